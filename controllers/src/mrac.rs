//! Modified MRAC, eqs. (4.4)–(4.12), as simulated in §4.4.
//!
//! - reference model ẍ_m + c ẋ_m + k x_m = g r (4.18 with erratum 2: A_m = [[0,1],[−k,−c]],
//!   b_m = [0, g]), discretized exactly (zero-order hold on r, matrix exponential at build);
//! - control u_d = Θ̂ᵀΦ = â_r r + â_x x + â_ẋ ẋ − d̂ (4.4, 4.19), Φ = [r, x, ẋ, −1] (erratum 3);
//! - adaptation Θ̂̇ = −Γ bᵀe Φ − Γ ζ Θ̂ (4.11, 4.12) with bᵀe = ė = ẋ − ẋ_m (erratum 3: b = [0,1],
//!   which is what the Lyapunov function (4.13) needs, no Lyapunov matrix), and the switching
//!   σ-modification ζ = 0 while ‖Θ̂‖₂ ≤ ‖Θ*‖_max, ζ₀ beyond (the seed sets ‖Θ*‖_max = 15);
//! - v = Ĥ⁻¹(u_d) through the inverse filter.
//!
//! The estimates are integrated with forward Euler at the control period: Θ̂_{k+1} =
//! Θ̂_k + Δt·Θ̂̇(t_k), so u_d at t_k uses only Θ̂_k (causal, no algebraic loop).
//!
//! ```no_run
//! # fn demo(cfg: &controllers::ControllerConfig) {
//! use controllers::{mrac::Mrac, ControlLaw, Observation};
//! let mut law = Mrac::new(cfg, 1e-3).unwrap();
//! let cmd = law.step(&Observation { seq: 0, t: 0.0, r: 0.0, y: 0.0, ydot: 0.0, u_measured: f64::NAN });
//! assert_eq!(cmd.ym, 0.0);
//! # }
//! ```

use plant::ParamError;

use crate::config::ControllerConfig;
use crate::inverse::InverseFilter;
use crate::state::{self, Reader, Writer};
use crate::{
    Applied, Command, ControlLaw, ControllerKind, Observation, ParamUpdateError, StateError,
};

/// Modified MRAC with its inverse filter.
pub struct Mrac {
    gain_dt: [f64; 4],
    norm_bound: f64,
    leakage: f64,
    phi_m: [[f64; 2]; 2],
    gamma_m: [f64; 2],
    initial_estimates: [f64; 4],
    // state
    xm: [f64; 2],
    theta: [f64; 4],
    last: Command,
    inverse: InverseFilter,
    /// The last period was a `track` (exported with the state).
    tracking: bool,
}

impl Mrac {
    pub fn new(cfg: &ControllerConfig, dt: f64) -> Result<Self, ParamError> {
        let c = &cfg.mrac;
        c.validate("controller.mrac")?;
        let inv_cfg = cfg.inverse.as_ref().ok_or_else(|| ParamError {
            key: "controller.inverse".into(),
            value: "missing".into(),
            fix: "MRAC drives the actuator through the inverse filter: add [controller.inverse]"
                .into(),
        })?;
        let inverse = InverseFilter::new(inv_cfg, "controller.inverse", dt)?;
        let am = vec![
            vec![0.0, 1.0],
            vec![-c.reference_stiffness, -c.reference_damping],
        ];
        let (phi, gam) = crate::lti::zoh(&am, &[0.0, c.reference_gain], dt);
        let g = c.adaptation_gain.components();
        Ok(Mrac {
            gain_dt: [g[0] * dt, g[1] * dt, g[2] * dt, g[3] * dt],
            norm_bound: c.norm_bound,
            leakage: c.leakage,
            phi_m: [[phi[0][0], phi[0][1]], [phi[1][0], phi[1][1]]],
            gamma_m: [gam[0], gam[1]],
            initial_estimates: c.initial_estimates,
            xm: [0.0; 2],
            theta: c.initial_estimates,
            last: Command {
                v: 0.0,
                u_d: 0.0,
                ym: 0.0,
                sigma: c.initial_estimates[3],
            },
            inverse,
            tracking: false,
        })
    }

    /// Θ̂ = [â_r, â_x, â_ẋ, d̂].
    pub fn estimates(&self) -> [f64; 4] {
        self.theta
    }

    /// The reference-model state x_m = [x_m, ẋ_m].
    pub fn model_state(&self) -> [f64; 2] {
        self.xm
    }

    /// The inverse filter.
    pub fn inverse(&self) -> &InverseFilter {
        &self.inverse
    }

