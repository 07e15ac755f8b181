//! Linear structural dynamics of the stage: ẋ = A x + b·u + d·f_d, y = x[position].
//!
//! Every plant of the seed is linear in its state; the nonlinearity (hysteresis, the
//! electrostrictive force (3.6)) is all in the input u. So one state-space type
//! ([`LinearSystem`]) carries the ch. 4/5/7 second-order plants ([`second_order`]), the lumped
//! rod (3.13)–(3.16) ([`rod`]) and the finite-element rod (3.12) ([`fem`]), and one stepper
//! ([`DiscretePlant`]) integrates them with the implicit Euler or trapezoid rule of §3.1.2.
//! The step matrices are built and factored once; a step is two matrix–vector products into
//! preallocated buffers.
//!
//! ```
//! use plant::dynamics::{DiscretePlant, Integrator, second_order::SecondOrder};
//! // ch. 4: 1.5ẍ + 1.8ẋ + 8.1x = u, unit step input.
//! let sys = SecondOrder::from_mck(1.5, 1.8, 8.1).system();
//! let mut p = DiscretePlant::new(&sys, Integrator::Trapezoid, 1e-3).unwrap();
//! for _ in 0..20_000 { p.step(1.0, 0.0, 0.0); }
//! assert!((p.position() - 1.0 / 8.1).abs() < 1e-6);
//! ```

pub mod fem;
pub mod rod;
pub mod second_order;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::ParamError;

/// Time-stepping rule of §3.1.2.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// x_{k+1} = U x_k + V B(v_k) + ½ V [F_d(t_k) + F_d(t_{k+1})]; second order in Δt.
    #[default]
    Trapezoid,
    /// x_{k+1} = (I − ΔtA)⁻¹ (x_k + Δt B(v_k) + Δt F_d(t_{k+1})) (erratum 4: the printed
    /// (3.15) step lacks the Δt on input and load); first order in Δt.
    ImplicitEuler,
}

impl Integrator {
    /// Order of accuracy in Δt.
    pub fn order(self) -> u32 {
        match self {
            Integrator::Trapezoid => 2,
            Integrator::ImplicitEuler => 1,
        }
    }
}

/// ẋ = A x + input·u + load·f_d with a scalar control input u (a force, or the HEM output)
/// and a scalar load f_d. `position`/`velocity` index the measured tip displacement and rate.
/// For mechanical plants, `mass`/`stiffness` give the energy ½ẇᵀMẇ + ½wᵀKw of the
/// displacement half `w = x[..n/2]` of the state.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearSystem {
    pub a: DMatrix<f64>,
    pub input: DVector<f64>,
    pub load: DVector<f64>,
    pub position: usize,
    pub velocity: usize,
    pub mass: Option<DMatrix<f64>>,
    pub stiffness: Option<DMatrix<f64>>,
}

impl LinearSystem {
    pub fn dim(&self) -> usize {
        self.a.nrows()
    }

    /// Mechanical energy of a state laid out as [w, ẇ]; `None` for a plant given only by (A, b).
    pub fn energy(&self, x: &DVector<f64>) -> Option<f64> {
        let (m, k) = (self.mass.as_ref()?, self.stiffness.as_ref()?);
        let n = m.nrows();
        let w = x.rows(0, n);
        let v = x.rows(n, n);
        Some(0.5 * (v.dot(&(m * v)) + w.dot(&(k * w))))
    }

    /// Eigenvalues of A (complex pairs as (re, im)), for stability and resonance reports.
    pub fn eigenvalues(&self) -> Vec<(f64, f64)> {
        self.a
            .clone()
            .complex_eigenvalues()
            .iter()
            .map(|z| (z.re, z.im))
            .collect()
    }
}

/// A [`LinearSystem`] discretized with a fixed step: its propagator and input/load gains,
/// and the current state.
#[derive(Clone, Debug)]
pub struct DiscretePlant {
    integrator: Integrator,
    dt: f64,
    propagator: DMatrix<f64>,
    input_gain: DVector<f64>,
    load_gain_now: DVector<f64>,
    load_gain_next: DVector<f64>,
    state: DVector<f64>,
    scratch: DVector<f64>,
    position: usize,
    velocity: usize,
}

