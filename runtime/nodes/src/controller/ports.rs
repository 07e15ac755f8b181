//! The controller's ports of the loop: sensor samples and estimator updates in, commands out,
//! and its one wait (for the next sample).

use super::{ControllerPeriod, Delivery};
use crate::ports::{listener, notifier, publisher, subscriber};
use crate::{NodeError, PortResult};
use controllers::ControlLaw;
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::samples::{ActuatorCommand, ParameterUpdate, SensorSample};
use hysteron_base::transport::{events, Endpoint, Svc};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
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
    strategy: WakeStrategy,
}

impl ControllerPorts {
    /// Open the group's loop services (created by the launcher).
    pub(crate) fn open(ep: &Endpoint, cfg: &RunConfig) -> Result<Self, NodeError> {
        let qos = cfg.group.qos();
        Ok(ControllerPorts {
            sensor_sub: subscriber(ep, &qos, Some(4), "sensor subscriber")?,
            command_pub: publisher(ep, &qos, "command publisher")?,
            params_sub: subscriber(ep, &qos, Some(64), "parameter subscriber")?,
            sensor_ev: listener(ep, events::SENSOR, "sensor listener")?,
            command_ev: notifier(ep, events::COMMAND, "command notifier")?,
            strategy: cfg.group.wake.strategy(),
        })
    }

    /// Wait for the next sensor sample (due at `expected`, when known); the newest of those
    /// received at once and how many there were. `None`: a stop was requested.
    pub(crate) fn receive(
        &self,
        expected: Option<u64>,
    ) -> Result<Option<(SensorSample, u64)>, NodeError> {
        let sub = &self.sensor_sub;
        loop {
            let (mut newest, mut drained, mut err) = (None, 0u64, None);
            let w = wait_for(self.strategy, &self.sensor_ev, expected, u64::MAX, || {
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
            if let Some(e) = err {
                return Err(e).port("sensor receive");
            }
            if w == Waited::Stopped {
                return Ok(None);
            }
            if let Some(s) = newest {
                return Ok(Some((s, drained)));
            }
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
