//! The plant's ports of the loop: sensor sample and trace row out, commands and estimator
//! updates in, and the two waits of a period (the command, the estimator's acknowledgement).

use super::CommandArbiter;
use crate::ports::{listener, notifier, publisher, subscriber};
use crate::{NodeError, PortResult};
use hysteron_base::clock::now_ns;
use hysteron_base::samples::{ActuatorCommand, ParameterUpdate, Sample, SensorSample, TraceRow};
use hysteron_base::transport::{events, Endpoint, Svc};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, notifier::Notifier};
use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};

/// The plant's loop ports and how long it waits on them.
pub(crate) struct PlantPorts {
    sensor_pub: Publisher<Svc, SensorSample, ()>,
    trace_pub: Publisher<Svc, TraceRow, ()>,
    command_sub: Subscriber<Svc, ActuatorCommand, ()>,
    params_sub: Subscriber<Svc, ParameterUpdate, ()>,
    sensor_ev: Notifier<Svc>,
    command_ev: Listener<Svc>,
    params_ev: Listener<Svc>,
    lockstep: bool,
    with_estimator: bool,
    window_ns: u64,
    lockstep_timeout_ns: u64,
    strategy: WakeStrategy,
}

impl PlantPorts {
    /// Open the group's loop services (created by the launcher).
    pub(crate) fn open(ep: &Endpoint, cfg: &RunConfig) -> Result<Self, NodeError> {
        let (g, qos) = (&cfg.group, cfg.group.qos());
        Ok(PlantPorts {
            sensor_pub: publisher(ep, &qos, "sensor publisher")?,
            trace_pub: publisher(ep, &qos, "trace publisher")?,
            command_sub: subscriber(ep, &qos, Some(8), "command subscriber")?,
            params_sub: subscriber(ep, &qos, Some(64), "parameter subscriber")?,
            sensor_ev: notifier(ep, events::SENSOR, "sensor notifier")?,
            command_ev: listener(ep, events::COMMAND, "command listener")?,
            params_ev: listener(ep, events::PARAMETERS, "parameter listener")?,
            lockstep: g.mode == Mode::Lockstep,
            with_estimator: cfg.estimator_enabled(),
            window_ns: (g.period_ns() as f64 * g.command_window) as u64,
            lockstep_timeout_ns: (g.lockstep_timeout_s * 1e9) as u64,
            // The plant knows when the command is due (right after its own publish), so the
            // hybrid wait spins at once and blocks after the spin window (an `auto` spin: the
            // controller's start value, up to half a period, which the command window bounds).
            strategy: match g.wake.strategy(g.period_ns()) {
                WakeStrategy::Hybrid { spin_ns, .. } => WakeStrategy::Hybrid {
                    lead_ns: 0,
                    spin_ns,
                },
                s => s,
            },
        })
    }

    /// Publish sensor sample `s` and wake the controllers.
    pub(crate) fn publish_sample(&self, s: SensorSample) -> Result<(), NodeError> {
        self.sensor_pub
            .loan_uninit()
            .port("sensor loan")?
            .write_payload(s)
            .send()
            .port("sensor send")?;
        let _ = self.sensor_ev.notify();
        Ok(())
    }

    /// Publish a trace row for the recorder.
    pub(crate) fn publish_row(&self, row: TraceRow) -> Result<(), NodeError> {
        self.trace_pub
            .loan_uninit()
            .port("trace loan")?
            .write_payload(row)
            .send()
            .port("trace send")?;
        Ok(())
    }

    /// Offer every command that arrives to `arbiter` until it is settled, the window
    /// (realtime: from the sample's stamp) or the lockstep timeout passes, or a stop comes.
    pub(crate) fn wait_command(
        &self,
        arbiter: &mut CommandArbiter,
        stamp_ns: u64,
    ) -> Result<Waited, NodeError> {
        let give_up = if self.lockstep {
            now_ns() + self.lockstep_timeout_ns
        } else {
            // The window opens when the sample is out: a plant that woke late is a timer
            // overrun (counted and recorded as such), not a command that missed its period.
            stamp_ns + self.window_ns
        };
        let sub = &self.command_sub;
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

    /// Realtime: it is now more than half a window past the window of the sample stamped
    /// `stamp_ns`, so a wait for it that timed out was overslept (the plant itself stalled).
    pub(crate) fn past_window(&self, stamp_ns: u64) -> bool {
        !self.lockstep && now_ns() > stamp_ns + self.window_ns + self.window_ns / 2
    }

    /// Lockstep with an estimator: wait until it has acknowledged period k; true when that
    /// timed out (the caller counts it). Otherwise drop its updates: the plant does not use
    /// the coefficients.
    pub(crate) fn wait_estimator(&self, k: u64, stopped: bool) -> bool {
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
            w == Waited::TimedOut
        } else {
            while let Ok(Some(_)) = self.params_sub.receive() {}
            false
        }
    }
}
