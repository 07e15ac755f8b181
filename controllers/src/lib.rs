//! Control laws of the seed and the HEM inverse filter, behind one interface.
//!
//! - [`ControlLaw`]: a step from a sensor sample (and the reference) to a command, with the
//!   desired output y_m it tracks; `export_state`/`import_state` of everything it adapts or
//!   filters (the live swap needs it); `apply_parameters` for the estimator's Galerkin
//!   coefficients, taken at a sample boundary.
//!   `track` is the tracking mode of bumpless transfer: a period in which another law's command
//!   drove, run on that applied command (a live swap's shadow warm-up uses it).
//! - [`mrac`]: modified MRAC, eqs. (4.4)–(4.12), with d̂ and the switching σ-modification.
//! - [`l1`]: L1 adaptive control, eqs. (5.5)–(5.9), with the projection of Def. 5.15
//!   ([`projection`]), the filters of [`filter`] and the design check of [`design`].
//! - [`pi`]: PI through the inverse filter (ch. 6.3).
//! - [`backstepping`]: adaptive backstepping (7.9)–(7.11) with the HEM and no inverse.
//! - [`open_loop`]: the field is the reference, or the reference through the inverse filter.
//! - [`inverse`]: u_d → Ĥ⁻¹ → v with its own model state and the saturation clamp of §6.1.2.
//!
//! Nothing here does I/O; `step` does not allocate (everything is sized in [`build`]).
//!
//! ```
//! use controllers::{build, ControllerConfig, Observation};
//! use plant::signal::Signal;
//! let cfg: ControllerConfig = toml::from_str(r#"kind = "open_loop""#).unwrap();
//! cfg.validate().unwrap();
//! let r = Signal::Constant { value: 1.0e5 };
//! let mut law = build(&cfg, 1e-3, &r).unwrap();
//! let cmd = law.step(&Observation { seq: 0, t: 0.0, r: 1.0e5, y: 0.0, ydot: 0.0, u_measured: f64::NAN });
//! assert_eq!(cmd.v, 1.0e5);
//! ```

// Index loops mirror the equations' subscripts (Σ_j a_ij x_j) in the small fixed-size algebra.
#![allow(clippy::needless_range_loop)]

pub mod backstepping;
pub mod config;
pub mod design;
pub mod filter;
pub mod inverse;
pub mod l1;
pub mod lti;
pub mod mrac;
pub mod open_loop;
pub mod pi;
pub mod projection;
mod state;

pub use config::{
    BacksteppingConfig, ControllerConfig, FilterConfig, InverseConfig, L1Config, MracConfig,
    OpenLoopConfig, OpenLoopInput, ParameterSet, PiConfig,
};
pub use design::DesignReport;
pub use filter::FilterKind;

use plant::signal::Signal;
use plant::ParamError;
use serde::{Deserialize, Serialize};

/// One sensor sample as the controller sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub seq: u64,
    /// plant time (s)
    pub t: f64,
    /// reference r(t)
    pub r: f64,
    /// measured position and velocity
    pub y: f64,
    pub ydot: f64,
    /// measured actuator output u, NaN if not measurable
    pub u_measured: f64,
}

impl Observation {
    /// r, y and ẏ are all finite: a sample a state-feedback law may act on (a sample that is
    /// not repeats the last command and changes no state).
    #[inline]
    pub fn state_is_finite(&self) -> bool {
        self.r.is_finite() && self.y.is_finite() && self.ydot.is_finite()
    }
}

/// What the controller answers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// field to the actuator (V/m)
    pub v: f64,
    /// the desired actuator output before the inverse filter
    pub u_d: f64,
    /// the desired output y_m the law is tracking
    pub ym: f64,
    /// inversion-error/disturbance estimate (d̂, σ̂) or NaN
    pub sigma: f64,
}

