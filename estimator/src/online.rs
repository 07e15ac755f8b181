//! The online estimator: its own HEM driven with the applied field, the prediction error
//! against the measured actuator output, and the update (6.8) of the Galerkin coefficients.
//!
//! ```
//! use estimator::{Estimator, EstimatorConfig};
//! use plant::actuator::HysteresisActuator;
//!
//! let model: plant::ActuatorParams = toml::from_str(r#"
//!     kernel = "relaxation_free"
//!     remanence = 0.045
//!     reciprocal_slope = 4.0e8
//!     [density]
//!     kind = "galerkin"
//!     coercive_mean = 1.05e5
//!     coercive_shape = 0.3018
//!     interaction_variance = 2.1924e11
//!     coercive_basis = 3
//!     interaction_basis = 1
//!     coefficients = [0.2, 0.5, 0.3]
//!     [quadrature]
//!     coercive_intervals = 8
//!     interaction_intervals = 8
//! "#).unwrap();
//! // the truth has other coefficients than the estimator's model
//! let mut truth_params = model.clone();
//! if let plant::hem::DensityParams::Galerkin { coefficients, .. } = &mut truth_params.density {
//!     *coefficients = Some(vec![0.6, 0.1, 0.3]);
//! }
//! let mut truth = HysteresisActuator::new(&truth_params).unwrap();
//! let cfg = EstimatorConfig { gain: 1.0, model: Some(model), ..Default::default() };
//! let mut est = Estimator::new(&cfg, None).unwrap();
//! let (dt, n) = (1e-3, 20_000);
//! let mut rms = estimator::TenthsRms::new(n);
//! for k in 0..n {
//!     let t = k as f64 * dt;
//!     // a sine whose amplitude wanders through the coercive range: persistent excitation
//!     let v = 1.5e6 * (2.0 * std::f64::consts::PI * t).sin() * (0.6 - 0.4 * (0.37 * t).sin());
//!     let u = truth.forward(v, dt).unwrap();
//!     est.update(v, u, dt);
//!     rms.push(est.last_prediction_error());
//! }
//! assert!(rms.last_tenth_rms().unwrap() < 0.2 * rms.first_tenth_rms().unwrap());
//! assert_eq!(est.version(), est.counters().updates);
//! ```

use plant::actuator::HysteresisActuator;
use plant::hem::DensityParams;
use plant::{ActuatorParams, InitialState, KernelKind, ParamError};

use crate::config::{EstimateKind, EstimatorConfig};
use crate::gradient::{capped_gradient_step, linear_prediction, Bounds};
use crate::output::OutputLaw;

/// What happened so far; all counts are since construction (or [`Estimator::reset`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EstimatorCounters {
    /// Calls to [`Estimator::update`].
    pub samples: u64,
    /// Steps of (6.8) taken.
    pub updates: u64,
    /// Coefficient versions published (the current version number).
    pub publications: u64,
    /// Samples whose field was not finite or that the model refused: the model did not advance.
    pub rejected_field: u64,
    /// Samples without a finite measured output: the model advanced, no update.
    pub missing_output: u64,
    /// Updates skipped because |e| was inside the dead zone.
    pub dead_zone: u64,
    /// Updates skipped because the regressor was zero (no information in the sample).
    pub no_excitation: u64,
    /// Updates after which the projection moved at least one coefficient.
    pub projected: u64,
    /// Updates whose length `max_step` capped.
    pub capped: u64,
}

/// P_R and η estimated jointly online, with the unit-mass coefficients (estimate = "joint").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointEstimate {
    pub remanence: f64,
    pub reciprocal_slope: f64,
}

/// The second model of the joint estimate and the reversible masses it needs.
#[derive(Clone)]
struct Joint {
    /// Same model with η/2: the difference of the two regressors is the reversible part.
    twin: HysteresisActuator,
    twin_regressor: Vec<f64>,
    /// m_a: the quadrature mass of basis function a (∂/∂E of its reversible regressor × η).
    masses: Vec<f64>,
}

