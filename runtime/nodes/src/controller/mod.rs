//! The controller node: wake on each sensor sample, run [`ControllerPeriod`] (the control law,
//! inverse filter included), answer with a command.
//!
//! Wake-up (realtime): the sample is due at the plant's next deadline, so the node sleeps
//! until just before it, spins a bounded window, then blocks on the iceoryx2 listener (the
//! hybrid of `wake`). Estimator coefficients are applied at the sample boundary named by
//! their `effective_seq`, never in the middle of a period; a slow or dead estimator only
//! means the previous coefficients stay in use.
//!
//! The swap side ([`ControllerSwap`]) gets the swap messages and chunks before the period and
//! sends what it has to say after the step, before the command. A swap candidate may carry
//! an injected fault ([`fault`]); the shell applies it where it
//! publishes, so the period and the swap side know nothing of it.

pub mod fault;
pub mod period;

pub use fault::{CommandFault, Delivery};
pub use period::{ControllerPeriod, Gate, NoSwap, SwapGate};

use crate::ports::{listener, notifier, publisher, subscriber};
use crate::swap::controller::{ControllerSwap, SwapPorts};
use crate::{NodeArgs, NodeError, PortResult, Shell};
use controllers::ControlLaw;
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::rt::RtRequest;
use hysteron_base::samples::{sensor_flags, ActuatorCommand, ParameterUpdate, SensorSample};
use hysteron_base::transport::{events, Endpoint, Role, Svc};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, notifier::Notifier};
use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};
use serde::{Deserialize, Serialize};

/// What the controller counted.
#[derive(Debug, Default, Clone, Copy, Serialize, Deserialize)]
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

/// The controller process: its ports and swap side around its period.
pub(crate) struct ControllerShell {
    period: ControllerPeriod<Box<dyn ControlLaw>>,
    swap: ControllerSwap,
    swap_ports: SwapPorts,
    fault: Option<CommandFault>,
    sensor_sub: Subscriber<Svc, SensorSample, ()>,
    command_pub: Publisher<Svc, ActuatorCommand, ()>,
    params_sub: Subscriber<Svc, ParameterUpdate, ()>,
    sensor_ev: Listener<Svc>,
    command_ev: Notifier<Svc>,
    strategy: WakeStrategy,
    realtime: bool,
    period_ns: u64,
}

impl Shell for ControllerShell {
    const ROLE: Role = Role::Controller;
    type Counters = ControllerNodeCounters;

    fn open(ep: &Endpoint, cfg: &RunConfig, args: &NodeArgs) -> Result<Self, NodeError> {
        let (g, qos) = (&cfg.group, cfg.group.qos());
        let law = controllers::build(&cfg.controller, g.period_s(), &cfg.reference)?;
        let sensor_sub = subscriber(ep, &qos, Some(4), "sensor subscriber")?;
        let command_pub = publisher(ep, &qos, "command publisher")?;
        let params_sub = subscriber(ep, &qos, Some(64), "parameter subscriber")?;
        let sensor_ev = listener(ep, events::SENSOR, "sensor listener")?;
        let command_ev = notifier(ep, events::COMMAND, "command notifier")?;
        // State export/import and candidate gating; before the real-time set-up.
        let (swap_ports, swap) = SwapPorts::open(ep, cfg, &*law, args.instance)?;
        let fault = CommandFault::from_env(swap.is_candidate(), g.period_ns());
        if fault.is_some_and(|f| f.crashes_at_start()) {
            eprintln!("hysteron node controller: injected fault crash_at_start (swap test aid)");
            std::process::abort();
        }
        Ok(ControllerShell {
            period: ControllerPeriod::new(law, args.instance),
            swap,
            swap_ports,
            fault,
            sensor_sub,
            command_pub,
            params_sub,
            sensor_ev,
            command_ev,
            strategy: g.wake.strategy(),
            realtime: g.mode == Mode::Realtime,
            period_ns: g.period_ns(),
        })
    }

    fn rt_request(cfg: &RunConfig) -> RtRequest {
        RtRequest {
            core: cfg.group.cores.controller.core(),
            fifo_priority: cfg.group.scheduling.fifo_priority,
            mlockall: cfg.group.scheduling.mlockall,
        }
    }

    fn run(&mut self) -> Result<Option<ControllerNodeCounters>, NodeError> {
        self.swap.announce();
        self.swap_ports.send(&mut self.swap);
        let mut expected: Option<u64> = None;
        while let Some((s, drained)) = self.receive(expected)? {
            let received_ns = now_ns();
            self.swap_ports.receive(&mut self.swap);
            self.period
                .begin(&s, drained, received_ns, &mut self.swap)?;
            while let Ok(Some(p)) = self.params_sub.receive() {
                self.period.offer_update(&p);
            }
            if self.fault.is_some_and(|f| !f.answers()) {
                self.period.withhold();
            }
            let command = self.period.step(&mut self.swap);
            // An exported state goes out before the command it was exported with.
            self.swap_ports.send(&mut self.swap);
            if let Some(mut cmd) = command {
                let delivery = match &mut self.fault {
                    Some(f) => f.deliver(&mut cmd),
                    None => Delivery::Now { copies: 1 },
                };
                self.publish(cmd, delivery)?;
                // Realtime: the next sample is due one period after this one's deadline.
                // Lockstep: it comes as soon as the plant has integrated, so there is nothing
                // to sleep for.
                if self.realtime {
                    expected = Some(s.deadline_ns + self.period_ns);
                }
            }
            if s.flags & sensor_flags::LAST != 0 {
                break;
            }
        }
        Ok(Some(self.period.report()))
    }
}

impl ControllerShell {
    /// Publish `cmd` (stamped when it leaves) as `delivery` says: once, unless a fault holds it
    /// back (an absolute clock sleep, not a tick-rounded wait) or sends it twice.
    fn publish(&mut self, mut cmd: ActuatorCommand, delivery: Delivery) -> Result<(), NodeError> {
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

    /// Wait for the next sensor sample (due at `expected`, when known); the newest of those
    /// received at once and how many there were. `None`: a stop was requested.
    fn receive(&mut self, expected: Option<u64>) -> Result<Option<(SensorSample, u64)>, NodeError> {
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
}
