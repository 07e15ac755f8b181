//! A control law in another program (`controller.kind = "external"`), e.g. a Python
//! prototype on iceoryx2's Python package.
//!
//! The controller node stays the one that talks to the plant: it starts the program
//! (`controller.command`), sends it each period's observation ([`ExternalObservation`],
//! addressed to this instance) and turns its answer ([`ExternalAnswer`]) into the command. So
//! every rule of the runtime applies to the program unchanged: the plant's deadline and miss
//! accounting, NaN rejection, the watchdog and restarts (the program dies with its node), the
//! live swap (the node warms up, shadows and blends for it; in shadow it forwards the applied
//! field with `TRACK`). The program sees the group through `HYSTERON_GROUP`,
//! `HYSTERON_INSTANCE`, `HYSTERON_RATE_HZ` and `HYSTERON_MODE`, and says it is connected with
//! a `HELLO` answer; `examples/python/hysteron_external.py` is such a program's loop.
//!
//! Contract of [`ControlLaw::step`] here: one observation out, then wait for the answer to
//! that sequence — at most [`ANSWER_PERIODS`] periods in realtime (a late answer still goes
//! out, and the plant counts the miss it caused), [`LOCKSTEP_ANSWER_TIMEOUT`] in lockstep.
//! Without an answer the law reports [`ControlLaw::answered`] false and the node sends no
//! command for the period, which the plant counts as a miss (during a live swap, a miss of
//! the candidate, not an invalid command); a program that has exited ends the node with its
//! exit status, so the launcher's restart policy applies. The
//! wait is the one wait of `wake` (a `ppoll` on the answer event), the only syscalls the
//! period adds.

use crate::ports::{listener, notifier, publisher, subscriber};
use crate::NodeError;
use controllers::{Applied, Command, ControlLaw, ControllerKind, Observation};
use controllers::{ParamUpdateError, StateError};
use hysteron_base::clock::now_ns;
use hysteron_base::samples::{
    answer_flags, observation_flags, ExternalAnswer, ExternalObservation, Sample,
};
use hysteron_base::transport::{events, Endpoint, Svc};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, notifier::Notifier};
use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};
use std::os::unix::process::CommandExt;
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Realtime: how many periods the node waits for an answer before it gives the period up.
pub const ANSWER_PERIODS: u64 = 2;
/// Lockstep: how long the node waits for an answer (there is no deadline, only a dead peer).
pub const LOCKSTEP_ANSWER_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a starting program may take to say `HELLO` (an interpreter importing iceoryx2).
pub const HELLO_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a program may take to exit after the last observation.
const EXIT_GRACE: Duration = Duration::from_secs(2);

/// What the external law counted, for the node report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ExternalCounters {
    /// Observations answered in time for `step`.
    pub answered: u64,
    /// Periods given up without an answer.
    pub unanswered: u64,
    /// Answers to another sequence or with a foreign layout, dropped.
    pub dropped: u64,
}

/// The node's side of an external law: its ports and the program.
pub struct ExternalLaw {
    observations: Publisher<Svc, ExternalObservation, ()>,
    observation_ev: Notifier<Svc>,
    answers: Subscriber<Svc, ExternalAnswer, ()>,
    answer_ev: Listener<Svc>,
    program: Child,
    command_line: String,
    instance: u32,
    period_s: f64,
    answer_timeout_ns: u64,
    last: Command,
    answered: bool,
    counters: Arc<SharedCounters>,
}

/// The counters, shared with the shell that reports them (the law itself is behind
/// `Box<dyn ControlLaw>`); relaxed atomics, written by the one controller thread.
#[derive(Debug, Default)]
pub struct SharedCounters {
    answered: AtomicU64,
    unanswered: AtomicU64,
    dropped: AtomicU64,
}

