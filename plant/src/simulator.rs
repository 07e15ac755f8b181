//! The plant simulator: the `[plant]` table, and the per-period step the plant node runs.
//!
//! Each period the simulator validates the command (a field v, V/m; or a force for
//! `input = "force"`), holds it over the period (zero-order hold, as the B(v_k) of the §3.1.2
//! steps), applies it through the input path (the HEM actuator u = [H(v)](t) = g(P) of §2,
//! whose output map g is the force (3.6) for the rods; a linear gain; or the force itself),
//! integrates the structure over `substeps` steps with the load f_d(t) sampled at every
//! substep, and returns the tip measurement with seeded sensor noise. A relaxation-free HEM
//! kernel is evaluated once per period (its output only depends on the held field); the
//! thermal kernel relaxes in time and is advanced every substep. Everything after
//! [`PlantSimulator::new`] is allocation-free and deterministic.
//!
//! Command handling (the plant node is the receiver that validates, ARCHITECTURE.md):
//! - NaN/±Inf: rejected and counted (`rejected_nan`); the period counts as silent.
//! - |v| > command max (±E_max): clamped and counted (`clamped`); still a valid command.
//! - `None` (no answer this period): counted (`missing`); silent.
//! - A silent period holds the last applied field. At the `silent_periods`-th consecutive
//!   silent period the safe state is entered (`safe_state_entries`): `safe_state = "zero"`
//!   ramps the field linearly to zero over `safe_ramp_s` (a step would excite the stage
//!   resonance and jump along the hysteresis loop), `"hold"` keeps it. The next valid command
//!   leaves the safe state.
//!
//! ```
//! use plant::simulator::{PlantConfig, PlantSimulator};
//! let cfg: PlantConfig = toml::from_str(r#"
//!     model = "second_order"
//!     input = "linear_gain"
//!     gain = 1.0
//!     [second_order]
//!     preset = "ch4"
//! "#).unwrap();
//! cfg.validate().unwrap();
//! let mut sim = PlantSimulator::new(&cfg, 1e-3).unwrap();
//! for _ in 0..40_000 { sim.step(Some(8.1)); }   // u = 8.1 → x → u/k = 1
//! assert!((sim.measurement().y - 1.0).abs() < 1e-6);
//! assert_eq!(sim.counters().clamped, 0);
//! ```

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::actuator::HysteresisActuator;
use crate::dynamics::fem::{FemConfig, FemRod};
use crate::dynamics::rod::RodParams;
use crate::dynamics::second_order::SecondOrderConfig;
use crate::dynamics::{DiscretePlant, Integrator, LinearSystem};
use crate::error::ParamError;
use crate::hem::{ActuatorParams, KernelKind, OutputMap};
use crate::signal::Signal;

/// Which structure the actuator drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// `[second_order]`: the ch. 4/5/7 plants, or any (m, c, k) or (A, b).
    #[default]
    SecondOrder,
    /// `[rod]`: the lumped rod (3.13)–(3.16).
    LumpedRod,
    /// `[rod]` + `[fem]`: the finite-element rod (3.12).
    FemRod,
}

/// What the command drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum InputPath {
    /// The command is the field v; u = [H(v)](t) = g(P(v)) through `[actuator]`, whose output
    /// map g is the force (3.6) (or its linearization) for the rods.
    #[default]
    Hem,
    /// The command is a field; u = gain·v (no hysteresis; for checks).
    LinearGain,
    /// The command is u itself (a force for the rods).
    Force,
}

/// What the plant does once commands have been missing for `silent_periods` periods.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SafeState {
    /// Ramp the applied field to zero over `safe_ramp_s`.
    #[default]
    Zero,
    /// Keep the last applied field.
    Hold,
}

/// `[plant.noise]`: additive Gaussian sensor noise on y (and ẏ), from a seeded ChaCha8 RNG.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Standard deviation of the position noise (the unit of y).
    pub std: f64,
    /// Standard deviation of the velocity noise.
    pub velocity_std: f64,
    pub seed: u64,
}

