//! The homogenized energy model (ch. 2): densities, quadrature, three kernels, state, inverses.
//!
//! [`Hem`] is the model plus its state. `forward` applies a field (V/m) over one sample period
//! and returns the polarization (C/m²); `inverse` finds the field that produces a target
//! polarization from the current state, applies it and reports the residual, by one of three
//! methods ([`InverseMethod`]):
//! - `exact` (relaxation-free kernels): P(E) along the monotone path is piecewise linear with
//!   presorted jumps (grid) or continuous in closed form (boundary); solved to rounding;
//! - `step`: the seed's §2.3 method, the baseline: advance by a field step until the target is
//!   passed, interpolate linearly;
//! - `newton` (thermal kernel): bracketed, safeguarded Newton on the one-step map.
//!
//! Targets beyond what ±E_max reaches from the current state return ±E_max with
//! `saturated = true` and the residual (the saturation clamp of §6.1.2).
//!
//! ```
//! use plant::{ActuatorParams, Hem, InverseMethod, KernelKind};
//! let mut p = ActuatorParams::table_2_1();
//! p.kernel = KernelKind::Boundary;
//! let mut hem = Hem::new(&p).unwrap();
//! let target = 0.02;
//! let inv = hem.inverse(target, 1e-3, InverseMethod::Exact).unwrap();
//! assert!(inv.residual.abs() < 1e-12);
//! assert_eq!(hem.polarization(), inv.polarization);
//! ```

pub mod boundary;
pub mod density;
pub mod error;
pub mod grid;
mod lanes;
pub mod params;
pub mod quadrature;
pub mod special;
pub mod state;
pub mod thermal;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub use error::HemError;
pub use params::{
    ActuatorParams, DensityParams, InitialState, KernelKind, OutputMap, QuadratureParams,
    RateBeyondCoercive, ThermalParams,
};

use crate::error::ParamError;
use boundary::BoundaryKernel;
use grid::GridKernel;
use thermal::ThermalKernel;

/// How `inverse` solves (2.19).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InverseMethod {
    /// Exact to rounding (relaxation-free and boundary kernels).
    Exact,
    /// The seed's step-and-interpolate method with the given field step (V/m).
    Step { field_step: f64 },
    /// Safeguarded Newton with the analytic derivative (thermal kernel).
    Newton,
}

impl InverseMethod {
    /// Default field step of `"step"` given without one: 1e3 V/m (E_max/1800 for Table 2.1).
    pub const DEFAULT_FIELD_STEP: f64 = 1.0e3;

    pub fn name(self) -> &'static str {
        match self {
            InverseMethod::Exact => "exact",
            InverseMethod::Step { .. } => "step",
            InverseMethod::Newton => "newton",
        }
    }

    /// The natural method of a kernel: exact for the relaxation-free ones, Newton for thermal.
    pub fn default_for(kernel: KernelKind) -> InverseMethod {
        match kernel {
            KernelKind::Thermal => InverseMethod::Newton,
            _ => InverseMethod::Exact,
        }
    }

    /// Parses "exact" | "newton" | "step" (with `field_step` or the default).
    pub fn parse(name: &str, field_step: Option<f64>) -> Result<InverseMethod, ParamError> {
        match name {
            "exact" => Ok(InverseMethod::Exact),
            "newton" => Ok(InverseMethod::Newton),
            "step" => Ok(InverseMethod::Step {
                field_step: field_step.unwrap_or(Self::DEFAULT_FIELD_STEP),
            }),
            other => Err(ParamError::new(
                "method",
                format!("\"{other}\""),
                "use \"exact\", \"step\" or \"newton\"",
            )),
        }
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum MethodRepr {
    Name(String),
    Table {
        method: String,
        #[serde(default)]
        field_step: Option<f64>,
    },
}

/// Deserializes from `"exact"`, `"newton"`, `"step"` or `{ method = "step", field_step = 500.0 }`.
impl<'de> Deserialize<'de> for InverseMethod {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let (name, step) = match MethodRepr::deserialize(d)? {
            MethodRepr::Name(n) => (n, None),
            MethodRepr::Table { method, field_step } => (method, field_step),
        };
        InverseMethod::parse(&name, step).map_err(serde::de::Error::custom)
    }
}

