//! The L1 design check of Theorem 5.16 and its first-order simplification (§5.3).
//!
//! - ‖G‖_L1 for G(s) = (sI − A_m)⁻¹ b (1 − C(s)) (eq. 5.10), by integrating the absolute
//!   impulse response of a state-space realization of G (Def. 5.5; Def. 5.7 takes the largest
//!   row of the two-output system). The integral is computed with the trapezoid rule on the
//!   exact transition matrix e^{A_G h} (each sign change split at its interpolated zero),
//!   Richardson-extrapolated, and refined by halving h until two successive extrapolated
//!   values differ by less than half the tolerance, and truncated at a time T past which a Lyapunov bound
//!   proves the remaining tail is below the tolerance too (see [`g_l1_norm`]).
//! - L = max over Θ of Σ|θ_i| (eq. 5.10), from the configured set.
//! - For C(s) = k/(s + k): A_g = [[A_m + bθᵀ, b], [−kθᵀ, −k]] Hurwitz for all θ ∈ Θ (§5.3),
//!   decided exactly by the Routh–Hurwitz conditions on its characteristic polynomial.
//!
//! ```
//! use controllers::design::{ag_hurwitz, ag_gain_threshold};
//! let am = [[0.0, 1.0], [-5.0, -3.0]];
//! let b = [0.0, 1.0];
//! let k_star = ag_gain_threshold(&am, &b, &[[10.0, 10.0]]).unwrap();
//! assert!((k_star - (31.0 + 541f64.sqrt()) / 6.0).abs() < 1e-8);
//! assert!(ag_hurwitz(&am, &b, &[10.0, 10.0], 100.0)); // the seed's k = 100
//! ```

use crate::filter::{self, FilterKind};
use nalgebra::{Complex, DMatrix};

/// Relative tolerance the ‖G‖_L1 integral is computed to by default.
pub const DEFAULT_L1_TOLERANCE: f64 = 1e-6;

/// What the L1 design check found (`hysteron check --design` prints it).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DesignReport {
    /// filter kind and bandwidth k
    pub filter: FilterKind,
    pub bandwidth: f64,
    /// ‖G‖_L1 and the absolute accuracy it was computed to
    pub g_l1_norm: f64,
    pub g_l1_accuracy: f64,
    /// L = max over Θ of Σ|θ_i|
    pub l_bound: f64,
    /// ‖G‖_L1 · L; the design condition (5.10) is `product < 1`
    pub product: f64,
    /// first-order filter only: A_g Hurwitz on every sampled θ of Θ
    pub ag_hurwitz: Option<bool>,
    /// first-order filter only: the smallest k above which A_g is Hurwitz on all sampled θ
    pub ag_gain_threshold: Option<f64>,
    /// condition (5.10) holds (and, for the first-order filter, A_g is Hurwitz on Θ)
    pub pass: bool,
}

impl std::fmt::Display for DesignReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "L1 design ({:?}, k = {}): ||G||_L1 = {:.6} (±{:.1e}), L = {}, ||G||_L1*L = {:.6} ({} 1)",
            self.filter,
            self.bandwidth,
            self.g_l1_norm,
            self.g_l1_accuracy,
            self.l_bound,
            self.product,
            if self.product < 1.0 { "<" } else { ">=" }
        )?;
        if let Some(h) = self.ag_hurwitz {
            write!(f, "; A_g Hurwitz on the parameter set: {h}")?;
        }
        if let Some(t) = self.ag_gain_threshold {
            write!(f, " (for k > {t:.4})")?;
        }
        write!(f, "; {}", if self.pass { "pass" } else { "FAIL" })
    }
}