/// The `[plant]` table of a run config.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    #[serde(default)]
    pub model: PlantModel,
    #[serde(default)]
    pub integrator: Integrator,
    /// Integration steps per control period (Δt = period / substeps).
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    #[serde(default)]
    pub input: InputPath,
    /// u = gain · v for `input = "linear_gain"`.
    #[serde(default = "default_gain")]
    pub gain: f64,
    /// Largest |command|; commands beyond it are clamped and counted. Defaults to the
    /// actuator's E_max for `input = "hem"`, unbounded otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_max: Option<f64>,
    #[serde(default)]
    pub second_order: SecondOrderConfig,
    #[serde(default)]
    pub rod: RodParams,
    #[serde(default)]
    pub fem: FemConfig,
    /// The HEM actuator; required for `input = "hem"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<ActuatorParams>,
    /// Load f_d(t): a force on the rods, added to u for the second-order plants (§4.4).
    #[serde(default)]
    pub disturbance: Signal,
    #[serde(default)]
    pub noise: SensorNoise,
    #[serde(default)]
    pub safe_state: SafeState,
    /// Consecutive periods without a valid command after which the safe state is entered.
    #[serde(default = "default_silent_periods")]
    pub silent_periods: u32,
    /// Duration of the ramp to zero field in the `zero` safe state (s); 0 drops it at once.
    #[serde(default = "default_safe_ramp_s")]
    pub safe_ramp_s: f64,
    /// Whether the actuator output u is measured (else the controller sees NaN).
    #[serde(default = "default_true")]
    pub u_measurable: bool,
    /// Initial tip displacement (the FE rod starts in the static shape of a tip force).
    #[serde(default)]
    pub initial_position: f64,
    #[serde(default)]
    pub initial_velocity: f64,
    /// `[plant.drift]`: the true density moves during the run (Figure 6.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift: Option<DensityDrift>,
}

/// `[plant.drift]`: the true Galerkin density changes slowly during the run, as it does with
/// temperature (§6.1, Figure 6.2), so that the online estimator has a moving truth to follow.
/// Θ(t) = (1 − s(t))·Θ_a + s(t)·Θ_b with s clamped to [0, 1], where Θ_a is
/// `[plant.actuator.density].coefficients`. The dipole state is kept across the change (the
/// density weights the same relays; only the weights move), and Θ(t) is set once per period.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DensityDrift {
    /// Θ_b, the coefficients the density moves to (same length as Θ_a, all ≥ 0).
    pub coefficients: Vec<f64>,
    /// s(t), the share of Θ_b at time t (clamped to [0, 1]).
    pub weight: Signal,
}

fn default_substeps() -> usize {
    10
}
fn default_gain() -> f64 {
    1.0
}
fn default_silent_periods() -> u32 {
    10
}
fn default_safe_ramp_s() -> f64 {
    0.01
}
fn default_true() -> bool {
    true
}

/// Upper bound on `substeps` (a period of Δt steps must stay cheap).
pub const MAX_SUBSTEPS: usize = 10_000;

impl Default for PlantConfig {
    /// An empty `[plant]` table plus the Table 2.1 actuator: the ch. 4 plant driven through
    /// the relaxation-free HEM with u = P, trapezoid, 10 substeps.
    fn default() -> Self {
        Self {
            model: PlantModel::SecondOrder,
            integrator: Integrator::Trapezoid,
            substeps: default_substeps(),
            input: InputPath::Hem,
            gain: 1.0,
            command_max: None,
            second_order: SecondOrderConfig::default(),
            rod: RodParams::default(),
            fem: FemConfig::default(),
            actuator: Some(ActuatorParams::table_2_1()),
            disturbance: Signal::default(),
            noise: SensorNoise::default(),
            safe_state: SafeState::Zero,
            silent_periods: default_silent_periods(),
            safe_ramp_s: default_safe_ramp_s(),
            u_measurable: true,
            initial_position: 0.0,
            initial_velocity: 0.0,
            drift: None,
        }
    }
}

