//! The inverse filter u_d → Ĥ⁻¹ → v (Figure 2.5, eq. 2.19) with the saturation clamp of
//! §6.1.2.
//!
//! It owns a [`HysteresisActuator`] built from `[controller.inverse.model]`: its own model
//! state, kernel and quadrature (the seed's coarse 4 intervals × 2-point Gauss by default in
//! our scenarios, while the plant's true actuator is finer), and inverts it every period with
//! the configured method. Inverting advances the model's state along the field it returns,
//! so the model follows the real actuator as long as the plant applies that field.
//!
//! §6.1.2: v = v_min for u_d < −û_sat, v = v_max for u_d > û_sat, Ĥ⁻¹(u_d) between, with
//! ±û_sat the outputs the model reaches at ±E_max; the actuator's inverse reports `saturated`
//! when it applied that clamp.
//!
//! New Galerkin coefficients from the estimator ([`InverseFilter::apply_parameters`]) are
//! taken between two calls of `invert`, i.e. at a sample boundary, and only when they describe
//! a density at all: finite and ≥ 0 each (§2.2), and of a total weight above 0 and within
//! [`MAX_COEFFICIENT_SCALE`] times the configured model's.
//!
//! ```no_run
//! # fn demo(cfg: &controllers::InverseConfig) {
//! use controllers::inverse::InverseFilter;
//! let mut f = InverseFilter::new(cfg, "controller.inverse", 1e-3).unwrap();
//! let out = f.invert(2.0);
//! println!("field {} V/m gives {} (residual {})", out.field, out.model_output, out.residual);
//! # }
//! ```

use plant::actuator::HysteresisActuator;
use plant::hem::InverseMethod;
use plant::ParamError;

use crate::config::InverseConfig;

/// Largest total weight Σc of coefficients [`InverseFilter::apply_parameters`] takes, as a
/// multiple of the configured model's Σc₀. The estimator's own scale is Σ|Θ̂(0)| (its step
/// cap is a fraction of it), and the bounds of our scenarios allow 15 times it (three
/// coefficients ≤ 5 from Σ = 1). A vector far beyond is no density this filter was designed
/// around: positive and finite, it passes the §2.2 check, yet inverting it drove the loop away
/// (measured with `hysteron chaos`' bad-coefficients-estimator: weights of 1e12 took
/// |y − ym| from 5·10⁻³ to 2·10³ within a second, and the loop did not come back).
pub const MAX_COEFFICIENT_SCALE: f64 = 100.0;
use crate::{ControllerKind, ParamUpdateError, StateError};

/// What one inversion gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverseOutput {
    /// field v (V/m)
    pub field: f64,
    /// the model's output at that field, û = Ĥ(v)
    pub model_output: f64,
    /// û − u_d as the model sees it (NaN when the inversion failed)
    pub residual: f64,
    /// the §6.1.2 clamp was applied
    pub saturated: bool,
}

/// The inverse filter with its own model state.
pub struct InverseFilter {
    actuator: HysteresisActuator,
    method: InverseMethod,
    dt: f64,
    initial_state: Vec<f64>,
    initial_coefficients: Vec<f64>,
    coefficients: Vec<f64>,
    last: InverseOutput,
    failures: u64,
}

impl InverseFilter {
    /// Builds the model; `key` is the config path of the table, for error messages.
    pub fn new(cfg: &InverseConfig, key: &str, dt: f64) -> Result<Self, ParamError> {
        cfg.validate(key)?;
        let actuator =
            HysteresisActuator::new(&cfg.model).map_err(|e| e.prefixed(&format!("{key}.model")))?;
        let method = cfg.plant_method();
        let mut initial_state = vec![0.0; actuator.hem().state_len()];
        actuator.hem().export_state(&mut initial_state);
        let initial_coefficients = actuator
            .hem()
            .galerkin_coefficients()
            .map(|c| c.to_vec())
            .unwrap_or_default();
        let output = actuator.output();
        Ok(InverseFilter {
            actuator,
            method,
            dt,
            initial_state,
            coefficients: initial_coefficients.clone(),
            initial_coefficients,
            last: InverseOutput {
                field: 0.0,
                model_output: output,
                residual: 0.0,
                saturated: false,
            },
            failures: 0,
        })
    }

    /// v = Ĥ⁻¹(u_d), advancing the model. A non-finite u_d, or an inversion the model
    /// refuses, holds the previous field and leaves the model state as it was.
    pub fn invert(&mut self, u_d: f64) -> InverseOutput {
        if !u_d.is_finite() {
            self.failures += 1;
            return InverseOutput {
                residual: f64::NAN,
                ..self.last
            };
        }
        match self.actuator.inverse(u_d, self.dt, self.method) {
            Ok(inv) => {
                self.last = InverseOutput {
                    field: inv.field,
                    model_output: inv.output,
                    residual: inv.output - u_d,
                    saturated: inv.saturated,
                };
                self.last
            }
            Err(_) => {
                self.failures += 1;
                InverseOutput {
                    residual: f64::NAN,
                    ..self.last
                }
            }
        }
    }

