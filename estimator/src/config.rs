//! The `[estimator]` table of a run config.
//!
//! ```
//! let cfg: estimator::EstimatorConfig = toml::from_str(r#"
//!     gain = 0.8
//!     every_n = 2
//!     [bounds]
//!     lower = 0.0
//!     upper = 5.0
//! "#).unwrap();
//! cfg.validate().unwrap();
//! assert!(cfg.enabled);
//! let bad: estimator::EstimatorConfig = toml::from_str("gain = 2.0").unwrap();
//! assert_eq!(bad.validate().unwrap_err().key, "gain");
//! ```
//!
//! Keys are relative to the table; the runtime prefixes them (`estimator.gain`) with
//! [`plant::ParamError::prefixed`], and [`EstimatorConfig::validate_at`] does it here.

use plant::{ActuatorParams, KernelKind, OutputMap, ParamError};
use serde::{Deserialize, Serialize};

use crate::gradient::Bounds;

/// What the estimator estimates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimateKind {
    /// The Galerkin coefficients Θ of (6.4) by (6.8), with P_R and η fixed at the model's
    /// values (the seed's assumption in §6.1.1).
    #[default]
    Coefficients,
    /// Θ, P_R and η together online (the seed's future work, §6.4): see the crate docs for the
    /// over-parameterized regression this uses and its assumptions.
    Joint,
}

/// A bound given once for every coefficient or once per coefficient.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(untagged)]
pub enum BoundValue {
    Uniform(f64),
    PerCoefficient(Vec<f64>),
}

impl BoundValue {
    fn expand(&self, n: usize, key: &str) -> Result<Vec<f64>, ParamError> {
        match self {
            BoundValue::Uniform(v) => Ok(vec![*v; n]),
            BoundValue::PerCoefficient(v) if v.len() == n => Ok(v.clone()),
            BoundValue::PerCoefficient(v) => Err(ParamError::new(
                key,
                format!("({} values)", v.len()),
                format!("the model has {n} Galerkin coefficients: give one number or exactly {n}"),
            )),
        }
    }
}

/// The box the projection keeps Θ̂ in (§6.1.1: "a projection step can be used").
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BoundsConfig {
    /// Lower bounds, ≥ 0: §2.2 requires the coefficients to be positive.
    #[serde(default = "zero_bound")]
    pub lower: BoundValue,
    /// Upper bounds; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<BoundValue>,
}

fn zero_bound() -> BoundValue {
    BoundValue::Uniform(0.0)
}

impl Default for BoundsConfig {
    fn default() -> Self {
        Self {
            lower: zero_bound(),
            upper: None,
        }
    }
}

fn yes() -> bool {
    true
}
fn one() -> u32 {
    1
}
fn one_usize() -> usize {
    1
}
fn default_gain() -> f64 {
    0.5
}
fn default_apply_delay() -> u64 {
    2
}
fn default_regularization() -> f64 {
    0.0
}
fn default_max_step() -> f64 {
    0.05
}

