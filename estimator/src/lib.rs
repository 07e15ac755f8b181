//! Online estimation of the HEM's Galerkin density coefficients (ch. 6 of the seed), and of
//! the remanence P_R and reciprocal slope η, for the inverse filter. No I/O; no allocation in
//! [`Estimator::update`].
//!
//! ## The coefficient update (§6.1, eqs. (6.4)–(6.8), Theorem 6.1)
//! With a Galerkin density ν = ΘᵀΦ (6.4) the HEM output (2.9) is linear in Θ: the dipole states
//! depend on the field history and the grid only, never on the weights. The estimator keeps its
//! own model ([`plant::actuator::HysteresisActuator`], same kernel and grid as the plant's) and
//! each sample
//! 1. drives it with the field v the plant applied, giving û = g(P̂) with the current Θ̂;
//! 2. reads the regressor φ = ∂û/∂Θ = g'(P̂)·`galerkin_regressor` (∂P̂/∂Θ);
//! 3. forms the a-priori prediction error e = û − u against the measured output u (6.7);
//! 4. steps Θ̂ ← Π[Θ̂ − αγ e φ/(φᵀφ + δ)] (6.8, see [`gradient`] for the reading of the printed
//!    formula) with Π the projection on the configured box (lower bounds ≥ 0: positivity, §2.2),
//!    δ = ρ|φ_sat|² (ρ = `regularization`, 0 by default: the seed's form) and α ≤ 1 the factor
//!    that caps the step length at `max_step`·Σ|Θ̂(0)|. Capping is a smaller gain αγ ∈ (0, γ]
//!    for that one sample, so Theorem 6.1's decrease of ε is kept; it binds only when |e|/|φ|
//!    is large, which an exact model never produces (|e| ≤ |Θ̃||φ|) but a model that cannot
//!    represent the actuator does near the field where φ is small: there, without a cap, one
//!    sample can throw every coefficient onto a bound (observed with a 4×2 model of an 8×2
//!    actuator in closed loop: the L1 loop then saturated for good);
//! 5. every `publish_every` updates publishes a new version, which the controller's inverse
//!    filter applies with `ControlLaw::apply_parameters` `apply_delay` samples later.
//!
//! The model must see the same field history as the actuator: it is driven with the applied
//! field of every sample (also when the output is missing), its state can be imported from
//! another model on the same grid ([`Estimator::import_model_state`]), and after a (re)start
//! `warmup_samples` lets it forget its initial state before it may publish;
//! [`Estimator::resume_versions_from`] keeps version numbers increasing across restarts.
//!
//! If the true actuator is this model with some Θ* in the box, e = Θ̃ᵀφ exactly and
//! ε = |Θ̃|² decreases by γ(2−γ)e²/φᵀφ per step (6.10): for γ ∈ (0, 2) the errors are square
//! summable and e → 0 (Theorem 6.1); at γ = 2 the step is a reflection that keeps ε (the
//! update stalls), beyond 2 or below 0 the excited components grow (divergence); the tests
//! show all three. Θ̂ → Θ* itself needs persistent excitation: a field that keeps visiting
//! the coercive range with varying amplitude.
//!
//! ## P_R and η
//! *From data, on request* ([`material`]): the saturation branches of a major loop are parallel
//! lines P = E/η ± P_R (kernel (2.3)); a common-slope least-squares fit gives η (6.2)–(6.3)
//! and P_R (the lines' half distance); (6.1)'s value at E = 0 is reported beside it.
//!
//! *Jointly online* (`estimate = "joint"`, the seed's future work §6.4/§8.2), by
//! over-parameterization as in the Tao–Kokotović approach the seed cites for §6.2. For the
//! relaxation-free kernels each dipole contributes (E + E_I)/η ± P_R and its state does not
//! depend on η or P_R, so with the estimator's nominal η₀, P_R0
//!
//! ```text
//!   P = Σ_a Θ_a [A_a(E)/η + P_R·B_a(state)] = Σ_a θ^L_a ℓ_a + Σ_a θ^R_a r_a,
//!   ℓ_a = A_a/η₀,  r_a = P_R0·B_a,  θ^L = (η₀/η)·Θ,  θ^R = (P_R/P_R0)·Θ,
//! ```
//!
//! linear in the 2n-vector [θ^L, θ^R], so (6.8) and Theorem 6.1 apply unchanged. ℓ and r come
//! from two models that differ only in η (η₀ and η₀/2): their regressors g, g₂ give ℓ = g₂ − g
//! and r = 2g − g₂. Then, with the unit-mass convention ΣΘ_a = 1 (each basis function has unit
//! mass, §2.1.2 constraint 4): P_R = P_R0·Σθ^R, Θ = θ^R/Σθ^R, and η = η₀·(Σ_a Θ_a m_a)/(Σ_a θ^L_a m_a)
//! where m_a is basis a's quadrature mass (the slope of ℓ_a in E, measured at construction).
//! Assumptions: a relaxation-free kernel (`relaxation_free` or `boundary`; the thermal kernel's
//! switching rates depend on η and P_R); an output affine in P; the true density in the span
//! of the basis; and excitation that reaches the remanent part (switching) and the reversible
//! part (field amplitude changes). Only the products M/η and P_R·M are identifiable from data
//! (M the density mass); the unit-mass convention fixes M = 1.
//!
//! ```
//! use estimator::gradient::{normalized_gradient_step, parameter_error_sq};
//! // Theorem 6.1 on a toy linear regression: ε never increases for γ in (0, 2)
//! let truth = [0.5, 0.25, 0.25];
//! let mut theta = [0.0, 1.0, 0.0];
//! let mut eps = parameter_error_sq(&theta, &truth);
//! let eps0 = eps;
//! for k in 0..2000 {
//!     let x = k as f64 * 0.37;
//!     let phi = [x.sin(), (2.0 * x).cos(), 1.0];
//!     let e: f64 = (0..3).map(|i| (theta[i] - truth[i]) * phi[i]).sum();
//!     normalized_gradient_step(&mut theta, &phi, e, 1.2, 0.0);
//!     let next = parameter_error_sq(&theta, &truth);
//!     assert!(next <= eps + 1e-15);
//!     eps = next;
//! }
//! assert!(eps < 1e-6 * eps0);
//! ```

pub mod config;
pub mod gradient;
pub mod material;
pub mod online;
pub mod output;
pub mod stats;

pub use config::{BoundValue, BoundsConfig, EstimateKind, EstimatorConfig};
pub use material::{fit_material, MaterialEstimate, MaterialFitError, MaterialFitOptions};
pub use online::{Estimator, EstimatorCounters, JointEstimate};
pub use stats::TenthsRms;
