//! The plant's period as a pure state machine: no I/O, no clock read, no allocation after
//! [`PlantPeriod::new`]. The shell (or the in-process loop) feeds it the time and the
//! commands that arrived, in this order, once per period k:
//!
//! 1. [`PlantPeriod::begin`]`(k, deadline, late)`: counts an overrun, clears the
//!    [`CommandArbiter`] and lets the swap [`Switchboard`] begin a handover at k. Its events
//!    (`BEGIN`) must be published *before* sample k, so both controllers see them with it.
//! 2. [`PlantPeriod::sample`]`(stamp)`: sensor sample k, to publish.
//! 3. [`CommandArbiter::offer`] for every command received while waiting, then
//!    [`CommandArbiter::settled`]: may the wait end?
//! 4. [`PlantPeriod::resolve`]: the switchboard judges the candidate, switches or falls back
//!    (publish its events).
//! 5. [`PlantPeriod::finish`]`(interrupted)`: integrate the period with the chosen command and
//!    count; returns trace row k, to publish.

use crate::swap::plant::Switchboard;
use hysteron_base::samples::{
    command_flags, sensor_flags, trace_flags, ActuatorCommand, Sample, SensorSample, TraceRow,
};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use plant::signal::Signal;
use plant::simulator::{Measurement, PlantCounters, PlantSimulator};
use plant::ParamError;
use serde::{Deserialize, Serialize};

/// What the plant counted.
#[derive(Debug, Default, Clone, Serialize, Deserialize)]
pub struct PlantNodeCounters {
    /// Periods run.
    pub cycles: u64,
    /// Sensor samples published.
    pub sensor_published: u64,
    /// Trace rows published.
    pub trace_published: u64,
    /// Periods with a valid command in time.
    pub commands_applied: u64,
    /// Periods without one (deadline misses).
    pub misses: u64,
    /// Commands rejected (layout, non-finite).
    pub invalid_commands: u64,
    /// Commands that arrived after their period.
    pub late_commands: u64,
    /// Wake-ups more than a period late.
    pub overruns: u64,
    /// Realtime, `group.overrun = "skip"`: periods the plant skipped after a stall of its own
    /// (integrated without a sample or a command; also counted as misses).
    #[serde(default)]
    pub skipped: u64,
    /// Lockstep: estimator acknowledgements that did not come in time.
    pub estimator_timeouts: u64,
    /// Lockstep: times the recorder did not catch up within 10 s (rows may be lost).
    pub recorder_stalls: u64,
    /// The simulator's own counters.
    #[serde(with = "PlantCountersDef")]
    pub simulator: PlantCounters,
    /// Stopped by a signal before the configured duration.
    pub interrupted: bool,
}

/// [`PlantCounters`] as the report writes and reads it (the plant library derives no
/// `Deserialize`); the same keys.
#[derive(Serialize, Deserialize)]
#[serde(remote = "PlantCounters")]
struct PlantCountersDef {
    periods: u64,
    valid_commands: u64,
    rejected_nan: u64,
    clamped: u64,
    missing: u64,
    safe_state_entries: u64,
    safe_state_periods: u64,
    actuator_errors: u64,
}

/// Which command period k applies: the one received command, whether the period was answered
/// with an invalid one, the late ones, and the swap [`Switchboard`] that decides whose command
/// counts during a handover.
pub struct CommandArbiter {
    board: Switchboard,
    lockstep: bool,
    k: u64,
    chosen: Option<ActuatorCommand>,
    taken_ns: u64,
    answered_invalid: bool,
    late: u32,
}

impl CommandArbiter {
    /// Around a switchboard; `lockstep`: an invalid answer ends the wait too.
    pub fn new(board: Switchboard, lockstep: bool) -> Self {
        CommandArbiter {
            board,
            lockstep,
            k: 0,
            chosen: None,
            taken_ns: 0,
            answered_invalid: false,
            late: 0,
        }
    }

    /// The swap state machine (messages in, events out, the lockstep wait at a scheduled
    /// swap).
    pub fn board(&self) -> &Switchboard {
        &self.board
    }

    /// See [`CommandArbiter::board`].
    pub fn board_mut(&mut self) -> &mut Switchboard {
        &mut self.board
    }

    fn clear(&mut self, k: u64) {
        self.k = k;
        self.chosen = None;
        self.taken_ns = 0;
        self.answered_invalid = false;
        self.late = 0;
    }

    fn begin(&mut self, k: u64, deadline_ns: u64) {
        self.clear(k);
        self.board.begin_period(k, deadline_ns);
    }