#[derive(Clone)]
pub struct Estimator {
    enabled: bool,
    gain: f64,
    every_n: u64,
    publish_every: u64,
    apply_delay: u64,
    regularization: f64,
    /// HEM steps per sample (1 unless the kernel is thermal).
    substeps: usize,
    warmup_samples: u64,
    version_base: u64,
    /// Absolute step cap: max_step·Σ|Θ̂(0)|.
    max_step: f64,
    dead_zone: f64,
    kind: EstimateKind,
    model: HysteresisActuator,
    law: OutputLaw,
    n: usize,
    /// Θ̂: n coefficients, or [θ^L, θ^R] (2n) for the joint estimate.
    theta: Vec<f64>,
    initial_theta: Vec<f64>,
    /// ∂û/∂Θ in output units.
    phi: Vec<f64>,
    /// ∂P̂/∂Θ of the main model (scratch).
    p_regressor: Vec<f64>,
    published: Vec<f64>,
    bounds: Bounds,
    joint: Option<Joint>,
    remanence0: f64,
    reciprocal_slope0: f64,
    initial_state: Vec<f64>,
    counters: EstimatorCounters,
    last_error: f64,
    last_prediction: f64,
    /// |φ_sat|², the scale of the regularization.
    regressor_sat_sq: f64,
}

fn with_coefficients(p: &ActuatorParams, c: &[f64]) -> ActuatorParams {
    let mut q = p.clone();
    if let DensityParams::Galerkin { coefficients, .. } = &mut q.density {
        *coefficients = Some(c.to_vec());
    }
    q
}

fn initial_coefficients(p: &ActuatorParams, n: usize) -> Vec<f64> {
    match &p.density {
        DensityParams::Galerkin {
            coefficients: Some(c),
            ..
        } => c.clone(),
        // the plant's default: all equal with unit total mass
        _ => vec![1.0 / n as f64; n],
    }
}

/// Σ|Θ̂(0)|, or 1 for an all-zero start: the scale `max_step` is relative to.
fn coefficient_scale(c: &[f64]) -> f64 {
    let s: f64 = c.iter().map(|x| x.abs()).sum();
    if s > 0.0 {
        s
    } else {
        1.0
    }
}

/// P^τ of the model, as the actuator defaults it: the polarization after poling.
fn poled_remanence(p: &ActuatorParams) -> Result<f64, ParamError> {
    let mut q = p.clone();
    q.initial_state = InitialState::Positive;
    Ok(HysteresisActuator::new(&q)?.hem().polarization())
}

impl Estimator {
    /// Builds the estimator from its config. `fallback_model` is the controller's inverse model,
    /// used when the config has no `[estimator.model]`. Keys in errors are relative to the
    /// `[estimator]` table (`gain`, `model.density.kind`, ...).
    pub fn new(
        cfg: &EstimatorConfig,
        fallback_model: Option<&ActuatorParams>,
    ) -> Result<Self, ParamError> {
        let (model_params, model_key) = cfg.resolve_model(fallback_model)?;
        cfg.validate_with_model(model_params, model_key)?;
        let n = model_params.galerkin_len();
        let c0 = cfg
            .initial_coefficients
            .clone()
            .unwrap_or_else(|| initial_coefficients(model_params, n));
        let at = |k: &str| {
            if model_key.is_empty() {
                k.to_string()
            } else {
                format!("{model_key}.{k}")
            }
        };
        let params = with_coefficients(model_params, &c0);
        let model = HysteresisActuator::new(&params).map_err(|e| e.prefixed(model_key))?;
        if model.hem().galerkin_len() != n {
            return Err(ParamError::new(
                at("density"),
                model.hem().galerkin_len(),
                format!(
                    "the model reports {} Galerkin coefficients, the parameters {n}",
                    model.hem().galerkin_len()
                ),
            ));
        }
        let law = OutputLaw::from_params(&params, poled_remanence(&params)?);
        let coefficient_bounds = cfg.bounds(n)?;
        let (theta, bounds, joint) = match cfg.estimate {
            EstimateKind::Coefficients => (c0.clone(), coefficient_bounds, None),
            EstimateKind::Joint => {
                let joint = Self::joint_model(&params).map_err(|e| e.prefixed(model_key))?;
                let mut lower = coefficient_bounds.lower().to_vec();
                lower.extend_from_slice(coefficient_bounds.lower());
                let mut upper = coefficient_bounds.upper().to_vec();
                upper.extend_from_slice(coefficient_bounds.upper());
                // θ^L = (η0/η)·Θ, θ^R = (P_R/P_R0)·Θ: both start at the nominal Θ̂(0)
                let mut theta = c0.clone();
                theta.extend_from_slice(&c0);
                (theta, Bounds::new(lower, upper), Some(joint))
            }
        };
        let mut initial_state = vec![0.0; model.hem().state_len()];
        model.hem().export_state(&mut initial_state);
        let field_max = model.field_max();
        let mut est = Self {
            enabled: cfg.enabled,
            gain: cfg.gain,
            every_n: u64::from(cfg.every_n),
            publish_every: u64::from(cfg.publish_every),
            apply_delay: cfg.apply_delay,
            regularization: cfg.regularization,
            max_step: cfg.max_step * coefficient_scale(&c0),
            warmup_samples: cfg.warmup_samples,
            version_base: 0,
            substeps: if params.kernel == KernelKind::Thermal {
                cfg.substeps
            } else {
                1
            },
            dead_zone: cfg.dead_zone,
            kind: cfg.estimate,
            law,
            n,
            phi: vec![0.0; theta.len()],
            p_regressor: vec![0.0; n],
            published: c0,
            initial_theta: theta.clone(),
            theta,
            bounds,
            joint,
            remanence0: params.remanence,
            reciprocal_slope0: params.reciprocal_slope,
            initial_state,
            model,
            counters: EstimatorCounters::default(),
            last_error: f64::NAN,
            last_prediction: f64::NAN,
            regressor_sat_sq: 0.0,
        };
        // |φ_sat|²: the regressor after driving a copy into positive saturation (a long
        // period, so the thermal kernel gets there too)
        let mut probe = est.clone();
        probe.predict(field_max, 1.0);
        est.regressor_sat_sq = probe.phi.iter().map(|p| p * p).sum();
        est.regularization = cfg.regularization * est.regressor_sat_sq;
        Ok(est)
    }