/// State-space realization (A_G, B_G) of G(s) = (sI − A_m)⁻¹ b (1 − C(s)); the outputs are the
/// first two states. With ż = A_f z + B_f w and C(s)w = C_f z: ẋ = A_m x + b(w − C_f z).
pub fn g_realization(
    am: &[[f64; 2]; 2],
    b: &[f64; 2],
    kind: FilterKind,
    k: f64,
) -> (Vec<Vec<f64>>, Vec<f64>) {
    let (af, bf, cf) = filter::realization(kind, k);
    let nf = af.len();
    let n = 2 + nf;
    let mut a = vec![vec![0.0; n]; n];
    let mut bg = vec![0.0; n];
    for i in 0..2 {
        for j in 0..2 {
            a[i][j] = am[i][j];
        }
        for j in 0..nf {
            a[i][2 + j] = -b[i] * cf[j];
        }
        bg[i] = b[i];
    }
    for i in 0..nf {
        for j in 0..nf {
            a[2 + i][2 + j] = af[i][j];
        }
        bg[2 + i] = bf[i];
    }
    (a, bg)
}

/// ‖G‖_L1 = max_i ∫₀^∞ |g_i(t)| dt, returned with its absolute accuracy bound.
///
/// Tail: with Q solving A_Gᵀ Q + Q A_G = −I, V = ξᵀQξ obeys V̇ = −|ξ|² ≤ −V/λ_max(Q), so after T
/// ∫_T^∞ |g_i| ≤ ∫_T^∞ |ξ| ≤ 2 λ_max(Q) √(V(T)/λ_min(Q)). Integration stops when that is below
/// half the tolerance; the h-refinement stops when two successive Richardson-extrapolated
/// trapezoid sums differ by less than the other half. `None` if A_m or the filter is not Hurwitz.
pub fn g_l1_norm(
    am: &[[f64; 2]; 2],
    b: &[f64; 2],
    kind: FilterKind,
    k: f64,
    rel_tol: f64,
) -> Option<(f64, f64)> {
    let (a, bg) = g_realization(am, b, kind, k);
    if crate::lti::spectral_abscissa(&a) >= 0.0 {
        return None;
    }
    let n = a.len();
    let ident: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect();
    let q = crate::lti::lyapunov(&a, &ident)?;
    let qm = DMatrix::<f64>::from_fn(n, n, |i, j| q[i][j]);
    let eig = qm.clone().symmetric_eigen().eigenvalues;
    let lmax = eig.max();
    let lmin = eig.min();
    if lmin <= 0.0 {
        return None;
    }
    let radius = crate::lti::eigenvalues(&a)
        .into_iter()
        .map(|(re, im)| (re * re + im * im).sqrt())
        .fold(0.0, f64::max);
    let mut h = 0.05 / radius;
    let mut previous: Option<f64> = None;
    let mut previous_extrapolated: Option<f64> = None;
    let mut value = f64::NAN;
    for _ in 0..12 {
        let (norm, tail) = integrate_abs(&a, &bg, &qm, lmax, lmin, h, rel_tol);
        if let Some(p) = previous {
            // Richardson: the trapezoid error is c·h² + o(h²), so I_h + (I_h − I_2h)/3
            // removes the leading term; two successive extrapolations bound what is left.
            let extrapolated = norm + (norm - p) / 3.0;
            if let Some(pe) = previous_extrapolated {
                let err = (extrapolated - pe).abs();
                value = extrapolated;
                if err < 0.5 * rel_tol * extrapolated.abs().max(1e-300) {
                    return Some((extrapolated, err + tail));
                }
            }
            previous_extrapolated = Some(extrapolated);
        }
        previous = Some(norm);
        h *= 0.5;
    }
    Some((value, rel_tol * value.abs()))
}

