//! Adaptive backstepping with the HEM and no inverse, eqs. (7.9)–(7.11) (ch. 7).
//!
//! Plant (7.1)/(7.6): ẍ = aᵀx + b·u(v), x = [x, ẋ], a = [−a₂, −a₁] (erratum 11), u(v) the
//! actuator output at field v. The HEM split (7.2)/(7.4) writes b·u(v) = b_η v + (P_B(v) − b_R)
//! with a linear part λv (the reciprocal-slope term u/η of 7.2, times the output map's slope)
//! and the rest, so b_η = bλ and φ = 1/b_η is what (7.11) adapts; the compensator
//! u_N = −(P̂_B − b_R) = −b(û(v) − λv) (7.10) comes from the controller's own model û.
//!
//! Control (7.9)–(7.10): z₁ = x₁ − x_d, α₁ = −c₁z₁, z₂ = x₂ − ẋ_d − α₁, α̇₁ = −c₁(x₂ − ẋ_d),
//! v_r = ẍ_d − âᵀx + u_N − c₂z₂ − z₁ + α̇₁, v = φ̂ v_r. x_d, ẋ_d, ẍ_d come from the reference
//! signal's analytic derivatives.
//!
//! Adaptation (7.11), forward Euler at the period: â̇ = γ₁ x z₂, φ̂̇ = −γ₂ v_r z₂ (projected onto
//! [φ_min, φ_max] with Def. 5.15, as §7.2 allows: φ must keep its sign), and, when γ₃ > 0 and the
//! model's density is Galerkin, ċᵢ = γ₃ z₂ ∂P̂_B/∂cᵢ — the Galerkin form of ∂p̂_b/∂t = γ₃ x₊ z₂,
//! since P̂_B is linear in the coefficients — kept ≥ 0.
//!
//! **The algebraic loop (erratum 11).** u_N needs P̂_B at the current input v, which itself
//! depends on u_N. Two readings are implemented (`algebraic_loop`):
//! - `"solve"` (default): v is the root of F(v) = v/φ̂ + b(û(v) − λv) − w = 0 with
//!   w = ẍ_d − âᵀx − c₂z₂ − z₁ + α̇₁ — (7.9)–(7.10) taken literally, with û(v) the model's
//!   one-step output from its current state (`Hem::evaluate`, which does not change the state).
//!   F is strictly increasing (1/φ̂ > 0 and the switching only adds slope, û′ ≥ λ), so the root is
//!   unique; it is bracketed in [−E_max, E_max] and found by the Illinois variant of regula falsi
//!   with a bisection fallback to |Δv| ≤ 1e-9·E_max (no allocation). A root beyond ±E_max gives
//!   ±E_max. When φ̂ = 1/(bλ) this is b·û(v) = w, so the loop solve does invert the model — the
//!   price of taking the compensator at the current input.
//! - `"previous_input"`: û at the previous sample's input (the model's output after v_{k−1}),
//!   explicit and inversion-free. Then v_k = φ̂(w − b N(v_{k−1})) is an iteration whose slope is
//!   −(η·dP/dE − 1), far beyond 1 on the steep part of the loop: on our actuator it chatters
//!   between ±E_max at the sample rate (a test shows it). Kept for comparison.
//!
//! After v_k is chosen, the model is advanced with it.
//!
//! ```no_run
//! # fn demo(cfg: &controllers::ControllerConfig, xd: &plant::signal::Signal) {
//! use controllers::{backstepping::Backstepping, ControlLaw, Observation};
//! let mut law = Backstepping::new(cfg, 1e-3, xd).unwrap();
//! let cmd = law.step(&Observation { seq: 0, t: 0.0, r: xd.value(0.0), y: 0.0, ydot: 0.0, u_measured: f64::NAN });
//! println!("{cmd:?}");
//! # }
//! ```

use plant::actuator::HysteresisActuator;
use plant::signal::Signal;
use plant::ParamError;

