//! The plant node: the clock of the group, a shell of ports around [`PlantPeriod`].
//!
//! Each period k (deadline D_k on the absolute grid): publish sensor sample k, wait for the
//! command answering k — realtime: for `command_window`·period after the sample went out (a
//! late wake-up of the plant itself is a timer overrun, counted apart), then it is a counted
//! miss and the simulator holds the last field (entering its safe state after
//! `plant.silent_periods` silent periods); lockstep: until it comes (and, with an estimator,
//! until the estimator has acknowledged k) — integrate one period with it and publish the
//! period's trace row for the recorder. Nothing in the loop allocates, locks or logs.

mod launcher;
mod period;

pub use period::{CommandArbiter, PlantNodeCounters, PlantPeriod};

use crate::ports::{listener, notifier, publisher, subscriber};
use crate::swap::plant::Handover;
use crate::{NodeArgs, NodeError, PortResult, Shell};
use hysteron_base::clock::{now_ns, PeriodicClock};
use hysteron_base::rt::RtRequest;
use hysteron_base::samples::{ActuatorCommand, ParameterUpdate, Sample};
use hysteron_base::samples::{SensorSample, TraceRow};
use hysteron_base::signals;
use hysteron_base::transport::{events, Endpoint, Role, Svc};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::group::{Mode, Overrun};
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, notifier::Notifier};
use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};
use launcher::LauncherLink;

/// The plant process: its ports around its period.
pub(crate) struct PlantShell {
    period: PlantPeriod,
    handover: Handover,
    sensor_pub: Publisher<Svc, SensorSample, ()>,
    trace_pub: Publisher<Svc, TraceRow, ()>,
    command_sub: Subscriber<Svc, ActuatorCommand, ()>,
    params_sub: Subscriber<Svc, ParameterUpdate, ()>,
    sensor_ev: Notifier<Svc>,
    command_ev: Listener<Svc>,
    params_ev: Listener<Svc>,
    launcher: LauncherLink,
    period_ns: u64,
    lockstep: bool,
    with_estimator: bool,
    window_ns: u64,
    lockstep_timeout_ns: u64,
    strategy: WakeStrategy,
    /// Realtime, `group.overrun = "skip"`: after a stall, go on at the next grid point.
    skip_overruns: bool,
}

impl Shell for PlantShell {
    const ROLE: Role = Role::Plant;
    type Counters = PlantNodeCounters;