impl Serialize for InverseMethod {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        match self {
            InverseMethod::Step { field_step } => {
                let mut m = s.serialize_map(Some(2))?;
                m.serialize_entry("method", "step")?;
                m.serialize_entry("field_step", field_step)?;
                m.end()
            }
            other => s.serialize_str(other.name()),
        }
    }
}

/// Result of an inversion; the state has advanced to `field`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inversion {
    /// The field applied, V/m (|field| ≤ E_max).
    pub field: f64,
    /// The polarization it produced, C/m².
    pub polarization: f64,
    /// polarization − target, C/m².
    pub residual: f64,
    /// The target was beyond what ±E_max reaches from the state (§6.1.2 clamp).
    pub saturated: bool,
}

#[derive(Clone, Debug)]
enum Engine {
    Grid(GridKernel),
    Boundary(BoundaryKernel),
    Thermal(ThermalKernel),
}

/// The homogenized energy model and its state.
#[derive(Clone, Debug)]
pub struct Hem {
    engine: Engine,
    kernel: KernelKind,
    field_max: f64,
    p_scale: f64,
    newton_tol: f64,
    remanence: f64,
    inv_eta: f64,
    params: ActuatorParams,
}

/// Absolute residual at which the boundary kernel's Newton stops: ~100 ulp of P_sat, far
/// below the required 1e-9·P_sat; a bracket collapse stops it even earlier.
const BOUNDARY_TOLERANCE: f64 = 1e-14;

impl Hem {
    pub fn new(p: &ActuatorParams) -> Result<Hem, ParamError> {
        p.validate()?;
        let engine = match p.kernel {
            KernelKind::RelaxationFree => Engine::Grid(GridKernel::new(p)),
            KernelKind::Boundary => Engine::Boundary(BoundaryKernel::new(p)),
            KernelKind::Thermal => Engine::Thermal(ThermalKernel::new(p)),
        };
        let mut h = Hem {
            engine,
            kernel: p.kernel,
            field_max: p.field_max,
            p_scale: 0.0,
            newton_tol: p.newton_tolerance,
            remanence: p.remanence,
            inv_eta: 1.0 / p.reciprocal_slope,
            params: p.clone(),
        };
        h.update_scale();
        Ok(h)
    }

    fn update_scale(&mut self) {
        let m = self.mass();
        self.p_scale = m * (self.remanence + self.field_max * self.inv_eta);
    }

    /// The parameters the model was built from (Galerkin coefficients as at construction).
    pub fn params(&self) -> &ActuatorParams {
        &self.params
    }

    pub fn kernel(&self) -> KernelKind {
        self.kernel
    }

    pub fn field_max(&self) -> f64 {
        self.field_max
    }

    /// The current polarization, C/m².
    pub fn polarization(&self) -> f64 {
        match &self.engine {
            Engine::Grid(k) => k.polarization(),
            Engine::Boundary(k) => k.polarization(),
            Engine::Thermal(k) => k.polarization(),
        }
    }

    /// The field last applied, V/m (0 in an initial state).
    pub fn field(&self) -> f64 {
        match &self.engine {
            Engine::Grid(k) => k.field(),
            Engine::Boundary(k) => k.field(),
            Engine::Thermal(k) => k.field(),
        }
    }

    /// Mass of the density on the quadrature (the boundary kernel integrates E_I exactly).
    pub fn mass(&self) -> f64 {
        match &self.engine {
            Engine::Grid(k) => k.grid.mass(),
            Engine::Boundary(k) => k.mass(),
            Engine::Thermal(k) => k.grid.mass(),
        }
    }

    /// An upper bound of |P|: mass·(P_R + E_max/η). Tolerances are relative to it.
    pub fn saturation_scale(&self) -> f64 {
        self.p_scale
    }

    /// dP/dE of the reversible part, mass/η.
    pub fn reversible_slope(&self) -> f64 {
        match &self.engine {
            Engine::Grid(k) => k.slope(),
            Engine::Boundary(k) => k.slope(),
            Engine::Thermal(k) => k.slope(),
        }
    }