use crate::config::{AlgebraicLoop, ControllerConfig, InverseConfig, InverseMethodName};
use crate::inverse::InverseFilter;
use crate::projection::Projection;
use crate::state::{self, Reader, Writer};
use crate::{
    Applied, Command, ControlLaw, ControllerKind, Observation, ParamUpdateError, StateError,
};

/// Adaptive backstepping controller with its forward HEM model.
pub struct Backstepping {
    c1: f64,
    c2: f64,
    gamma_a_dt: f64,
    gamma_phi_dt: f64,
    gamma_density_dt: f64,
    b: f64,
    lambda: f64,
    /// g'(P): converts ∂P/∂cᵢ into ∂û/∂cᵢ (constant for the linear map u = scale·P)
    output_slope: f64,
    dt: f64,
    field_max: f64,
    phi_set: Projection<1>,
    algebraic_loop: AlgebraicLoop,
    initial_a: [f64; 2],
    initial_phi: f64,
    reference: Signal,
    // state
    a_hat: [f64; 2],
    phi_hat: f64,
    last: Command,
    model: InverseFilter,
    // preallocated scratch for the Galerkin regressor and coefficients
    regressor: Vec<f64>,
    coefficients: Vec<f64>,
}

/// The output map's slope dg/dP at the model's current polarization (central difference; exact
/// for the linear map u = scale·P).
pub fn output_slope(act: &HysteresisActuator) -> f64 {
    let p = act.hem().polarization();
    let h = 1e-6 * act.hem().saturation_scale().max(1e-300);
    (act.output_of(p + h) - act.output_of(p - h)) / (2.0 * h)
}

impl Backstepping {
    pub fn new(cfg: &ControllerConfig, dt: f64, reference: &Signal) -> Result<Self, ParamError> {
        let c = &cfg.backstepping;
        c.validate("controller.backstepping")?;
        let (params, key) = match (&c.model, &cfg.inverse) {
            (Some(m), _) => (m.clone(), "controller.backstepping"),
            (None, Some(inv)) => (inv.model.clone(), "controller.inverse"),
            (None, None) => {
                return Err(ParamError {
                    key: "controller.backstepping.model".into(),
                    value: "missing".into(),
                    fix: "add [controller.backstepping.model] (the keys of [plant.actuator]) or [controller.inverse.model]".into(),
                })
            }
        };
        // the model is only ever run forward; the wrapper gives it state export and
        // coefficient updates
        let holder = InverseConfig {
            method: InverseMethodName::Exact,
            field_step: None,
            model: params,
        };
        let model = InverseFilter::new(&holder, key, dt)?;
        // λ = g'(P)·dP/dE of the reversible term (mass/η: the u/η of 7.2)
        let g_slope = output_slope(model.actuator());
        let lambda = c
            .linear_slope
            .unwrap_or(g_slope * model.actuator().hem().reversible_slope());
        if !(lambda.is_finite() && lambda > 0.0) {
            return Err(ParamError::new(
                "controller.backstepping.linear_slope",
                lambda,
                "the model gives no positive reversible slope; give linear_slope (actuator output per V/m)",
            ));
        }
        let phi0 = c.initial_phi.unwrap_or(1.0 / (c.input_gain * lambda));
        let [lo, hi] = c.phi_bounds.unwrap_or([0.1 * phi0, 10.0 * phi0]);
        if phi0 < lo || phi0 > hi {
            return Err(ParamError {
                key: "controller.backstepping.initial_phi".into(),
                value: phi0.to_string(),
                fix: format!("initial_phi must lie in phi_bounds [{lo}, {hi}]"),
            });
        }
        let n = model.coefficient_len();
        if c.gamma_density > 0.0 && n == 0 {
            return Err(ParamError {
                key: "controller.backstepping.gamma_density".into(),
                value: c.gamma_density.to_string(),
                fix: "density adaptation needs a Galerkin density in the model ([density] kind = \"galerkin\"); set gamma_density = 0 otherwise".into(),
            });
        }
        let field_max = model.field_max();
        Ok(Backstepping {
            c1: c.position_gain,
            c2: c.velocity_gain,
            gamma_a_dt: c.gamma_a * dt,
            gamma_phi_dt: c.gamma_phi * dt,
            gamma_density_dt: c.gamma_density * dt,
            b: c.input_gain,
            lambda,
            output_slope: g_slope,
            dt,
            field_max,
            phi_set: Projection::new_box([lo], [hi], 0.1),
            algebraic_loop: c.algebraic_loop,
            initial_a: c.initial_a,
            initial_phi: phi0,
            reference: reference.clone(),
            a_hat: c.initial_a,
            phi_hat: phi0,
            last: Command {
                v: 0.0,
                u_d: 0.0,
                ym: 0.0,
                sigma: f64::NAN,
            },
            regressor: vec![0.0; n],
            coefficients: vec![0.0; n],
            model,
        })
    }