fn err(key: &str, value: impl std::fmt::Display, fix: impl Into<String>) -> ParamError {
    ParamError::new(key, value, fix)
}

impl PlantConfig {
    /// Checks the table. Keys in errors are relative to `[plant]` (`substeps`,
    /// `rod.length`, `actuator.density.kind`, ...): the caller adds `.prefixed("plant")`.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.substeps == 0 || self.substeps > MAX_SUBSTEPS {
            return Err(err(
                "substeps",
                self.substeps,
                format!("give 1..={MAX_SUBSTEPS} integration steps per period (10 is typical)"),
            ));
        }
        match self.model {
            PlantModel::SecondOrder => self
                .second_order
                .validate()
                .map_err(|e| e.prefixed("second_order"))?,
            PlantModel::LumpedRod => self.rod.validate().map_err(|e| e.prefixed("rod"))?,
            PlantModel::FemRod => {
                self.rod.validate().map_err(|e| e.prefixed("rod"))?;
                self.fem.validate().map_err(|e| e.prefixed("fem"))?;
            }
        }
        match self.input {
            InputPath::Hem => match &self.actuator {
                None => {
                    return Err(err(
                        "actuator",
                        "missing",
                        "input = \"hem\" needs a [plant.actuator] table (the HEM parameters), \
                         or set input = \"linear_gain\" / \"force\"",
                    ))
                }
                Some(a) => {
                    a.validate().map_err(|e| e.prefixed("actuator"))?;
                    if self.model != PlantModel::SecondOrder {
                        check_rod_force(&self.rod, &a.output)?;
                    }
                }
            },
            InputPath::LinearGain => {
                if !(self.gain.is_finite() && self.gain != 0.0) {
                    return Err(err(
                        "gain",
                        self.gain,
                        "give a finite, nonzero gain u = gain·v for input = \"linear_gain\"",
                    ));
                }
            }
            InputPath::Force => {}
        }
        if let Some(m) = self.command_max {
            if m.is_nan() || m <= 0.0 {
                return Err(err(
                    "command_max",
                    m,
                    "give the largest |command| (> 0), or omit it (E_max of the actuator)",
                ));
            }
        }
        self.disturbance.validate("disturbance")?;
        for (key, v) in [
            ("noise.std", self.noise.std),
            ("noise.velocity_std", self.noise.velocity_std),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(err(
                    key,
                    v,
                    "give a finite standard deviation >= 0 (0 = no noise)",
                ));
            }
        }
        if self.silent_periods == 0 {
            return Err(err(
                "silent_periods",
                0,
                "give the number of periods (>= 1) without a valid command before the safe state",
            ));
        }
        if !(self.safe_ramp_s.is_finite() && self.safe_ramp_s >= 0.0) {
            return Err(err(
                "safe_ramp_s",
                self.safe_ramp_s,
                "give the ramp-to-zero time in seconds (>= 0; 0 = drop the field at once)",
            ));
        }
        if let Some(drift) = &self.drift {
            self.validate_drift(drift)?;
        }
        for (key, v) in [
            ("initial_position", self.initial_position),
            ("initial_velocity", self.initial_velocity),
        ] {
            if !v.is_finite() {
                return Err(err(key, v, "give a finite initial condition"));
            }
        }
        Ok(())
    }

    fn validate_drift(&self, drift: &DensityDrift) -> Result<(), ParamError> {
        let basis_len = match (&self.input, &self.actuator) {
            (InputPath::Hem, Some(a)) => match &a.density {
                crate::hem::DensityParams::Galerkin {
                    coercive_basis,
                    interaction_basis,
                    ..
                } => Some(coercive_basis * interaction_basis),
                _ => None,
            },
            _ => None,
        };
        let Some(basis_len) = basis_len else {
            return Err(err(
                "drift",
                "set",
                "a drift moves Galerkin coefficients: use input = \"hem\" with \
                 [plant.actuator.density] kind = \"galerkin\", or remove [plant.drift]",
            ));
        };
        if drift.coefficients.len() != basis_len {
            return Err(err(
                "drift.coefficients",
                format!("{} values", drift.coefficients.len()),
                format!(
                    "give one target coefficient per basis function ({}, as \
                     actuator.density.coefficients)",
                    basis_len
                ),
            ));
        }
        if let Some(c) = drift
            .coefficients
            .iter()
            .find(|c| !(c.is_finite() && **c >= 0.0))
        {
            return Err(err(
                "drift.coefficients",
                c,
                "Galerkin coefficients must be finite and >= 0",
            ));
        }
        drift.weight.validate("drift.weight")
    }

    /// The continuous-time state space of the selected structure.
    pub fn system(&self) -> Result<LinearSystem, ParamError> {
        Ok(match self.model {
            PlantModel::SecondOrder => self
                .second_order
                .resolve()
                .map_err(|e| e.prefixed("second_order"))?
                .system(),
            PlantModel::LumpedRod => {
                self.rod.validate().map_err(|e| e.prefixed("rod"))?;
                self.rod.lumped().system()
            }
            PlantModel::FemRod => {
                FemRod::new(&self.rod, self.fem.elements, self.fem.load)?.system()
            }
        })
    }
}