    fn open(ep: &Endpoint, cfg: &RunConfig, _args: &NodeArgs) -> Result<Self, NodeError> {
        let (g, qos) = (&cfg.group, cfg.group.qos());
        Ok(PlantShell {
            period: PlantPeriod::new(cfg)?,
            sensor_pub: publisher(ep, &qos, "sensor publisher")?,
            trace_pub: publisher(ep, &qos, "trace publisher")?,
            command_sub: subscriber(ep, &qos, Some(8), "command subscriber")?,
            params_sub: subscriber(ep, &qos, Some(64), "parameter subscriber")?,
            sensor_ev: notifier(ep, events::SENSOR, "sensor notifier")?,
            command_ev: listener(ep, events::COMMAND, "command listener")?,
            params_ev: listener(ep, events::PARAMETERS, "parameter listener")?,
            launcher: LauncherLink {
                sub: subscriber(ep, &qos, None, "control subscriber")?,
                ev: listener(ep, events::CONTROL, "control listener")?,
                pid: std::os::unix::process::parent_id(),
                ahead_max: qos.lossless_trace.then_some((qos.trace_buffer / 2) as u64),
                recorded: 0,
            },
            handover: Handover::new(ep, cfg)?,
            period_ns: g.period_ns(),
            lockstep: g.mode == Mode::Lockstep,
            with_estimator: cfg.estimator_enabled(),
            window_ns: (g.period_ns() as f64 * g.command_window) as u64,
            lockstep_timeout_ns: (g.lockstep_timeout_s * 1e9) as u64,
            skip_overruns: g.mode == Mode::Realtime && g.overrun == Overrun::Skip,
            // The plant knows when the command is due (right after its own publish), so the
            // hybrid wait spins at once and blocks after the spin window.
            strategy: match g.wake.strategy() {
                WakeStrategy::Hybrid { spin_ns, .. } => WakeStrategy::Hybrid {
                    lead_ns: 0,
                    spin_ns,
                },
                s => s,
            },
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
        // First deadline two periods (at least 1 ms) out, so every node is waiting already.
        let start_ns = now_ns() + (2 * self.period_ns).max(1_000_000);
        let mut clock = PeriodicClock::new(self.period_ns, start_ns);
        let cycles = self.period.cycles();
        let mut k = 0;
        while k < cycles {
            if self.launcher.pace(k) {
                self.period.count_recorder_stall();
            }
            let (deadline_ns, late_ns) = if self.lockstep {
                (now_ns(), 0)
            } else {
                let mut w = clock.wait_next_or_stop(&signals::STOP);
                // Skipping takes time too (a row per period): skip again until the period
                // the plant runs is the one it is in. The last period always runs, so the
                // record ends as usual.
                while self.skip_overruns {
                    let n = clock.passed_since(&w, now_ns()).min(cycles - 1 - k);
                    if n == 0 {
                        break;
                    }
                    self.skip(&clock, k, n)?;
                    clock.skip(n);
                    k += n;
                    w.deadline_ns = clock.deadline(k);
                    w.late_ns = now_ns().saturating_sub(w.deadline_ns);
                }
                (w.deadline_ns, w.late_ns)
            };
            self.handover
                .before_period(self.period.arbiter().board_mut(), k);
            self.period.begin(k, deadline_ns, late_ns);
            self.handover.publish(self.period.arbiter().board_mut());
            let sample = self.period.sample(now_ns());
            self.sensor_pub
                .loan_uninit()
                .port("sensor loan")?
                .write_payload(sample)
                .send()
                .port("sensor send")?;
            let _ = self.sensor_ev.notify();

            let stopped = self.wait_command(sample.stamp_ns)? == Waited::Stopped;
            self.period.resolve();
            self.handover.publish(self.period.arbiter().board_mut());
            self.wait_estimator(k, stopped);
            let row = self.period.finish(stopped || signals::stop_requested());
            self.publish_row(row)?;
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
    fn publish_row(&self, row: TraceRow) -> Result<(), NodeError> {
        self.trace_pub
            .loan_uninit()
            .port("trace loan")?
            .write_payload(row)
            .send()
            .port("trace send")?;
        Ok(())
    }

    /// Periods `k..k + n` are over (the plant itself stalled): record them as skipped, with
    /// their own deadlines, so the record has a row for every period of wall time.
    fn skip(&mut self, clock: &PeriodicClock, k: u64, n: u64) -> Result<(), NodeError> {
        for j in k..k + n {
            let deadline = clock.deadline(j);
            self.handover
                .before_period(self.period.arbiter().board_mut(), j);
            let row = self
                .period
                .skip(j, deadline, now_ns().saturating_sub(deadline));
            self.handover.publish(self.period.arbiter().board_mut());
            self.publish_row(row)?;
        }
        Ok(())
    }

    /// Offer every command that arrives to the arbiter until it is settled, the window
    /// (realtime: from the sample's stamp) or the lockstep timeout passes, or a stop comes.
    fn wait_command(&mut self, stamp_ns: u64) -> Result<Waited, NodeError> {
        let give_up = if self.lockstep {
            now_ns() + self.lockstep_timeout_ns
        } else {
            // The window opens when the sample is out: a plant that woke late is a timer
            // overrun (counted and recorded as such), not a command that missed its period.
            stamp_ns + self.window_ns
        };
        let (sub, arbiter) = (&self.command_sub, self.period.arbiter());
        let mut poll_error = None;
        let outcome = wait_for(self.strategy, &self.command_ev, None, give_up, || {
            loop {
                match sub.receive() {
                    Ok(Some(c)) => arbiter.offer(&c, now_ns()),
                    Ok(None) => break,
                    Err(e) => {
                        poll_error = Some(e);
                        break;
                    }
                }
            }
            arbiter.settled()
        });
        match poll_error {
            Some(e) => Err(e).port("command receive"),
            None => Ok(outcome),
        }
    }

    /// Lockstep with an estimator: wait until it has acknowledged period k (a timeout is
    /// counted). Otherwise drop its updates: the plant does not use the coefficients.
    fn wait_estimator(&mut self, k: u64, stopped: bool) {
        if self.lockstep && self.with_estimator && !stopped {
            let give_up = now_ns() + self.lockstep_timeout_ns;
            let mut acked = false;
            let sub = &self.params_sub;
            let w = wait_for(WakeStrategy::Event, &self.params_ev, None, give_up, || {
                while let Ok(Some(p)) = sub.receive() {
                    if p.layout_ok() && p.source_seq >= k {
                        acked = true;
                    }
                }
                acked
            });
            if w == Waited::TimedOut {
                self.period.count_estimator_timeout();
            }
        } else {
            while let Ok(Some(_)) = self.params_sub.receive() {}
        }
    }
}