    /// Largest jump of P(E) on this grid, 2·P_R·max w_ij: the inversion error floor of the
    /// relaxation-free grid kernel. 0 for the boundary kernel (P is continuous), and for the
    /// thermal kernel (its one-step map is continuous).
    pub fn jump_floor(&self) -> f64 {
        match &self.engine {
            Engine::Grid(k) => k.jump_floor(),
            _ => 0.0,
        }
    }

    fn check_dt(&self, dt: f64) -> Result<(), HemError> {
        if self.kernel == KernelKind::Thermal && !(dt.is_finite() && dt > 0.0) {
            return Err(HemError::InvalidTimeStep { dt });
        }
        Ok(())
    }

    /// Applies `field` for one sample period `dt` (s; only the thermal kernel uses it) and
    /// returns the new polarization. The field between samples is taken monotone.
    pub fn forward(&mut self, field: f64, dt: f64) -> Result<f64, HemError> {
        if !field.is_finite() {
            return Err(HemError::NonFinite {
                what: "field",
                value: field,
            });
        }
        self.check_dt(dt)?;
        Ok(match &mut self.engine {
            Engine::Grid(k) => k.forward(field),
            Engine::Boundary(k) => k.forward(field),
            Engine::Thermal(k) => k.forward(field, dt),
        })
    }

    /// The polarization `forward(field, dt)` would return, without changing the state.
    pub fn evaluate(&self, field: f64, dt: f64) -> Result<f64, HemError> {
        if !field.is_finite() {
            return Err(HemError::NonFinite {
                what: "field",
                value: field,
            });
        }
        self.check_dt(dt)?;
        Ok(self.eval_unchecked(field, dt))
    }

    fn eval_unchecked(&self, field: f64, dt: f64) -> f64 {
        match &self.engine {
            Engine::Grid(k) => k.evaluate(field),
            Engine::Boundary(k) => k.evaluate(field),
            Engine::Thermal(k) => k.evaluate(field, dt),
        }
    }

    /// (P, dP/dE) of the one-step map at `field`, the state unchanged (scratch buffers are
    /// used, hence `&mut`). Relaxation-free kernels: the derivative between jumps (grid) or
    /// the one-sided derivative in the direction from the current field (boundary).
    pub fn evaluate_with_derivative(
        &mut self,
        field: f64,
        dt: f64,
    ) -> Result<(f64, f64), HemError> {
        if !field.is_finite() {
            return Err(HemError::NonFinite {
                what: "field",
                value: field,
            });
        }
        self.check_dt(dt)?;
        Ok(match &mut self.engine {
            Engine::Grid(k) => (k.evaluate(field), k.slope()),
            Engine::Boundary(k) => k.evaluate_with_derivative(field),
            Engine::Thermal(k) => k.evaluate_with_derivative(field, dt),
        })
    }

    /// (P at −E_max, P at +E_max) reachable in one step from the current state: the
    /// saturation bounds ±û_sat of §6.1.2.
    pub fn saturation_bounds(&self, dt: f64) -> Result<(f64, f64), HemError> {
        self.check_dt(dt)?;
        Ok((
            self.eval_unchecked(-self.field_max, dt),
            self.eval_unchecked(self.field_max, dt),
        ))
    }