/// For the rods the HEM output must be the force (3.6) of this rod: the plant integrates it as
/// F_p, and the inverse filter (built from the same `ActuatorParams`) inverts it. One source of
/// truth for A, h1, h2 would be nicer, but `[plant.rod]` is the physical description (Table 3.1)
/// and the output map is the actuator's; so they must agree, and a mismatch is an error.
fn check_rod_force(rod: &RodParams, output: &OutputMap) -> Result<(), ParamError> {
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
    let mismatch = |key: &str, v: f64, rod_key: &str, r: f64| {
        err(
            key,
            v,
            format!(
                "the rod's force (3.6) uses rod.{rod_key} = {r}; make actuator.{} equal to it",
                key.trim_start_matches("actuator.")
            ),
        )
    };
    let (area, h1, h2) = match output {
        OutputMap::Force { area, h1, h2, .. } => (*area, *h1, Some(*h2)),
        OutputMap::LinearizedForce { area, h1, .. } => (*area, *h1, None),
        other => {
            return Err(err(
                "actuator.output.kind",
                format!("{other:?}"),
                "a rod is driven by a force: use output = { kind = \"force\", area, h1, h2 } \
                 (3.6) or kind = \"linearized_force\" (§3.1.2), with the [plant.rod] values",
            ))
        }
    };
    if !same(area, rod.area) {
        return Err(mismatch("actuator.output.area", area, "area", rod.area));
    }
    if !same(h1, rod.piezoelectric_coefficient) {
        return Err(mismatch(
            "actuator.output.h1",
            h1,
            "piezoelectric_coefficient",
            rod.piezoelectric_coefficient,
        ));
    }
    if let Some(h2) = h2 {
        if !same(h2, rod.electrostrictive_coefficient) {
            return Err(mismatch(
                "actuator.output.h2",
                h2,
                "electrostrictive_coefficient",
                rod.electrostrictive_coefficient,
            ));
        }
    }
    Ok(())
}

/// One sensor sample, taken at the end of a period.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Measurement {
    /// Time of the sample (s), k·period.
    pub t: f64,
    /// Tip displacement with sensor noise.
    pub y: f64,
    /// Tip velocity with sensor noise.
    pub ydot: f64,
    /// Actuator output u driving the structure (force for the rods) over the last period.
    pub u: f64,
    /// `u` if `u_measurable`, NaN otherwise: what a controller may see.
    pub u_measured: f64,
    /// HEM polarization P (C/m²); NaN without a HEM input path.
    pub polarization: f64,
    /// The command actually applied over the last period (after clamping / safe state).
    pub field_applied: f64,
    /// Load f_d(t) at the sample time.
    pub disturbance: f64,
    /// True while in the safe state.
    pub safe_state: bool,
}