    /// A command received while waiting for period k's, taken at `now_ns`. An earlier
    /// period's is late; a foreign layout or a non-finite value answering k is an invalid
    /// answer; a shadow command, or one the switchboard holds back, is not applied.
    pub fn offer(&mut self, c: &ActuatorCommand, now_ns: u64) {
        let k = self.k;
        if !c.layout_ok() || c.seq > k {
            self.answered_invalid |= c.seq == k;
            return;
        }
        if c.seq < k {
            self.late += 1;
            return;
        }
        if !self.board.route(c, now_ns) || c.flags & command_flags::SHADOW != 0 {
            return;
        }
        if c.is_valid() {
            self.chosen = Some(*c);
            self.taken_ns = now_ns;
        } else {
            self.answered_invalid = true;
        }
    }

    /// The wait for period k's command may end: the command is in (in lockstep, an invalid
    /// answer too) and, during a handover, the other controller's as well.
    pub fn settled(&self) -> bool {
        self.board
            .settled(self.chosen.is_some() || (self.lockstep && self.answered_invalid))
    }

    /// Period k was skipped by the plant (no sample, so no command can answer it): cleared
    /// like [`CommandArbiter::begin`], but the switchboard takes it as the plant's own period
    /// (no handover begins in it, the candidate is not judged on it).
    fn skip(&mut self, k: u64, deadline_ns: u64) {
        self.clear(k);
        self.board.skip_period(k, deadline_ns);
    }

    fn resolve(&mut self) -> u32 {
        self.board.resolve(&mut self.chosen, &mut self.taken_ns)
    }

    /// The command applied this period (after [`PlantPeriod::resolve`]).
    pub fn chosen(&self) -> Option<&ActuatorCommand> {
        self.chosen.as_ref()
    }
}

/// The plant's period: the simulator, the command arbitration, what the node counts.
pub struct PlantPeriod {
    sim: PlantSimulator,
    reference: Signal,
    cycles: u64,
    period_ns: u64,
    arbiter: CommandArbiter,
    counters: PlantNodeCounters,
    meas: Measurement,
    last_ym: f64,
    last_controller: u32,
    last_parameter_version: u64,
    // period k
    k: u64,
    deadline_ns: u64,
    flags: u32,
    late_ns: u64,
    stamp_ns: u64,
    r: f64,
}

impl PlantPeriod {
    /// The plant of `cfg`, with the sequences of its scheduled swaps.
    pub fn new(cfg: &RunConfig) -> Result<Self, ParamError> {
        let g = &cfg.group;
        let scheduled: Vec<u64> = cfg
            .swap
            .iter()
            .filter_map(|s| s.at_s)
            .map(|t| hysteron_config::swap::at_seq(t, g.rate_hz))
            .collect();
        let lockstep = g.mode == Mode::Lockstep;
        let sim = PlantSimulator::new(&cfg.plant, g.period_s())?;
        let board = Switchboard::new(lockstep, &scheduled);
        Ok(Self::from_parts(
            sim,
            cfg.reference.clone(),
            g.cycles(),
            g.period_ns(),
            CommandArbiter::new(board, lockstep),
        ))
    }

    /// From its parts: `cycles` periods of `period_ns` following `reference`.
    pub fn from_parts(
        sim: PlantSimulator,
        reference: Signal,
        cycles: u64,
        period_ns: u64,
        arbiter: CommandArbiter,
    ) -> Self {
        let meas = sim.measurement();
        PlantPeriod {
            sim,
            reference,
            cycles,
            period_ns,
            arbiter,
            counters: PlantNodeCounters::default(),
            meas,
            last_ym: f64::NAN,
            last_controller: 0,
            last_parameter_version: 0,
            k: 0,
            deadline_ns: 0,
            flags: 0,
            late_ns: 0,
            stamp_ns: 0,
            r: f64::NAN,
        }
    }

    /// Periods of the run.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Who arbitrates the commands (offer, settled, the swap switchboard).
    pub fn arbiter(&mut self) -> &mut CommandArbiter {
        &mut self.arbiter
    }

    /// What has been counted so far.
    pub fn counters(&self) -> &PlantNodeCounters {
        &self.counters
    }

    /// The simulator.
    pub fn simulator(&self) -> &PlantSimulator {
        &self.sim
    }

    /// Lockstep: the estimator did not acknowledge this period in time.
    pub fn count_estimator_timeout(&mut self) {
        self.counters.estimator_timeouts += 1;
    }

    /// Lockstep: the recorder did not catch up in time.
    pub fn count_recorder_stall(&mut self) {
        self.counters.recorder_stalls += 1;
    }