    /// Solves (2.19) for `target` (C/m²) from the current state, applies the field and
    /// returns it with the polarization reached and the residual.
    pub fn inverse(
        &mut self,
        target: f64,
        dt: f64,
        method: InverseMethod,
    ) -> Result<Inversion, HemError> {
        if !target.is_finite() {
            return Err(HemError::NonFinite {
                what: "target polarization",
                value: target,
            });
        }
        self.check_dt(dt)?;
        let e_max = self.field_max;
        let (field, saturated) = match (method, &mut self.engine) {
            (InverseMethod::Step { field_step }, _) => {
                if !(field_step.is_finite() && field_step > 0.0) {
                    return Err(HemError::InvalidFieldStep { value: field_step });
                }
                self.step_inverse(target, dt, field_step)
            }
            (InverseMethod::Exact, Engine::Grid(k)) => {
                let (e, sat) = k.solve_exact(target, e_max);
                k.forward(e);
                (e, sat)
            }
            (InverseMethod::Exact, Engine::Boundary(k)) => {
                k.inverse_exact(target, e_max, BOUNDARY_TOLERANCE * self.p_scale)
            }
            (InverseMethod::Newton, Engine::Thermal(k)) => {
                k.inverse_newton(target, dt, e_max, self.newton_tol * self.p_scale)
            }
            (InverseMethod::Exact, Engine::Thermal(_)) => {
                return Err(HemError::UnsupportedMethod {
                    method: "exact",
                    kernel: "thermal",
                    use_instead: "newton",
                })
            }
            (InverseMethod::Newton, _) => {
                return Err(HemError::UnsupportedMethod {
                    method: "newton",
                    kernel: self.kernel.name(),
                    use_instead: "exact",
                })
            }
        };
        let p = self.polarization();
        Ok(Inversion {
            field,
            polarization: p,
            residual: p - target,
            saturated,
        })
    }

    /// §2.3: advance from the current field by `h` towards the target until it is passed,
    /// then interpolate linearly between the last two points; apply the result.
    fn step_inverse(&mut self, target: f64, dt: f64, h: f64) -> (f64, bool) {
        let e_max = self.field_max;
        let e0 = self.field().clamp(-e_max, e_max);
        let p0 = self.eval_unchecked(e0, dt);
        let dir = if target > p0 {
            1.0
        } else if target < p0 {
            -1.0
        } else {
            0.0
        };
        let mut result = (e0, false);
        if dir != 0.0 {
            let (mut e_prev, mut p_prev) = (e0, p0);
            loop {
                let e = (e_prev + dir * h).clamp(-e_max, e_max);
                let p = self.eval_unchecked(e, dt);
                if dir * (p - target) >= 0.0 {
                    let t = if p != p_prev {
                        (target - p_prev) / (p - p_prev)
                    } else {
                        1.0
                    };
                    result = (e_prev + (e - e_prev) * t, false);
                    break;
                }
                if e.abs() >= e_max {
                    result = (e, true);
                    break;
                }
                e_prev = e;
                p_prev = p;
            }
        }
        match &mut self.engine {
            Engine::Grid(k) => {
                k.forward(result.0);
            }
            Engine::Boundary(k) => {
                k.forward(result.0);
            }
            Engine::Thermal(k) => {
                k.forward(result.0, dt);
            }
        }
        result
    }

    /// Number of f64 in an exported state: the per-cell dipole fractions (grid, thermal) or the
    /// per-node boundaries (boundary kernel), then the field; the thermal kernel appends its
    /// Newton warm start (last derivative, up to three previous solutions), so that an imported
    /// model also inverts bit-identically.
    pub fn state_len(&self) -> usize {
        match &self.engine {
            Engine::Grid(k) => k.state_len(),
            Engine::Boundary(k) => k.state_len(),
            Engine::Thermal(k) => k.state_len(),
        }
    }

    /// Writes the state into `out[..state_len()]`. Panics if `out` is shorter.
    pub fn export_state(&self, out: &mut [f64]) {
        let n = self.state_len();
        assert!(
            out.len() >= n,
            "export_state needs {n} values, got {}",
            out.len()
        );
        match &self.engine {
            Engine::Grid(k) => k.export_state(out),
            Engine::Boundary(k) => k.export_state(out),
            Engine::Thermal(k) => k.export_state(out),
        }
    }

    /// Restores a state written by `export_state`; the model then continues bit-identically.
    /// An invalid state is rejected and the current state kept.
    pub fn import_state(&mut self, state: &[f64]) -> Result<(), HemError> {
        let n = self.state_len();
        if state.len() != n {
            return Err(HemError::StateLength {
                expected: n,
                got: state.len(),
            });
        }
        match &mut self.engine {
            Engine::Grid(k) => k.import_state(state),
            Engine::Boundary(k) => k.import_state(state),
            Engine::Thermal(k) => k.import_state(state),
        }
    }