/// What the plant counted, for the run summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlantCounters {
    pub periods: u64,
    pub valid_commands: u64,
    /// NaN or ±Inf commands rejected.
    pub rejected_nan: u64,
    /// Commands beyond ±command max, clamped.
    pub clamped: u64,
    /// Periods with no command at all.
    pub missing: u64,
    pub safe_state_entries: u64,
    pub safe_state_periods: u64,
    /// HEM evaluations that failed (the last output was held).
    pub actuator_errors: u64,
}

enum Drive {
    Hem(Box<HysteresisActuator>),
    Linear { gain: f64 },
    Force,
}

/// The simulated plant: structure + input path + disturbance + sensor + command guard.
pub struct PlantSimulator {
    period: f64,
    substeps: usize,
    dt: f64,
    plant: DiscretePlant,
    drive: Drive,
    disturbance: Signal,
    noise: SensorNoise,
    rng: ChaCha8Rng,
    command_max: f64,
    safe_kind: SafeState,
    silent_periods: u32,
    safe_ramp_s: f64,
    u_measurable: bool,
    /// Thermal kernel: the HEM is advanced every substep (it relaxes within a period).
    actuator_per_substep: bool,
    k: u64,
    field: f64,
    u: f64,
    silent: u32,
    safe: bool,
    ramp_per_period: f64,
    drift: Option<Drift>,
    measurement: Measurement,
    counters: PlantCounters,
}

/// The running form of `[plant.drift]`, with its buffer preallocated.
struct Drift {
    start: Vec<f64>,
    end: Vec<f64>,
    weight: Signal,
    now: Vec<f64>,
}

impl PlantSimulator {
    /// Builds the structure, factors its step matrices for Δt = period/substeps, builds the
    /// actuator, and takes the initial sample (t = 0).
    pub fn new(cfg: &PlantConfig, period_s: f64) -> Result<Self, ParamError> {
        cfg.validate()?;
        if !(period_s.is_finite() && period_s > 0.0) {
            return Err(err(
                "period",
                period_s,
                "the control period (1/group.rate_hz) must be finite and > 0",
            ));
        }
        let sys = cfg.system()?;
        let dt = period_s / cfg.substeps as f64;
        let mut plant = DiscretePlant::new(&sys, cfg.integrator, dt)?;
        let n = sys.dim();
        let mut x0 = vec![0.0; n];
        if cfg.model == PlantModel::FemRod {
            // Static shape of a tip force in a uniform rod: linear in x, w_i = (i/N)·w_L.
            let m = n / 2;
            for i in 0..m {
                let s = (i + 1) as f64 / m as f64;
                x0[i] = s * cfg.initial_position;
                x0[m + i] = s * cfg.initial_velocity;
            }
        } else {
            x0[sys.position] = cfg.initial_position;
            x0[sys.velocity] = cfg.initial_velocity;
        }
        plant
            .set_state(&x0)
            .map_err(|e| err("initial_position", cfg.initial_position, e.fix))?;
        let (drive, default_max) = match cfg.input {
            InputPath::Hem => {
                let params = cfg.actuator.as_ref().ok_or_else(|| {
                    err(
                        "actuator",
                        "missing",
                        "input = \"hem\" needs [plant.actuator]",
                    )
                })?;
                let actuator =
                    HysteresisActuator::new(params).map_err(|e| e.prefixed("actuator"))?;
                let e_max = actuator.field_max();
                (Drive::Hem(Box::new(actuator)), e_max)
            }
            InputPath::LinearGain => (Drive::Linear { gain: cfg.gain }, f64::INFINITY),
            InputPath::Force => (Drive::Force, f64::INFINITY),
        };
        let actuator_per_substep = cfg.input == InputPath::Hem
            && cfg
                .actuator
                .as_ref()
                .is_some_and(|a| a.kernel == KernelKind::Thermal);
        let drift = match (&cfg.drift, &drive) {
            (Some(d), Drive::Hem(actuator)) => {
                let start = actuator
                    .hem()
                    .galerkin_coefficients()
                    .ok_or_else(|| err("drift", "set", "the actuator density is not Galerkin"))?
                    .to_vec();
                Some(Drift {
                    now: start.clone(),
                    start,
                    end: d.coefficients.clone(),
                    weight: d.weight.clone(),
                })
            }
            _ => None,
        };
        let mut sim = Self {
            period: period_s,
            substeps: cfg.substeps,
            dt,
            plant,
            drive,
            disturbance: cfg.disturbance.clone(),
            noise: cfg.noise.clone(),
            rng: ChaCha8Rng::seed_from_u64(cfg.noise.seed),
            command_max: cfg.command_max.unwrap_or(default_max),
            safe_kind: cfg.safe_state,
            silent_periods: cfg.silent_periods,
            safe_ramp_s: cfg.safe_ramp_s,
            u_measurable: cfg.u_measurable,
            actuator_per_substep,
            k: 0,
            field: 0.0,
            u: 0.0,
            silent: 0,
            safe: false,
            ramp_per_period: 0.0,
            drift,
            measurement: Measurement {
                t: 0.0,
                y: 0.0,
                ydot: 0.0,
                u: 0.0,
                u_measured: 0.0,
                polarization: f64::NAN,
                field_applied: 0.0,
                disturbance: 0.0,
                safe_state: false,
            },
            counters: PlantCounters::default(),
        };
        // u at zero field: the remanent state may already push (F_p(P^τ) = 0 by (3.6)).
        sim.u = sim.input_at_rest();
        sim.sample();
        Ok(sim)
    }

