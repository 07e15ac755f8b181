//! The controller node: wake on each sensor sample, run [`ControllerPeriod`] (the control law,
//! inverse filter included), answer with a command.
//!
//! Wake-up (realtime): the sample is due at the plant's next deadline, so the node sleeps
//! until just before it, spins a bounded window, then blocks on the iceoryx2 listener (the
//! hybrid of `wake`). With `group.wake.lead_us` / `spin_us` = `"auto"` (the default) the lead
//! and the spin are sized from the arrivals the node measures (`wake::auto`), and its report
//! says what they were sized to and where the samples were found. Estimator coefficients are applied at the sample boundary named by
//! their `effective_seq`, never in the middle of a period; a slow or dead estimator only
//! means the previous coefficients stay in use.
//!
//! The swap side ([`ControllerSwap`]) gets the swap messages and chunks before the period and
//! sends what it has to say after the step, before the command. A swap candidate may carry
//! an injected fault ([`fault`]); the shell applies it where it
//! publishes, so the period and the swap side know nothing of it.

pub mod external;
pub mod fault;
pub mod period;
mod ports;

pub use fault::{CommandFault, Delivery};
pub use period::{ControllerNodeCounters, ControllerPeriod, Gate, NoSwap, SwapGate};

use crate::swap::controller::{ControllerSwap, SwapPorts};
use crate::{NodeArgs, NodeError, Shell};
use controllers::{ControlLaw, ControllerKind};
use hysteron_base::rt::RtRequest;
use hysteron_base::samples::sensor_flags;
use hysteron_base::transport::{Endpoint, Role};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use ports::ControllerPorts;
use std::sync::Arc;

/// The controller process: its ports and swap side around its period.
pub(crate) struct ControllerShell {
    period: ControllerPeriod<Box<dyn ControlLaw>>,
    swap: ControllerSwap,
    swap_ports: SwapPorts,
    fault: Option<CommandFault>,
    ports: ControllerPorts,
    realtime: bool,
    period_ns: u64,
    external: Option<Arc<external::SharedCounters>>,
}

impl Shell for ControllerShell {
    const ROLE: Role = Role::Controller;
    type Counters = ControllerNodeCounters;

    fn open(ep: &Endpoint, cfg: &RunConfig, args: &NodeArgs) -> Result<Self, NodeError> {
        let g = &cfg.group;
        let ports = ControllerPorts::open(ep, cfg)?;
        let (law, external): (Box<dyn ControlLaw>, _) = match cfg.controller.kind {
            ControllerKind::External => {
                let law = external::ExternalLaw::start(ep, cfg, args.instance)?;
                let counters = law.counters();
                (Box::new(law), Some(counters))
            }
            _ => (
                controllers::build(&cfg.controller, g.period_s(), &cfg.reference)?,
                None,
            ),
        };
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
            ports,
            realtime: g.mode == Mode::Realtime,
            period_ns: g.period_ns(),
            external,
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
        while let Some((s, drained, received_ns)) = self.ports.receive(expected)? {
            self.swap_ports.receive(&mut self.swap);
            self.period
                .begin(&s, drained, received_ns, &mut self.swap)?;
            self.ports.offer_updates(&mut self.period);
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
                self.ports.publish(cmd, delivery)?;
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
        let mut counters = self.period.report();
        counters.wake = self.ports.wake_report();
        counters.external = self.external.as_ref().map(|c| c.get());
        Ok(Some(counters))
    }
}
