//! Small linear-time-invariant helpers used at construction time: exact zero-order-hold
//! discretization through the matrix exponential, and the continuous Lyapunov equation.
//!
//! Everything here allocates (nalgebra `DMatrix`) and is called only from `build`, never
//! from a periodic `step`.
//!
//! ```
//! use controllers::lti::zoh;
//! // ẋ = -x + u over 0.1 s: Φ = e^{-0.1}, Γ = 1 - e^{-0.1}
//! let (phi, gamma) = zoh(&[vec![-1.0]], &[1.0], 0.1);
//! assert!((phi[0][0] - (-0.1f64).exp()).abs() < 1e-14);
//! assert!((gamma[0] - (1.0 - (-0.1f64).exp())).abs() < 1e-14);
//! ```

use nalgebra::DMatrix;

/// Exact zero-order-hold discretization of ẋ = A x + B u over `dt`:
/// Φ = e^{A dt}, Γ = ∫₀^dt e^{A τ} dτ B, both read off the exponential of the augmented
/// matrix [[A, B], [0, 0]]·dt (Van Loan's construction), so a singular A needs no special case.
pub fn zoh(a: &[Vec<f64>], b: &[f64], dt: f64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let n = a.len();
    let mut m = DMatrix::<f64>::zeros(n + 1, n + 1);
    for i in 0..n {
        for j in 0..n {
            m[(i, j)] = a[i][j] * dt;
        }
        m[(i, n)] = b[i] * dt;
    }
    let e = m.exp();
    let phi = (0..n)
        .map(|i| (0..n).map(|j| e[(i, j)]).collect())
        .collect();
    let gamma = (0..n).map(|i| e[(i, n)]).collect();
    (phi, gamma)
}

/// Matrix exponential e^{A t} (construction-time helper).
pub fn expm(a: &[Vec<f64>], t: f64) -> Vec<Vec<f64>> {
    let n = a.len();
    let m = DMatrix::<f64>::from_fn(n, n, |i, j| a[i][j] * t);
    let e = m.exp();
    (0..n)
        .map(|i| (0..n).map(|j| e[(i, j)]).collect())
        .collect()
}

/// Solves Aᵀ P + P A = −Q for symmetric P by the Kronecker form
/// (I ⊗ Aᵀ + Aᵀ ⊗ I) vec(P) = −vec(Q). Returns `None` when A has eigenvalues λᵢ + λⱼ = 0
/// (then the equation is singular; a Hurwitz A never is).
pub fn lyapunov(a: &[Vec<f64>], q: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let nn = n * n;
    let mut k = DMatrix::<f64>::zeros(nn, nn);
    // vec is column-major: index (i, j) ↦ i + n j.
    // (Aᵀ P)_{ij} = Σ_l A_{li} P_{lj};  (P A)_{ij} = Σ_l P_{il} A_{lj}.
    for i in 0..n {
        for j in 0..n {
            let row = i + n * j;
            for l in 0..n {
                k[(row, l + n * j)] += a[l][i];
                k[(row, i + n * l)] += a[l][j];
            }
        }
    }
    let rhs = DMatrix::<f64>::from_fn(nn, 1, |r, _| -q[r % n][r / n]);
    let sol = k.lu().solve(&rhs)?;
    let mut p = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..n {
            p[i][j] = sol[(i + n * j, 0)];
        }
    }
    // symmetrize against rounding
    for i in 0..n {
        for j in (i + 1)..n {
            let s = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = s;
            p[j][i] = s;
        }
    }
    Some(p)
}

/// Eigenvalues of a real square matrix (real, imaginary parts).
pub fn eigenvalues(a: &[Vec<f64>]) -> Vec<(f64, f64)> {
    let n = a.len();
    let m = DMatrix::<f64>::from_fn(n, n, |i, j| a[i][j]);
    m.complex_eigenvalues()
        .iter()
        .map(|z| (z.re, z.im))
        .collect()
}

/// Largest real part of the eigenvalues of `a` (negative ⇔ Hurwitz).
pub fn spectral_abscissa(a: &[Vec<f64>]) -> f64 {
    eigenvalues(a)
        .into_iter()
        .map(|(re, _)| re)
        .fold(f64::NEG_INFINITY, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoh_matches_closed_form_for_double_integrator() {
        // ẍ = u: Φ = [[1, h], [0, 1]], Γ = [h²/2, h]
        let h = 0.01;
        let (phi, gamma) = zoh(&[vec![0.0, 1.0], vec![0.0, 0.0]], &[0.0, 1.0], h);
        assert!((phi[0][1] - h).abs() < 1e-15);
        assert!((gamma[0] - h * h / 2.0).abs() < 1e-15);
        assert!((gamma[1] - h).abs() < 1e-15);
    }

    #[test]
    fn lyapunov_solves_the_equation() {
        let a = vec![vec![0.0, 1.0], vec![-5.0, -3.0]];
        let p = lyapunov(&a, &[vec![1.0, 0.0], vec![0.0, 1.0]]).unwrap();
        for i in 0..2 {
            for j in 0..2 {
                let mut s = 0.0;
                for l in 0..2 {
                    s += a[l][i] * p[l][j] + p[i][l] * a[l][j];
                }
                let want = if i == j { -1.0 } else { 0.0 };
                assert!((s - want).abs() < 1e-12, "({i},{j}) {s}");
            }
        }
        assert!(p[0][0] > 0.0 && p[0][0] * p[1][1] - p[0][1] * p[1][0] > 0.0);
    }

    #[test]
    fn spectral_abscissa_of_unstable_plant() {
        // A = [[0,1],[5,7]]: λ = (7 ± √69)/2, the larger ≈ 7.653
        let s = spectral_abscissa(&[vec![0.0, 1.0], vec![5.0, 7.0]]);
        assert!((s - (7.0 + 69f64.sqrt()) / 2.0).abs() < 1e-10);
    }
}