    /// Adaptation and reference model to k + 1 once u_d and the field of period k are known.
    fn advance(&mut self, obs: &Observation, u_d: f64, field: f64) -> Command {
        let phi = [obs.r, obs.y, obs.ydot, -1.0]; // Φ of (4.5), erratum 3
        let ym = self.xm[0];
        let edot = obs.ydot - self.xm[1]; // bᵀe with b = [0, 1]
                                          // (4.11)–(4.12): switching σ-modification on ‖Θ̂‖₂
        let norm = self.theta.iter().map(|t| t * t).sum::<f64>().sqrt();
        let zeta = if norm <= self.norm_bound {
            0.0
        } else {
            self.leakage
        };
        for i in 0..4 {
            self.theta[i] += self.gain_dt[i] * (-edot * phi[i] - zeta * self.theta[i]);
        }
        // reference model (4.2)/(4.18), exact ZOH
        let xm = self.xm;
        for i in 0..2 {
            self.xm[i] =
                self.phi_m[i][0] * xm[0] + self.phi_m[i][1] * xm[1] + self.gamma_m[i] * obs.r;
        }
        self.last = Command {
            v: field,
            u_d,
            ym,
            sigma: self.theta[3],
        };
        self.last
    }
}

impl ControlLaw for Mrac {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Mrac
    }

    fn step(&mut self, obs: &Observation) -> Command {
        if !obs.state_is_finite() {
            return self.last;
        }
        let phi = [obs.r, obs.y, obs.ydot, -1.0]; // Φ of (4.5), erratum 3
                                                  // (4.4): u_d = Θ̂ᵀΦ
        let u_d: f64 = (0..4).map(|i| self.theta[i] * phi[i]).sum();
        let out = self.inverse.invert(u_d);
        self.tracking = false;
        self.advance(obs, u_d, out.field)
    }

    /// Tracking mode: the inverse filter's model follows the applied field, and d̂ is
    /// back-calculated so that Θ̂ᵀΦ equals the applied u_d at this sample (the bias term is
    /// MRAC's integrator: the same back-calculation as a PI's in tracking mode), then (4.11)–
    /// (4.12) and the reference model advance as in `step`. The other estimates keep adapting
    /// on the model-following error, which does not depend on who drives. The applied u_d is
    /// the driving law's when known, else the model's output at the applied field. Entering
    /// tracking mode (the first `track` after construction or a `step`) starts the reference
    /// model at the measured state, x_m = [y, ẏ], as MRAC from rest starts with x_m(0) = x(0):
    /// a model started at rest beside a moving stage would feed (4.11) a large ė for seconds.
    fn track(&mut self, obs: &Observation, applied: &Applied) {
        let model_output = self.inverse.track(applied.v);
        if !obs.state_is_finite() {
            return;
        }
        let u_d = applied.u_d_or(model_output);
        if !u_d.is_finite() {
            return;
        }
        if !self.tracking {
            self.xm = [obs.y, obs.ydot];
            self.tracking = true;
        }
        // (4.4) solved for d̂: u_d = â_r r + â_x x + â_ẋ ẋ − d̂
        self.theta[3] =
            self.theta[0] * obs.r + self.theta[1] * obs.y + self.theta[2] * obs.ydot - u_d;
        self.advance(obs, u_d, applied.v);
    }

    fn reset(&mut self) {
        self.xm = [0.0; 2];
        self.theta = self.initial_estimates;
        self.inverse.reset();
        self.tracking = false;
        self.last = Command {
            v: 0.0,
            u_d: 0.0,
            ym: 0.0,
            sigma: self.theta[3],
        };
    }

    fn state_len(&self) -> usize {
        1 + 2 + 4 + 3 + 1 + self.inverse.state_len()
    }

    fn export_state(&self, out: &mut [f64]) {
        let mut w = Writer::new(out, self.kind());
        w.put_all(&self.xm);
        w.put_all(&self.theta);
        w.put_all(&[self.last.v, self.last.u_d, self.last.ym]);
        w.put(if self.tracking { 1.0 } else { 0.0 });
        let n = self.inverse.state_len();
        let slots = w.slots(n);
        if slots.len() == n {
            self.inverse.export_state(slots);
        }
    }

    fn import_state(&mut self, s: &[f64]) -> Result<(), StateError> {
        state::check(s, self.kind(), self.state_len())?;
        let mut r = Reader::new(s);
        let xm = [r.get(), r.get()];
        let theta = [r.get(), r.get(), r.get(), r.get()];
        let last = [r.get(), r.get(), r.get()];
        let tracking = r.get() != 0.0;
        self.inverse
            .import_state(r.take(self.inverse.state_len()))?;
        self.tracking = tracking;
        self.xm = xm;
        self.theta = theta;
        self.last = Command {
            v: last[0],
            u_d: last[1],
            ym: last[2],
            sigma: theta[3],
        };
        Ok(())
    }

    fn apply_parameters(&mut self, coefficients: &[f64]) -> Result<(), ParamUpdateError> {
        self.inverse.apply_parameters(self.kind(), coefficients)
    }
}