    /// Resets to one of the initial states (field 0).
    pub fn reset(&mut self, state: InitialState) {
        let mut p = self.params.clone();
        p.initial_state = state;
        let coefficients = self.galerkin_coefficients().map(|c| c.to_vec());
        let mut fresh = Hem::new(&p).expect("parameters validated at construction");
        if let Some(c) = coefficients {
            fresh
                .set_galerkin_coefficients(&c)
                .expect("coefficients validated when set");
        }
        *self = fresh;
    }

    fn galerkin_tables(&self) -> Option<&density::GalerkinTables> {
        match &self.engine {
            Engine::Grid(k) => k.grid.galerkin.as_ref(),
            Engine::Boundary(k) => k.galerkin.as_ref(),
            Engine::Thermal(k) => k.grid.galerkin.as_ref(),
        }
    }

    /// Number of Galerkin coefficients Θ (6.4); 0 unless the density is Galerkin.
    pub fn galerkin_len(&self) -> usize {
        self.galerkin_tables().map_or(0, |t| t.basis.len())
    }

    /// The current Galerkin coefficients, coercive index major.
    pub fn galerkin_coefficients(&self) -> Option<&[f64]> {
        self.galerkin_tables()
            .map(|t| t.basis.coefficients.as_slice())
    }

    /// Replaces Θ (all finite, ≥ 0); the state is kept, P is recomputed. No allocation.
    pub fn set_galerkin_coefficients(&mut self, c: &[f64]) -> Result<(), HemError> {
        let n = self.galerkin_len();
        if n == 0 {
            return Err(HemError::NotGalerkin);
        }
        if c.len() != n {
            return Err(HemError::CoefficientCount {
                expected: n,
                got: c.len(),
            });
        }
        if let Some((index, &value)) = c
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(HemError::InvalidCoefficient { index, value });
        }
        match &mut self.engine {
            Engine::Grid(k) => {
                let t = k.grid.galerkin.as_mut().expect("galerkin");
                t.basis.coefficients.copy_from_slice(c);
                t.cell_weights(&mut k.grid.w);
                k.refresh();
            }
            Engine::Thermal(k) => {
                let t = k.grid.galerkin.as_mut().expect("galerkin");
                t.basis.coefficients.copy_from_slice(c);
                t.cell_weights(&mut k.grid.w);
                k.refresh();
            }
            Engine::Boundary(k) => {
                k.galerkin
                    .as_mut()
                    .expect("galerkin")
                    .basis
                    .coefficients
                    .copy_from_slice(c);
                k.refresh_components();
            }
        }
        self.update_scale();
        Ok(())
    }

    /// dP/dΘ at the current state (P is linear in Θ): writes `galerkin_len()` values.
    pub fn galerkin_regressor(&self, out: &mut [f64]) {
        let Some(t) = self.galerkin_tables() else {
            return;
        };
        let (na, nb) = (t.n_coercive(), t.n_interaction());
        assert!(
            out.len() >= na * nb,
            "galerkin_regressor needs {} values",
            na * nb
        );
        match &self.engine {
            Engine::Boundary(k) => k.galerkin_regressor(out),
            Engine::Grid(k) => grid_regressor(t, out, |i, j| k.cell_kernel(i, j)),
            Engine::Thermal(k) => grid_regressor(t, out, |i, j| k.cell_kernel(i, j)),
        }
    }
}

/// dP/dΘ_ab = Σ_ij Φ_a,i Ψ_b,j k_ij with k_ij the kernel polarization of cell (i, j).
fn grid_regressor(
    t: &density::GalerkinTables,
    out: &mut [f64],
    kernel: impl Fn(usize, usize) -> f64,
) {
    let (na, nb) = (t.n_coercive(), t.n_interaction());
    let (nc, ni) = (t.nc, t.ni);
    for v in out[..na * nb].iter_mut() {
        *v = 0.0;
    }
    for i in 0..nc {
        for j in 0..ni {
            let kern = kernel(i, j);
            for a in 0..na {
                let f = t.phi[a * nc + i] * kern;
                for b in 0..nb {
                    out[a * nb + b] += f * t.psi[b * ni + j];
                }
            }
        }
    }
}
