//! The actuator's output map u = g(P) as the estimator needs it: its value and its slope
//! g'(P), so that the regressor in output units is ∂û/∂Θ = g'(P̂)·∂P̂/∂Θ.
//!
//! ```
//! use estimator::output::OutputLaw;
//! let g = OutputLaw::Affine { slope: 2000.0, offset: 0.0 };
//! assert_eq!(g.value(0.01), 20.0);
//! assert_eq!(g.slope(0.01), 2000.0);
//! ```

use plant::{ActuatorParams, OutputMap};

/// g(P), resolved once at construction (P^τ defaulted from the model).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OutputLaw {
    /// u = slope·P + offset: `polarization` (scale·P) and `linearized_force` (A·h1·(P − P^τ)).
    Affine { slope: f64, offset: f64 },
    /// (3.6): u = A[h1(P − P^τ) + h2(P − P^τ)²].
    Force {
        area: f64,
        h1: f64,
        h2: f64,
        p_tau: f64,
    },
}

impl OutputLaw {
    /// `poled_remanence` is the model's own P^τ (its polarization after poling), used when the
    /// config leaves `p_tau` out, as the actuator does.
    pub fn from_params(p: &ActuatorParams, poled_remanence: f64) -> Self {
        match &p.output {
            OutputMap::Polarization { scale } => OutputLaw::Affine {
                slope: *scale,
                offset: 0.0,
            },
            OutputMap::LinearizedForce { area, h1, p_tau } => {
                let pt = p_tau.unwrap_or(poled_remanence);
                OutputLaw::Affine {
                    slope: area * h1,
                    offset: -area * h1 * pt,
                }
            }
            OutputMap::Force {
                area,
                h1,
                h2,
                p_tau,
            } => OutputLaw::Force {
                area: *area,
                h1: *h1,
                h2: *h2,
                p_tau: p_tau.unwrap_or(poled_remanence),
            },
        }
    }

    pub fn value(&self, p: f64) -> f64 {
        match *self {
            OutputLaw::Affine { slope, offset } => slope * p + offset,
            // eq. (3.6)
            OutputLaw::Force {
                area,
                h1,
                h2,
                p_tau,
            } => {
                let d = p - p_tau;
                area * (h1 * d + h2 * d * d)
            }
        }
    }

    /// dg/dP at P.
    pub fn slope(&self, p: f64) -> f64 {
        match *self {
            OutputLaw::Affine { slope, .. } => slope,
            OutputLaw::Force {
                area,
                h1,
                h2,
                p_tau,
            } => area * (h1 + 2.0 * h2 * (p - p_tau)),
        }
    }

    /// Whether u is affine in P, so that û is linear in Θ and Theorem 6.1 applies as stated.
    pub fn is_affine(&self) -> bool {
        matches!(self, OutputLaw::Affine { .. })
    }
}
