//! The runtime's own tables: `[group]` (name, rate, duration, mode, cores, scheduling, wake-up,
//! supervision) and `[record]`.
//!
//! ```
//! use hysteron_config::group::{GroupConfig, Mode};
//! let g: GroupConfig = toml::from_str("name = \"a\"\nrate_hz = 1000\nduration_s = 2\nmode = \"lockstep\"").unwrap();
//! assert_eq!(g.mode, Mode::Lockstep);
//! assert_eq!(g.cycles(), 2000);
//! g.validate().unwrap();
//! ```

use hysteron_base::transport::Qos;
use hysteron_base::wake::{auto, WakeStrategy};
use plant::ParamError;
use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use std::fmt;

/// `group.mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The plant is the clock; late commands are counted misses.
    Realtime,
    /// The plant waits for each answer; bit-identical, as fast as possible.
    Lockstep,
}

impl Mode {
    /// The TOML name.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// A core to pin to, or `"none"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pin {
    /// Leave the process to the scheduler.
    None,
    /// Pin to this core id.
    Core(usize),
}

impl Pin {
    /// The core id, if pinned.
    pub fn core(self) -> Option<usize> {
        match self {
            Pin::None => None,
            Pin::Core(c) => Some(c),
        }
    }
}

impl Serialize for Pin {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Pin::None => s.serialize_str("none"),
            Pin::Core(c) => s.serialize_u64(*c as u64),
        }
    }
}

impl<'de> Deserialize<'de> for Pin {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Pin;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a core id (integer >= 0) or \"none\"")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Pin, E> {
                if v < 0 {
                    Err(E::custom(format!(
                        "core id {v} is negative; give a core id >= 0 or \"none\""
                    )))
                } else {
                    Ok(Pin::Core(v as usize))
                }
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Pin, E> {
                Ok(Pin::Core(v as usize))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Pin, E> {
                if v == "none" {
                    Ok(Pin::None)
                } else {
                    Err(E::custom(format!(
                        "\"{v}\" is not a core; give a core id (integer >= 0) or \"none\""
                    )))
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// `[group.cores]`: default plant on core 0, controller on core 1, the rest unpinned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cores {
    /// Core of the plant process.
    pub plant: Pin,
    /// Core of the controller process.
    pub controller: Pin,
    /// Core of the estimator process.
    pub estimator: Pin,
}

impl Default for Cores {
    fn default() -> Self {
        Cores {
            plant: Pin::Core(0),
            controller: Pin::Core(1),
            estimator: Pin::None,
        }
    }
}

/// `[group.scheduling]`: SCHED_FIFO for plant and controller when permitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scheduling {
    /// SCHED_FIFO priority of plant and controller, 1..=99; 0 = normal scheduler.
    pub fifo_priority: i32,
    /// mlockall in plant and controller.
    pub mlockall: bool,
    /// Realtime: while the group runs, cores are kept out of idle states that take longer
    /// than this to leave (PM QoS `/dev/cpu_dma_latency`, as `cyclictest` does); `"off"`
    /// lets them sleep deep.
    pub cpu_dma_latency_us: IdleLatency,
}

impl Default for Scheduling {
    fn default() -> Self {
        Scheduling {
            fifo_priority: 80,
            mlockall: true,
            cpu_dma_latency_us: IdleLatency::Us(0),
        }
    }
}

/// `group.scheduling.cpu_dma_latency_us`: a bound in µs (0: idle cores only poll), or `"off"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdleLatency {
    /// Hold the bound while the group runs.
    Us(u32),
    /// No bound.
    Off,
}

impl Serialize for IdleLatency {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            IdleLatency::Us(us) => s.serialize_u32(*us),
            IdleLatency::Off => s.serialize_str("off"),
        }
    }
}

impl<'de> Deserialize<'de> for IdleLatency {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        const EXPECTED: &str = "a bound in µs (an integer from 0, e.g. 0) or \"off\"";
        impl serde::de::Visitor<'_> for V {
            type Value = IdleLatency;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(EXPECTED)
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<IdleLatency, E> {
                u32::try_from(v)
                    .map(IdleLatency::Us)
                    .map_err(|_| E::custom(format!("{v} is not {EXPECTED}")))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<IdleLatency, E> {
                self.visit_i64(i64::try_from(v).unwrap_or(-1))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<IdleLatency, E> {
                match v {
                    "off" => Ok(IdleLatency::Off),
                    _ => Err(E::custom(format!("\"{v}\" is not {EXPECTED}"))),
                }
            }
        }
        d.deserialize_any(V)
    }
}

