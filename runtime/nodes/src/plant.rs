//! The plant node: the clock of the group.
//!
//! Each period k (deadline D_k on the absolute grid): publish sensor sample k, wait for the
//! command answering k — realtime: for `command_window`·period after the sample went out (a
//! late wake-up of the plant itself is a timer overrun, counted apart), then it is a counted
//! miss and the simulator holds the last field (entering its safe state after
//! `plant.silent_periods` silent periods); lockstep: until it comes (and, with an estimator,
//! until the estimator has acknowledged k) — integrate one period with it and publish the
//! period's trace row for the recorder. Nothing in the loop allocates, locks or logs.

use crate::{write_report, NodeArgs};
use anyhow::{anyhow, bail, Result};
use hysteron_base::clock::{now_ns, PeriodicClock};
use hysteron_base::rt::{self, RtRequest};
use hysteron_base::samples::{
    command_flags, control_kind, sensor_flags, trace_flags, ActuatorCommand, Control,
    ParameterUpdate, Sample, SensorSample, TraceRow,
};
use hysteron_base::signals;
use hysteron_base::transport::{events, Endpoint, Role};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use plant::simulator::PlantSimulator;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// What the plant counted.
#[derive(Debug, Default, Serialize, Deserialize)]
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
    /// Lockstep: estimator acknowledgements that did not come in time.
    pub estimator_timeouts: u64,
    /// Lockstep: times the recorder did not catch up within 10 s (rows may be lost).
    pub recorder_stalls: u64,
    /// The simulator's own counters.
    pub simulator: plant::simulator::PlantCounters,
    /// Stopped by a signal before the configured duration.
    pub interrupted: bool,
}