    /// Applies `command` for one period and integrates it. `None` = no command arrived.
    /// Returns the sample at the end of the period. No allocation.
    pub fn step(&mut self, command: Option<f64>) -> Measurement {
        self.counters.periods += 1;
        let valid = match command {
            Some(v) if v.is_finite() => {
                if v.abs() > self.command_max {
                    self.counters.clamped += 1;
                    Some(v.clamp(-self.command_max, self.command_max))
                } else {
                    Some(v)
                }
            }
            Some(_) => {
                self.counters.rejected_nan += 1;
                None
            }
            None => {
                self.counters.missing += 1;
                None
            }
        };
        match valid {
            Some(v) => {
                self.counters.valid_commands += 1;
                self.silent = 0;
                self.safe = false;
                self.field = v;
            }
            None => {
                self.silent = self.silent.saturating_add(1);
                if !self.safe && self.silent >= self.silent_periods {
                    self.safe = true;
                    self.counters.safe_state_entries += 1;
                    self.ramp_per_period = if self.safe_ramp_s > 0.0 {
                        self.field.abs() * self.period / self.safe_ramp_s
                    } else {
                        f64::INFINITY
                    };
                }
                if self.safe {
                    self.counters.safe_state_periods += 1;
                    if self.safe_kind == SafeState::Zero {
                        let step = self.ramp_per_period.min(self.field.abs());
                        self.field -= step * self.field.signum();
                    }
                }
            }
        }
        self.integrate_period();
        self.k += 1;
        self.sample();
        self.measurement
    }

    fn integrate_period(&mut self) {
        let t0 = self.k as f64 * self.period;
        self.apply_drift(t0);
        let mut load_now = self.disturbance.value(t0);
        // The field is held over the period. A relaxation-free kernel answers it at once, so
        // one evaluation covers the period; the thermal kernel relaxes in time and is
        // advanced substep by substep.
        if !self.actuator_per_substep {
            self.u = self.drive_output(self.field, self.period);
        }
        for j in 0..self.substeps {
            let t1 = t0 + (j + 1) as f64 * self.dt;
            let load_next = self.disturbance.value(t1);
            if self.actuator_per_substep {
                self.u = self.drive_output(self.field, self.dt);
            }
            self.plant.step(self.u, load_now, load_next);
            load_now = load_next;
        }
    }

