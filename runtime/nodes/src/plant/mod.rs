//! The plant node: the clock of the group, a shell of ports around [`PlantPeriod`].
//!
//! Each period k (deadline D_k on the absolute grid, see [`pacing`]): publish sensor sample k,
//! wait for the command answering k — realtime: for `command_window`·period after the sample
//! went out (a late wake-up of the plant itself is a timer overrun, counted apart), then it is
//! a counted miss and the simulator holds the last field (entering its safe state after
//! `plant.silent_periods` silent periods); lockstep: until it comes (and, with an estimator,
//! until the estimator has acknowledged k) — integrate one period with it and publish the
//! period's trace row for the recorder. Nothing in the loop allocates, locks or logs.

mod launcher;
mod pacing;
mod period;
mod ports;

pub use period::{CommandArbiter, PlantNodeCounters, PlantPeriod};

use crate::swap::plant::Handover;
use crate::{NodeArgs, NodeError, Shell};
use hysteron_base::clock::{now_ns, Wake};
use hysteron_base::rt::RtRequest;
use hysteron_base::signals;
use hysteron_base::transport::{Endpoint, Role};
use hysteron_base::wake::Waited;
use hysteron_config::RunConfig;
use launcher::LauncherLink;
use pacing::Pacer;
use ports::PlantPorts;

/// The plant process: its ports around its period.
pub(crate) struct PlantShell {
    period: PlantPeriod,
    pacer: Pacer,
    ports: PlantPorts,
    launcher: LauncherLink,
    handover: Handover,
}

impl Shell for PlantShell {
    const ROLE: Role = Role::Plant;
    type Counters = PlantNodeCounters;

    fn open(ep: &Endpoint, cfg: &RunConfig, _args: &NodeArgs) -> Result<Self, NodeError> {
        let period = PlantPeriod::new(cfg)?;
        Ok(PlantShell {
            pacer: Pacer::new(cfg, period.cycles()),
            period,
            ports: PlantPorts::open(ep, cfg)?,
            launcher: LauncherLink::open(ep, cfg)?,
            handover: Handover::new(ep, cfg)?,
        })
    }

    fn rt_request(cfg: &RunConfig) -> RtRequest {
        RtRequest {
            core: cfg.group.cores.plant.core(),
            fifo_priority: cfg.group.scheduling.fifo_priority,
            mlockall: cfg.group.scheduling.mlockall,
        }
    }

    fn run(&mut self) -> Result<Option<PlantNodeCounters>, NodeError> {
        if !self.launcher.wait_for_start()? {
            return Ok(None);
        }
        self.pacer.start(now_ns());
        let mut k = 0;
        while k < self.period.cycles() {
            if self.launcher.pace(k) {
                self.period.count_recorder_stall();
            }
            let mut start = self.pacer.wait(k);
            // Skipping takes time too (a row per period): skip again until the period the
            // plant runs is the one it is in.
            loop {
                let n = self.pacer.overdue(&start, now_ns());
                if n == 0 {
                    break;
                }
                self.skip(k, n)?;
                start = self.pacer.skip(&start, n, now_ns());
                k += n;
            }
            self.period_k(start)?;
            if self.period.interrupted() {
                break;
            }
            k += 1;
        }
        Ok(Some(self.period.report()))
    }

    fn after_report(&mut self) {
        self.launcher.wait_for_stop();
    }
}

impl PlantShell {
    /// Period `start.seq`, in the period's order: begin (the swap's events before the
    /// sample) → sample → publish → wait for the command → resolve (its events) → the
    /// estimator's acknowledgement → finish → trace row.
    fn period_k(&mut self, start: Wake) -> Result<(), NodeError> {
        let k = start.seq;
        self.handover
            .before_period(self.period.arbiter().board_mut(), k);
        self.period.begin(k, start.deadline_ns, start.late_ns);
        self.handover.publish(self.period.arbiter().board_mut());
        let sample = self.period.sample(now_ns());
        self.ports.publish_sample(sample)?;
        let waited = self
            .ports
            .wait_command(self.period.arbiter(), sample.stamp_ns)?;
        if waited == Waited::TimedOut && self.ports.past_window(sample.stamp_ns) {
            // The plant stalled in its own wait: a command it did not find then says nothing
            // of a swap's candidate.
            self.period.arbiter().board_mut().window_cut();
        }
        let stopped = waited == Waited::Stopped;
        self.period.resolve();
        self.handover.publish(self.period.arbiter().board_mut());
        if self.ports.wait_estimator(k, stopped) {
            self.period.count_estimator_timeout();
        }
        let row = self.period.finish(stopped || signals::stop_requested());
        self.ports.publish_row(row)
    }

    /// Periods `k..k + n` are over (the plant itself stalled): record them as skipped, with
    /// their own deadlines, so the record has a row for every period of wall time.
    fn skip(&mut self, k: u64, n: u64) -> Result<(), NodeError> {
        for j in k..k + n {
            let deadline = self.pacer.deadline(j);
            self.handover
                .before_period(self.period.arbiter().board_mut(), j);
            let row = self
                .period
                .skip(j, deadline, now_ns().saturating_sub(deadline));
            self.handover.publish(self.period.arbiter().board_mut());
            self.ports.publish_row(row)?;
        }
        Ok(())
    }
}