    /// â (estimates of [−a₂, −a₁]).
    pub fn a_hat(&self) -> [f64; 2] {
        self.a_hat
    }

    /// φ̂ (estimate of 1/(bλ)).
    pub fn phi_hat(&self) -> f64 {
        self.phi_hat
    }

    /// λ in use.
    pub fn linear_slope(&self) -> f64 {
        self.lambda
    }

    /// The control period.
    pub fn period(&self) -> f64 {
        self.dt
    }

    /// F(v) = v/φ̂ + b(û(v) − λv) − w with û the model's one-step output from its state.
    fn loop_residual(&self, v: f64, w: f64) -> f64 {
        let act = self.model.actuator();
        let u = match act.hem().evaluate(v, self.dt) {
            Ok(p) => act.output_of(p),
            Err(_) => f64::NAN,
        };
        v / self.phi_hat + self.b * (u - self.lambda * v) - w
    }

    /// The root of the algebraic loop in [−E_max, E_max] (module docs).
    fn solve_loop(&self, w: f64) -> f64 {
        let (mut a, mut b) = (-self.field_max, self.field_max);
        let mut fa = self.loop_residual(a, w);
        let mut fb = self.loop_residual(b, w);
        if !(fa.is_finite() && fb.is_finite()) {
            return self.model.last().field;
        }
        if fa >= 0.0 {
            return a;
        }
        if fb <= 0.0 {
            return b;
        }
        let tol = 1e-9 * self.field_max;
        let mut side = 0i8;
        for _ in 0..200 {
            if b - a <= tol {
                break;
            }
            // Illinois regula falsi, bisection when the secant point is not strictly inside
            let mut c = (a * fb - b * fa) / (fb - fa);
            if !(c > a && c < b) {
                c = 0.5 * (a + b);
            }
            let fc = self.loop_residual(c, w);
            if !fc.is_finite() {
                break;
            }
            if fc == 0.0 {
                return c;
            }
            if fc < 0.0 {
                a = c;
                fa = fc;
                if side == -1 {
                    fb *= 0.5;
                }
                side = -1;
            } else {
                b = c;
                fb = fc;
                if side == 1 {
                    fa *= 0.5;
                }
                side = 1;
            }
        }
        0.5 * (a + b)
    }

    /// Model and (7.11) to k + 1 once the field v of period k (own or applied) is known.
    fn advance(&mut self, x: [f64; 2], z2: f64, v: f64, v_r: f64, xd: f64) -> Command {
        let u_model = self.model.follow(v);
        // (7.11)
        self.a_hat[0] += self.gamma_a_dt * x[0] * z2;
        self.a_hat[1] += self.gamma_a_dt * x[1] * z2;
        let mut p = [self.phi_hat];
        self.phi_set.step(&mut p, &[-v_r * z2], self.gamma_phi_dt);
        self.phi_hat = p[0];
        if self.gamma_density_dt > 0.0 && !self.regressor.is_empty() {
            self.model
                .actuator()
                .hem()
                .galerkin_regressor(&mut self.regressor);
            self.model.export_coefficients(&mut self.coefficients);
            let g = self.gamma_density_dt * z2 * self.b * self.output_slope;
            for (c, r) in self.coefficients.iter_mut().zip(&self.regressor) {
                *c = (*c + g * r).max(0.0);
            }
            // the coefficients are finite and ≥ 0, so the model takes them
            let _ = self
                .model
                .apply_parameters(ControllerKind::Backstepping, &self.coefficients);
        }
        self.last = Command {
            v,
            u_d: u_model,
            ym: xd,
            sigma: f64::NAN,
        };
        self.last
    }
}