impl DiscretePlant {
    /// Builds and factors the step matrices once (LU of I − θΔtA, θ = 1 or ½).
    /// Errors name `substeps` (relative to `[plant]`), the knob that sets Δt.
    /// Fails if that matrix is singular (Δt hits 1/λ or 2/λ of a real unstable eigenvalue).
    pub fn new(sys: &LinearSystem, integrator: Integrator, dt: f64) -> Result<Self, ParamError> {
        let n = sys.dim();
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ParamError {
                key: "substeps".into(),
                value: format!("step {dt} s"),
                fix: "the integration step period/substeps must be finite and > 0".into(),
            });
        }
        let eye = DMatrix::<f64>::identity(n, n);
        let theta = match integrator {
            Integrator::Trapezoid => 0.5,
            Integrator::ImplicitEuler => 1.0,
        };
        let lhs = &eye - &sys.a * (theta * dt);
        let lu = lhs.clone().lu();
        let singular = || ParamError {
            key: "substeps".into(),
            value: format!("step {dt} s"),
            fix: format!(
                "I - {theta}·Δt·A is singular at this step; change substeps (or the period) so \
                 Δt avoids {}/λ of the plant's real eigenvalues",
                1.0 / theta
            ),
        };
        // V/Δt = (I − θΔtA)⁻¹: the one inverse every gain below is built from.
        let inv = lu.try_inverse().ok_or_else(singular)?;
        // Exact singularity is rare in floating point; near it the step amplifies rounding
        // without bound, so an ill-conditioned I − θΔtA (1-norm condition > 1e12) is refused too.
        let condition = norm1(&lhs) * norm1(&inv);
        if !inv.iter().all(|v| v.is_finite()) || condition.is_nan() || condition >= 1e12 {
            return Err(singular());
        }
        let (propagator, input_gain, load_now, load_next) = match integrator {
            // (3.15) with erratum 4.
            Integrator::ImplicitEuler => {
                let e = inv;
                let g = &e * &sys.input * dt;
                let l = &e * &sys.load * dt;
                (e, g, DVector::zeros(n), l)
            }
            // §3.1.2: U = [I − Δt/2 A]⁻¹[I + Δt/2 A], V = Δt[I − Δt/2 A]⁻¹.
            Integrator::Trapezoid => {
                let v = &inv * dt;
                let u = &inv * (&eye + &sys.a * (0.5 * dt));
                let g = &v * &sys.input;
                let l = &v * &sys.load * 0.5;
                (u, g, l.clone(), l)
            }
        };
        Ok(Self {
            integrator,
            dt,
            propagator,
            input_gain,
            load_gain_now: load_now,
            load_gain_next: load_next,
            state: DVector::zeros(n),
            scratch: DVector::zeros(n),
            position: sys.position,
            velocity: sys.velocity,
        })
    }

    /// One step of length Δt with the input u held over the step and the load sampled at the
    /// step's start (`load_now` = f_d(t_k)) and end (`load_next` = f_d(t_{k+1})).
    /// No allocation: gemv into the scratch vector, then a swap.
    pub fn step(&mut self, u: f64, load_now: f64, load_next: f64) {
        self.scratch.gemv(1.0, &self.propagator, &self.state, 0.0);
        self.scratch.axpy(u, &self.input_gain, 1.0);
        if load_now != 0.0 {
            self.scratch.axpy(load_now, &self.load_gain_now, 1.0);
        }
        if load_next != 0.0 {
            self.scratch.axpy(load_next, &self.load_gain_next, 1.0);
        }
        std::mem::swap(&mut self.state, &mut self.scratch);
    }

    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    pub fn position(&self) -> f64 {
        self.state[self.position]
    }

    pub fn velocity(&self) -> f64 {
        self.state[self.velocity]
    }

    pub fn state(&self) -> &DVector<f64> {
        &self.state
    }

    /// Sets the full state (e.g. an initial condition); `x.len()` must equal the dimension.
    pub fn set_state(&mut self, x: &[f64]) -> Result<(), ParamError> {
        if x.len() != self.state.len() || !x.iter().all(|v| v.is_finite()) {
            return Err(ParamError {
                key: "initial_state".into(),
                value: format!("{x:?}"),
                fix: format!(
                    "give {} finite numbers (the plant's state dimension)",
                    self.state.len()
                ),
            });
        }
        self.state.copy_from_slice(x);
        Ok(())
    }

    /// The propagator (U for the trapezoid, (I − ΔtA)⁻¹ for implicit Euler).
    pub fn propagator(&self) -> &DMatrix<f64> {
        &self.propagator
    }
}

/// Largest absolute column sum.
fn norm1(m: &DMatrix<f64>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

pub(crate) fn positive(key: &str, v: f64, what: &str) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            key: key.into(),
            value: v.to_string(),
            fix: format!("give a finite value > 0: {what}"),
        })
    }
}

pub(crate) fn non_negative(key: &str, v: f64, what: &str) -> Result<(), ParamError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ParamError {
            key: key.into(),
            value: v.to_string(),
            fix: format!("give a finite value >= 0: {what}"),
        })
    }
}