/// The command that was applied to the plant in one period while this law did not drive
/// (shadow warm-up of a live swap, or any other law driving): the input of
/// [`ControlLaw::track`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Applied {
    /// Field the actuator received over the period (V/m), after the plant's clamp.
    pub v: f64,
    /// Desired actuator output u_d of the law that drove, NaN when unknown (then a law uses
    /// its own inverse-filter model's output at `v`, û = Ĥ(v), in its place).
    pub u_d: f64,
}

impl Applied {
    /// The applied u_d, or `model_output` (the model's û at the applied field) when unknown.
    #[inline]
    pub fn u_d_or(&self, model_output: f64) -> f64 {
        if self.u_d.is_finite() {
            self.u_d
        } else {
            model_output
        }
    }
}

/// `controller.kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    Mrac,
    L1,
    Pi,
    Backstepping,
    OpenLoop,
    /// A law in another program (`controller.command`), run through the controller node: the
    /// node sends it each observation and forwards its answer, so every rule of the runtime
    /// (deadlines, misses, NaN rejection, restarts, live swap) applies to it unchanged.
    External,
}

impl ControllerKind {
    /// The TOML name.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Mrac => "mrac",
            ControllerKind::L1 => "l1",
            ControllerKind::Pi => "pi",
            ControllerKind::Backstepping => "backstepping",
            ControllerKind::OpenLoop => "open_loop",
            ControllerKind::External => "external",
        }
    }

    /// Tag written as the first value of an exported state, so a state is never imported into
    /// a law of another kind.
    pub(crate) fn state_tag(self) -> f64 {
        match self {
            ControllerKind::Mrac => 1.0,
            ControllerKind::L1 => 2.0,
            ControllerKind::Pi => 3.0,
            ControllerKind::Backstepping => 4.0,
            ControllerKind::OpenLoop => 5.0,
            ControllerKind::External => 6.0,
        }
    }
}

impl std::fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// An exported state that does not fit this controller.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StateError {
    #[error("state has {got} values, this {kind} controller needs {expected}")]
    Length {
        kind: ControllerKind,
        expected: usize,
        got: usize,
    },
    #[error("state belongs to another controller kind (tag {got}), this one is {kind}")]
    Kind { kind: ControllerKind, got: f64 },
    #[error("state value {index} is {value}, every value must be finite")]
    NonFinite { index: usize, value: f64 },
    #[error("inverse-filter model state rejected: {0}")]
    Model(String),
}

/// A parameter update the controller cannot take.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamUpdateError {
    #[error("this {0} controller has no Galerkin actuator model to update")]
    NoModel(ControllerKind),
    #[error("{got} coefficients given, the model has {expected}")]
    Length { expected: usize, got: usize },
    #[error("coefficient {index} is {value}: coefficients must be finite and >= 0")]
    Invalid { index: usize, value: f64 },
    #[error("the model rejected the coefficients: {0}")]
    Model(String),
    #[error(
        "the coefficients weigh {sum} in all: give more than 0 and at most {max} \
         (inverse::MAX_COEFFICIENT_SCALE times the configured model's)"
    )]
    Scale { sum: f64, max: f64 },
}

/// Handover bandwidth (rad/s) of a law without a filter of its own: the seed's L1 filter,
/// C(s) = 100/(s + 100) (§5.5.1), a 10 ms time constant.
pub const DEFAULT_HANDOVER_BANDWIDTH: f64 = 100.0;