impl ControlLaw for Backstepping {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Backstepping
    }

    fn step(&mut self, obs: &Observation) -> Command {
        if !(obs.y.is_finite() && obs.ydot.is_finite() && obs.t.is_finite()) {
            return self.last;
        }
        let [xd, xd1, xd2] = self.reference.derivatives(obs.t);
        let x = [obs.y, obs.ydot];
        // (7.10)
        let z1 = x[0] - xd;
        let alpha1 = -self.c1 * z1;
        let z2 = x[1] - xd1 - alpha1;
        let alpha1_dot = -self.c1 * (x[1] - xd1);
        let ax = self.a_hat[0] * x[0] + self.a_hat[1] * x[1];
        // (7.9) without u_N: v_r = w + u_N
        let w = xd2 - ax - self.c2 * z2 - z1 + alpha1_dot;
        let (v, v_r) = match self.algebraic_loop {
            AlgebraicLoop::Solve => {
                let v = self.solve_loop(w);
                (v, v / self.phi_hat)
            }
            AlgebraicLoop::PreviousInput => {
                let prev = self.model.last();
                let u_n = -self.b * (prev.model_output - self.lambda * prev.field);
                let v_r = w + u_n;
                (
                    (self.phi_hat * v_r).clamp(-self.field_max, self.field_max),
                    v_r,
                )
            }
        };
        self.advance(x, z2, v, v_r, xd)
    }

    /// Tracking mode: the forward model follows the applied field (its hysteresis state stays
    /// the actuator's) and (7.11) adapts as in `step`, with v_r = v/φ̂ the signal that would
    /// have given the applied field. Backstepping has no u_d, so `applied.u_d` is not used.
    fn track(&mut self, obs: &Observation, applied: &Applied) {
        if !applied.v.is_finite() {
            return;
        }
        if !(obs.y.is_finite() && obs.ydot.is_finite() && obs.t.is_finite()) {
            let _ = self.model.track(applied.v);
            return;
        }
        let [xd, xd1, _] = self.reference.derivatives(obs.t);
        let x = [obs.y, obs.ydot];
        let z1 = x[0] - xd;
        let z2 = x[1] - xd1 + self.c1 * z1;
        let v = applied.v;
        let _ = self.advance(x, z2, v, v / self.phi_hat, xd);
    }

    fn reset(&mut self) {
        self.a_hat = self.initial_a;
        self.phi_hat = self.initial_phi;
        self.model.reset();
        self.last = Command {
            v: 0.0,
            u_d: 0.0,
            ym: 0.0,
            sigma: f64::NAN,
        };
    }

    fn state_len(&self) -> usize {
        1 + 2 + 1 + 3 + self.model.state_len()
    }

    fn export_state(&self, out: &mut [f64]) {
        let mut w = Writer::new(out, self.kind());
        w.put_all(&self.a_hat);
        w.put(self.phi_hat);
        w.put_all(&[self.last.v, self.last.u_d, self.last.ym]);
        let n = self.model.state_len();
        let slots = w.slots(n);
        if slots.len() == n {
            self.model.export_state(slots);
        }
    }

    fn import_state(&mut self, s: &[f64]) -> Result<(), StateError> {
        state::check(s, self.kind(), self.state_len())?;
        let mut r = Reader::new(s);
        let a = [r.get(), r.get()];
        let phi = r.get();
        let last = [r.get(), r.get(), r.get()];
        self.model.import_state(r.take(self.model.state_len()))?;
        self.a_hat = a;
        self.phi_hat = phi;
        self.last = Command {
            v: last[0],
            u_d: last[1],
            ym: last[2],
            sigma: f64::NAN,
        };
        Ok(())
    }

    fn apply_parameters(&mut self, coefficients: &[f64]) -> Result<(), ParamUpdateError> {
        self.model.apply_parameters(self.kind(), coefficients)
    }
}