    /// The twin model (η/2) and the reversible masses m_a, from two probe fields.
    fn joint_model(params: &ActuatorParams) -> Result<Joint, ParamError> {
        let mut twin_params = params.clone();
        twin_params.reciprocal_slope = 0.5 * params.reciprocal_slope;
        let twin = HysteresisActuator::new(&twin_params)?;
        let n = params.galerkin_len();
        // ℓ_a(E) = (E·m_a + μ_a)/η is affine in E: two fields give m_a
        let mut a = HysteresisActuator::new(params)?;
        let mut b = HysteresisActuator::new(&twin_params)?;
        let (e1, e2) = (0.5 * params.field_max, params.field_max);
        let mut ga = vec![0.0; n];
        let mut gb = vec![0.0; n];
        let mut l1 = vec![0.0; n];
        let probe = |e: f64,
                     a: &mut HysteresisActuator,
                     b: &mut HysteresisActuator,
                     ga: &mut [f64],
                     gb: &mut [f64],
                     out: &mut [f64]|
         -> Result<(), ParamError> {
            for m in [&mut *a, &mut *b] {
                m.forward(e, 0.0).map_err(|err| {
                    ParamError::new(
                        "field_max",
                        e,
                        format!("the model refused the probe field: {err}"),
                    )
                })?;
            }
            a.hem().galerkin_regressor(ga);
            b.hem().galerkin_regressor(gb);
            for k in 0..out.len() {
                out[k] = gb[k] - ga[k];
            }
            Ok(())
        };
        probe(e1, &mut a, &mut b, &mut ga, &mut gb, &mut l1)?;
        let mut l2 = vec![0.0; n];
        probe(e2, &mut a, &mut b, &mut ga, &mut gb, &mut l2)?;
        let masses = l1
            .iter()
            .zip(&l2)
            .map(|(x, y)| params.reciprocal_slope * (y - x) / (e2 - e1))
            .collect();
        Ok(Joint {
            twin,
            twin_regressor: vec![0.0; n],
            masses,
        })
    }

