//! L1 adaptive control, eqs. (5.5)–(5.9) with the inverse filter (§5.2–5.3).
//!
//! - plant model (5.3): ẋ = A_m x + b(u + θᵀx), b = [0, b₂], u = u_d + σ (5.4);
//! - state predictor (5.5): x̂̇ = A_m x̂ + b(u_d + θ̂ᵀx + σ̂), discretized exactly (zero-order
//!   hold on the bracket, matrix exponential at build);
//! - adaptation (5.6): θ̂̇ = Γ_c Proj(θ̂, −x x̃ᵀPb), σ̂̇ = Γ_c Proj(σ̂, −x̃ᵀPb), x̃ = x̂ − x, P from
//!   A_mᵀP + PA_m = −I, with the projection of Def. 5.15 on the configured box or ball
//!   ([`crate::projection`]), integrated with forward Euler and clamped onto the set;
//! - control law (5.7)–(5.9): u_d = C(s)[k_g r − θ̂ᵀx − σ̂] — the same signal as u_d = −kD(s) r̄
//!   with r̄ = u_d + θ̂ᵀx + σ̂ − k_g r (5.8), since C = kD/(1 + kD); C(s) is k/(s + k) or
//!   (3k²s + k³)/(s + k)³, discretized exactly ([`crate::filter`]);
//! - k_g = −1/(cᵀA_m⁻¹b) unless configured (erratum 7);
//! - optional time-delay compensation (§5.5.1): r(t + t₀) read from the reference signal.
//!
//! `Command::ym` is the predictor output ŷ = x̂₁: the signal the L1 architecture makes y
//! follow (the seed plots x₁ against x̂₁, "almost the same"). `Command::sigma` is σ̂.
//!
//! Per period, with the sample x_k: x̃ = x̂_k − x_k; u_d,k = C_f z_k (strictly proper filter:
//! the filter state holds inputs up to k−1); v = Ĥ⁻¹(u_d,k); then θ̂, σ̂, x̂ and z advance to
//! k+1 using the values at k.
//!
//! ```no_run
//! # fn demo(cfg: &controllers::ControllerConfig, r: &plant::signal::Signal) {
//! use controllers::{l1::L1, ControlLaw, Observation};
//! let mut law = L1::new(cfg, 1e-3, r).unwrap();
//! let cmd = law.step(&Observation { seq: 0, t: 0.0, r: 1.0, y: 0.0, ydot: 0.0, u_measured: f64::NAN });
//! println!("{cmd:?}");
//! # }
//! ```

use plant::signal::Signal;
use plant::ParamError;

use crate::config::{ControllerConfig, L1Config};
use crate::design::{self, DesignReport, DEFAULT_L1_TOLERANCE};
use crate::filter::{FilterKind, LowPass};
use crate::inverse::InverseFilter;
use crate::projection::Projection;
use crate::state::{self, Reader, Writer};
use crate::{
    Applied, Command, ControlLaw, ControllerKind, Observation, ParamUpdateError, StateError,
};

/// Runs the design check of an `[controller.l1]` table.
pub fn design_report(c: &L1Config) -> DesignReport {
    let am = c.reference_matrix;
    let b = c.b();
    let k = c.filter.bandwidth;
    let proj = c.theta_projection();
    let l_bound = proj.l1_bound();
    let (g, acc) = design::g_l1_norm(&am, &b, c.filter.kind, k, DEFAULT_L1_TOLERANCE)
        .unwrap_or((f64::INFINITY, f64::INFINITY));
    let product = g * l_bound;
    let (ag_hurwitz, ag_gain_threshold) = if c.filter.kind == FilterKind::FirstOrder {
        let pts = proj.sample_points(21);
        let ok = pts.iter().all(|t| design::ag_hurwitz(&am, &b, t, k));
        (Some(ok), design::ag_gain_threshold(&am, &b, &pts))
    } else {
        (None, None)
    };
    DesignReport {
        filter: c.filter.kind,
        bandwidth: k,
        g_l1_norm: g,
        g_l1_accuracy: acc,
        l_bound,
        product,
        ag_hurwitz,
        ag_gain_threshold,
        pass: product < 1.0 && ag_hurwitz.unwrap_or(true),
    }
}

