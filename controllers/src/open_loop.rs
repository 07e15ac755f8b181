//! Open loop: the field is the reference (v = r, V/m), or the reference is the desired
//! actuator output and goes through the inverse filter (v = Ĥ⁻¹(r)), the seed's feed-forward
//! compensation of Figure 2.5 without a feedback K. Either way y_m = r.
//!
//! ```
//! use controllers::{build, ControllerConfig, Observation};
//! let cfg: ControllerConfig = toml::from_str(r#"kind = "open_loop""#).unwrap();
//! let mut law = build(&cfg, 1e-3, &plant::signal::Signal::Constant { value: 0.0 }).unwrap();
//! let c = law.step(&Observation { seq: 0, t: 0.0, r: 3.0e5, y: 0.0, ydot: 0.0, u_measured: f64::NAN });
//! assert_eq!((c.v, c.ym), (3.0e5, 3.0e5));
//! ```

use plant::ParamError;

use crate::config::{ControllerConfig, OpenLoopInput};
use crate::inverse::InverseFilter;
use crate::state::{self, Reader, Writer};
use crate::{
    Applied, Command, ControlLaw, ControllerKind, Observation, ParamUpdateError, StateError,
};

/// Open-loop drive.
pub struct OpenLoop {
    inverse: Option<InverseFilter>,
    input: OpenLoopInput,
    last: Command,
}

impl OpenLoop {
    pub fn new(cfg: &ControllerConfig, dt: f64) -> Result<Self, ParamError> {
        let input = cfg.open_loop.input;
        let inverse = match (&cfg.inverse, input) {
            (Some(inv), _) => Some(InverseFilter::new(inv, "controller.inverse", dt)?),
            (None, OpenLoopInput::Inverse) => {
                return Err(ParamError {
                    key: "controller.inverse".into(),
                    value: "missing".into(),
                    fix: "controller.open_loop.input = \"inverse\" needs [controller.inverse]"
                        .into(),
                })
            }
            (None, OpenLoopInput::Field) => None,
        };
        Ok(OpenLoop {
            inverse,
            input,
            last: Command {
                v: 0.0,
                u_d: 0.0,
                ym: 0.0,
                sigma: f64::NAN,
            },
        })
    }
}

impl ControlLaw for OpenLoop {
    fn kind(&self) -> ControllerKind {
        ControllerKind::OpenLoop
    }

    fn step(&mut self, obs: &Observation) -> Command {
        if !obs.r.is_finite() {
            return self.last;
        }
        self.last = match (self.input, self.inverse.as_mut()) {
            (OpenLoopInput::Inverse, Some(inv)) => {
                let out = inv.invert(obs.r);
                Command {
                    v: out.field,
                    u_d: obs.r,
                    ym: obs.r,
                    sigma: f64::NAN,
                }
            }
            (_, inv) => {
                // the model, when there is one, follows the applied field, so u_d shows
                // what the model predicts the actuator gives
                let u = inv.map(|m| m.follow(obs.r)).unwrap_or(f64::NAN);
                Command {
                    v: obs.r,
                    u_d: u,
                    ym: obs.r,
                    sigma: f64::NAN,
                }
            }
        };
        self.last
    }

    /// Tracking mode: the model, when there is one, follows the applied field.
    fn track(&mut self, obs: &Observation, applied: &Applied) {
        let u = match self.inverse.as_mut() {
            Some(m) => m.track(applied.v),
            None => f64::NAN,
        };
        if applied.v.is_finite() {
            self.last = Command {
                v: applied.v,
                u_d: applied.u_d_or(u),
                ym: obs.r,
                sigma: f64::NAN,
            };
        }
    }

    fn reset(&mut self) {
        if let Some(inv) = self.inverse.as_mut() {
            inv.reset();
        }
        self.last = Command {
            v: 0.0,
            u_d: 0.0,
            ym: 0.0,
            sigma: f64::NAN,
        };
    }

    fn state_len(&self) -> usize {
        1 + 3 + self.inverse.as_ref().map_or(0, |i| i.state_len())
    }

    fn export_state(&self, out: &mut [f64]) {
        let mut w = Writer::new(out, self.kind());
        // u_d is NaN without a model; store 0 so the state stays finite
        let u_d = if self.last.u_d.is_finite() {
            self.last.u_d
        } else {
            0.0
        };
        w.put_all(&[self.last.v, u_d, self.last.ym]);
        if let Some(inv) = &self.inverse {
            let n = inv.state_len();
            let slots = w.slots(n);
            if slots.len() == n {
                inv.export_state(slots);
            }
        }
    }

    fn import_state(&mut self, s: &[f64]) -> Result<(), StateError> {
        state::check(s, self.kind(), self.state_len())?;
        let mut r = Reader::new(s);
        let last = [r.get(), r.get(), r.get()];
        if let Some(inv) = self.inverse.as_mut() {
            let n = inv.state_len();
            inv.import_state(r.take(n))?;
        }
        self.last = Command {
            v: last[0],
            u_d: if self.inverse.is_some() {
                last[1]
            } else {
                f64::NAN
            },
            ym: last[2],
            sigma: f64::NAN,
        };
        Ok(())
    }

    fn apply_parameters(&mut self, coefficients: &[f64]) -> Result<(), ParamUpdateError> {
        let kind = self.kind();
        match self.inverse.as_mut() {
            Some(inv) => inv.apply_parameters(kind, coefficients),
            None => Err(ParamUpdateError::NoModel(kind)),
        }
    }
}
