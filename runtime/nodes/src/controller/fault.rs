//! Injected controller faults (a test aid of live swaps): what a faulty candidate does to
//! each command it would publish. No I/O, no clock read, no allocation: the shell asks
//! [`CommandFault::answers`] before the law steps and [`CommandFault::deliver`] for each
//! command, and does what the answer says where it publishes.
//!
//! The fault comes from the candidate's environment ([`ENV_FAULT`], [`Fault::encode`]) and
//! is honoured only in a process started as a swap candidate, so a run's own controller
//! never carries one. From the `after_commands`-th command on (counted over the commands the
//! law computed, shadow ones included), every command is faulty; before, none is.
//!
//! ```
//! use hysteron_config::swap::{Fault, FaultKind};
//! use hysteron_nodes::controller::fault::{CommandFault, Delivery};
//! use hysteron_base::samples::ActuatorCommand;
//! let mut f = CommandFault::new(Fault::new(FaultKind::StaleSeq, 1), 1_000_000);
//! let mut c = ActuatorCommand { seq: 7, v: 1.0, received_ns: 50, ..ActuatorCommand::new() };
//! assert_eq!(f.deliver(&mut c), Delivery::Now { copies: 1 });
//! assert_eq!(c.seq, 7, "the first command is answered normally");
//! c.seq = 8;
//! f.deliver(&mut c);
//! assert_eq!(c.seq, 7, "then each answers the sample before its own");
//! ```

use hysteron_base::samples::ActuatorCommand;
use hysteron_config::swap::{Fault, FaultKind};

/// Environment of a candidate: the fault to inject ([`Fault::encode`]).
pub const ENV_FAULT: &str = "HYSTERON_SWAP_FAULT";

/// How the shell publishes one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Publish it `copies` times, now.
    Now {
        /// 1, or 2 for a duplicate.
        copies: u32,
    },
    /// Hold it until CLOCK_MONOTONIC `at_ns`, then publish it once (stamp `sent_ns` after).
    At {
        /// `received_ns + fraction·period`.
        at_ns: u64,
    },
}

/// The fault of one controller process and how many commands it has computed.
#[derive(Debug, Clone, Copy)]
pub struct CommandFault {
    fault: Fault,
    period_ns: u64,
    commands: u64,
}

impl CommandFault {
    /// `fault` in a loop of period `period_ns`.
    pub fn new(fault: Fault, period_ns: u64) -> Self {
        CommandFault {
            fault,
            period_ns,
            commands: 0,
        }
    }

    /// The fault in this process's environment, honoured only in a swap `candidate`; `None`
    /// when there is none or it does not decode.
    pub fn from_env(candidate: bool, period_ns: u64) -> Option<Self> {
        if !candidate {
            return None;
        }
        let f = Fault::decode(&std::env::var(ENV_FAULT).ok()?)?;
        Some(CommandFault::new(f, period_ns))
    }

    /// The fault.
    pub fn fault(&self) -> Fault {
        self.fault
    }

    /// The process must end before it announces itself.
    pub fn crashes_at_start(&self) -> bool {
        self.fault.kind == FaultKind::CrashAtStart
    }

    fn active(&self) -> bool {
        self.commands >= self.fault.after_commands
    }

    /// Whether the law steps and answers this sample at all: false once a stall has begun.
    pub fn answers(&self) -> bool {
        !(self.fault.kind == FaultKind::Stall && self.active())
    }

    /// A command the law computed: change it as the fault says and tell how to publish it.
    pub fn deliver(&mut self, cmd: &mut ActuatorCommand) -> Delivery {
        let active = self.active();
        self.commands += 1;
        if !active {
            return Delivery::Now { copies: 1 };
        }
        match self.fault.kind {
            FaultKind::Nan => cmd.v = f64::NAN,
            FaultKind::Inf => cmd.v = f64::INFINITY,
            FaultKind::StaleSeq => cmd.seq = cmd.seq.saturating_sub(1),
            FaultKind::Duplicate => return Delivery::Now { copies: 2 },
            FaultKind::Late => {
                let hold = (self.fault.late_fraction() * self.period_ns as f64) as u64;
                return Delivery::At {
                    at_ns: cmd.received_ns + hold,
                };
            }
            FaultKind::Stall | FaultKind::CrashAtStart => {}
        }
        Delivery::Now { copies: 1 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u64) -> ActuatorCommand {
        ActuatorCommand {
            seq,
            v: 2.0,
            received_ns: 1_000,
            ..ActuatorCommand::new()
        }
    }

    /// What command 10 (`v` = 2) looks like once the fault of `kind` is active.
    fn faulty(kind: FaultKind, c: &ActuatorCommand, d: Delivery) -> bool {
        let once = d == Delivery::Now { copies: 1 };
        match kind {
            FaultKind::Nan => c.v.is_nan() && once,
            FaultKind::Inf => c.v == f64::INFINITY && once,
            FaultKind::StaleSeq => c.seq == 9 && c.v == 2.0 && once,
            FaultKind::Duplicate => c.v == 2.0 && d == Delivery::Now { copies: 2 },
            FaultKind::Late => c.v == 2.0 && d == Delivery::At { at_ns: 601_000 },
            FaultKind::Stall | FaultKind::CrashAtStart => unreachable!(),
        }
    }

    #[test]
    fn each_kind_changes_the_commands_from_the_nth_on() {
        let after = 2;
        for kind in [
            FaultKind::Nan,
            FaultKind::Inf,
            FaultKind::StaleSeq,
            FaultKind::Duplicate,
            FaultKind::Late,
        ] {
            let mut f = CommandFault::new(Fault::new(kind, after), 1_000_000);
            for seq in 0..after {
                let mut c = cmd(seq);
                assert!(f.answers());
                assert_eq!(f.deliver(&mut c), Delivery::Now { copies: 1 }, "{kind:?}");
                assert_eq!((c.seq, c.v), (seq, 2.0), "{kind:?}");
            }
            for _ in 0..3 {
                let mut c = cmd(10);
                assert!(f.answers(), "{kind:?}");
                let d = f.deliver(&mut c);
                assert!(faulty(kind, &c, d), "{kind:?}: {c:?} {d:?}");
            }
        }
    }

    #[test]
    fn a_stall_stops_answering_and_a_late_fraction_is_honoured() {
        let mut f = CommandFault::new(Fault::new(FaultKind::Stall, 1), 1_000_000);
        assert!(f.answers());
        assert_eq!(f.deliver(&mut cmd(0)), Delivery::Now { copies: 1 });
        assert!(!f.answers());
        assert!(!f.answers(), "for good");
        let late = Fault {
            fraction: Some(0.25),
            ..Fault::new(FaultKind::Late, 0)
        };
        let mut f = CommandFault::new(late, 2_000_000);
        assert_eq!(f.deliver(&mut cmd(0)), Delivery::At { at_ns: 501_000 });
        assert!(CommandFault::new(Fault::new(FaultKind::CrashAtStart, 0), 1).crashes_at_start());
    }
}