/// L1 adaptive controller with its inverse filter.
pub struct L1 {
    // design
    ad: [[f64; 2]; 2],
    bd: [f64; 2],
    pb: [f64; 2],
    kg: f64,
    gain_dt: f64,
    theta_set: Projection<2>,
    sigma_set: Projection<1>,
    delay: f64,
    reference: Signal,
    // state
    x_hat: [f64; 2],
    theta: [f64; 2],
    sigma: f64,
    filter: LowPass,
    /// C(s)'s bandwidth k, rad/s.
    filter_bandwidth: f64,
    last: Command,
    inverse: InverseFilter,
    /// The last period was a `track` (exported with the state, so a re-run from an exported
    /// state sees the same mode).
    tracking: bool,
}

impl L1 {
    pub fn new(cfg: &ControllerConfig, dt: f64, reference: &Signal) -> Result<Self, ParamError> {
        let c = &cfg.l1;
        c.validate("controller.l1")?;
        let inv_cfg = cfg.inverse.as_ref().ok_or_else(|| ParamError {
            key: "controller.inverse".into(),
            value: "missing".into(),
            fix: "L1 drives the actuator through the inverse filter: add [controller.inverse]"
                .into(),
        })?;
        let inverse = InverseFilter::new(inv_cfg, "controller.inverse", dt)?;
        let am: Vec<Vec<f64>> = c.reference_matrix.iter().map(|r| r.to_vec()).collect();
        let b = c.b();
        let (ad, bd) = crate::lti::zoh(&am, &b, dt);
        let p = crate::lti::lyapunov(&am, &[vec![1.0, 0.0], vec![0.0, 1.0]]).ok_or_else(|| {
            ParamError {
                key: "controller.l1.reference_matrix".into(),
                value: format!("{:?}", c.reference_matrix),
                fix: "A_mᵀP + PA_m = −I has no solution: A_m must be Hurwitz".into(),
            }
        })?;
        let pb = [
            p[0][0] * b[0] + p[0][1] * b[1],
            p[1][0] * b[0] + p[1][1] * b[1],
        ];
        let sigma_set =
            Projection::<1>::new_box([-c.sigma_bound], [c.sigma_bound], c.projection_tolerance);
        Ok(L1 {
            ad: [[ad[0][0], ad[0][1]], [ad[1][0], ad[1][1]]],
            bd: [bd[0], bd[1]],
            pb,
            kg: c.kg(),
            gain_dt: c.adaptation_gain * dt,
            theta_set: c.theta_projection(),
            sigma_set,
            delay: c.delay_compensation_s,
            reference: reference.clone(),
            x_hat: [0.0; 2],
            theta: [0.0; 2],
            sigma: 0.0,
            filter: LowPass::new(c.filter.kind, c.filter.bandwidth, dt),
            filter_bandwidth: c.filter.bandwidth,
            last: Command {
                v: 0.0,
                u_d: 0.0,
                ym: 0.0,
                sigma: 0.0,
            },
            inverse,
            tracking: false,
        })
    }

    /// θ̂.
    pub fn theta(&self) -> [f64; 2] {
        self.theta
    }

    /// σ̂.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Predictor state x̂.
    pub fn predictor(&self) -> [f64; 2] {
        self.x_hat
    }

    /// k_g in use.
    pub fn kg(&self) -> f64 {
        self.kg
    }

    /// The inverse filter.
    pub fn inverse(&self) -> &InverseFilter {
        &self.inverse
    }

    /// The rest of a period once u_d (the filter output, or the applied one in tracking mode)
    /// and the field are known: predictor, adaptation and filter advance to k + 1 on the
    /// values at k.
    fn advance(&mut self, obs: &Observation, u_d: f64, field: f64) -> Command {
        let x = [obs.y, obs.ydot];
        // time-delay compensation r(t + t₀) (§5.5.1)
        let r = if self.delay > 0.0 {
            self.reference.value(obs.t + self.delay)
        } else {
            obs.r
        };
        let x_tilde = [self.x_hat[0] - x[0], self.x_hat[1] - x[1]];
        let ym = self.x_hat[0];
        let theta_x = self.theta[0] * x[0] + self.theta[1] * x[1];
        let eta = self.kg * r - theta_x - self.sigma;
        // (5.5): predictor, exact ZOH on u_d + θ̂ᵀx + σ̂
        let drive = u_d + theta_x + self.sigma;
        let xh = self.x_hat;
        for i in 0..2 {
            self.x_hat[i] = self.ad[i][0] * xh[0] + self.ad[i][1] * xh[1] + self.bd[i] * drive;
        }
        // (5.6): projection-based adaptation with x̃ᵀPb
        let xpb = x_tilde[0] * self.pb[0] + x_tilde[1] * self.pb[1];
        self.theta_set
            .step(&mut self.theta, &[-x[0] * xpb, -x[1] * xpb], self.gain_dt);
        let mut s = [self.sigma];
        self.sigma_set.step(&mut s, &[-xpb], self.gain_dt);
        self.sigma = s[0];
        self.filter.advance(eta);
        self.last = Command {
            v: field,
            u_d,
            ym,
            sigma: self.sigma,
        };
        self.last
    }
}

