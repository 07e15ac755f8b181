//! The normalized-gradient step of eq. (6.8) and the projection onto the coefficient bounds.
//!
//! **Reading of (6.8).** The seed prints
//! `Θ̂(n+1) = Θ̂(n) − γ e(n+1) P_max Φ(n+1) / (Φᵀ(n+1) Φ(n+1))`, where Φ are the joint basis
//! values and `P_max` bounds the kernel, so `P_max Φ` bounds the sensitivity of the output to Θ
//! (6.7). As printed the units do not close (Θ would carry `[P]²`). The self-consistent reading,
//! and the one under which the proof (6.9)–(6.12) holds with equality, uses the exact
//! sensitivity `φ(n+1) = ∂û/∂Θ` (the regressor: the kernel-weighted quadrature of each basis
//! function, which the HEM returns as `galerkin_regressor`), so that `e = Θ̃ᵀφ` exactly:
//!
//! ```text
//!   Θ̂(n+1) = Π[ Θ̂(n) − γ e(n+1) φ(n+1) / (φᵀ(n+1) φ(n+1) + δ) ]
//! ```
//!
//! with Π the projection onto the box of bounds (Definition 5.15's role: keep the estimate in a
//! known set; a box projection is non-expansive towards any point of the box, so it never undoes
//! the decrease of ε) and δ ≥ 0 an optional regularization of the normalization. With δ = 0,
//! (6.10) becomes `ε(n+1) = ε(n) − γ(2−γ) e²/(φᵀφ)` before projection, which the tests check.
//!
//! ```
//! use estimator::gradient::{normalized_gradient_step, Bounds};
//! let truth = [0.3, 0.7];
//! let mut theta = [1.0, 0.0];
//! let phi = [2.0, 1.0];
//! let e = (theta[0] - truth[0]) * phi[0] + (theta[1] - truth[1]) * phi[1]; // û − u
//! normalized_gradient_step(&mut theta, &phi, e, 1.0, 0.0);
//! // γ = 1 removes the whole prediction error along φ in one step:
//! let e_after = (theta[0] - truth[0]) * phi[0] + (theta[1] - truth[1]) * phi[1];
//! assert!(e_after.abs() < 1e-12);
//! Bounds::positive(2).project(&mut theta);
//! assert!(theta.iter().all(|c| *c >= 0.0));
//! ```

/// Applies one step of (6.8) in place. Returns `false` (and leaves `theta` unchanged) when the
/// normalization `φᵀφ + δ` is zero or not finite, i.e. when the sample carries no information
/// about Θ. `e` is the a-priori prediction error `û(n+1) − u(n+1)` computed with Θ̂(n).
///
/// The gain is not checked here: the analysis tests use γ outside (0, 2) on purpose; the
/// configuration rejects it (see [`crate::config::EstimatorConfig::validate`]).
pub fn normalized_gradient_step(
    theta: &mut [f64],
    phi: &[f64],
    e: f64,
    gain: f64,
    regularization: f64,
) -> bool {
    debug_assert_eq!(theta.len(), phi.len());
    let norm: f64 = phi.iter().map(|p| p * p).sum::<f64>() + regularization;
    if !(norm.is_finite() && norm > 0.0 && e.is_finite()) {
        return false;
    }
    // eq. (6.8), self-consistent reading (module docs)
    let scale = gain * e / norm;
    for (t, p) in theta.iter_mut().zip(phi) {
        *t -= scale * p;
    }
    true
}

/// [`normalized_gradient_step`] with the step length capped at `max_step`: a longer step is
/// shortened along its own direction, i.e. taken with the gain αγ, α = max_step/|ΔΘ| < 1, so
/// ε still falls by αγ(2 − αγ)e²/φᵀφ ≥ 0. Returns the factor α applied (1 = uncapped), or
/// `None` when the sample carries no information (no update).
pub fn capped_gradient_step(
    theta: &mut [f64],
    phi: &[f64],
    e: f64,
    gain: f64,
    regularization: f64,
    max_step: f64,
) -> Option<f64> {
    let norm: f64 = phi.iter().map(|p| p * p).sum::<f64>() + regularization;
    if !(norm.is_finite() && norm > 0.0 && e.is_finite()) {
        return None;
    }
    // |ΔΘ| = |γ e| |φ| / (φᵀφ + δ)
    let length = (gain * e).abs() * (norm - regularization).max(0.0).sqrt() / norm;
    let alpha = if length > max_step {
        max_step / length
    } else {
        1.0
    };
    normalized_gradient_step(theta, phi, e, alpha * gain, regularization).then_some(alpha)
}

/// Inner product Θᵀφ: the linear prediction of the output from coefficients and regressor.
pub fn linear_prediction(theta: &[f64], phi: &[f64]) -> f64 {
    theta.iter().zip(phi).map(|(t, p)| t * p).sum()
}

/// Squared parameter error ε = Θ̃ᵀΘ̃ of (6.9).
pub fn parameter_error_sq(estimate: &[f64], truth: &[f64]) -> f64 {
    estimate
        .iter()
        .zip(truth)
        .map(|(a, b)| (a - b) * (a - b))
        .sum()
}

