//! The controller node: wake on each sensor sample, run the control law (inverse filter
//! included), answer with a command.
//!
//! Wake-up (realtime): the sample is due at the plant's next deadline, so the node sleeps
//! until just before it, spins a bounded window, then blocks on the iceoryx2 listener (the
//! hybrid of `wake`). Estimator coefficients are applied at the sample boundary named by
//! their `effective_seq`, never in the middle of a period; a slow or dead estimator only
//! means the previous coefficients stay in use.

use crate::{write_report, NodeArgs};
use anyhow::{anyhow, bail, Result};
use controllers::Observation;
use hysteron_base::clock::now_ns;
use hysteron_base::rt::{self, RtRequest};
use hysteron_base::samples::{
    sensor_flags, ActuatorCommand, ParameterUpdate, Sample, SensorSample,
};
use hysteron_base::transport::{events, Endpoint, Role};
use hysteron_base::wake::{wait_for, Waited};
use hysteron_config::RunConfig;
use serde::{Deserialize, Serialize};

/// What the controller counted.
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct ControllerNodeCounters {
    /// Sensor samples answered.
    pub commands_sent: u64,
    /// Samples skipped because a newer one was already there (realtime, after a stall).
    pub samples_skipped: u64,
    /// Estimator updates applied.
    pub parameter_updates_applied: u64,
    /// Estimator updates the law rejected (wrong length, invalid values).
    pub parameter_updates_rejected: u64,
    /// Estimator updates dropped because the pending queue was full.
    pub parameter_updates_dropped: u64,
    /// Version of the coefficients in use at the end.
    pub parameter_version: u64,
}

/// Run the controller node.
pub fn run(cfg: &RunConfig, args: &NodeArgs) -> Result<()> {
    let g = &cfg.group;
    let mut law = controllers::build(&cfg.controller, g.period_s(), &cfg.reference)
        .map_err(|e| anyhow!("{e}"))?;
    let ep = Endpoint::new(&g.name, Role::Controller, args.instance)?;
    let qos = g.qos();
    let sensor_sub = ep
        .pubsub::<SensorSample>(&qos, false)?
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .map_err(|e| anyhow!("sensor subscriber: {e:?}"))?;
    let command_pub = ep
        .pubsub::<ActuatorCommand>(&qos, false)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("command publisher: {e:?}"))?;
    let params_sub = ep
        .pubsub::<ParameterUpdate>(&qos, false)?
        .subscriber_builder()
        .buffer_size(64)
        .create()
        .map_err(|e| anyhow!("parameter subscriber: {e:?}"))?;
    let sensor_ev = ep
        .event(events::SENSOR, false)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("sensor listener: {e:?}"))?;
    let command_ev = ep
        .event(events::COMMAND, false)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("command notifier: {e:?}"))?;
    let ready = ep
        .event(events::READY, false)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("ready notifier: {e:?}"))?;
    // Live swap (issue 8): state export/import, candidate gating; before the real-time set-up.
    let mut swap = crate::swap::controller::ControllerSide::new(&ep, cfg, &*law, args.instance)?;
    let rt_outcome = rt::apply(
        "controller",
        &RtRequest {
            core: g.cores.controller.core(),
            fifo_priority: g.scheduling.fifo_priority,
            mlockall: g.scheduling.mlockall,
        },
    );
    ready
        .notify_with_custom_event_id(iceoryx2::prelude::EventId::new(Role::Controller.ready_id()))
        .map_err(|e| anyhow!("ready: {e:?}"))?;
    swap.announce();

    let strategy = g.wake.strategy();
    let realtime = g.mode == hysteron_config::group::Mode::Realtime;
    let period_ns = g.period_ns();
    let mut counters = ControllerNodeCounters::default();
    let mut pending = crate::pending::PendingUpdates::new();
    let mut expected: Option<u64> = None;
    let mut parameter_version = 0u64;

    loop {
        let mut newest: Option<SensorSample> = None;
        let mut drained = 0u64;
        let mut err = None;
        let w = wait_for(strategy, &sensor_ev, expected, u64::MAX, || {
            loop {
                match sensor_sub.receive() {
                    Ok(Some(s)) => {
                        newest = Some(*s);
                        drained += 1;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        err = Some(e);
                        break;
                    }
                }
            }
            newest.is_some()
        });
        if let Some(e) = err {
            bail!("sensor receive: {e:?}");
        }
        if w == Waited::Stopped {
            break;
        }
        let Some(s) = newest else { continue };
        let taken_ns = now_ns();
        counters.samples_skipped += drained.saturating_sub(1);
        if !s.layout_ok() {
            bail!(
                "sensor sample with a foreign layout (hash {:016x}, expected {:016x}): the plant \
                 was built from another hysteron version; rebuild and restart the group",
                s.layout,
                SensorSample::LAYOUT_HASH
            );
        }

        // A swap candidate imports the running controller's state here (before the updates
        // due at this sample, which the exporter has not applied yet) or sits this one out.
        let gate = swap.gate(&mut *law, &s, &mut pending);
        if let crate::swap::controller::Gate::Answer {
            parameter_version: Some(v),
        } = gate
        {
            parameter_version = v;
        }

        // Estimator updates: queue them, apply those due at this sample boundary in order.
        let mut apply = |c: &[f64]| law.apply_parameters(c).is_ok();
        while let Ok(Some(p)) = params_sub.receive() {
            pending.receive(&p, s.seq, &mut parameter_version, &mut apply);
        }
        pending.apply_due(s.seq, &mut parameter_version, &mut apply);

        if gate == crate::swap::controller::Gate::Skip {
            if s.flags & sensor_flags::LAST != 0 {
                break;
            }
            continue;
        }
        let obs = Observation {
            seq: s.seq,
            t: s.t,
            r: s.r,
            y: s.y,
            ydot: s.ydot,
            u_measured: s.u_measured,
        };
        // a shadow candidate keeps the state to re-run this period on the applied command
        swap.before_step(&*law, &obs);
        let mut c = law.step(&obs);
        swap.after_step(&*law, &s, &mut c, parameter_version, &pending);
        let cmd = ActuatorCommand {
            seq: s.seq,
            v: c.v,
            u_d: c.u_d,
            ym: c.ym,
            sigma: c.sigma,
            received_ns: taken_ns,
            sent_ns: now_ns(),
            parameter_version,
            controller_id: args.instance,
            flags: 0,
            ..ActuatorCommand::new()
        };
        command_pub
            .loan_uninit()
            .map_err(|e| anyhow!("command loan: {e:?}"))?
            .write_payload(cmd)
            .send()
            .map_err(|e| anyhow!("command send: {e:?}"))?;
        let _ = command_ev.notify();
        counters.commands_sent += 1;
        // Realtime: the next sample is due one period after this one's deadline. Lockstep:
        // it comes as soon as the plant has integrated, so there is nothing to sleep for.
        if realtime {
            expected = Some(s.deadline_ns + period_ns);
        }
        if s.flags & sensor_flags::LAST != 0 {
            break;
        }
    }
    counters.parameter_version = parameter_version;
    counters.parameter_updates_applied = pending.applied;
    counters.parameter_updates_rejected = pending.rejected;
    counters.parameter_updates_dropped = pending.dropped;
    write_report(&args.out, "controller", args.instance, rt_outcome, counters)
}