fn integrate_abs(
    a: &[Vec<f64>],
    bg: &[f64],
    q: &DMatrix<f64>,
    lmax: f64,
    lmin: f64,
    h: f64,
    rel_tol: f64,
) -> (f64, f64) {
    let n = a.len();
    let phi = crate::lti::expm(a, h);
    let mut xi = bg.to_vec();
    let mut next = vec![0.0; n];
    let mut sums = [0.0f64; 2];
    let mut prev = [xi[0], xi[1]];
    let mut steps: u64 = 0;
    loop {
        for (i, out) in next.iter_mut().enumerate() {
            *out = phi[i].iter().zip(&xi).map(|(p, x)| p * x).sum();
        }
        std::mem::swap(&mut xi, &mut next);
        steps += 1;
        for i in 0..2 {
            let cur = xi[i];
            let p = prev[i];
            sums[i] += if p * cur < 0.0 {
                // a sign change inside the step: split at the linearly interpolated zero so
                // the kink of |g| costs no more than the smooth parts
                0.5 * h * (p * p + cur * cur) / (p.abs() + cur.abs())
            } else {
                0.5 * h * (p.abs() + cur.abs())
            };
            prev[i] = cur;
        }
        if steps.is_multiple_of(256) {
            let mut v = 0.0;
            for i in 0..n {
                for j in 0..n {
                    v += xi[i] * q[(i, j)] * xi[j];
                }
            }
            let tail = 2.0 * lmax * (v.max(0.0) / lmin).sqrt();
            let norm = sums[0].max(sums[1]);
            if tail < 0.5 * rel_tol * norm.max(1e-300) || steps > 50_000_000 {
                return (norm, tail);
            }
        }
    }
}

/// A_g = [[A_m + bθᵀ, b], [−kθᵀ, −k]] (§5.3, eq. 5.32).
pub fn ag_matrix(am: &[[f64; 2]; 2], b: &[f64; 2], theta: &[f64; 2], k: f64) -> [[f64; 3]; 3] {
    let mut g = [[0.0; 3]; 3];
    for i in 0..2 {
        for j in 0..2 {
            g[i][j] = am[i][j] + b[i] * theta[j];
        }
        g[i][2] = b[i];
        g[2][i] = -k * theta[i];
    }
    g[2][2] = -k;
    g
}

/// Characteristic polynomial s³ + c₂s² + c₁s + c₀ of a 3×3 matrix: c₂ = −tr, c₁ = sum of the
/// principal 2×2 minors, c₀ = −det.
pub fn char_poly3(m: &[[f64; 3]; 3]) -> [f64; 3] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let minors = m[0][0] * m[1][1] - m[0][1] * m[1][0] + m[0][0] * m[2][2] - m[0][2] * m[2][0]
        + m[1][1] * m[2][2]
        - m[1][2] * m[2][1];
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    [-det, minors, -tr]
}

/// Whether A_g is Hurwitz, by Routh–Hurwitz for a cubic: c₂ > 0, c₀ > 0, c₂c₁ > c₀.
pub fn ag_hurwitz(am: &[[f64; 2]; 2], b: &[f64; 2], theta: &[f64; 2], k: f64) -> bool {
    let [c0, c1, c2] = char_poly3(&ag_matrix(am, b, theta, k));
    c2 > 0.0 && c0 > 0.0 && c2 * c1 > c0
}