impl SharedCounters {
    /// A copy of what was counted.
    pub fn get(&self) -> ExternalCounters {
        ExternalCounters {
            answered: self.answered.load(Ordering::Relaxed),
            unanswered: self.unanswered.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}

impl ExternalLaw {
    /// Open the external services, start `controller.command` and wait for its `HELLO`.
    pub fn start(ep: &Endpoint, cfg: &RunConfig, instance: u32) -> Result<Self, NodeError> {
        let qos = cfg.group.qos();
        let command = &cfg.controller.command;
        let command_line = command.join(" ");
        let fail = |detail: String| NodeError::External {
            command: command_line.clone(),
            detail,
        };
        let (program, args) = command
            .split_first()
            .ok_or_else(|| fail("controller.command is empty".into()))?;
        let mut law = ExternalLaw {
            observations: publisher(ep, &qos, "external observation publisher")?,
            observation_ev: notifier(ep, events::EXTERNAL_OBSERVATION, "observation notifier")?,
            answers: subscriber(ep, &qos, Some(8), "external answer subscriber")?,
            answer_ev: listener(ep, events::EXTERNAL_ANSWER, "answer listener")?,
            program: {
                let mut c = std::process::Command::new(program);
                c.args(args)
                    .env("HYSTERON_GROUP", &ep.group)
                    .env("HYSTERON_INSTANCE", instance.to_string())
                    .env("HYSTERON_RATE_HZ", cfg.group.rate_hz.to_string())
                    .env("HYSTERON_MODE", cfg.group.mode.name())
                    .stdin(Stdio::null());
                // SAFETY: prctl is async-signal-safe; the closure allocates nothing.
                unsafe {
                    c.pre_exec(|| {
                        // The program dies with its node, also when the watchdog SIGKILLs it.
                        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                        Ok(())
                    });
                }
                c.spawn().map_err(|e| {
                    fail(format!(
                        "cannot start `{program}`: {e}; check controller.command (a program \
                         on PATH, or a path relative to where `hysteron up` runs)"
                    ))
                })?
            },
            command_line: command_line.clone(),
            instance,
            period_s: cfg.group.period_s(),
            answer_timeout_ns: match cfg.group.mode {
                Mode::Realtime => ANSWER_PERIODS * cfg.group.period_ns(),
                Mode::Lockstep => LOCKSTEP_ANSWER_TIMEOUT.as_nanos() as u64,
            },
            last: Command {
                v: 0.0,
                u_d: f64::NAN,
                ym: f64::NAN,
                sigma: f64::NAN,
            },
            answered: true,
            counters: Arc::default(),
        };
        law.await_hello()?;
        Ok(law)
    }

    fn await_hello(&mut self) -> Result<(), NodeError> {
        let give_up = now_ns() + HELLO_TIMEOUT.as_nanos() as u64;
        let instance = self.instance;
        loop {
            let mut hello = false;
            let answers = &self.answers;
            let step_end = (now_ns() + 50_000_000).min(give_up);
            let w = wait_for(WakeStrategy::Event, &self.answer_ev, None, step_end, || {
                while let Ok(Some(a)) = answers.receive() {
                    hello |= a.layout_ok()
                        && a.instance == instance
                        && a.flags & answer_flags::HELLO != 0;
                }
                hello
            });
            if hello {
                return Ok(());
            }
            if w == Waited::Stopped {
                return Err(self.failure("stopped before the program said HELLO".into()));
            }
            if let Some(status) = self.exited() {
                return Err(self.failure(format!(
                    "the program exited ({status}) before it said HELLO; its output is in \
                     this node's log"
                )));
            }
            if now_ns() >= give_up {
                return Err(self.failure(format!(
                    "no HELLO within {} s: the program must open the group's \
                     external_answer service and send an ExternalAnswer with flags = HELLO \
                     and instance = $HYSTERON_INSTANCE (see examples/python)",
                    HELLO_TIMEOUT.as_secs()
                )));
            }
        }
    }

    fn failure(&self, detail: String) -> NodeError {
        NodeError::External {
            command: self.command_line.clone(),
            detail,
        }
    }

    fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.program.try_wait().ok().flatten()
    }

    /// The law's counters, to read after the run (the law itself moves into the period).
    pub fn counters(&self) -> Arc<SharedCounters> {
        Arc::clone(&self.counters)
    }

    fn send(&self, obs: &Observation, flags: u32, applied_v: f64) {
        let sample = ExternalObservation {
            layout: ExternalObservation::LAYOUT_HASH,
            seq: obs.seq,
            instance: self.instance,
            flags,
            t: obs.t,
            r: obs.r,
            y: obs.y,
            ydot: obs.ydot,
            u_measured: obs.u_measured,
            applied_v,
            period_s: self.period_s,
        };
        // A full or vanished subscriber only costs this observation: the answer's absence is
        // what the period reports.
        if let Ok(s) = self.observations.loan_uninit() {
            let _ = s.write_payload(sample).send();
        }
        let _ = self.observation_ev.notify();
    }
}

impl ControlLaw for ExternalLaw {
    fn kind(&self) -> ControllerKind {
        ControllerKind::External
    }

