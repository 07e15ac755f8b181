//! The hysteretic actuator: a [`Hem`] and its output map u = g(P).
//!
//! The plant drives it with a field and feeds u to the dynamics; the inverse filter inverts it
//! (field for a desired u), with the saturation clamp of §6.1.2: a desired u beyond what ±E_max
//! reaches from the current state gives ±E_max, `saturated = true` and the residual.
//!
//! Output maps ([`OutputMap`]): `polarization` u = scale·P (default scale 1, u = P in C/m²);
//! `force` (3.6) F_p = A[h1(P − P^τ) + h2(P − P^τ)²] in N; `linearized_force` A·h1·(P − P^τ).
//!
//! ```
//! use plant::{ActuatorParams, HysteresisActuator, InverseMethod, KernelKind, OutputMap};
//! let mut p = ActuatorParams::table_2_1();
//! p.kernel = KernelKind::Boundary;
//! p.output = OutputMap::Polarization { scale: 2000.0 };
//! let mut a = HysteresisActuator::new(&p).unwrap();
//! let inv = a.inverse(40.0, 1e-3, InverseMethod::Exact).unwrap();
//! assert!((a.output() - 40.0).abs() < 1e-9 && !inv.saturated);
//! let far = a.inverse(1e4, 1e-3, InverseMethod::Exact).unwrap();
//! assert!(far.saturated && far.field == a.field_max());
//! ```

use crate::error::ParamError;
use crate::hem::{ActuatorParams, Hem, HemError, InitialState, InverseMethod, OutputMap};

/// Result of an actuator inversion; the model state has advanced to `field`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorInversion {
    pub field: f64,
    pub output: f64,
    /// output − target.
    pub residual: f64,
    pub saturated: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Map {
    Linear {
        scale: f64,
    },
    Force {
        area: f64,
        h1: f64,
        h2: f64,
        p_tau: f64,
    },
}

impl Map {
    #[inline]
    fn apply(self, p: f64) -> f64 {
        match self {
            Map::Linear { scale } => scale * p,
            // (3.6)
            Map::Force {
                area,
                h1,
                h2,
                p_tau,
            } => {
                let q = p - p_tau;
                area * (h1 * q + h2 * q * q)
            }
        }
    }

    /// The polarization that gives output u; ±∞ when no polarization does.
    #[inline]
    fn invert(self, u: f64) -> f64 {
        match self {
            Map::Linear { scale } => u / scale,
            Map::Force {
                area,
                h1,
                h2,
                p_tau,
            } => {
                let f = u / area;
                if h2 == 0.0 {
                    return p_tau + f / h1;
                }
                // h2 q² + h1 q − f = 0, the root through q = 0 at f = 0 (the increasing branch,
                // where h1 + 2h2q = √disc > 0), in the cancellation-free form.
                let disc = h1 * h1 + 4.0 * h2 * f;
                if disc < 0.0 {
                    return if h2 > 0.0 {
                        f64::NEG_INFINITY
                    } else {
                        f64::INFINITY
                    };
                }
                p_tau + 2.0 * f / (h1 + disc.sqrt())
            }
        }
    }
}

/// A [`Hem`] and its output map: what the plant drives and the inverse filter inverts.
#[derive(Clone, Debug)]
pub struct HysteresisActuator {
    hem: Hem,
    map: Map,
}

impl HysteresisActuator {
    pub fn new(p: &ActuatorParams) -> Result<Self, ParamError> {
        let hem = Hem::new(p)?;
        let p_tau_default = || -> Result<f64, ParamError> {
            let mut q = p.clone();
            q.initial_state = InitialState::Positive;
            Ok(Hem::new(&q)?.polarization())
        };
        let map = match &p.output {
            OutputMap::Polarization { scale } => Map::Linear { scale: *scale },
            OutputMap::LinearizedForce { area, h1, p_tau } => Map::Force {
                area: *area,
                h1: *h1,
                h2: 0.0,
                p_tau: match p_tau {
                    Some(v) => *v,
                    None => p_tau_default()?,
                },
            },
            OutputMap::Force {
                area,
                h1,
                h2,
                p_tau,
            } => {
                let p_tau = match p_tau {
                    Some(v) => *v,
                    None => p_tau_default()?,
                };
                // The map must be increasing on every polarization the model can reach, or the
                // inverse filter cannot invert it: h1 + 2h2(P − P^τ) > 0 for |P| ≤ P_sat.
                let ps = hem.saturation_scale();
                let worst = if *h2 >= 0.0 { -ps - p_tau } else { ps - p_tau };
                if h1 + 2.0 * h2 * worst <= 0.0 {
                    return Err(ParamError::new(
                        "output.h2",
                        h2,
                        format!(
                            "F_p (3.6) must increase with P on |P| ≤ {ps:.4} C/m²: need h1 + 2·h2·(P − P^τ) > 0 there, \
                             i.e. |h2| < {:e}",
                            h1 / (2.0 * worst.abs())
                        ),
                    ));
                }
                Map::Force {
                    area: *area,
                    h1: *h1,
                    h2: *h2,
                    p_tau,
                }
            }
        };
        Ok(HysteresisActuator { hem, map })
    }

    /// Applies `field` for one period and returns the output u.
    pub fn forward(&mut self, field: f64, dt: f64) -> Result<f64, HemError> {
        let p = self.hem.forward(field, dt)?;
        Ok(self.map.apply(p))
    }

    /// The field that produces `u_target` from the current state (applied), §6.1.2 clamp.
    pub fn inverse(
        &mut self,
        u_target: f64,
        dt: f64,
        method: InverseMethod,
    ) -> Result<ActuatorInversion, HemError> {
        if !u_target.is_finite() {
            return Err(HemError::NonFinite {
                what: "target output",
                value: u_target,
            });
        }
        let p_target = self.map.invert(u_target);
        let e_max = self.hem.field_max();
        let inv = if p_target.is_infinite() {
            // No polarization gives this output: drive to the limit on that side.
            let e = if p_target > 0.0 { e_max } else { -e_max };
            self.hem.forward(e, dt)?;
            crate::hem::Inversion {
                field: e,
                polarization: self.hem.polarization(),
                residual: f64::NAN,
                saturated: true,
            }
        } else {
            self.hem.inverse(p_target, dt, method)?
        };
        let u = self.output();
        Ok(ActuatorInversion {
            field: inv.field,
            output: u,
            residual: u - u_target,
            saturated: inv.saturated,
        })
    }

    /// Current output u = g(P).
    pub fn output(&self) -> f64 {
        self.map.apply(self.hem.polarization())
    }

    /// g(P) for any P.
    pub fn output_of(&self, polarization: f64) -> f64 {
        self.map.apply(polarization)
    }

    /// (u at −E_max, u at +E_max) reachable in one step: ±û_sat of §6.1.2.
    pub fn saturation_bounds(&self, dt: f64) -> Result<(f64, f64), HemError> {
        let (lo, hi) = self.hem.saturation_bounds(dt)?;
        Ok((self.map.apply(lo), self.map.apply(hi)))
    }

    pub fn field_max(&self) -> f64 {
        self.hem.field_max()
    }

    pub fn hem(&self) -> &Hem {
        &self.hem
    }

    pub fn hem_mut(&mut self) -> &mut Hem {
        &mut self.hem
    }

    pub fn state_len(&self) -> usize {
        self.hem.state_len()
    }

    pub fn export_state(&self, out: &mut [f64]) {
        self.hem.export_state(out)
    }

    pub fn import_state(&mut self, state: &[f64]) -> Result<(), HemError> {
        self.hem.import_state(state)
    }
}