#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// false: no estimator runs; the controller keeps the coefficients of its own model.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// γ of (6.8), in the open interval (0, 2) of Theorem 6.1.
    #[serde(default = "default_gain")]
    pub gain: f64,
    /// Update every N-th sample (the model is still driven with every sample).
    #[serde(default = "one")]
    pub every_n: u32,
    /// Publish a new coefficient version every this many updates.
    #[serde(default = "one")]
    pub publish_every: u32,
    /// The controller applies a published version this many samples after the sample it was
    /// computed from (the named sample boundary; deterministic in lockstep).
    #[serde(default = "default_apply_delay")]
    pub apply_delay: u64,
    #[serde(default)]
    pub estimate: EstimateKind,
    /// ρ ≥ 0: δ = ρ·|φ_sat|² is added to φᵀφ in (6.8), where φ_sat is the regressor at positive
    /// saturation (so ρ is scale-free). It bounds the step where the regressor is small but the
    /// error is not (unmodelled dynamics, a finer true grid, noise). 0 is the seed's (6.8);
    /// it slows learning wherever |φ|² ≪ δ, so `max_step` is usually the better guard.
    #[serde(default = "default_regularization")]
    pub regularization: f64,
    /// Largest length |ΔΘ̂| of one step, as a fraction of Σ|Θ̂(0)| (the coefficient scale).
    /// A longer step of (6.8) is shortened along its own direction, which is the same as a
    /// smaller γ for that sample, so ε still decreases (Theorem 6.1); it only binds when
    /// |e|/|φ| is large, i.e. when the model cannot explain the sample (mismatch, noise).
    #[serde(default = "default_max_step")]
    pub max_step: f64,
    /// |e| at or below this (output unit) causes no update: a dead zone against sensor noise.
    #[serde(default)]
    pub dead_zone: f64,
    /// Samples after (re)start during which the model is only driven, with no update and no
    /// publication. A (re)started estimator's model begins in the configured initial state,
    /// not in the actuator's; the relaxation-free kernels forget their past once the field
    /// has swept a node's whole switching range (wiping out), so a warm-up of a few periods of
    /// the reference brings the model back in step before it may teach the inverse filter.
    #[serde(default)]
    pub warmup_samples: u64,
    /// HEM steps per sample, each of dt/substeps. Only the thermal kernel depends on the step
    /// (its dipole fractions relax over time): give it the plant's `plant.substeps` so the
    /// estimator's model steps like the true actuator. The rate-independent kernels ignore it.
    #[serde(default = "one_usize")]
    pub substeps: usize,
    #[serde(default)]
    pub bounds: BoundsConfig,
    /// Θ̂(0). Absent: the model's own `density.coefficients`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_coefficients: Option<Vec<f64>>,
    /// The estimator's own model (a `[plant.actuator]`-shaped table with a Galerkin density).
    /// Absent: the controller's `[controller.inverse]` model, which the runtime passes in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ActuatorParams>,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            gain: default_gain(),
            every_n: 1,
            publish_every: 1,
            apply_delay: default_apply_delay(),
            estimate: EstimateKind::Coefficients,
            regularization: default_regularization(),
            max_step: default_max_step(),
            dead_zone: 0.0,
            substeps: 1,
            warmup_samples: 0,
            bounds: BoundsConfig::default(),
            initial_coefficients: None,
            model: None,
        }
    }
}

impl EstimatorConfig {
    /// Checks everything that does not need the model, and the model too when `model` is set.
    pub fn validate(&self) -> Result<(), ParamError> {
        self.validate_scalars()?;
        if let Some(m) = &self.model {
            self.validate_with_model(m, "model")?;
        }
        Ok(())
    }

    /// [`validate`](Self::validate) with keys prefixed by the table's position (`estimator`).
    pub fn validate_at(&self, prefix: &str) -> Result<(), ParamError> {
        self.validate().map_err(|e| e.prefixed(prefix))
    }