    /// Moves the true density to Θ(t0) (`[plant.drift]`); no allocation.
    fn apply_drift(&mut self, t0: f64) {
        let (Some(drift), Drive::Hem(actuator)) = (&mut self.drift, &mut self.drive) else {
            return;
        };
        let s = drift.weight.value(t0).clamp(0.0, 1.0);
        for ((now, a), b) in drift.now.iter_mut().zip(&drift.start).zip(&drift.end) {
            *now = (1.0 - s) * a + s * b;
        }
        if actuator
            .hem_mut()
            .set_galerkin_coefficients(&drift.now)
            .is_err()
        {
            self.counters.actuator_errors += 1;
        }
    }

    /// The current true Galerkin coefficients (they move under `[plant.drift]`).
    pub fn true_coefficients(&self) -> Option<&[f64]> {
        self.actuator()
            .and_then(|a| a.hem().galerkin_coefficients())
    }

    /// u for the field held over `dt` (advances the HEM state by dt).
    fn drive_output(&mut self, field: f64, dt: f64) -> f64 {
        match &mut self.drive {
            Drive::Hem(actuator) => match actuator.forward(field, dt) {
                Ok(out) => out,
                Err(_) => {
                    self.counters.actuator_errors += 1;
                    self.u
                }
            },
            Drive::Linear { gain } => *gain * field,
            Drive::Force => field,
        }
    }

    fn input_at_rest(&self) -> f64 {
        match &self.drive {
            Drive::Hem(actuator) => actuator.output(),
            Drive::Linear { .. } | Drive::Force => 0.0,
        }
    }

    fn gaussian(&mut self) -> f64 {
        // Box–Muller on two uniforms from the seeded stream; 1 − u1 ∈ (0, 1] keeps ln finite.
        let u1: f64 = self.rng.random();
        let u2: f64 = self.rng.random();
        (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn sample(&mut self) {
        let t = self.k as f64 * self.period;
        let mut y = self.plant.position();
        let mut ydot = self.plant.velocity();
        if self.noise.std > 0.0 {
            y += self.noise.std * self.gaussian();
        }
        if self.noise.velocity_std > 0.0 {
            ydot += self.noise.velocity_std * self.gaussian();
        }
        let polarization = match &self.drive {
            Drive::Hem(actuator) => actuator.hem().polarization(),
            _ => f64::NAN,
        };
        self.measurement = Measurement {
            t,
            y,
            ydot,
            u: self.u,
            u_measured: if self.u_measurable { self.u } else { f64::NAN },
            polarization,
            field_applied: self.field,
            disturbance: self.disturbance.value(t),
            safe_state: self.safe,
        };
    }

    /// The latest sample (the initial one before the first step).
    pub fn measurement(&self) -> Measurement {
        self.measurement
    }

    pub fn counters(&self) -> PlantCounters {
        self.counters
    }

    /// Time of the latest sample (s).
    pub fn time(&self) -> f64 {
        self.k as f64 * self.period
    }

    pub fn period(&self) -> f64 {
        self.period
    }

    /// The integration step Δt = period / substeps.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Largest command magnitude accepted before clamping (±E_max for the HEM path).
    pub fn command_max(&self) -> f64 {
        self.command_max
    }

    pub fn in_safe_state(&self) -> bool {
        self.safe
    }

    /// The noise-free structural state ([w, ẇ]).
    pub fn state(&self) -> &[f64] {
        self.plant.state().as_slice()
    }

    /// The actuator, when the input path is the HEM.
    pub fn actuator(&self) -> Option<&HysteresisActuator> {
        match &self.drive {
            Drive::Hem(actuator) => Some(actuator),
            _ => None,
        }
    }
}