impl IdleLatency {
    /// The bound to hold, if any.
    pub fn bound_us(&self) -> Option<u32> {
        match self {
            IdleLatency::Us(us) => Some(*us),
            IdleLatency::Off => None,
        }
    }
}

/// `group.wake.strategy`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WakeKind {
    /// Sleep until just before the sample, spin a bounded window, then block.
    Hybrid,
    /// Block on the iceoryx2 listener.
    Event,
    /// Spin (a whole core).
    Busy,
}

/// `group.wake.lead_us` / `group.wake.spin_us`: a time in µs, or `"auto"` (sized from the
/// measured arrivals, see [`hysteron_base::wake::auto`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WakeTime {
    /// Sized by the waiter from what it measures.
    Auto,
    /// As given, µs.
    Us(f64),
}

impl WakeTime {
    /// The time in ns, `None` for `auto`.
    pub fn fixed_ns(self) -> Option<u64> {
        match self {
            WakeTime::Auto => None,
            WakeTime::Us(us) => Some((us * 1e3) as u64),
        }
    }
}

impl fmt::Display for WakeTime {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            WakeTime::Auto => f.write_str("\"auto\""),
            WakeTime::Us(us) => write!(f, "{us}"),
        }
    }
}

impl Serialize for WakeTime {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            WakeTime::Auto => s.serialize_str("auto"),
            WakeTime::Us(us) => s.serialize_f64(*us),
        }
    }
}

