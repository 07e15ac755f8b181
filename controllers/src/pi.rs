//! PI feedback through the inverse filter (ch. 6.3, Figure 1.2(a)): u_d = k_P e + k_I ∫e dt,
//! e = r − y, v = Ĥ⁻¹(u_d). The seed uses k_P = 0.4, k_I = 10⁴ with the adaptive inverse.
//!
//! The integral is the backward rectangle sum I_k = I_{k−1} + Δt e_k (u_d at t_k sees e_k).
//! Anti-windup (the seed is silent; on by default): while the inverse filter is saturated
//! (§6.1.2 clamp) the integral does not grow further in the direction of the saturation.
//!
//! ```no_run
//! # fn demo(cfg: &controllers::ControllerConfig) {
//! use controllers::{pi::Pi, ControlLaw, Observation};
//! let mut law = Pi::new(cfg, 1e-4).unwrap();
//! let cmd = law.step(&Observation { seq: 0, t: 0.0, r: 1e-6, y: 0.0, ydot: 0.0, u_measured: f64::NAN });
//! assert_eq!(cmd.ym, 1e-6);
//! # }
//! ```

use plant::ParamError;

use crate::config::ControllerConfig;
use crate::inverse::InverseFilter;
use crate::state::{self, Reader, Writer};
use crate::{
    Applied, Command, ControlLaw, ControllerKind, Observation, ParamUpdateError, StateError,
};

/// PI with the inverse filter.
pub struct Pi {
    kp: f64,
    ki: f64,
    dt: f64,
    anti_windup: bool,
    integral: f64,
    last: Command,
    inverse: InverseFilter,
}

impl Pi {
    pub fn new(cfg: &ControllerConfig, dt: f64) -> Result<Self, ParamError> {
        cfg.pi.validate("controller.pi")?;
        let inv_cfg = cfg.inverse.as_ref().ok_or_else(|| ParamError {
            key: "controller.inverse".into(),
            value: "missing".into(),
            fix: "PI drives the actuator through the inverse filter: add [controller.inverse]"
                .into(),
        })?;
        Ok(Pi {
            kp: cfg.pi.proportional_gain,
            ki: cfg.pi.integral_gain,
            dt,
            anti_windup: cfg.pi.anti_windup,
            integral: 0.0,
            last: Command {
                v: 0.0,
                u_d: 0.0,
                ym: 0.0,
                sigma: f64::NAN,
            },
            inverse: InverseFilter::new(inv_cfg, "controller.inverse", dt)?,
        })
    }

    /// ∫e dt so far.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// The inverse filter.
    pub fn inverse(&self) -> &InverseFilter {
        &self.inverse
    }
}

impl ControlLaw for Pi {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Pi
    }

    fn step(&mut self, obs: &Observation) -> Command {
        if !(obs.r.is_finite() && obs.y.is_finite()) {
            return self.last;
        }
        let e = obs.r - obs.y;
        let candidate = self.integral + self.dt * e;
        let u_d = self.kp * e + self.ki * candidate;
        let out = self.inverse.invert(u_d);
        // conditional integration: keep the sum only if it does not push deeper into the clamp
        let winding = out.saturated && (u_d - out.model_output) * e > 0.0;
        if !(self.anti_windup && winding) {
            self.integral = candidate;
        }
        self.last = Command {
            v: out.field,
            u_d,
            ym: obs.r,
            sigma: f64::NAN,
        };
        self.last
    }

    /// Tracking mode: the inverse filter's model follows the applied field and the integral is
    /// back-calculated so that k_P e + k_I I equals the applied u_d (the driving law's when
    /// known, else the model's output at the applied field): the next `step` then starts from
    /// the applied command plus one period of its own action. With k_I = 0 the integral plays
    /// no part and keeps summing as in `step`.
    fn track(&mut self, obs: &Observation, applied: &Applied) {
        let model_output = self.inverse.track(applied.v);
        if !(obs.r.is_finite() && obs.y.is_finite()) {
            return;
        }
        let u_d = applied.u_d_or(model_output);
        if !u_d.is_finite() {
            return;
        }
        let e = obs.r - obs.y;
        self.integral = if self.ki != 0.0 {
            (u_d - self.kp * e) / self.ki
        } else {
            self.integral + self.dt * e
        };
        self.last = Command {
            v: applied.v,
            u_d,
            ym: obs.r,
            sigma: f64::NAN,
        };
    }

    fn reset(&mut self) {
        self.integral = 0.0;
        self.inverse.reset();
        self.last = Command {
            v: 0.0,
            u_d: 0.0,
            ym: 0.0,
            sigma: f64::NAN,
        };
    }

    fn state_len(&self) -> usize {
        1 + 1 + 3 + self.inverse.state_len()
    }

    fn export_state(&self, out: &mut [f64]) {
        let mut w = Writer::new(out, self.kind());
        w.put(self.integral);
        w.put_all(&[self.last.v, self.last.u_d, self.last.ym]);
        let n = self.inverse.state_len();
        let slots = w.slots(n);
        if slots.len() == n {
            self.inverse.export_state(slots);
        }
    }

    fn import_state(&mut self, s: &[f64]) -> Result<(), StateError> {
        state::check(s, self.kind(), self.state_len())?;
        let mut r = Reader::new(s);
        let integral = r.get();
        let last = [r.get(), r.get(), r.get()];
        self.inverse
            .import_state(r.take(self.inverse.state_len()))?;
        self.integral = integral;
        self.last = Command {
            v: last[0],
            u_d: last[1],
            ym: last[2],
            sigma: f64::NAN,
        };
        Ok(())
    }

    fn apply_parameters(&mut self, coefficients: &[f64]) -> Result<(), ParamUpdateError> {
        self.inverse.apply_parameters(self.kind(), coefficients)
    }
}