/// One interface for every control law.
///
/// Not `Send`: a law run by a node may hold that process's single-threaded iceoryx2 ports (the
/// external law, whose program answers over them). Every law of this crate is `Send`, and
/// [`build`] says so.
pub trait ControlLaw {
    fn kind(&self) -> ControllerKind;
    /// One control period: sample in, command out (including the inverse filter). A sample
    /// with a non-finite r, y or ẏ changes no state and repeats the previous command.
    fn step(&mut self, obs: &Observation) -> Command;
    /// Tracking mode (bumpless transfer): one control period on `obs` in which `applied`, not
    /// this law's own command, drove the actuator. Every state that integrates the law's own
    /// command (predictor, filter, integrator, the inverse filter's hysteresis model) is run on
    /// the applied one instead, so that a later `step` continues from a state consistent with
    /// the plant — the tracking mode of industrial PID stations. What each law does is in its
    /// module. No allocation.
    ///
    /// The default, for a law that keeps no such state, is a `step` whose command is dropped.
    fn track(&mut self, obs: &Observation, applied: &Applied) {
        let _ = applied;
        let _ = self.step(obs);
    }
    /// The bandwidth (rad/s) at which this law, taking over from another, moves from the
    /// field that was applied to its own command (a bumpless switch blends the gap away at
    /// this rate). A law with a low-pass filter on its command (L1) gives the filter's; the
    /// default, for the others, is [`DEFAULT_HANDOVER_BANDWIDTH`].
    fn handover_bandwidth(&self) -> f64 {
        DEFAULT_HANDOVER_BANDWIDTH
    }
    /// Whether the last `step` gave a command of this law. Only a law in another process (the
    /// external law, whose program may not answer in time) can fail to; then the controller
    /// sends no command for the period, and the plant counts the miss as for any controller
    /// that did not answer in time. The default, for every law of this crate, is `true`.
    fn answered(&self) -> bool {
        true
    }
    /// Back to the state right after `build`.
    fn reset(&mut self);
    /// Number of values `export_state` writes.
    fn state_len(&self) -> usize;
    /// Writes the whole state (adaptive estimates, filter and predictor states, the inverse
    /// filter's model state and coefficients) into `out[..state_len()]`.
    fn export_state(&self, out: &mut [f64]);
    /// Loads a state exported by a controller built from the same config; the next `step`
    /// then gives bit-identically what the exporting controller would have given.
    fn import_state(&mut self, state: &[f64]) -> Result<(), StateError>;
    /// New Galerkin density coefficients for the actuator model (from the estimator).
    fn apply_parameters(&mut self, coefficients: &[f64]) -> Result<(), ParamUpdateError>;
}

/// Builds the configured law for sample period `period_s`; `reference` is the `[reference]`
/// signal (L1's delay compensation reads r(t + t₀) from it, backstepping its derivatives).
pub fn build(
    cfg: &ControllerConfig,
    period_s: f64,
    reference: &Signal,
) -> Result<Box<dyn ControlLaw + Send>, ParamError> {
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(ParamError {
            key: "group.rate_hz".into(),
            value: format!("period {period_s} s"),
            fix: "the control period must be finite and > 0".into(),
        });
    }
    cfg.validate()?;
    Ok(match cfg.kind {
        ControllerKind::Mrac => Box::new(mrac::Mrac::new(cfg, period_s)?),
        ControllerKind::L1 => Box::new(l1::L1::new(cfg, period_s, reference)?),
        ControllerKind::Pi => Box::new(pi::Pi::new(cfg, period_s)?),
        ControllerKind::Backstepping => {
            Box::new(backstepping::Backstepping::new(cfg, period_s, reference)?)
        }
        ControllerKind::OpenLoop => Box::new(open_loop::OpenLoop::new(cfg, period_s)?),
        ControllerKind::External => {
            return Err(ParamError {
                key: "controller.kind".into(),
                value: "\"external\"".into(),
                fix: "an external law runs in its own process, started by the controller node \
                      (hysteron_nodes); it cannot be built in this one"
                    .into(),
            })
        }
    })
}

/// Checks that the configured law can run: builds it, or for an external law checks its
/// command (the program itself is started, and judged, by the controller node).
pub fn check(cfg: &ControllerConfig, period_s: f64, reference: &Signal) -> Result<(), ParamError> {
    match cfg.kind {
        ControllerKind::External => cfg.validate(),
        _ => build(cfg, period_s, reference).map(|_| ()),
    }
}

/// The L1 design check of the config's `[controller.l1]` table (`None` unless kind = "l1").
pub fn design_check(cfg: &ControllerConfig) -> Option<DesignReport> {
    if cfg.kind != ControllerKind::L1 {
        return None;
    }
    Some(l1::design_report(&cfg.l1))
}