    /// One sample: `field_v` is the field the plant actually applied (after its clamp) during
    /// the period that produced the measured output `u_measured`; `dt` the sample period.
    /// Returns the coefficients when a new version is published: the vector the controller's
    /// inverse filter takes through `ControlLaw::apply_parameters` (for its model with this
    /// model's P_R and η), `apply_delay` samples after this one.
    ///
    /// No allocation; the model advances even when the output is missing (NaN), so it stays in
    /// step with the plant.
    pub fn update(&mut self, field_v: f64, u_measured: f64, dt: f64) -> Option<&[f64]> {
        if !self.enabled {
            return None;
        }
        self.counters.samples += 1;
        if !field_v.is_finite() || !dt.is_finite() || dt < 0.0 {
            self.counters.rejected_field += 1;
            return None;
        }
        let prediction = match self.predict(field_v, dt) {
            Some(p) => p,
            None => {
                self.counters.rejected_field += 1;
                return None;
            }
        };
        self.last_prediction = prediction;
        if !u_measured.is_finite() {
            self.counters.missing_output += 1;
            self.last_error = f64::NAN;
            return None;
        }
        // the a-priori prediction error e(n+1) = û(n+1) − u(n+1) of (6.7), with Θ̂(n)
        let e = prediction - u_measured;
        self.last_error = e;
        if self.counters.samples <= self.warmup_samples {
            // the model is still forgetting its initial state (see `warmup_samples`)
            return None;
        }
        if !self.counters.samples.is_multiple_of(self.every_n) {
            return None;
        }
        if e.abs() <= self.dead_zone {
            self.counters.dead_zone += 1;
            return None;
        }
        match capped_gradient_step(
            &mut self.theta,
            &self.phi,
            e,
            self.gain,
            self.regularization,
            self.max_step,
        ) {
            None => {
                self.counters.no_excitation += 1;
                return None;
            }
            Some(alpha) if alpha < 1.0 => self.counters.capped += 1,
            Some(_) => {}
        }
        if self.bounds.project(&mut self.theta) > 0 {
            self.counters.projected += 1;
        }
        self.counters.updates += 1;
        if self.kind == EstimateKind::Coefficients {
            // keep the model's output equal to Θ̂ᵀφ for the next prediction; a validated,
            // finite, in-bounds vector of the right length cannot be refused
            let _ = self.model.hem_mut().set_galerkin_coefficients(&self.theta);
        }
        if !self.counters.updates.is_multiple_of(self.publish_every) {
            return None;
        }
        self.counters.publications += 1;
        // joint: θ^R = (P_R/P_R0)·Θ is the vector that makes the inverse filter's model, which
        // keeps P_R0, reproduce the switching part exactly
        let src = match self.kind {
            EstimateKind::Coefficients => &self.theta[..],
            EstimateKind::Joint => &self.theta[self.n..],
        };
        self.published.copy_from_slice(src);
        Some(&self.published)
    }

    /// Advances the model(s) with the field and fills φ; returns û. None if the model refused.
    fn predict(&mut self, field_v: f64, dt: f64) -> Option<f64> {
        let h = dt / self.substeps as f64;
        let mut u_model = 0.0;
        for _ in 0..self.substeps {
            u_model = self.model.forward(field_v, h).ok()?;
        }
        let p_model = self.model.hem().polarization();
        self.model.hem().galerkin_regressor(&mut self.p_regressor);
        match &mut self.joint {
            None => {
                let slope = self.law.slope(p_model);
                for (f, r) in self.phi.iter_mut().zip(&self.p_regressor) {
                    *f = slope * r;
                }
                Some(u_model)
            }
            Some(j) => {
                for _ in 0..self.substeps {
                    j.twin.forward(field_v, h).ok()?;
                }
                j.twin.hem().galerkin_regressor(&mut j.twin_regressor);
                let n = self.n;
                for a in 0..n {
                    let (g, g2) = (self.p_regressor[a], j.twin_regressor[a]);
                    // g = A/η0 + P_R0·B, g2 = 2A/η0 + P_R0·B (twin has η0/2)
                    self.phi[a] = g2 - g; // reversible part A/η0
                    self.phi[n + a] = 2.0 * g - g2; // remanent part P_R0·B
                }
                let p_hat = linear_prediction(&self.theta, &self.phi);
                let slope = self.law.slope(p_hat);
                for f in self.phi.iter_mut() {
                    *f *= slope;
                }
                Some(self.law.value(p_hat))
            }
        }
    }

    /// Back to Θ̂(0) and the model's initial state; counters cleared.
    pub fn reset(&mut self) {
        self.theta.copy_from_slice(&self.initial_theta);
        let _ = self.model.hem_mut().import_state(&self.initial_state);
        if let Some(j) = &mut self.joint {
            let _ = j.twin.hem_mut().import_state(&self.initial_state);
        }
        let _ = self
            .model
            .hem_mut()
            .set_galerkin_coefficients(&self.initial_theta[..self.n]);
        self.published
            .copy_from_slice(&self.initial_theta[..self.n]);
        self.counters = EstimatorCounters::default();
        self.last_error = f64::NAN;
        self.last_prediction = f64::NAN;
    }

    /// Re-synchronizes the model's hysteresis state with another model on the same grid (the
    /// controller's inverse filter, which has seen the same fields), e.g. after a restart.
    /// The state does not depend on Θ, P_R or η for the relaxation-free kernels, so it can be
    /// shared between models that differ only in those.
    pub fn import_model_state(&mut self, state: &[f64]) -> Result<(), plant::hem::HemError> {
        self.model.hem_mut().import_state(state)?;
        if let Some(j) = &mut self.joint {
            j.twin.hem_mut().import_state(state)?;
        }
        Ok(())
    }