    /// Advances the model along a field that was applied without inverting (open loop).
    pub fn follow(&mut self, field: f64) -> f64 {
        if let Ok(u) = self.actuator.forward(field, self.dt) {
            self.last = InverseOutput {
                field,
                model_output: u,
                residual: 0.0,
                saturated: false,
            };
        } else {
            self.failures += 1;
        }
        self.last.model_output
    }

    /// Tracking mode: the model follows a field another law applied, so its hysteresis state
    /// stays the actuator's; returns the model's output û there (the last one when the field
    /// is not finite: the plant rejects such a field and applies none).
    pub fn track(&mut self, field: f64) -> f64 {
        if field.is_finite() {
            self.follow(field)
        } else {
            self.last.model_output
        }
    }

    /// The last inversion.
    pub fn last(&self) -> InverseOutput {
        self.last
    }

    /// Inversions refused so far (held field instead).
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// ±E_max of the model.
    pub fn field_max(&self) -> f64 {
        self.actuator.field_max()
    }

    /// The model (for backstepping's forward evaluation).
    pub fn actuator(&self) -> &HysteresisActuator {
        &self.actuator
    }

    /// Mutable model access.
    pub fn actuator_mut(&mut self) -> &mut HysteresisActuator {
        &mut self.actuator
    }

    /// Number of Galerkin coefficients the model takes (0 unless its density is Galerkin).
    pub fn coefficient_len(&self) -> usize {
        self.coefficients.len()
    }

    /// The coefficients in use.
    pub fn export_coefficients(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.coefficients);
    }

    /// Takes the estimator's coefficients (between two `invert` calls: a sample boundary).
    pub fn apply_parameters(
        &mut self,
        kind: ControllerKind,
        coefficients: &[f64],
    ) -> Result<(), ParamUpdateError> {
        if self.coefficients.is_empty() {
            return Err(ParamUpdateError::NoModel(kind));
        }
        if coefficients.len() != self.coefficients.len() {
            return Err(ParamUpdateError::Length {
                expected: self.coefficients.len(),
                got: coefficients.len(),
            });
        }
        if let Some((index, value)) = coefficients
            .iter()
            .enumerate()
            .find(|(_, c)| !(c.is_finite() && **c >= 0.0))
        {
            return Err(ParamUpdateError::Invalid {
                index,
                value: *value,
            });
        }
        let sum: f64 = coefficients.iter().sum();
        let max = MAX_COEFFICIENT_SCALE * self.initial_coefficients.iter().sum::<f64>();
        if !(sum > 0.0 && sum <= max) {
            return Err(ParamUpdateError::Scale { sum, max });
        }
        self.actuator
            .hem_mut()
            .set_galerkin_coefficients(coefficients)
            .map_err(|e| ParamUpdateError::Model(e.to_string()))?;
        self.coefficients.copy_from_slice(coefficients);
        Ok(())
    }

    /// Values in [`export_state`](Self::export_state): model state, coefficients, last field,
    /// last model output.
    pub fn state_len(&self) -> usize {
        self.actuator.hem().state_len() + self.coefficients.len() + 2
    }

    pub fn export_state(&self, out: &mut [f64]) {
        let n = self.actuator.hem().state_len();
        let m = self.coefficients.len();
        self.actuator.hem().export_state(&mut out[..n]);
        out[n..n + m].copy_from_slice(&self.coefficients);
        out[n + m] = self.last.field;
        out[n + m + 1] = self.last.model_output;
    }

    pub fn import_state(&mut self, state: &[f64]) -> Result<(), StateError> {
        let n = self.actuator.hem().state_len();
        let m = self.coefficients.len();
        if m > 0 {
            self.actuator
                .hem_mut()
                .set_galerkin_coefficients(&state[n..n + m])
                .map_err(|e| StateError::Model(e.to_string()))?;
            self.coefficients.copy_from_slice(&state[n..n + m]);
        }
        self.actuator
            .hem_mut()
            .import_state(&state[..n])
            .map_err(|e| StateError::Model(e.to_string()))?;
        self.last = InverseOutput {
            field: state[n + m],
            model_output: state[n + m + 1],
            residual: 0.0,
            saturated: false,
        };
        Ok(())
    }

    /// Back to the model state and coefficients of construction.
    pub fn reset(&mut self) {
        if !self.initial_coefficients.is_empty() {
            // the coefficients were accepted at construction, so they are accepted again
            let _ = self
                .actuator
                .hem_mut()
                .set_galerkin_coefficients(&self.initial_coefficients);
            self.coefficients
                .copy_from_slice(&self.initial_coefficients);
        }
        let _ = self.actuator.hem_mut().import_state(&self.initial_state);
        self.last = InverseOutput {
            field: 0.0,
            model_output: self.actuator.output(),
            residual: 0.0,
            saturated: false,
        };
        self.failures = 0;
    }
}
