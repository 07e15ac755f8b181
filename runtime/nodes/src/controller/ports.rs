//! The controller's ports of the loop: sensor samples and estimator updates in, commands out,
//! and its one wait (for the next sample).

use super::{ControllerPeriod, Delivery};
use crate::ports::{listener, notifier, publisher, subscriber};
use crate::{NodeError, PortResult};
use controllers::ControlLaw;
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::samples::{ActuatorCommand, ParameterUpdate, SensorSample};
use hysteron_base::transport::{events, Endpoint, Svc};
use hysteron_base::wake::auto::{AutoWake, WakeReport};
use hysteron_base::wake::{wait_observed, Waited, WakeStrategy};
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, notifier::Notifier};
use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};

/// The controller's loop ports and how it waits on them.
pub(crate) struct ControllerPorts {
    sensor_sub: Subscriber<Svc, SensorSample, ()>,
    command_pub: Publisher<Svc, ActuatorCommand, ()>,
    params_sub: Subscriber<Svc, ParameterUpdate, ()>,
    sensor_ev: Listener<Svc>,
    command_ev: Notifier<Svc>,
    wake: Wake,
}

/// How the controller waits for its sample.
enum Wake {
    /// Hybrid: lead and spin sized by [`AutoWake`] from the arrivals (`auto`), or as configured
    /// (then only measured, for the report).
    Hybrid(Box<AutoWake>),
    /// Event or busy: nothing to size.
    Other(WakeStrategy),
}

impl ControllerPorts {
    /// Open the group's loop services (created by the launcher).
    pub(crate) fn open(ep: &Endpoint, cfg: &RunConfig) -> Result<Self, NodeError> {
        let (g, qos) = (&cfg.group, cfg.group.qos());
        let wake = match g.wake.strategy(g.period_ns()) {
            WakeStrategy::Hybrid { .. } => Wake::Hybrid(Box::new(AutoWake::new(
                g.period_ns(),
                g.wake.lead_us.fixed_ns(),
                g.wake.spin_us.fixed_ns(),
            ))),
            other => Wake::Other(other),
        };
        Ok(ControllerPorts {
            sensor_sub: subscriber(ep, &qos, Some(4), "sensor subscriber")?,
            command_pub: publisher(ep, &qos, "command publisher")?,
            params_sub: subscriber(ep, &qos, Some(64), "parameter subscriber")?,
            sensor_ev: listener(ep, events::SENSOR, "sensor listener")?,
            command_ev: notifier(ep, events::COMMAND, "command notifier")?,
            wake,
        })
    }

    /// Wait for the next sensor sample (due at the plant's deadline `due`, when known); the
    /// newest of those received at once, how many there were and when it was taken (the clock
    /// right after the wait). `None`: a stop was requested. A hybrid wait is planned from, and
    /// its outcome fed to, the [`AutoWake`]: no clock read or syscall beyond the wait's own.
    pub(crate) fn receive(
        &mut self,
        due: Option<u64>,
    ) -> Result<Option<(SensorSample, u64, u64)>, NodeError> {
        let sub = &self.sensor_sub;
        loop {
            let (strategy, expected) = match (&self.wake, due) {
                (Wake::Hybrid(a), Some(d)) => {
                    let (e, s) = a.plan(d);
                    (s, Some(e))
                }
                (Wake::Hybrid(a), None) => (a.unplanned(), None),
                (Wake::Other(s), d) => (*s, d),
            };
            let (mut newest, mut drained, mut err) = (None, 0u64, None);
            let (w, trace) = wait_observed(strategy, &self.sensor_ev, expected, u64::MAX, || {
                loop {
                    match sub.receive() {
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
            let taken_ns = now_ns();
            if let Some(e) = err {
                return Err(e).port("sensor receive");
            }
            if w == Waited::Stopped {
                return Ok(None);
            }
            if let Some(s) = newest {
                if let (Wake::Hybrid(a), Some(d)) = (&mut self.wake, due) {
                    a.observe(d, s.deadline_ns, s.stamp_ns, trace, taken_ns);
                }
                return Ok(Some((s, drained, taken_ns)));
            }
        }
    }

    /// What the hybrid wake-up was sized to and saw (`None` for event or busy).
    pub(crate) fn wake_report(&self) -> Option<WakeReport> {
        match &self.wake {
            Wake::Hybrid(a) => Some(a.report()),
            Wake::Other(_) => None,
        }
    }

    /// Offer every estimator update that arrived to the period.
    pub(crate) fn offer_updates<L>(&self, period: &mut ControllerPeriod<L>)
    where
        L: std::ops::DerefMut,
        L::Target: ControlLaw,
    {
        while let Ok(Some(p)) = self.params_sub.receive() {
            period.offer_update(&p);
        }
    }

    /// Publish `cmd` (stamped when it leaves) as `delivery` says: once, unless a fault holds it
    /// back (an absolute clock sleep, not a tick-rounded wait) or sends it twice.
    pub(crate) fn publish(
        &self,
        mut cmd: ActuatorCommand,
        delivery: Delivery,
    ) -> Result<(), NodeError> {
        let copies = match delivery {
            Delivery::Now { copies } => copies,
            Delivery::At { at_ns } => {
                sleep_until(at_ns);
                1
            }
        };
        for _ in 0..copies {
            cmd.sent_ns = now_ns();
            self.command_pub
                .loan_uninit()
                .port("command loan")?
                .write_payload(cmd)
                .send()
                .port("command send")?;
            let _ = self.command_ev.notify();
        }
        Ok(())
    }
}