/// Per-coefficient box `[lower_i, upper_i]`. §2.2 requires positivity of the Galerkin
/// coefficients, so every configured lower bound is at least 0; upper bounds may be `+∞`.
/// Preallocated: projecting never allocates.
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl Bounds {
    /// `[0, ∞)` for each of `n` coefficients: the positivity constraint of §2.2.
    pub fn positive(n: usize) -> Self {
        Self {
            lower: vec![0.0; n],
            upper: vec![f64::INFINITY; n],
        }
    }

    /// A box from per-coefficient limits. The caller has validated `lower ≤ upper`.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Self {
        assert_eq!(lower.len(), upper.len(), "bounds of different lengths");
        Self { lower, upper }
    }

    /// No constraint at all (`(−∞, ∞)`): only for the analysis of (6.8) outside its theorem.
    pub fn unbounded(n: usize) -> Self {
        Self {
            lower: vec![f64::NEG_INFINITY; n],
            upper: vec![f64::INFINITY; n],
        }
    }

    pub fn len(&self) -> usize {
        self.lower.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lower.is_empty()
    }

    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Euclidean projection onto the box (componentwise clamp). Returns how many components
    /// were moved, which the estimator counts (a bound that is always active says the model
    /// basis or the bounds are wrong).
    pub fn project(&self, theta: &mut [f64]) -> usize {
        let mut moved = 0;
        for ((t, lo), hi) in theta.iter_mut().zip(&self.lower).zip(&self.upper) {
            let c = t.clamp(*lo, *hi);
            if c != *t {
                *t = c;
                moved += 1;
            }
        }
        moved
    }

    /// Whether every component lies in the box.
    pub fn contains(&self, theta: &[f64]) -> bool {
        theta
            .iter()
            .zip(self.lower.iter().zip(&self.upper))
            .all(|(t, (lo, hi))| *t >= *lo && *t <= *hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (6.10) with equality: one step changes ε by exactly −γ(2−γ)e²/φᵀφ.
    #[test]
    fn epsilon_decrease_matches_6_10() {
        let truth = [0.2, 0.5, 1.3];
        let phi = [0.7, -0.1, 0.4];
        for &gain in &[0.1, 0.5, 1.0, 1.5, 1.9, 2.0, 2.5, -0.3] {
            let mut theta = [1.0, 0.0, 0.4];
            let e: f64 = theta
                .iter()
                .zip(&truth)
                .zip(&phi)
                .map(|((t, c), p)| (t - c) * p)
                .sum();
            let eps0 = parameter_error_sq(&theta, &truth);
            assert!(normalized_gradient_step(&mut theta, &phi, e, gain, 0.0));
            let eps1 = parameter_error_sq(&theta, &truth);
            let norm: f64 = phi.iter().map(|p| p * p).sum();
            let predicted = eps0 - gain * (2.0 - gain) * e * e / norm;
            assert!(
                (eps1 - predicted).abs() < 1e-12,
                "gain {gain}: {eps1} vs {predicted}"
            );
        }
    }

    #[test]
    fn capped_step_is_a_smaller_gain() {
        let truth = [0.2, 0.5];
        let phi = [1e-3, 2e-3];
        let mut theta = [3.0, 1.0];
        let e = (theta[0] - truth[0]) * phi[0] + (theta[1] - truth[1]) * phi[1];
        let eps0 = parameter_error_sq(&theta, &truth);
        let before = theta;
        let alpha = capped_gradient_step(&mut theta, &phi, e, 1.0, 0.0, 0.1).unwrap();
        assert!(alpha < 1.0);
        let step = ((theta[0] - before[0]).powi(2) + (theta[1] - before[1]).powi(2)).sqrt();
        assert!((step - 0.1).abs() < 1e-12, "{step}");
        assert!(parameter_error_sq(&theta, &truth) < eps0);
        let mut t2 = before;
        assert_eq!(
            capped_gradient_step(&mut t2, &phi, e, 1.0, 0.0, 1e9),
            Some(1.0)
        );
    }

    #[test]
    fn zero_regressor_is_no_update() {
        let mut theta = [1.0, 2.0];
        assert!(!normalized_gradient_step(
            &mut theta,
            &[0.0, 0.0],
            1.0,
            1.0,
            0.0
        ));
        assert_eq!(theta, [1.0, 2.0]);
        assert!(!normalized_gradient_step(
            &mut theta,
            &[1.0, 0.0],
            f64::NAN,
            1.0,
            0.0
        ));
        assert_eq!(theta, [1.0, 2.0]);
    }

    #[test]
    fn projection_clamps_and_counts() {
        let b = Bounds::new(vec![0.0, 0.0, 1.0], vec![1.0, f64::INFINITY, 2.0]);
        let mut t = [-0.5, 7.0, 3.0];
        assert_eq!(b.project(&mut t), 2);
        assert_eq!(t, [0.0, 7.0, 2.0]);
        assert!(b.contains(&t));
    }
}