impl ControlLaw for L1 {
    fn kind(&self) -> ControllerKind {
        ControllerKind::L1
    }

    /// C(s)'s bandwidth k: the rate L1 lets through to the actuator, eq. (5.7).
    fn handover_bandwidth(&self) -> f64 {
        self.filter_bandwidth
    }

    fn step(&mut self, obs: &Observation) -> Command {
        if !obs.state_is_finite() {
            return self.last;
        }
        // (5.7)–(5.9): u_d = C(s) η, η = k_g r − θ̂ᵀx − σ̂
        let u_d = self.filter.output();
        let out = self.inverse.invert(u_d);
        self.tracking = false;
        self.advance(obs, u_d, out.field)
    }

    /// Tracking mode: the inverse filter's model follows the applied field; the filter is put
    /// at its steady state at the applied u_d (so the first own u_d after the switch is one
    /// filter step from it, [`LowPass::set_output`]); the predictor (5.5) integrates the
    /// applied u_d — the signal it integrates when L1 drives, σ̂ then carries the applied
    /// command's inversion error as it does its own — and the adaptation (5.6) runs on the
    /// prediction error as in `step`. The applied u_d is the driving law's when known, else the
    /// model's output at the applied field (the u_d an exact inversion of this model would have
    /// had to ask for). Entering tracking mode (the first `track` after construction or a
    /// `step`) puts the predictor at the measured state, x̂ = x: a predictor started far from
    /// the plant (x̂ = 0 at build while another law has the stage moving) leaves an x̃ that the
    /// A_m dynamics and the adaptation take seconds to work off — L1 from t = 0 starts with
    /// x̂(0) = x(0) too.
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
            self.x_hat = [obs.y, obs.ydot];
            self.tracking = true;
        }
        self.filter.set_output(u_d);
        self.advance(obs, u_d, applied.v);
    }

    fn reset(&mut self) {
        self.x_hat = [0.0; 2];
        self.theta = [0.0; 2];
        self.sigma = 0.0;
        self.filter.reset();
        self.inverse.reset();
        self.tracking = false;
        self.last = Command {
            v: 0.0,
            u_d: 0.0,
            ym: 0.0,
            sigma: 0.0,
        };
    }

    fn state_len(&self) -> usize {
        1 + 2 + 2 + 1 + self.filter.order() + 3 + 1 + self.inverse.state_len()
    }

    fn export_state(&self, out: &mut [f64]) {
        let mut w = Writer::new(out, self.kind());
        w.put_all(&self.x_hat);
        w.put_all(&self.theta);
        w.put(self.sigma);
        w.put_all(self.filter.state());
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
        let x_hat = [r.get(), r.get()];
        let theta = [r.get(), r.get()];
        let sigma = r.get();
        let z = r.take(self.filter.order());
        let last = [r.get(), r.get(), r.get()];
        let tracking = r.get() != 0.0;
        self.inverse
            .import_state(r.take(self.inverse.state_len()))?;
        self.tracking = tracking;
        self.filter.set_state(z);
        self.x_hat = x_hat;
        self.theta = theta;
        self.sigma = sigma;
        self.last = Command {
            v: last[0],
            u_d: last[1],
            ym: last[2],
            sigma,
        };
        Ok(())
    }

    fn apply_parameters(&mut self, coefficients: &[f64]) -> Result<(), ParamUpdateError> {
        self.inverse.apply_parameters(self.kind(), coefficients)
    }
}