    /// Start of period `k`, whose deadline is `deadline_ns` (the plant woke `late_ns` after
    /// it). Publish the switchboard's events before the sample.
    pub fn begin(&mut self, k: u64, deadline_ns: u64, late_ns: u64) {
        self.open(k, deadline_ns, late_ns);
        self.arbiter.begin(k, deadline_ns);
        if late_ns > self.period_ns {
            self.flags |= trace_flags::OVERRUN;
            self.counters.overruns += 1;
        }
    }

    fn open(&mut self, k: u64, deadline_ns: u64, late_ns: u64) {
        self.k = k;
        self.deadline_ns = deadline_ns;
        self.late_ns = late_ns;
        self.flags = 0;
    }

    fn last(&self) -> bool {
        self.k + 1 == self.cycles
    }

    /// Sensor sample k, stamped `stamp_ns` (when it goes out; the realtime command window
    /// opens then).
    pub fn sample(&mut self, stamp_ns: u64) -> SensorSample {
        let m = &self.meas;
        self.stamp_ns = stamp_ns;
        self.r = self.reference.value(m.t);
        self.counters.sensor_published += 1;
        SensorSample {
            seq: self.k,
            deadline_ns: self.deadline_ns,
            stamp_ns,
            t: m.t,
            r: self.r,
            ym: self.last_ym,
            y: m.y,
            ydot: m.ydot,
            u_measured: m.u_measured,
            field_applied: m.field_applied,
            flags: if m.safe_state {
                sensor_flags::SAFE_STATE
            } else {
                0
            } | if self.last() { sensor_flags::LAST } else { 0 }
                | if self.arbiter.board().candidate_drives() {
                    sensor_flags::HANDOVER
                } else {
                    0
                },
            controller_id: self.last_controller,
            parameter_version: self.last_parameter_version,
            ..SensorSample::new()
        }
    }

    /// The wait for commands is over: the switchboard judges, switches or falls back. Publish
    /// its events.
    pub fn resolve(&mut self) {
        self.flags |= self.arbiter.resolve();
    }

    /// Integrate period k with the chosen command (none: the simulator holds the field; an
    /// invalid answer: it rejects and counts it) and count. `interrupted`: a stop came during
    /// the period (its row ends the record). Returns trace row k.
    pub fn finish(&mut self, interrupted: bool) -> TraceRow {
        let a = &self.arbiter;
        self.counters.late_commands += a.late as u64;
        let field = match &a.chosen {
            Some(c) => Some(c.v),
            None if a.answered_invalid => Some(f64::NAN),
            None => None,
        };
        let mut flags = self.flags;
        if a.chosen.is_some() {
            self.counters.commands_applied += 1;
        } else {
            self.counters.misses += 1;
            flags |= trace_flags::MISSED;
        }
        if a.answered_invalid {
            self.counters.invalid_commands += 1;
            flags |= trace_flags::INVALID_COMMAND;
        }
        let m = self.sim.step(field);
        if m.safe_state {
            flags |= trace_flags::SAFE_STATE;
        }
        self.counters.interrupted |= interrupted;
        if self.last() || self.counters.interrupted {
            flags |= trace_flags::LAST;
        }
        let row = self.row(&m, flags);
        self.counters.trace_published += 1;
        self.counters.cycles += 1;
        self.meas = m;
        row
    }

    fn row(&mut self, m: &Measurement, flags: u32) -> TraceRow {
        let meas = &self.meas;
        let mut row = TraceRow {
            seq: self.k,
            t: meas.t,
            r: self.r,
            y: meas.y,
            ydot: meas.ydot,
            v: m.field_applied,
            u: m.u,
            wake_late_ns: self.late_ns,
            late_commands: self.arbiter.late,
            flags,
            ..TraceRow::new()
        };
        if let Some(c) = &self.arbiter.chosen {
            row.ym = c.ym;
            row.u_d = c.u_d;
            row.sigma = c.sigma;
            row.latency_ns = self.arbiter.taken_ns.saturating_sub(self.stamp_ns);
            row.compute_ns = c.sent_ns.saturating_sub(c.received_ns);
            row.parameter_version = c.parameter_version;
            row.controller_id = c.controller_id;
            if c.parameter_version != self.last_parameter_version {
                row.flags |= trace_flags::PARAMETERS_APPLIED;
                self.last_parameter_version = c.parameter_version;
            }
            self.last_ym = c.ym;
            self.last_controller = c.controller_id;
        } else {
            row.ym = self.last_ym;
            row.parameter_version = self.last_parameter_version;
        }
        row
    }

