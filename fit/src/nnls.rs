//! Non-negative least squares, min ‖Ax − b‖ subject to x ≥ 0, by the active-set method of
//! Lawson & Hanson (Solving Least Squares Problems, 1974, ch. 23, algorithm NNLS). Each
//! passive-set subproblem is solved by a QR factorization of the passive columns (not the
//! normal equations, which would square the condition of the Galerkin regressors), so a
//! noise-free problem is solved to the conditioning of A. Tested against an exhaustive
//! active-set reference.

use nalgebra::{DMatrix, DVector};

/// Result of [`nnls`].
#[derive(Clone, Debug, PartialEq)]
pub struct Nnls {
    pub x: DVector<f64>,
    /// ‖Ax − b‖.
    pub residual_norm: f64,
    /// Outer iterations (variables moved into the passive set).
    pub iterations: usize,
}

/// Solves min ‖Ax − b‖, x ≥ 0. `tol` is the threshold on the dual wᵢ = [Aᵀ(b − Ax)]ᵢ below
/// which a variable stays at 0; `None` uses 10·ε·‖A‖₁·‖b‖ scaled by the column count.
pub fn nnls(a: &DMatrix<f64>, b: &DVector<f64>, tol: Option<f64>) -> Nnls {
    let (m, n) = a.shape();
    assert_eq!(b.len(), m, "nnls: A has {m} rows, b has {}", b.len());
    if m > 2 * n && n > 0 {
        // ‖Ax − b‖² = ‖Rx − Qᵀb‖² + ‖(I − QQᵀ)b‖² with A = QR (thin): the same minimizer
        // from an n × n problem, each passive-set solve then costs O(n³), not O(mn²).
        let qr = a.clone().qr();
        let (q, r) = (qr.q(), qr.r());
        let qtb = q.tr_mul(b);
        let small = nnls(&r, &qtb, tol.or(Some(default_tol(a, b))));
        let residual_norm = (b - a * &small.x).norm();
        return Nnls {
            residual_norm,
            ..small
        };
    }
    let tol = tol.unwrap_or_else(|| default_tol(a, b));
    let mut x = DVector::zeros(n);
    let mut passive = vec![false; n];
    let mut iterations = 0;
    let max_outer = 3 * n + 10;
    loop {
        let w = a.tr_mul(&(b - a * &x));
        // The most positive dual among the active (zero) variables.
        let cand = (0..n)
            .filter(|&j| !passive[j])
            .max_by(|&i, &j| w[i].total_cmp(&w[j]));
        let Some(j) = cand else { break };
        if w[j] <= tol || iterations >= max_outer {
            break;
        }
        iterations += 1;
        passive[j] = true;
        // Inner loop: solve on the passive set; step back to keep x ≥ 0.
        loop {
            let idx: Vec<usize> = (0..n).filter(|&k| passive[k]).collect();
            let z = solve_subset(a, b, &idx);
            if idx.iter().zip(z.iter()).all(|(_, &v)| v > 0.0) {
                x.fill(0.0);
                for (&k, &v) in idx.iter().zip(z.iter()) {
                    x[k] = v;
                }
                break;
            }
            // α = min over the non-positive z of x/(x − z).
            let mut alpha = f64::INFINITY;
            for (&k, &v) in idx.iter().zip(z.iter()) {
                if v <= 0.0 {
                    let d = x[k] - v;
                    if d > 0.0 {
                        alpha = alpha.min(x[k] / d);
                    } else {
                        alpha = 0.0;
                    }
                }
            }
            if !alpha.is_finite() {
                alpha = 0.0;
            }
            for (&k, &v) in idx.iter().zip(z.iter()) {
                x[k] += alpha * (v - x[k]);
            }
            for &k in &idx {
                if x[k] <= f64::EPSILON * x.amax().max(f64::MIN_POSITIVE) {
                    x[k] = 0.0;
                    passive[k] = false;
                }
            }
            if !passive.iter().any(|&p| p) {
                break;
            }
        }
    }
    let residual_norm = (b - a * &x).norm();
    Nnls {
        x,
        residual_norm,
        iterations,
    }
}

/// 10·ε·‖A‖₁·‖b‖∞ times the larger dimension: duals below it are rounding.
fn default_tol(a: &DMatrix<f64>, b: &DVector<f64>) -> f64 {
    let (m, n) = a.shape();
    10.0 * f64::EPSILON * a.abs().column_sum().max() * b.amax() * (n.max(m) as f64)
}

/// Unconstrained least squares on the columns `idx` (QR; SVD if QR is rank deficient).
pub fn solve_subset(a: &DMatrix<f64>, b: &DVector<f64>, idx: &[usize]) -> DVector<f64> {
    let m = a.nrows();
    let sub = DMatrix::from_fn(m, idx.len(), |r, c| a[(r, idx[c])]);
    let qr = sub.clone().qr();
    let r = qr.r();
    let ok = idx.len() <= m && (0..idx.len()).all(|k| r[(k, k)].abs() > 1e-14 * r[(0, 0)].abs());
    if ok {
        let qtb = qr.q().tr_mul(b);
        if let Some(z) = r.solve_upper_triangular(&qtb) {
            return z;
        }
    }
    sub.svd(true, true)
        .solve(b, 1e-14)
        .unwrap_or_else(|_| DVector::zeros(idx.len()))
}