    fn step(&mut self, obs: &Observation) -> Command {
        if !(obs.r.is_finite() && obs.y.is_finite() && obs.ydot.is_finite()) {
            return self.last;
        }
        self.send(obs, 0, f64::NAN);
        let (seq, instance) = (obs.seq, self.instance);
        let mut answer = None;
        let mut dropped = 0;
        let answers = &self.answers;
        let give_up = now_ns() + self.answer_timeout_ns;
        wait_for(WakeStrategy::Event, &self.answer_ev, None, give_up, || {
            while let Ok(Some(a)) = answers.receive() {
                if a.layout_ok() && a.instance == instance && a.seq == seq {
                    answer = Some(*a);
                } else if a.instance == instance && a.flags & answer_flags::HELLO == 0 {
                    dropped += 1;
                }
            }
            answer.is_some()
        });
        self.counters.dropped.fetch_add(dropped, Ordering::Relaxed);
        self.answered = answer.is_some();
        match answer {
            Some(a) => {
                self.counters.answered.fetch_add(1, Ordering::Relaxed);
                self.last = Command {
                    v: a.v,
                    u_d: a.u_d,
                    ym: a.ym,
                    sigma: a.sigma,
                };
                self.last
            }
            None => {
                self.counters.unanswered.fetch_add(1, Ordering::Relaxed);
                if let Some(status) = self.exited() {
                    // A dead program never answers again: end the node, so the launcher's
                    // restart policy starts both anew.
                    eprintln!(
                        "hysteron node controller: external controller `{}` exited ({status}); \
                         the node exits so the launcher can restart it",
                        self.command_line
                    );
                    std::process::exit(1);
                }
                // Not a command of this law: the period sends none (`answered`).
                self.last
            }
        }
    }

    fn answered(&self) -> bool {
        self.answered
    }

    fn track(&mut self, obs: &Observation, applied: &Applied) {
        self.last = Command {
            v: applied.v,
            u_d: applied.u_d,
            ym: f64::NAN,
            sigma: f64::NAN,
        };
        self.send(obs, observation_flags::TRACK, applied.v);
    }

    /// The program keeps its own state; a reset is its business (nothing is sent).
    fn reset(&mut self) {}

    fn state_len(&self) -> usize {
        0
    }

    fn export_state(&self, _out: &mut [f64]) {}

    fn import_state(&mut self, state: &[f64]) -> Result<(), StateError> {
        if state.is_empty() {
            Ok(())
        } else {
            Err(StateError::Length {
                kind: ControllerKind::External,
                expected: 0,
                got: state.len(),
            })
        }
    }

    fn apply_parameters(&mut self, _coefficients: &[f64]) -> Result<(), ParamUpdateError> {
        Err(ParamUpdateError::NoModel(ControllerKind::External))
    }
}

impl Drop for ExternalLaw {
    /// Tell the program the run is over, give it [`EXIT_GRACE`] to exit, then end it.
    fn drop(&mut self) {
        let last = Observation {
            seq: u64::MAX,
            t: f64::NAN,
            r: f64::NAN,
            y: f64::NAN,
            ydot: f64::NAN,
            u_measured: f64::NAN,
        };
        self.send(&last, observation_flags::LAST, f64::NAN);
        let deadline = std::time::Instant::now() + EXIT_GRACE;
        while std::time::Instant::now() < deadline {
            if self.exited().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.program.kill();
        let _ = self.program.wait();
    }
}