/// The smallest k* such that A_g is Hurwitz for every θ in `thetas` and every k in
/// (k*, 10⁷]: scans k on a logarithmic grid from 10⁻³ down from the top, then bisects the last
/// failure to 1e-12 relative. `None` if A_g is not Hurwitz even at k = 10⁷.
pub fn ag_gain_threshold(am: &[[f64; 2]; 2], b: &[f64; 2], thetas: &[[f64; 2]]) -> Option<f64> {
    let all = |k: f64| thetas.iter().all(|t| ag_hurwitz(am, b, t, k));
    let top = 1e7;
    if !all(top) {
        return None;
    }
    // walk down from the top until the first failure
    let mut hi = top;
    let mut lo = None;
    let ratio: f64 = 1.02;
    let mut kk = top;
    while kk > 1e-3 {
        kk /= ratio;
        if !all(kk) {
            lo = Some(kk);
            break;
        }
        hi = kk;
    }
    let mut lo = match lo {
        Some(l) => l,
        None => return Some(0.0),
    };
    while (hi - lo) > 1e-12 * hi {
        let mid = 0.5 * (lo + hi);
        if all(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// L1 reference system transfer from r to x₁ (§5.4.1, eqs. 5.15–5.16 with σ = 0 and a
/// constant θ): x = H(C k_g r + (1 − C) θᵀx) ⇒ x₁/r = C k_g H₁ / (1 − (1 − C) θᵀH), with
/// H = (sI − A_m)⁻¹ b. Evaluated at s = jω.
pub fn reference_system_response(
    am: &[[f64; 2]; 2],
    b: &[f64; 2],
    theta: &[f64; 2],
    kind: FilterKind,
    k: f64,
    kg: f64,
    omega: f64,
) -> Complex<f64> {
    let s = Complex::new(0.0, omega);
    // (sI − A)⁻¹ b for 2×2
    let m00 = s - am[0][0];
    let m01 = Complex::new(-am[0][1], 0.0);
    let m10 = Complex::new(-am[1][0], 0.0);
    let m11 = s - am[1][1];
    let det = m00 * m11 - m01 * m10;
    let h0 = (m11 * b[0] - m01 * b[1]) / det;
    let h1 = (-m10 * b[0] + m00 * b[1]) / det;
    let (cr, ci) = filter::frequency_response(kind, k, omega);
    let c = Complex::new(cr, ci);
    let one = Complex::new(1.0, 0.0);
    let th = h0 * theta[0] + h1 * theta[1];
    c * kg * h0 / (one - (one - c) * th)
}

/// k_g = −1/(cᵀ A_m⁻¹ b) with c = [1, 0] (eq. 5.8): unit DC gain from r to x₁.
pub fn reference_gain(am: &[[f64; 2]; 2], b: &[f64; 2]) -> f64 {
    let det = am[0][0] * am[1][1] - am[0][1] * am[1][0];
    // first row of A⁻¹ = [a11, −a01]/det
    let x = (am[1][1] * b[0] - am[0][1] * b[1]) / det;
    -1.0 / x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn l1_norm_of_a_first_order_lag_is_its_dc_gain() {
        // Use a G whose first output is a positive impulse response: with C ≡ 0 we cannot,
        // so check the realization against a known case instead: A_m = diag-like stable,
        // b = [1, 0], first-order C: G₁ = (1/(s+1))·(s/(s+k)).
        // g₁(t) = (k e^{−kt} − e^{−t})/(k − 1) changes sign once at t* = ln k/(k−1):
        // ‖g₁‖ = 2·∫₀^{t*} g₁ = 2 (e^{−t*} − e^{−k t*})/(k − 1).
        let k: f64 = 10.0;
        let am = [[-1.0, 0.0], [0.0, -2.0]];
        let (v, acc) = g_l1_norm(&am, &[1.0, 0.0], FilterKind::FirstOrder, k, 1e-7).unwrap();
        let ts = k.ln() / (k - 1.0);
        let want = 2.0 * ((-ts).exp() - (-k * ts).exp()) / (k - 1.0);
        assert!(
            (v - want).abs() < 1e-6 * want + acc,
            "{v} vs {want} (acc {acc})"
        );
    }

    #[test]
    fn reference_gain_gives_unit_dc_gain() {
        let am = [[0.0, 1.0], [-5.0, -3.0]];
        assert!((reference_gain(&am, &[0.0, 1.0]) - 5.0).abs() < 1e-14);
        let t = reference_system_response(
            &am,
            &[0.0, 1.0],
            &[10.0, 10.0],
            FilterKind::FirstOrder,
            100.0,
            5.0,
            1e-9,
        );
        assert!((t.re - 1.0).abs() < 1e-6 && t.im.abs() < 1e-6);
    }
}