/// Run the plant node.
pub fn run(cfg: &RunConfig, args: &NodeArgs) -> Result<()> {
    let g = &cfg.group;
    let period_ns = g.period_ns();
    let lockstep = g.mode == Mode::Lockstep;
    let with_estimator = cfg.estimator_enabled();
    let launcher_pid = std::os::unix::process::parent_id();
    let mut sim = PlantSimulator::new(&cfg.plant, g.period_s()).map_err(|e| anyhow!("{e}"))?;

    let ep = Endpoint::new(&g.name, Role::Plant, args.instance)?;
    let qos = g.qos();
    let sensor_svc = ep.pubsub::<SensorSample>(&qos, false)?;
    let command_svc = ep.pubsub::<ActuatorCommand>(&qos, false)?;
    let params_svc = ep.pubsub::<ParameterUpdate>(&qos, false)?;
    let trace_svc = ep.pubsub::<TraceRow>(&qos, false)?;
    let control_svc = ep.pubsub::<Control>(&qos, false)?;
    let sensor_pub = sensor_svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("sensor publisher: {e:?}"))?;
    let trace_pub = trace_svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("trace publisher: {e:?}"))?;
    let command_sub = command_svc
        .subscriber_builder()
        .buffer_size(8)
        .create()
        .map_err(|e| anyhow!("command subscriber: {e:?}"))?;
    let params_sub = params_svc
        .subscriber_builder()
        .buffer_size(64)
        .create()
        .map_err(|e| anyhow!("parameter subscriber: {e:?}"))?;
    let control_sub = control_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("control subscriber: {e:?}"))?;
    let sensor_ev = ep
        .event(events::SENSOR, false)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("sensor notifier: {e:?}"))?;
    let command_ev = ep
        .event(events::COMMAND, false)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("command listener: {e:?}"))?;
    let params_ev = ep
        .event(events::PARAMETERS, false)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("parameter listener: {e:?}"))?;
    let control_ev = ep
        .event(events::CONTROL, false)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("control listener: {e:?}"))?;
    let ready = ep
        .event(events::READY, false)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("ready notifier: {e:?}"))?;
    // Live swap (issue 8): which controller's command is applied, period by period.
    let mut handover = crate::swap::plant::Handover::new(&ep, cfg)?;

    let rt_outcome = rt::apply(
        "plant",
        &RtRequest {
            core: g.cores.plant.core(),
            fifo_priority: g.scheduling.fifo_priority,
            mlockall: g.scheduling.mlockall,
        },
    );
    ready
        .notify_with_custom_event_id(iceoryx2::prelude::EventId::new(Role::Plant.ready_id()))
        .map_err(|e| anyhow!("ready: {e:?}"))?;

    // Wait for START from the launcher (every node connected).
    let mut started = false;
    while !started {
        while let Some(c) = control_sub
            .receive()
            .map_err(|e| anyhow!("control: {e:?}"))?
        {
            if !c.layout_ok() {
                bail!("control message with a foreign layout: rebuild every node from one binary");
            }
            match c.kind {
                control_kind::START => started = true,
                control_kind::STOP => return Ok(()),
                _ => {}
            }
        }
        if signals::stop_requested() {
            return Ok(());
        }
        if !started {
            let _ = control_ev.timed_wait(|_| {}, Duration::from_millis(50));
        }
    }

    let mut counters = PlantNodeCounters::default();
    let cycles = g.cycles();
    let window_ns = (period_ns as f64 * g.command_window) as u64;
    let lockstep_timeout_ns = (g.lockstep_timeout_s * 1e9) as u64;
    // The plant knows when the command is due (right after its own publish), so the hybrid
    // wait spins at once and blocks after the spin window.
    let strategy = match g.wake.strategy() {
        WakeStrategy::Hybrid { spin_ns, .. } => WakeStrategy::Hybrid {
            lead_ns: 0,
            spin_ns,
        },
        s => s,
    };
    // First deadline two periods (at least 1 ms) out, so every node is waiting already.
    let start_ns = now_ns() + (2 * period_ns).max(1_000_000);
    let mut clock = PeriodicClock::new(period_ns, start_ns);
    let mut meas = sim.measurement();
    let mut last_ym = f64::NAN;
    let mut last_controller = 0u32;
    let mut last_parameter_version = 0u64;

    // Lockstep flow control: rows the recorder has acknowledged.
    let mut recorded = 0u64;
    let ahead_max = (qos.trace_buffer / 2) as u64;
    for k in 0..cycles {
        if qos.lossless_trace && k >= recorded + ahead_max {
            let until = now_ns() + 10_000_000_000;
            while k >= recorded + ahead_max && now_ns() < until && !signals::stop_requested() {
                while let Ok(Some(c)) = control_sub.receive() {
                    if c.layout_ok() && c.kind == control_kind::RECORDED {
                        recorded = recorded.max(c.at_seq);
                    }
                }
                if k >= recorded + ahead_max {
                    let _ = control_ev.timed_wait(|_| {}, Duration::from_millis(5));
                }
            }
            if k >= recorded + ahead_max {
                counters.recorder_stalls += 1;
            }
        }
        let (deadline_ns, late_ns) = if lockstep {
            (now_ns(), 0)
        } else {
            let w = clock.wait_next_or_stop(&signals::STOP);
            (w.deadline_ns, w.late_ns)
        };
        let last = k + 1 == cycles;
        let mut flags = 0u32;
        if late_ns > period_ns {
            flags |= trace_flags::OVERRUN;
            counters.overruns += 1;
        }
        handover.before_sample(k, deadline_ns);
        let stamp_ns = now_ns();
        let sample = SensorSample {
            seq: k,
            deadline_ns,
            stamp_ns,
            t: meas.t,
            r: cfg.reference.value(meas.t),
            ym: last_ym,
            y: meas.y,
            ydot: meas.ydot,
            u_measured: meas.u_measured,
            field_applied: meas.field_applied,
            flags: if meas.safe_state {
                sensor_flags::SAFE_STATE
            } else {
                0
            } | if last { sensor_flags::LAST } else { 0 },
            controller_id: last_controller,
            parameter_version: last_parameter_version,
            ..SensorSample::new()
        };
        let loan = sensor_pub
            .loan_uninit()
            .map_err(|e| anyhow!("sensor loan: {e:?}"))?;
        loan.write_payload(sample)
            .send()
            .map_err(|e| anyhow!("sensor send: {e:?}"))?;
        counters.sensor_published += 1;
        let _ = sensor_ev.notify();

        // Wait for the answer to k.
        let give_up = if lockstep {
            now_ns() + lockstep_timeout_ns
        } else {
            // The window opens when the sample is out: a plant that woke late is a timer
            // overrun (counted and recorded as such), not a command that missed its period.
            stamp_ns + window_ns
        };
        let mut chosen: Option<ActuatorCommand> = None;
        let mut answered_invalid = false;
        let mut late = 0u32;
        let mut taken_ns = 0u64;
        let mut poll_error = None;
        let outcome = wait_for(strategy, &command_ev, None, give_up, || {
            loop {
                match command_sub.receive() {
                    Ok(Some(c)) => {
                        let c = *c;
                        if !c.layout_ok() || c.seq > k {
                            answered_invalid |= c.seq == k;
                            continue;
                        }
                        if c.seq < k {
                            late += 1;
                            continue;
                        }
                        if !handover.route(&c, now_ns()) || c.flags & command_flags::SHADOW != 0 {
                            continue;
                        }
                        if c.is_valid() {
                            chosen = Some(c);
                            taken_ns = now_ns();
                        } else {
                            answered_invalid = true;
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        poll_error = Some(e);
                        break;
                    }
                }
            }
            handover.settled(chosen.is_some() || (lockstep && answered_invalid))
        });
        if let Some(e) = poll_error {
            bail!("command receive: {e:?}");
        }
        flags |= handover.resolve(&mut chosen, &mut taken_ns);
        if outcome == Waited::Stopped {
            counters.interrupted = true;
        }
        if lockstep && with_estimator && outcome != Waited::Stopped {
            let give_up = now_ns() + lockstep_timeout_ns;
            let mut acked = false;
            let w = wait_for(WakeStrategy::Event, &params_ev, None, give_up, || {
                while let Ok(Some(p)) = params_sub.receive() {
                    if p.layout_ok() && p.source_seq >= k {
                        acked = true;
                    }
                }
                acked
            });
            if w == Waited::TimedOut {
                counters.estimator_timeouts += 1;
            }
        } else {
            // Keep the queue short; the plant does not use the coefficients in realtime.
            while let Ok(Some(_)) = params_sub.receive() {}
        }
        counters.late_commands += late as u64;

        let field = match &chosen {
            Some(c) => Some(c.v),
            None if answered_invalid => Some(f64::NAN), // the simulator rejects and counts it
            None => None,
        };
        if chosen.is_some() {
            counters.commands_applied += 1;
        } else {
            counters.misses += 1;
            flags |= trace_flags::MISSED;
        }
        if answered_invalid {
            counters.invalid_commands += 1;
            flags |= trace_flags::INVALID_COMMAND;
        }
        let m = sim.step(field);
        if m.safe_state {
            flags |= trace_flags::SAFE_STATE;
        }
        // The row that ends the record: the last period, or the one in which a stop arrived.
        counters.interrupted |= signals::stop_requested();
        if last || counters.interrupted {
            flags |= trace_flags::LAST;
        }
        let mut row = TraceRow {
            seq: k,
            t: meas.t,
            r: sample.r,
            y: meas.y,
            ydot: meas.ydot,
            v: m.field_applied,
            u: m.u,
            wake_late_ns: late_ns,
            late_commands: late,
            flags,
            ..TraceRow::new()
        };
        if let Some(c) = &chosen {
            row.ym = c.ym;
            row.u_d = c.u_d;
            row.sigma = c.sigma;
            row.latency_ns = taken_ns.saturating_sub(stamp_ns);
            row.compute_ns = c.sent_ns.saturating_sub(c.received_ns);
            row.parameter_version = c.parameter_version;
            row.controller_id = c.controller_id;
            if c.parameter_version != last_parameter_version {
                row.flags |= trace_flags::PARAMETERS_APPLIED;
                last_parameter_version = c.parameter_version;
            }
            last_ym = c.ym;
            last_controller = c.controller_id;
        } else {
            row.ym = last_ym;
            row.parameter_version = last_parameter_version;
        }
        let loan = trace_pub
            .loan_uninit()
            .map_err(|e| anyhow!("trace loan: {e:?}"))?;
        loan.write_payload(row)
            .send()
            .map_err(|e| anyhow!("trace send: {e:?}"))?;
        counters.trace_published += 1;
        counters.cycles += 1;
        meas = m;
        if counters.interrupted {
            break;
        }
    }
    counters.simulator = sim.counters();
    write_report(&args.out, "plant", args.instance, rt_outcome, counters)?;
    // Rows still in the recorder's queue live in this process's shared memory: stay until the
    // launcher has them all and says STOP (or 10 s pass, or it is gone).
    let until = now_ns() + 10_000_000_000;
    'wait: while now_ns() < until {
        while let Ok(Some(c)) = control_sub.receive() {
            if c.layout_ok() && c.kind == control_kind::STOP {
                break 'wait;
            }
        }
        if std::os::unix::process::parent_id() != launcher_pid {
            break; // the launcher died (we were re-parented)
        }
        let _ = control_ev.timed_wait(|_| {}, Duration::from_millis(20));
    }
    Ok(())
}