    /// Period `k` (deadline `deadline_ns`) was over before the plant could run it: a stall of
    /// the plant itself. No sample goes out and no command is awaited: the simulator
    /// integrates it as a period without a command (held field, then the safe state, as the
    /// amplifier would), so plant time stays wall time. Publish the switchboard's events and
    /// the returned trace row, flagged SKIPPED and MISSED.
    /// A skipped period is not counted as a timer overrun: the stall is counted in `skipped`.
    pub fn skip(&mut self, k: u64, deadline_ns: u64, late_ns: u64) -> TraceRow {
        self.open(k, deadline_ns, late_ns);
        self.arbiter.skip(k, deadline_ns);
        self.r = self.reference.value(self.meas.t);
        self.resolve();
        self.flags |= trace_flags::SKIPPED;
        self.counters.skipped += 1;
        self.finish(false)
    }

    /// True once a period ended by a stop.
    pub fn interrupted(&self) -> bool {
        self.counters.interrupted
    }

    /// The report's counters (the simulator's included).
    pub fn report(&self) -> PlantNodeCounters {
        PlantNodeCounters {
            simulator: self.sim.counters(),
            ..self.counters.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(id: u32, seq: u64, v: f64) -> ActuatorCommand {
        ActuatorCommand {
            seq,
            v,
            controller_id: id,
            ..ActuatorCommand::new()
        }
    }

    fn arbiter(lockstep: bool) -> CommandArbiter {
        CommandArbiter::new(Switchboard::new(lockstep, &[]), lockstep)
    }

    #[test]
    fn the_command_answering_k_is_chosen_and_earlier_ones_are_late() {
        let mut a = arbiter(false);
        a.begin(5, 0);
        assert!(!a.settled());
        a.offer(&cmd(1, 3, 9.0), 10);
        a.offer(&cmd(1, 4, 9.0), 11);
        assert!(!a.settled());
        a.offer(&cmd(1, 5, 1.5), 12);
        assert!(a.settled());
        assert_eq!(a.resolve(), 0);
        assert_eq!(
            (a.chosen().map(|c| c.v), a.taken_ns, a.late),
            (Some(1.5), 12, 2)
        );
        // the next period starts clean
        a.begin(6, 0);
        assert_eq!(
            (a.chosen().is_none(), a.late, a.answered_invalid),
            (true, 0, false)
        );
    }

    #[test]
    fn invalid_answers_settle_only_in_lockstep_and_shadow_commands_are_not_applied() {
        for lockstep in [false, true] {
            let mut a = arbiter(lockstep);
            a.begin(2, 0);
            let mut foreign = cmd(1, 2, 1.0);
            foreign.layout = 0;
            a.offer(&foreign, 1);
            assert!(a.answered_invalid && a.chosen().is_none());
            assert_eq!(a.settled(), lockstep);
            a.begin(3, 0);
            a.offer(&cmd(1, 3, f64::NAN), 1);
            assert!(a.answered_invalid);
            let mut shadow = cmd(2, 3, 1.0);
            shadow.flags = command_flags::SHADOW;
            a.offer(&shadow, 2);
            assert!(a.chosen().is_none());
            assert_eq!(a.settled(), lockstep);
        }
    }

    /// A skipped period (the plant stalled past it) is a period of plant time without a
    /// sample or a command: it advances t by one period, is flagged SKIPPED and MISSED, counts
    /// as skipped and missed, not as an overrun, and the run goes on from it as usual.
    #[test]
    fn a_skipped_period_advances_plant_time_without_a_sample() {
        let cfg = hysteron_config::load(&hysteron_config::Input::Embedded, &[])
            .unwrap()
            .config;
        let mut p = PlantPeriod::new(&cfg).unwrap();
        let period_s = cfg.group.period_s();
        p.begin(0, 1_000_000, 0);
        let _ = p.sample(1_000_000);
        p.arbiter().offer(&cmd(1, 0, 1e5), 1_000_010);
        p.resolve();
        let first = p.finish(false);
        assert_eq!(first.flags & trace_flags::MISSED, 0);
        let row = p.skip(1, 2_000_000, 3_500_000);
        assert_eq!(row.seq, 1);
        assert_ne!(row.flags & trace_flags::SKIPPED, 0);
        assert_ne!(row.flags & trace_flags::MISSED, 0);
        assert_eq!(row.flags & trace_flags::OVERRUN, 0);
        assert!(
            (row.t - period_s).abs() < 1e-12,
            "row 1 starts one period in"
        );
        let c = p.counters();
        assert_eq!(
            (c.skipped, c.misses, c.overruns, c.sensor_published),
            (1, 1, 0, 1)
        );
        // The next period samples the plant one more period on.
        p.begin(2, 3_000_000, 0);
        let s = p.sample(3_000_000);
        assert_eq!(s.seq, 2);
        assert!((s.t - 2.0 * period_s).abs() < 1e-12);
    }
}