    pub fn model_state_len(&self) -> usize {
        self.model.hem().state_len()
    }

    pub fn export_model_state(&self, out: &mut [f64]) {
        self.model.hem().export_state(out);
    }

    /// The coefficient vector the controller should use (last published or the initial one).
    pub fn published(&self) -> &[f64] {
        &self.published
    }

    /// The current estimate Θ̂ in the model's parameterization (joint: θ^R, see `update`).
    pub fn coefficients(&self) -> &[f64] {
        match self.kind {
            EstimateKind::Coefficients => &self.theta,
            EstimateKind::Joint => &self.theta[self.n..],
        }
    }

    /// The regression vector: Θ̂, or [θ^L, θ^R] for the joint estimate.
    pub fn parameters(&self) -> &[f64] {
        &self.theta
    }

    /// The last regressor ∂û/∂Θ (output units), aligned with [`parameters`](Self::parameters).
    pub fn regressor(&self) -> &[f64] {
        &self.phi
    }

    /// P_R, η and the unit-mass coefficients from the joint estimate (None for
    /// estimate = "coefficients"). Writes the coefficients into `unit_mass_coefficients`
    /// (length n) when given.
    pub fn joint_estimate(
        &self,
        unit_mass_coefficients: Option<&mut [f64]>,
    ) -> Option<JointEstimate> {
        let j = self.joint.as_ref()?;
        let n = self.n;
        let (theta_l, theta_r) = self.theta.split_at(n);
        // Θ has unit coefficient sum (each basis function has unit mass, §2.2 constraint 4):
        // θ^R = (P_R/P_R0)·Θ gives P_R, and Θ = θ^R/Σθ^R
        let b: f64 = theta_r.iter().sum();
        if b.is_nan() || b <= 0.0 {
            return None;
        }
        // θ^L·m = (η0/η)·Σ Θ_a m_a: the reversible part only sees the quadrature mass
        let kappa: f64 = theta_l.iter().zip(&j.masses).map(|(t, m)| t * m).sum();
        let mass_q: f64 = theta_r
            .iter()
            .zip(&j.masses)
            .map(|(t, m)| t * m)
            .sum::<f64>()
            / b;
        if let Some(out) = unit_mass_coefficients {
            for (o, t) in out.iter_mut().zip(theta_r) {
                *o = t / b;
            }
        }
        Some(JointEstimate {
            remanence: self.remanence0 * b,
            reciprocal_slope: self.reciprocal_slope0 * mass_q / kappa,
        })
    }

    /// The a-priori prediction error û − u of the last sample (NaN if it had no output).
    pub fn last_prediction_error(&self) -> f64 {
        self.last_error
    }

    /// The last prediction û (output units).
    pub fn last_prediction(&self) -> f64 {
        self.last_prediction
    }

    /// δ added to φᵀφ (output unit²): ρ·|φ_sat|².
    pub fn regularization(&self) -> f64 {
        self.regularization
    }

    /// Version of the last published vector (0 = none published yet).
    pub fn version(&self) -> u64 {
        self.version_base + self.counters.publications
    }

    /// Continue the version numbers after `version` (e.g. the version the controller is using,
    /// which every sensor sample carries), so a restarted estimator's vectors are newer than
    /// the ones the controller holds instead of being taken for stale ones.
    pub fn resume_versions_from(&mut self, version: u64) {
        self.version_base = version.saturating_sub(self.counters.publications);
    }

    pub fn counters(&self) -> EstimatorCounters {
        self.counters
    }

    pub fn apply_delay(&self) -> u64 {
        self.apply_delay
    }

    pub fn gain(&self) -> f64 {
        self.gain
    }

    pub fn enabled(&self) -> bool {
        self.enabled
    }

    pub fn estimate_kind(&self) -> EstimateKind {
        self.kind
    }

    pub fn galerkin_len(&self) -> usize {
        self.n
    }

    /// Whether the output map is affine in P, so that Theorem 6.1 holds as stated (with the
    /// quadratic force (3.6) the step is a linearized gradient step).
    pub fn linear_in_parameters(&self) -> bool {
        self.law.is_affine()
    }

    /// The reversible masses m_a of the joint estimate (empty otherwise).
    pub fn reversible_masses(&self) -> &[f64] {
        self.joint.as_ref().map_or(&[], |j| &j.masses)
    }
}