    /// The model the estimator runs: its own, or `fallback` (the inverse filter's).
    pub fn resolve_model<'a>(
        &'a self,
        fallback: Option<&'a ActuatorParams>,
    ) -> Result<(&'a ActuatorParams, &'static str), ParamError> {
        match (&self.model, fallback) {
            (Some(m), _) => Ok((m, "model")),
            (None, Some(m)) => Ok((m, "")),
            (None, None) => Err(ParamError::new(
                "model",
                "(missing)",
                "give the estimator a model: an [estimator.model] table, or a [controller.inverse] \
                 model with a Galerkin density that it can share",
            )),
        }
    }

    fn validate_scalars(&self) -> Result<(), ParamError> {
        let g = self.gain;
        // Theorem 6.1: ε(n) is non-increasing iff γ(2 − γ) > 0.
        if !(g.is_finite() && g > 0.0 && g < 2.0) {
            return Err(ParamError::new(
                "gain",
                g,
                "γ must lie in the open interval (0, 2) (Theorem 6.1): at 0 nothing is learnt, at 2 \
                 the step reflects the error and stalls, beyond it diverges; 0.5 to 1 is a safe choice",
            ));
        }
        if self.every_n == 0 {
            return Err(ParamError::new(
                "every_n",
                0,
                "update every N ≥ 1 samples (1 = every sample)",
            ));
        }
        if self.publish_every == 0 {
            return Err(ParamError::new(
                "publish_every",
                0,
                "publish every N ≥ 1 updates",
            ));
        }
        if self.apply_delay == 0 {
            return Err(ParamError::new(
                "apply_delay",
                0,
                "the controller can apply a version at the earliest on the sample after it was \
                 computed: use apply_delay ≥ 1 (2 leaves a period for the transport)",
            ));
        }
        if !(self.regularization.is_finite() && self.regularization >= 0.0) {
            return Err(ParamError::new(
                "regularization",
                self.regularization,
                "ρ (δ = ρ·|φ_sat|² added to φᵀφ) must be finite and ≥ 0; 0 (the default) is the seed's (6.8)",
            ));
        }
        if self.substeps == 0 || self.substeps > 10_000 {
            return Err(ParamError::new(
                "substeps",
                self.substeps,
                "HEM steps per sample must be 1 to 10000 (the plant's plant.substeps for the \
                 thermal kernel, 1 otherwise)",
            ));
        }
        if !(self.max_step.is_finite() && self.max_step > 0.0) {
            return Err(ParamError::new(
                "max_step",
                self.max_step,
                "the step cap is a fraction of the coefficient scale: finite and > 0 (0.05 caps \
                 a step at 5 % of Σ|Θ̂(0)|; a large value such as 1e9 disables it)",
            ));
        }
        if !(self.dead_zone.is_finite() && self.dead_zone >= 0.0) {
            return Err(ParamError::new(
                "dead_zone",
                self.dead_zone,
                "the dead zone is an error magnitude: finite and ≥ 0 (0 = update on every error)",
            ));
        }
        Ok(())
    }

    /// Full check against the model the estimator will run (`model_key` is where that model
    /// sits relative to `[estimator]`: `"model"`, or `""` when it is the controller's).
    pub fn validate_with_model(
        &self,
        model: &ActuatorParams,
        model_key: &str,
    ) -> Result<(), ParamError> {
        self.validate_scalars()?;
        model.validate().map_err(|e| e.prefixed(model_key))?;
        let n = model.galerkin_len();
        let at = |k: &str| {
            if model_key.is_empty() {
                k.to_string()
            } else {
                format!("{model_key}.{k}")
            }
        };
        if n == 0 {
            return Err(ParamError::new(
                at("density.kind"),
                "(not galerkin)",
                "the estimator fits Galerkin coefficients (6.4): give its model a density with \
                 kind = \"galerkin\"",
            ));
        }
        let bounds = self.bounds(n)?;
        if let Some(c) = &self.initial_coefficients {
            if c.len() != n {
                return Err(ParamError::new(
                    "initial_coefficients",
                    format!("({} values)", c.len()),
                    format!("the model has {n} Galerkin coefficients (coercive index major)"),
                ));
            }
            for (k, &v) in c.iter().enumerate() {
                let (lo, hi) = (bounds.lower()[k], bounds.upper()[k]);
                if !(v.is_finite() && v >= lo && v <= hi) {
                    return Err(ParamError::new(
                        format!("initial_coefficients[{k}]"),
                        v,
                        format!("Θ̂(0) must be finite and inside the bounds [{lo}, {hi}]"),
                    ));
                }
            }
        }
        if self.estimate == EstimateKind::Joint {
            if model.kernel == KernelKind::Thermal {
                return Err(ParamError::new(
                    at("kernel"),
                    "\"thermal\"",
                    "joint estimation of P_R and η needs a kernel whose switching does not depend on \
                     them (relaxation_free or boundary); use estimate = \"coefficients\" with the \
                     thermal kernel",
                ));
            }
            if !matches!(
                model.output,
                OutputMap::Polarization { .. } | OutputMap::LinearizedForce { .. }
            ) {
                return Err(ParamError::new(
                    at("output.kind"),
                    "\"force\"",
                    "joint estimation needs an output that is affine in P (polarization or \
                     linearized_force): the quadratic force (3.6) makes the regression nonlinear",
                ));
            }
        }
        Ok(())
    }

    /// The projection box for `n` coefficients.
    pub fn bounds(&self, n: usize) -> Result<Bounds, ParamError> {
        let lower = self.bounds.lower.expand(n, "bounds.lower")?;
        let upper = match &self.bounds.upper {
            Some(u) => u.expand(n, "bounds.upper")?,
            None => vec![f64::INFINITY; n],
        };
        for k in 0..n {
            let key = if matches!(self.bounds.lower, BoundValue::Uniform(_)) {
                "bounds.lower".to_string()
            } else {
                format!("bounds.lower[{k}]")
            };
            if !(lower[k].is_finite() && lower[k] >= 0.0) {
                return Err(ParamError::new(
                    key,
                    lower[k],
                    "lower bounds must be finite and ≥ 0: the Galerkin coefficients are positive (§2.2)",
                ));
            }
            if upper[k].is_nan() || upper[k] <= lower[k] {
                let key = if matches!(self.bounds.upper, Some(BoundValue::PerCoefficient(_))) {
                    format!("bounds.upper[{k}]")
                } else {
                    "bounds.upper".to_string()
                };
                return Err(ParamError::new(
                    key,
                    upper[k],
                    format!(
                        "each upper bound must exceed its lower bound ({})",
                        lower[k]
                    ),
                ));
            }
        }
        Ok(Bounds::new(lower, upper))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> EstimatorConfig {
        toml::from_str(s).unwrap()
    }

    #[test]
    fn gain_outside_open_interval_is_refused_with_its_key() {
        for g in ["0.0", "2.0", "2.5", "-0.1", "nan"] {
            let err = parse(&format!("gain = {g}")).validate().unwrap_err();
            assert_eq!(err.key, "gain");
            assert!(err.fix.contains("(0, 2)"));
        }
        for g in ["0.01", "1.0", "1.99"] {
            parse(&format!("gain = {g}")).validate().unwrap();
        }
    }

    #[test]
    fn unknown_key_is_refused() {
        assert!(toml::from_str::<EstimatorConfig>("gamma = 1.0").is_err());
        assert!(toml::from_str::<EstimatorConfig>("[bounds]\nlowr = 0.0").is_err());
    }

    #[test]
    fn scalar_errors_name_their_keys() {
        let cases = [
            ("every_n = 0", "every_n"),
            ("publish_every = 0", "publish_every"),
            ("apply_delay = 0", "apply_delay"),
            ("regularization = -1.0", "regularization"),
            ("dead_zone = -1.0", "dead_zone"),
            ("max_step = 0.0", "max_step"),
            ("substeps = 0", "substeps"),
        ];
        for (src, key) in cases {
            let e = parse(src).validate_at("estimator").unwrap_err();
            assert_eq!(e.key, format!("estimator.{key}"), "{src}");
        }
    }

    #[test]
    fn bounds_expand_and_check_positivity() {
        let c = parse("[bounds]\nlower = [0.0, 0.1]\nupper = 3.0");
        let b = c.bounds(2).unwrap();
        assert_eq!(b.lower(), &[0.0, 0.1]);
        assert_eq!(b.upper(), &[3.0, 3.0]);
        assert_eq!(c.bounds(3).unwrap_err().key, "bounds.lower");
        let neg = parse("[bounds]\nlower = [0.0, -0.1]");
        assert_eq!(neg.bounds(2).unwrap_err().key, "bounds.lower[1]");
        let inverted = parse("[bounds]\nlower = 1.0\nupper = 0.5");
        assert_eq!(inverted.bounds(2).unwrap_err().key, "bounds.upper");
    }
}