impl<'de> Deserialize<'de> for WakeTime {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        const EXPECTED: &str =
            "a time in µs (a number from 0, less than one period, e.g. 20) or \"auto\"";
        impl Visitor<'_> for V {
            type Value = WakeTime;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(EXPECTED)
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<WakeTime, E> {
                Ok(WakeTime::Us(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<WakeTime, E> {
                Ok(WakeTime::Us(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<WakeTime, E> {
                Ok(WakeTime::Us(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<WakeTime, E> {
                match v {
                    "auto" => Ok(WakeTime::Auto),
                    _ => Err(E::custom(format!("\"{v}\" is not {EXPECTED}"))),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// `[group.wake]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WakeConfig {
    /// How the controller (and the plant, for the command) waits.
    pub strategy: WakeKind,
    /// Hybrid: stop sleeping this long before the expected sample, µs; `"auto"`: the
    /// controller sizes it from the arrivals it measures (and says what it chose in its
    /// report).
    pub lead_us: WakeTime,
    /// Hybrid: spin at most this long, µs, before blocking; `"auto"`: sized as the lead is.
    pub spin_us: WakeTime,
}

impl Default for WakeConfig {
    fn default() -> Self {
        WakeConfig {
            strategy: WakeKind::Hybrid,
            lead_us: WakeTime::Auto,
            spin_us: WakeTime::Auto,
        }
    }
}

impl WakeConfig {
    /// As a [`WakeStrategy`] for a loop of `period_ns`, for a wait that does not size itself
    /// (the plant's command wait): an `auto` lead is the controller's start value
    /// ([`hysteron_base::wake::auto::start_lead_ns`]), an `auto` spin the default before
    /// `auto` ([`plain_spin_ns`](hysteron_base::wake::auto::plain_spin_ns): 100 µs, at most
    /// half a period).
    pub fn strategy(&self, period_ns: u64) -> WakeStrategy {
        match self.strategy {
            WakeKind::Hybrid => WakeStrategy::Hybrid {
                lead_ns: self
                    .lead_us
                    .fixed_ns()
                    .unwrap_or_else(|| auto::start_lead_ns(period_ns)),
                spin_ns: self
                    .spin_us
                    .fixed_ns()
                    .unwrap_or_else(|| auto::plain_spin_ns(period_ns)),
            },
            WakeKind::Event => WakeStrategy::Event,
            WakeKind::Busy => WakeStrategy::Busy,
        }
    }
}

/// Restart policy of one node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Policy {
    /// A node that exits ends the run.
    #[serde(rename = "never")]
    Never,
    /// A node that exits unexpectedly (or hangs, see `group.watchdog_periods`) is started
    /// again, at most `max` times within any `window_s`.
    #[serde(rename = "on-failure")]
    OnFailure,
}

/// `[group.restart.<node>]`: at most `max` restarts within any `window_s` of wall time (the
/// shape of systemd's StartLimitBurst/StartLimitIntervalSec and Erlang's intensity/period),
/// each after a backoff that doubles with every restart still in the window. The run fails
/// only when a node fails again with the budget of its window spent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartPolicy {
    /// `never` | `on-failure`.
    pub policy: Policy,
    /// Most restarts within `window_s`.
    #[serde(default = "default_max_restarts")]
    pub max: u32,
    /// The sliding window the restart budget counts in, s of wall time.
    #[serde(default = "default_restart_window")]
    pub window_s: f64,
    /// Delay before a restart when none other is in the window, ms; doubled for each restart
    /// already in the window, at most [`MAX_BACKOFF_MS`].
    #[serde(default = "default_backoff_ms")]
    pub backoff_ms: f64,
}

/// Longest backoff before a restart, ms: the safe state holds meanwhile, so a longer wait
/// only keeps the stage out of control.
pub const MAX_BACKOFF_MS: f64 = 1000.0;

fn default_max_restarts() -> u32 {
    3
}
fn default_restart_window() -> f64 {
    10.0
}
fn default_backoff_ms() -> f64 {
    10.0
}

impl RestartPolicy {
    /// A policy with the default window and backoff.
    pub fn new(policy: Policy, max: u32) -> Self {
        RestartPolicy {
            policy,
            max,
            window_s: default_restart_window(),
            backoff_ms: default_backoff_ms(),
        }
    }

    /// Range checks; `key` is `group.restart.<node>`.
    pub fn validate(&self, key: &str) -> Result<(), ParamError> {
        if self.max > 1000 {
            return Err(err(
                &format!("{key}.max"),
                self.max,
                "give at most 1000 restarts",
            ));
        }
        if !(self.window_s.is_finite() && self.window_s > 0.0 && self.window_s <= 86_400.0) {
            return Err(err(
                &format!("{key}.window_s"),
                self.window_s,
                "give the window the restart budget counts in, (0, 86400] s, e.g. 10",
            ));
        }
        if !(self.backoff_ms.is_finite() && (0.0..=MAX_BACKOFF_MS).contains(&self.backoff_ms)) {
            return Err(err(
                &format!("{key}.backoff_ms"),
                self.backoff_ms,
                "give a delay before a restart in [0, 1000] ms, e.g. 10",
            ));
        }
        Ok(())
    }

    /// Delay before a restart when `in_window` restarts already happened within `window_s`.
    pub fn backoff_ms_after(&self, in_window: u32) -> f64 {
        (self.backoff_ms * 2f64.powi(in_window.min(30) as i32)).min(MAX_BACKOFF_MS)
    }
}

/// `[group.restart]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Restart {
    /// The plant carries the simulated physics: restarting it would reset the stage.
    pub plant: RestartPolicy,
    /// Controller: restarted fresh (state reset), the plant holds its safe state meanwhile.
    pub controller: RestartPolicy,
    /// Estimator: restarted; the controller keeps its last coefficients meanwhile.
    pub estimator: RestartPolicy,
}

impl Default for Restart {
    fn default() -> Self {
        Restart {
            plant: RestartPolicy::new(Policy::Never, 0),
            controller: RestartPolicy::new(Policy::OnFailure, 3),
            estimator: RestartPolicy::new(Policy::OnFailure, 3),
        }
    }
}

/// `[group]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupConfig {
    /// Group name: the iceoryx2 service prefix `hysteron/<name>/`.
    pub name: String,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// Run length, s (simulated time; in realtime also wall time).
    pub duration_s: f64,
    /// `realtime` | `lockstep`.
    pub mode: Mode,
    /// Core pinning.
    #[serde(default)]
    pub cores: Cores,
    /// SCHED_FIFO / mlockall.
    #[serde(default)]
    pub scheduling: Scheduling,
    /// Wake-up strategy.
    #[serde(default)]
    pub wake: WakeConfig,
    /// Realtime: fraction of the period the plant waits for the command after publishing the
    /// sample; the rest is for its own integration step.
    #[serde(default = "default_command_window")]
    pub command_window: f64,
    /// How long the launcher waits for every node to connect, s.
    #[serde(default = "default_connect_timeout")]
    pub connect_timeout_s: f64,
    /// Lockstep: how long the plant waits for an answer before it counts a miss, s.
    #[serde(default = "default_lockstep_timeout")]
    pub lockstep_timeout_s: f64,
    /// Supervision.
    #[serde(default)]
    pub restart: Restart,
    /// Realtime: what the plant does after it woke more than a period late (a stall of its
    /// own: the VM, SIGSTOP).
    #[serde(default)]
    pub overrun: Overrun,
    /// A controller or estimator that is alive but has not answered for this many periods is
    /// hung: the launcher kills it and restarts it under its policy. 0 turns the watchdog off.
    #[serde(default = "default_watchdog_periods")]
    pub watchdog_periods: u64,
    /// … and silent at least this long in wall time, ms. The periods alone are 5 ms at
    /// 20 kHz, and a host that deschedules a vCPU stalls a healthy node for that long now and
    /// then; a restart costs over 100 ms of control, far more than the stall.
    #[serde(default = "default_watchdog_min_ms")]
    pub watchdog_min_ms: f64,
}

/// `group.overrun`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Overrun {
    /// Go on at the grid point the plant is in (the default); the periods in between are
    /// skipped (counted, flagged in the record, and integrated without a command so plant
    /// time stays wall time). Each skipped period is a period without control; a live swap's
    /// switchboard takes it as the plant's own (neither a miss nor a good period of the
    /// candidate).
    #[default]
    Skip,
    /// Run every missed period, back to back, until the loop is on its grid again (each one
    /// late, so the record's lateness after a stall is the stall's length).
    CatchUp,
}

fn default_watchdog_periods() -> u64 {
    100
}

fn default_watchdog_min_ms() -> f64 {
    50.0
}

/// Most periods the watchdog may wait (an hour at 10 kHz is far past any hang worth waiting).
pub const MAX_WATCHDOG_PERIODS: u64 = 36_000_000;

fn default_command_window() -> f64 {
    0.5
}
fn default_connect_timeout() -> f64 {
    10.0
}
fn default_lockstep_timeout() -> f64 {
    1.0
}

/// Highest loop rate accepted (the plant's integration step must fit in what remains).
pub const MAX_RATE_HZ: f64 = 100_000.0;

fn err(key: &str, value: impl fmt::Display, fix: &str) -> ParamError {
    ParamError::new(key, value, fix)
}

impl GroupConfig {
    /// The iceoryx2 QoS of this group, identical in every process of it.
    pub fn qos(&self) -> Qos {
        Qos::for_mode(self.rate_hz, self.mode == Mode::Lockstep)
    }

    /// Control period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }

    /// Number of periods in the run.
    pub fn cycles(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }

    /// Range checks; keys are full dotted paths.
    pub fn validate(&self) -> Result<(), ParamError> {
        let name_ok = !self.name.is_empty()
            && self.name.len() <= 48
            && self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !name_ok {
            return Err(err(
                "group.name",
                format!("{:?}", self.name),
                "use 1 to 48 characters from A-Z a-z 0-9 - _ (it becomes the iceoryx2 service prefix)",
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= MAX_RATE_HZ) {
            return Err(err(
                "group.rate_hz",
                self.rate_hz,
                "give a rate in (0, 100000] Hz, e.g. 1000",
            ));
        }
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(err(
                "group.duration_s",
                self.duration_s,
                "give a positive duration in seconds, e.g. 10",
            ));
        }
        if self.cycles() == 0 || self.cycles() > 10_000_000_000 {
            return Err(err(
                "group.duration_s",
                self.duration_s,
                "duration × rate must give between 1 and 1e10 periods",
            ));
        }
        let available: Vec<usize> = core_affinity::get_core_ids()
            .unwrap_or_default()
            .into_iter()
            .map(|c| c.id)
            .collect();
        for (key, pin) in [
            ("group.cores.plant", self.cores.plant),
            ("group.cores.controller", self.cores.controller),
            ("group.cores.estimator", self.cores.estimator),
        ] {
            if let Pin::Core(c) = pin {
                if !available.is_empty() && !available.contains(&c) {
                    return Err(err(
                        key,
                        c,
                        &format!(
                            "this machine has cores {:?}; pick one of them or \"none\"",
                            available
                        ),
                    ));
                }
            }
        }
        if !(0..=99).contains(&self.scheduling.fifo_priority) {
            return Err(err(
                "group.scheduling.fifo_priority",
                self.scheduling.fifo_priority,
                "give 1..=99 for SCHED_FIFO, or 0 for the normal scheduler",
            ));
        }
        let period_us = self.period_s() * 1e6;
        for (key, t) in [
            ("group.wake.lead_us", self.wake.lead_us),
            ("group.wake.spin_us", self.wake.spin_us),
        ] {
            if let WakeTime::Us(v) = t {
                if !(v.is_finite() && v >= 0.0 && v < period_us) {
                    return Err(err(
                        key,
                        v,
                        &format!(
                            "give a time in [0, {period_us}) µs (less than one period), or \"auto\" to size it from the measured arrivals"
                        ),
                    ));
                }
            }
        }
        if !(self.command_window.is_finite()
            && self.command_window > 0.0
            && self.command_window < 1.0)
        {
            return Err(err(
                "group.command_window",
                self.command_window,
                "give a fraction of the period in (0, 1), e.g. 0.5",
            ));
        }
        for (key, v) in [
            ("group.connect_timeout_s", self.connect_timeout_s),
            ("group.lockstep_timeout_s", self.lockstep_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 3600.0) {
                return Err(err(key, v, "give a timeout in (0, 3600] s"));
            }
        }
        if self.watchdog_periods > MAX_WATCHDOG_PERIODS {
            return Err(err(
                "group.watchdog_periods",
                self.watchdog_periods,
                "give the periods a live node may stay silent before it is restarted, e.g. 100 (0: no watchdog)",
            ));
        }
        if !(self.watchdog_min_ms.is_finite() && (0.0..=3.6e6).contains(&self.watchdog_min_ms)) {
            return Err(err(
                "group.watchdog_min_ms",
                self.watchdog_min_ms,
                "give the wall time, ms, a live node must also stay silent before it is restarted, e.g. 50 (0: the periods alone)",
            ));
        }
        for (key, r) in [
            ("group.restart.plant", self.restart.plant),
            ("group.restart.controller", self.restart.controller),
            ("group.restart.estimator", self.restart.estimator),
        ] {
            r.validate(key)?;
        }
        Ok(())
    }
}

/// `[record]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// Parent folder of the default run folder `<dir>/<group>-<UTC timestamp>/`.
    pub dir: String,
    /// Write the PNG plots and report.md.
    pub plots: bool,
    /// Write `trace.mcap` beside `trace.csv` (the same rows, the estimator's updates and the
    /// run's events, for Foxglove, PlotJuggler and the other MCAP readers).
    pub mcap: bool,
}

impl Default for RecordConfig {
    fn default() -> Self {
        RecordConfig {
            dir: "runs".into(),
            plots: true,
            mcap: true,
        }
    }
}

impl RecordConfig {
    /// Range checks.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.dir.trim().is_empty() {
            return Err(err(
                "record.dir",
                "\"\"",
                "give a folder for the runs, e.g. \"runs\"",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> GroupConfig {
        toml::from_str("name = \"t\"\nrate_hz = 1000\nduration_s = 1\nmode = \"realtime\"").unwrap()
    }

    #[test]
    fn the_idle_bound_is_microseconds_or_off_and_on_at_zero_by_default() {
        assert_eq!(base().scheduling.cpu_dma_latency_us.bound_us(), Some(0));
        let parse = |v: &str| {
            toml::from_str::<Scheduling>(&format!("cpu_dma_latency_us = {v}"))
                .map(|s| s.cpu_dma_latency_us)
        };
        assert_eq!(parse("\"off\"").unwrap(), IdleLatency::Off);
        assert_eq!(parse("20").unwrap(), IdleLatency::Us(20));
        for bad in ["-1", "\"on\"", "2.5"] {
            let e = parse(bad).unwrap_err().to_string();
            assert!(e.contains("\"off\""), "{bad}: {e}");
        }
    }

    #[test]
    fn wake_times_are_microseconds_or_auto_and_auto_by_default() {
        let g = base();
        assert_eq!(g.wake.lead_us, WakeTime::Auto);
        assert_eq!(g.wake.spin_us, WakeTime::Auto);
        g.validate().unwrap();
        let parse =
            |v: &str| toml::from_str::<WakeConfig>(&format!("lead_us = {v}")).map(|w| w.lead_us);
        assert_eq!(parse("\"auto\"").unwrap(), WakeTime::Auto);
        assert_eq!(parse("20").unwrap(), WakeTime::Us(20.0));
        assert_eq!(parse("2.5").unwrap(), WakeTime::Us(2.5));
        for bad in ["\"fast\"", "true"] {
            let e = parse(bad).unwrap_err().to_string();
            assert!(e.contains("\"auto\""), "{bad}: {e}");
        }
        // A number keeps its meaning; an auto lead and spin, for a wait that does not size
        // them, are the old defaults fitted to the period.
        let mut w = WakeConfig::default();
        assert_eq!(
            w.strategy(1_000_000),
            WakeStrategy::Hybrid {
                lead_ns: 30_000,
                spin_ns: 100_000
            }
        );
        assert_eq!(
            w.strategy(100_000),
            WakeStrategy::Hybrid {
                lead_ns: 25_000,
                spin_ns: 50_000
            }
        );
        w.lead_us = WakeTime::Us(20.0);
        w.spin_us = WakeTime::Us(40.0);
        assert_eq!(
            w.strategy(100_000),
            WakeStrategy::Hybrid {
                lead_ns: 20_000,
                spin_ns: 40_000
            }
        );
        // The range check names the key, the value and both ways out.
        let mut g = base();
        g.wake.lead_us = WakeTime::Us(-1.0);
        let e = g.validate().unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.value.as_str()),
            ("group.wake.lead_us", "-1")
        );
        assert!(e.fix.contains("\"auto\""), "{}", e.fix);
    }

    #[test]
    fn defaults_are_the_documented_ones() {
        let g = base();
        assert_eq!(g.cores.plant, Pin::Core(0));
        assert_eq!(g.cores.controller, Pin::Core(1));
        assert_eq!(g.cores.estimator, Pin::None);
        assert_eq!(g.restart.controller.policy, Policy::OnFailure);
        assert_eq!(g.period_ns(), 1_000_000);
    }

    #[test]
    fn range_errors_name_the_key() {
        let mut g = base();
        g.rate_hz = -5.0;
        assert_eq!(g.validate().unwrap_err().key, "group.rate_hz");
        let mut g = base();
        g.name = "a/b".into();
        assert_eq!(g.validate().unwrap_err().key, "group.name");
        let mut g = base();
        g.cores.controller = Pin::Core(4096);
        assert_eq!(g.validate().unwrap_err().key, "group.cores.controller");
        let mut g = base();
        g.wake.spin_us = WakeTime::Us(5000.0);
        assert_eq!(g.validate().unwrap_err().key, "group.wake.spin_us");
        let mut g = base();
        g.command_window = 1.0;
        assert_eq!(g.validate().unwrap_err().key, "group.command_window");
        let mut g = base();
        g.restart.controller.window_s = 0.0;
        assert_eq!(
            g.validate().unwrap_err().key,
            "group.restart.controller.window_s"
        );
        let mut g = base();
        g.restart.estimator.backoff_ms = -1.0;
        assert_eq!(
            g.validate().unwrap_err().key,
            "group.restart.estimator.backoff_ms"
        );
        for bad in [-1.0, f64::NAN] {
            let mut g = base();
            g.watchdog_min_ms = bad;
            assert_eq!(g.validate().unwrap_err().key, "group.watchdog_min_ms");
        }
    }

    #[test]
    fn restart_budget_and_backoff() {
        let g = base();
        let c = g.restart.controller;
        assert_eq!((c.max, c.window_s, c.backoff_ms), (3, 10.0, 10.0));
        assert_eq!(c.backoff_ms_after(0), 10.0);
        assert_eq!(c.backoff_ms_after(2), 40.0);
        assert_eq!(c.backoff_ms_after(200), MAX_BACKOFF_MS);
        assert_eq!(g.overrun, Overrun::Skip);
        assert_eq!(g.watchdog_periods, 100);
        assert_eq!(g.watchdog_min_ms, 50.0);
        let o: GroupConfig = toml::from_str(
            "name = \"t\"\nrate_hz = 1000\nduration_s = 1\nmode = \"realtime\"\noverrun = \"catch_up\"",
        )
        .unwrap();
        assert_eq!(o.overrun, Overrun::CatchUp);
    }

    #[test]
    fn pins_parse() {
        let c: Cores = toml::from_str("plant = \"none\"\ncontroller = 0").unwrap();
        assert_eq!(c.plant, Pin::None);
        assert_eq!(c.controller, Pin::Core(0));
        assert!(toml::from_str::<Cores>("plant = -1").is_err());
        assert!(toml::from_str::<Cores>("plant = \"fast\"").is_err());
        let r: Restart = toml::from_str("controller = { policy = \"never\" }").unwrap();
        assert_eq!(r.controller.policy, Policy::Never);
        assert_eq!(r.controller.max, 3);
    }
}
