//! The plant's side of a swap: which controller's command is applied, period by period.
//!
//! [`Switchboard`] is the pure state machine (no I/O, no allocation after construction), so
//! it is tested without processes; the plant's [`CommandArbiter`] owns it and calls it in the
//! order its period requires, and [`Handover`] carries its messages in and its events out
//! over the iceoryx2 swap services. Per period k:
//!
//! 1. [`Switchboard::begin_period`]`(k)`: when the candidate is ready, announce `BEGIN` at k
//!    (published before sample k, so both controllers see it when they take sample k). Before
//!    it, [`Handover::before_period`] takes the launcher's and the candidate's messages and,
//!    in lockstep, waits at a scheduled swap's sequence until its candidate is ready
//!    (deterministic begin).
//! 2. [`Switchboard::route`] for each command answering k: `true` = the command of the source
//!    in charge (the plant's usual path applies it), `false` = held here (the candidate before
//!    the switch, the old controller after it) or dropped (a retired controller).
//! 3. [`Switchboard::settled`] wraps the plant's "done waiting" condition: during a handover
//!    the plant waits (within the same window) for both commands.
//! 4. [`Switchboard::resolve`]: judge the candidate's command (valid, on time, and — same
//!    config, imported state — equal to the running one's to [`BUMPLESS_REL_TOL`] relative),
//!    switch at the sample boundary k+1 once it has warmed up, fall back to the old
//!    controller's command of the same period when the new one fails after the switch, and
//!    end the handover.
//!
//! [`CommandArbiter`]: crate::plant::CommandArbiter
//!
//! Periods that are the plant's own: a period the plant skipped after a stall of its own
//! ([`Switchboard::skip_period`] instead of `begin_period`: no sample went out, so no
//! controller could answer it), a period the whole loop missed (neither controller's
//! command came: the plant woke late, or the shared core was taken) and a period whose wait
//! the plant overslept ([`Switchboard::window_cut`]) say nothing about the candidate. Such a
//! period is a loop miss (`misses_during`) but neither a candidate miss nor a good period,
//! and it does not break "in a row": the candidate is abandoned after
//! `max_misses` misses in a row *of the periods it could answer*. No `BEGIN` is issued in a
//! skipped period (it must reach the controllers with its sample); the next period that runs
//! begins, and the switch, named by the first period the new command drove, is always a
//! period that ran.
//!
//! The loop therefore never lacks a valid command because of a swap: until confirmation the
//! old controller computes every period and its command is at hand.
//!
//! ```
//! use hysteron_nodes::swap::plant::{Plan, Switchboard};
//! let mut sb = Switchboard::new(false, &[]);
//! sb.prepare(Plan { swap_id: 1, from: 1, to: 2, import: false, expect_identical: false,
//!     at_seq: 0, index: 0, warm: 2, confirm: 2, max_misses: 3 });
//! sb.ready(1);
//! sb.begin_period(10, 0);
//! assert!(sb.in_handover());
//! ```

use crate::{NodeError, TransportResult};
use hysteron_base::clock::now_ns;
use hysteron_base::samples::{ActuatorCommand, Sample};
use hysteron_base::swap::channel::{self, MsgPub, MsgSub, Services};
use hysteron_base::swap::messages::{
    count, flags as mflags, value, MsgKind, Outcome, Reason, SwapMsg,
};
use hysteron_base::swap::trace_bits;
use hysteron_base::transport::Endpoint;
use hysteron_config::RunConfig;

/// Relative tolerance of "the command at the switch equals what the old controller would
/// have sent": a same-kind handover of an imported state must reproduce the running
/// controller's command to this, or it is abandoned before it drives.
pub const BUMPLESS_REL_TOL: f64 = 1e-9;
/// A lost state is asked for again at most this many times.
const MAX_BEGINS: u64 = 4;
/// Retired controller ids remembered (their commands are dropped).
const RETIRED: usize = 32;
/// Events one period can produce.
const EVENTS: usize = 4;

/// One handover as the launcher prepared it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// Launcher's swap number.
    pub swap_id: u32,
    /// Instance being replaced.
    pub from: u32,
    /// Instance taking over.
    pub to: u32,
    /// Same-kind: the old one exports its state after BEGIN's sample.
    pub import: bool,
    /// Identical configs: the candidate's commands must equal the old one's while it warms up.
    pub expect_identical: bool,
    /// First sequence the handover may begin at.
    pub at_seq: u64,
    /// Scheduled swap index + 1 (0: live).
    pub index: u32,
    /// Good periods before the switch.
    pub warm: u32,
    /// Good periods after the switch before the old one is stopped.
    pub confirm: u32,
    /// Deadlines in a row the candidate may miss.
    pub max_misses: u32,
}

impl Plan {
    /// From a `PREPARE` message.
    pub fn from_msg(m: &SwapMsg) -> Plan {
        Plan {
            swap_id: m.swap_id,
            from: m.from_id,
            to: m.to_id,
            import: m.flags & mflags::EXPORT != 0,
            expect_identical: m.flags & mflags::EXPECT_IDENTICAL != 0,
            at_seq: m.seq,
            index: m.index,
            warm: m.warm_periods.max(1),
            confirm: m.confirm_periods.max(1),
            max_misses: m.max_misses.max(1),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SlotState {
    Empty,
    Valid,
    Invalid,
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    state: SlotState,
    cmd: ActuatorCommand,
    taken_ns: u64,
}

impl Slot {
    fn empty() -> Self {
        Slot {
            state: SlotState::Empty,
            cmd: ActuatorCommand::new(),
            taken_ns: 0,
        }
    }
    fn filled(&self) -> bool {
        self.state != SlotState::Empty
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Idle,
    Prepared {
        ready: bool,
    },
    Warm {
        answer_from: u64,
        good: u32,
        in_row: u32,
        again: bool,
    },
    Confirm {
        good: u32,
        in_row: u32,
        drove: bool,
    },
}

/// Something the plant must tell the others.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// `BEGIN` at `seq`.
    Begin {
        /// Sequence.
        seq: u64,
    },
    /// The new controller drove for the first time at `seq`.
    Switched {
        /// Sequence.
        seq: u64,
    },
    /// The handover ended.
    Done {
        /// How it ended.
        outcome: Outcome,
        /// Why, when it was not confirmed.
        reason: Reason,
        /// The sequence the reason refers to.
        seq: u64,
        /// The value that explains it.
        value: f64,
    },
}

/// Figures of the current (or last) handover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Figures {
    /// First BEGIN.
    pub begin_seq: u64,
    /// BEGINs issued.
    pub begins: u64,
    /// First period the new controller drove.
    pub switch_seq: Option<u64>,
    /// Deadline (CLOCK_MONOTONIC ns) of that period.
    pub switch_deadline_ns: u64,
    /// |v_new − v_old| then.
    pub jump: f64,
    /// Relative to max(|v_new|, |v_old|).
    pub jump_rel: f64,
    /// Largest |v_new − v_old| during warm-up.
    pub warm_max_diff: f64,
    /// Periods without a valid applied command during the handover.
    pub misses_during: u64,
    /// Deadlines the candidate missed.
    pub candidate_misses: u64,
    /// Periods the old controller's command was applied after the switch.
    pub fallbacks: u64,
    /// Sequence the handover ended at.
    pub end_seq: u64,
}

impl Figures {
    fn new() -> Self {
        Figures {
            begin_seq: 0,
            begins: 0,
            switch_seq: None,
            switch_deadline_ns: 0,
            jump: f64::NAN,
            jump_rel: f64::NAN,
            warm_max_diff: 0.0,
            misses_during: 0,
            candidate_misses: 0,
            fallbacks: 0,
            end_seq: 0,
        }
    }
}

fn rel_diff(a: f64, b: f64) -> (f64, f64) {
    let d = (a - b).abs();
    let scale = a.abs().max(b.abs());
    (d, if scale > 0.0 { d / scale } else { 0.0 })
}

/// The plant's swap state machine.
pub struct Switchboard {
    lockstep: bool,
    phase: Phase,
    plan: Plan,
    active: Option<u32>,
    retired: [u32; RETIRED],
    n_retired: usize,
    from_slot: Slot,
    to_slot: Slot,
    /// This period's wait ended well past its window ([`Switchboard::window_cut`]).
    cut: bool,
    k: u64,
    deadline_ns: u64,
    figures: Figures,
    events: [Option<Event>; EVENTS],
    scheduled: Vec<u64>,
    next_scheduled: usize,
    ignored: u64,
}

impl Switchboard {
    /// `scheduled`: first sequences of the config's `[[swap]]`, in order.
    pub fn new(lockstep: bool, scheduled: &[u64]) -> Self {
        Switchboard {
            lockstep,
            phase: Phase::Idle,
            plan: Plan {
                swap_id: 0,
                from: 0,
                to: 0,
                import: false,
                expect_identical: false,
                at_seq: 0,
                index: 0,
                warm: 1,
                confirm: 1,
                max_misses: 1,
            },
            active: None,
            retired: [0; RETIRED],
            n_retired: 0,
            from_slot: Slot::empty(),
            to_slot: Slot::empty(),
            cut: false,
            k: 0,
            deadline_ns: 0,
            figures: Figures::new(),
            events: [None; EVENTS],
            scheduled: scheduled.to_vec(),
            next_scheduled: 0,
            ignored: 0,
        }
    }

    /// A handover is under way (BEGIN issued, not ended).
    pub fn in_handover(&self) -> bool {
        matches!(self.phase, Phase::Warm { .. } | Phase::Confirm { .. })
    }

    /// The switch is made: the candidate's command is the one applied this period (the
    /// running controller's is the fallback).
    pub fn candidate_drives(&self) -> bool {
        matches!(self.phase, Phase::Confirm { .. })
    }

    /// The controller instance whose commands are applied (None: any not retired).
    pub fn active(&self) -> Option<u32> {
        self.active
    }

    /// Figures of the current or last handover.
    pub fn figures(&self) -> &Figures {
        &self.figures
    }

    /// The plan of the current or last handover.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Events produced since the last call, oldest first.
    pub fn take_events(&mut self) -> [Option<Event>; EVENTS] {
        core::mem::replace(&mut self.events, [None; EVENTS])
    }

    fn push(&mut self, e: Event) {
        if let Some(slot) = self.events.iter_mut().find(|s| s.is_none()) {
            *slot = Some(e);
        }
    }

    fn retire(&mut self, id: u32) {
        if !self.is_retired(id) {
            self.retired[self.n_retired % RETIRED] = id;
            self.n_retired += 1;
        }
    }

    fn is_retired(&self, id: u32) -> bool {
        self.retired[..self.n_retired.min(RETIRED)].contains(&id)
    }

    fn matches(&self, swap_id: u32) -> bool {
        self.phase != Phase::Idle && swap_id == self.plan.swap_id
    }

    /// `PREPARE`: ignored unless idle (the launcher runs one swap at a time).
    pub fn prepare(&mut self, plan: Plan) {
        if self.phase == Phase::Idle {
            self.plan = plan;
            self.phase = Phase::Prepared { ready: false };
            self.figures = Figures::new();
        }
    }

    /// `READY` of the candidate.
    pub fn ready(&mut self, swap_id: u32) {
        if self.matches(swap_id) {
            if let Phase::Prepared { ready } = &mut self.phase {
                *ready = true;
            }
        }
    }

    /// `NEED_STATE`: the exported state was lost; begin again at the next period.
    pub fn need_state(&mut self, swap_id: u32) {
        if !self.matches(swap_id) {
            return;
        }
        if let Phase::Warm { good: 0, again, .. } = &mut self.phase {
            *again = true;
        }
    }

    /// `FAILED` or `ABORT`: give up the handover (rolling back if the new one drove).
    pub fn give_up(&mut self, swap_id: u32, why: Reason) {
        if self.matches(swap_id) {
            self.abandon(why, self.k, f64::NAN);
        }
    }

    /// Messages ignored because their kind code is unknown (a peer of another version).
    pub fn ignored_messages(&self) -> u64 {
        self.ignored
    }

    /// Take one message of the swap service (the plant reads the ones addressed to it; an
    /// unknown kind is ignored and counted).
    pub fn on_message(&mut self, m: &SwapMsg) {
        if !m.layout_ok() {
            return;
        }
        let Ok(kind) = m.kind() else {
            self.ignored += 1;
            return;
        };
        match kind {
            MsgKind::Prepare => self.prepare(Plan::from_msg(m)),
            MsgKind::Ready => self.ready(m.swap_id),
            MsgKind::NeedState => self.need_state(m.swap_id),
            MsgKind::Failed => self.give_up(m.swap_id, Reason::CandidateFailed),
            MsgKind::Abort => {
                if self.matches(m.swap_id) {
                    self.give_up(m.swap_id, Reason::Aborted);
                } else if m.index as usize > self.next_scheduled {
                    // A scheduled swap the launcher could not even prepare.
                    self.next_scheduled = m.index as usize;
                }
            }
            MsgKind::Request
            | MsgKind::Accepted
            | MsgKind::Result
            | MsgKind::Begin
            | MsgKind::Switched
            | MsgKind::Done => {}
        }
    }

    /// Lockstep: the plant must wait at `k` for a scheduled swap's candidate (so the handover
    /// begins at the same sequence in every run).
    pub fn must_wait(&self, k: u64) -> bool {
        if !self.lockstep {
            return false;
        }
        let Some(&due) = self.scheduled.get(self.next_scheduled) else {
            return false;
        };
        if k < due {
            return false;
        }
        match self.phase {
            Phase::Idle => true,
            Phase::Prepared { ready } => !ready || k < self.plan.at_seq,
            _ => false,
        }
    }

    /// Lockstep wait gave up on the next scheduled swap.
    pub fn skip_scheduled(&mut self) {
        self.next_scheduled += 1;
    }

    fn open_period(&mut self, k: u64, deadline_ns: u64) {
        self.k = k;
        self.deadline_ns = deadline_ns;
        self.from_slot = Slot::empty();
        self.to_slot = Slot::empty();
        self.cut = false;
    }

    /// This period's wait for commands ended well past its window: the plant itself was not
    /// running when the window closed (a stall of its own during the wait), so the commands
    /// it found on waking are those the controllers had sent by then, and on the shared core
    /// the running controller, a priority higher, resumes first. A missing candidate command
    /// then says nothing about the candidate: the period is the plant's own (the old
    /// controller's command is still applied where the candidate's would have been). Call
    /// before [`Switchboard::resolve`].
    pub fn window_cut(&mut self) {
        self.cut = true;
    }

    /// Period `k` was skipped by the plant (it stalled past it; no sample goes out): the
    /// plant's own period, see the module docs. Call [`Switchboard::resolve`] as usual; no
    /// handover begins in it.
    pub fn skip_period(&mut self, k: u64, deadline_ns: u64) {
        self.open_period(k, deadline_ns);
    }

    /// Start of period `k` (before the sample is published): clear the slots, begin when
    /// the candidate is ready.
    pub fn begin_period(&mut self, k: u64, deadline_ns: u64) {
        self.open_period(k, deadline_ns);
        let begin = match self.phase {
            Phase::Prepared { ready: true } => k >= self.plan.at_seq,
            Phase::Warm { again: true, .. } => true,
            _ => false,
        };
        if begin {
            if self.figures.begins >= MAX_BEGINS {
                self.abandon(Reason::StateLost, k, self.figures.begins as f64);
                return;
            }
            if self.figures.begins == 0 {
                self.figures.begin_seq = k;
            }
            self.figures.begins += 1;
            if self.plan.index as usize > self.next_scheduled {
                self.next_scheduled = self.plan.index as usize;
            }
            self.phase = Phase::Warm {
                answer_from: if self.plan.import { k + 1 } else { k },
                good: 0,
                in_row: 0,
                again: false,
            };
            self.push(Event::Begin { seq: k });
        }
    }

    fn candidate_expected(&self) -> bool {
        match self.phase {
            Phase::Warm { answer_from, .. } => self.k >= answer_from,
            Phase::Confirm { .. } => true,
            _ => false,
        }
    }

    /// A command answering this period (layout checked, `seq == k`): true = the plant's
    /// usual path takes it.
    pub fn route(&mut self, c: &ActuatorCommand, taken_ns: u64) -> bool {
        let id = c.controller_id;
        if self.is_retired(id) {
            return false;
        }
        let slot = Slot {
            state: if c.is_valid() {
                SlotState::Valid
            } else {
                SlotState::Invalid
            },
            cmd: *c,
            taken_ns,
        };
        match self.phase {
            Phase::Idle | Phase::Prepared { .. } => {
                if self.phase != Phase::Idle && id == self.plan.to {
                    return false; // the candidate has nothing to answer before BEGIN
                }
                self.active = Some(id);
                true
            }
            Phase::Warm { .. } => {
                if id == self.plan.to {
                    if self.candidate_expected() {
                        self.to_slot = slot;
                    }
                    false
                } else if id == self.plan.from {
                    self.from_slot = slot;
                    true
                } else {
                    false
                }
            }
            Phase::Confirm { .. } => {
                if id == self.plan.to {
                    self.to_slot = slot;
                    true
                } else {
                    if id == self.plan.from {
                        self.from_slot = slot;
                    }
                    false
                }
            }
        }
    }

    /// The plant's wait for this period may end: `base` is its own condition (the command
    /// it applies is in). During a handover it also waits for the other command: the
    /// candidate's (it is judged every period) and, after the switch, the old one's (the
    /// fallback); within the same window, so a missing one costs no deadline.
    pub fn settled(&self, base: bool) -> bool {
        match self.phase {
            Phase::Idle | Phase::Prepared { .. } => base,
            Phase::Warm { .. } => {
                if self.candidate_expected() {
                    base && self.to_slot.filled()
                } else {
                    base
                }
            }
            // The old controller (higher priority on the shared core) normally answers
            // first, so waiting for both costs nothing; its command is the fallback, and one
            // taken later would count as a late command.
            Phase::Confirm { .. } => self.to_slot.filled() && self.from_slot.filled(),
        }
    }

    /// End of the wait: judge, switch, fall back; returns trace flag bits
    /// ([`trace_bits`]) for this period's row.
    pub fn resolve(&mut self, chosen: &mut Option<ActuatorCommand>, taken_ns: &mut u64) -> u32 {
        match self.phase {
            Phase::Idle | Phase::Prepared { .. } => 0,
            Phase::Warm {
                answer_from,
                good,
                in_row,
                again,
            } => {
                trace_bits::HANDOVER
                    | self.resolve_warm(chosen.is_none(), answer_from, good, in_row, again)
            }
            Phase::Confirm {
                good,
                in_row,
                drove,
            } => trace_bits::HANDOVER | self.resolve_confirm(chosen, taken_ns, good, in_row, drove),
        }
    }

    /// Warm-up: the old controller drives; the candidate's command (from `answer_from` on) is
    /// judged against it. `plan.warm` good periods switch at the next sample boundary.
    /// Returns the period's trace bits beyond `HANDOVER`.
    fn resolve_warm(
        &mut self,
        missed: bool,
        answer_from: u64,
        mut good: u32,
        mut in_row: u32,
        again: bool,
    ) -> u32 {
        let k = self.k;
        if missed {
            self.figures.misses_during += 1;
        }
        if k < answer_from {
            return 0;
        }
        let mut bits = 0;
        match self.to_slot.state {
            SlotState::Valid => {
                good += 1;
                in_row = 0;
                if self.from_slot.state == SlotState::Valid {
                    let (d, rel) = rel_diff(self.to_slot.cmd.v, self.from_slot.cmd.v);
                    self.figures.warm_max_diff = self.figures.warm_max_diff.max(d);
                    if self.plan.expect_identical && rel > BUMPLESS_REL_TOL {
                        self.abandon(Reason::NotReproduced, k, rel);
                        return bits;
                    }
                }
            }
            SlotState::Invalid => {
                self.abandon(Reason::InvalidCommand, k, self.to_slot.cmd.v);
                return bits;
            }
            // Neither command came (a skipped period, or the loop as a whole missed), or the
            // plant's wait was cut: the plant's own period, neither good nor a miss of the
            // candidate's.
            SlotState::Empty if self.from_slot.state == SlotState::Empty || self.cut => {}
            SlotState::Empty => {
                self.figures.candidate_misses += 1;
                bits |= trace_bits::CANDIDATE_MISSED;
                in_row += 1;
                if in_row >= self.plan.max_misses {
                    self.abandon(Reason::MissedDeadlines, k, in_row as f64);
                    return bits;
                }
            }
        }
        self.phase = if good >= self.plan.warm {
            // The switch is named by sequence: the next sample boundary.
            Phase::Confirm {
                good: 0,
                in_row: 0,
                drove: false,
            }
        } else {
            Phase::Warm {
                answer_from,
                good,
                in_row,
                again,
            }
        };
        bits
    }

    /// After the switch: the candidate drives; when its command is invalid or missing, the
    /// old controller's command of the same period is applied instead. `plan.confirm` good
    /// periods end the handover. Returns the period's trace bits beyond `HANDOVER`.
    fn resolve_confirm(
        &mut self,
        chosen: &mut Option<ActuatorCommand>,
        taken_ns: &mut u64,
        mut good: u32,
        mut in_row: u32,
        mut drove: bool,
    ) -> u32 {
        let k = self.k;
        let mut bits = 0;
        match self.to_slot.state {
            SlotState::Valid => {
                good += 1;
                in_row = 0;
                if !drove {
                    drove = true;
                    bits |= trace_bits::SWITCH;
                    self.switched();
                }
            }
            SlotState::Invalid => {
                bits |= self.fall_back(chosen, taken_ns);
                if chosen.is_none() {
                    self.figures.misses_during += 1;
                }
                self.phase = Phase::Confirm {
                    good,
                    in_row,
                    drove,
                };
                self.abandon(Reason::InvalidCommand, k, self.to_slot.cmd.v);
                return bits;
            }
            // The plant's own period, as in the warm-up.
            SlotState::Empty if self.from_slot.state == SlotState::Empty => {}
            SlotState::Empty if self.cut => bits |= self.fall_back(chosen, taken_ns),
            SlotState::Empty => {
                self.figures.candidate_misses += 1;
                in_row += 1;
                bits |= trace_bits::CANDIDATE_MISSED | self.fall_back(chosen, taken_ns);
                if in_row >= self.plan.max_misses {
                    if chosen.is_none() {
                        self.figures.misses_during += 1;
                    }
                    self.phase = Phase::Confirm {
                        good,
                        in_row,
                        drove,
                    };
                    self.abandon(Reason::MissedDeadlines, k, in_row as f64);
                    return bits;
                }
            }
        }
        if chosen.is_none() {
            self.figures.misses_during += 1;
        }
        if good >= self.plan.confirm {
            self.confirmed();
        } else {
            self.phase = Phase::Confirm {
                good,
                in_row,
                drove,
            };
        }
        bits
    }

    /// The new controller drove for the first time (this period).
    fn switched(&mut self) {
        let k = self.k;
        self.figures.switch_seq = Some(k);
        self.figures.switch_deadline_ns = self.deadline_ns;
        if self.from_slot.state == SlotState::Valid {
            let (d, rel) = rel_diff(self.to_slot.cmd.v, self.from_slot.cmd.v);
            self.figures.jump = d;
            self.figures.jump_rel = rel;
        }
        self.push(Event::Switched { seq: k });
    }

    /// Apply the old controller's command of this period, if it has a valid one.
    fn fall_back(&mut self, chosen: &mut Option<ActuatorCommand>, taken_ns: &mut u64) -> u32 {
        if self.from_slot.state == SlotState::Valid {
            *chosen = Some(self.from_slot.cmd);
            *taken_ns = self.from_slot.taken_ns;
            self.figures.fallbacks += 1;
            trace_bits::FALLBACK
        } else {
            0
        }
    }

    /// The handover is confirmed: the old controller is retired, the new one is in charge.
    fn confirmed(&mut self) {
        let k = self.k;
        self.figures.end_seq = k;
        let from = self.plan.from;
        self.retire(from);
        self.active = Some(self.plan.to);
        self.phase = Phase::Idle;
        self.push(Event::Done {
            outcome: Outcome::Confirmed,
            reason: Reason::None,
            seq: k,
            value: f64::NAN,
        });
    }

    fn abandon(&mut self, why: Reason, seq: u64, value: f64) {
        let drove = matches!(self.phase, Phase::Confirm { drove: true, .. });
        if self.phase == Phase::Idle {
            return;
        }
        self.figures.end_seq = self.k;
        if self.plan.index as usize > self.next_scheduled {
            self.next_scheduled = self.plan.index as usize;
        }
        let to = self.plan.to;
        self.retire(to);
        self.active = Some(self.plan.from);
        self.phase = Phase::Idle;
        self.push(Event::Done {
            outcome: if drove {
                Outcome::RolledBack
            } else {
                Outcome::Abandoned
            },
            reason: why,
            seq,
            value,
        });
    }
}

/// The plant node's swap ports: messages in to a [`Switchboard`], its events out.
pub struct Handover {
    _services: Services,
    msg_pub: MsgPub,
    msg_sub: MsgSub,
    wait_timeout_ns: u64,
}

impl Handover {
    /// Open the group's swap services (created by the launcher).
    pub fn new(ep: &Endpoint, cfg: &RunConfig) -> Result<Self, NodeError> {
        let services = Services::new(ep, false).transport()?;
        let msg_pub = services.msg_pub().transport()?;
        let msg_sub = services.msg_sub().transport()?;
        Ok(Handover {
            _services: services,
            msg_pub,
            msg_sub,
            wait_timeout_ns: ((cfg.group.connect_timeout_s + 5.0) * 1e9) as u64,
        })
    }

    fn drain(&mut self, board: &mut Switchboard) {
        while let Ok(Some(m)) = self.msg_sub.receive() {
            board.on_message(&m);
        }
    }

    /// Before period `k` begins: take the launcher's and the candidate's messages; in
    /// lockstep, wait at a scheduled swap's sequence until its candidate is ready (so the
    /// handover begins at the same sequence in every run), giving up after the connect
    /// timeout (the switchboard then skips that swap).
    pub fn before_period(&mut self, board: &mut Switchboard, k: u64) {
        self.drain(board);
        if !board.must_wait(k) {
            return;
        }
        let give_up = now_ns() + self.wait_timeout_ns;
        while board.must_wait(k) {
            if hysteron_base::signals::stop_requested() {
                break;
            }
            if now_ns() > give_up {
                board.skip_scheduled();
                break;
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
            self.drain(board);
        }
    }

    /// Publish the events the switchboard produced since the last call.
    pub fn publish(&mut self, board: &mut Switchboard) {
        for e in board.take_events().into_iter().flatten() {
            let m = event_msg(&e, board.plan(), board.figures());
            channel::send(&self.msg_pub, &m);
        }
    }
}

/// The message that tells the launcher and the controllers about `e`.
fn event_msg(e: &Event, p: &Plan, f: &Figures) -> SwapMsg {
    let mut m = SwapMsg::new(match e {
        Event::Begin { .. } => MsgKind::Begin,
        Event::Switched { .. } => MsgKind::Switched,
        Event::Done { .. } => MsgKind::Done,
    });
    m.swap_id = p.swap_id;
    m.from_id = p.from;
    m.to_id = p.to;
    m.index = p.index;
    m.flags = if p.import { mflags::EXPORT } else { 0 }
        | if p.expect_identical {
            mflags::EXPECT_IDENTICAL
        } else {
            0
        };
    m.values[value::JUMP] = f.jump;
    m.values[value::JUMP_REL] = f.jump_rel;
    m.values[value::WARM_MAX_DIFF] = f.warm_max_diff;
    m.counts[count::MISSES_DURING] = f.misses_during;
    m.counts[count::CANDIDATE_MISSES] = f.candidate_misses;
    m.counts[count::FALLBACKS] = f.fallbacks;
    m.counts[count::BEGIN_SEQ] = f.begin_seq;
    m.counts[count::END_SEQ] = f.end_seq;
    m.counts[count::SWITCH_DEADLINE_NS] = f.switch_deadline_ns;
    m.counts[count::BEGINS] = f.begins;
    match *e {
        Event::Begin { seq } | Event::Switched { seq } => m.seq = seq,
        Event::Done {
            outcome,
            reason,
            seq,
            value: v,
        } => {
            m.seq = f.switch_seq.unwrap_or(u64::MAX);
            m.set_outcome(outcome);
            m.set_reason(reason);
            m.counts[count::SEQ] = seq;
            m.values[value::VALUE] = v;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(id: u32, seq: u64, v: f64) -> ActuatorCommand {
        ActuatorCommand {
            seq,
            v,
            controller_id: id,
            ..ActuatorCommand::new()
        }
    }

    fn plan(import: bool) -> Plan {
        Plan {
            swap_id: 7,
            from: 1,
            to: 2,
            import,
            expect_identical: import,
            at_seq: 0,
            index: 0,
            warm: 3,
            confirm: 4,
            max_misses: 2,
        }
    }

    /// One period: offer the commands in order, return (applied id, v, bits, events).
    fn period(
        sb: &mut Switchboard,
        k: u64,
        cmds: &[(u32, f64)],
    ) -> (Option<u32>, f64, u32, Vec<Event>) {
        period_cut_or_not(sb, k, cmds, false)
    }

    /// [`period`], with the plant's wait `cut` ([`Switchboard::window_cut`]) or not.
    fn period_cut_or_not(
        sb: &mut Switchboard,
        k: u64,
        cmds: &[(u32, f64)],
        cut: bool,
    ) -> (Option<u32>, f64, u32, Vec<Event>) {
        sb.begin_period(k, 1_000 * k);
        let mut ev: Vec<Event> = sb.take_events().into_iter().flatten().collect();
        let mut chosen = None;
        let mut taken = 0;
        for &(id, v) in cmds {
            let c = cmd(id, k, v);
            if sb.route(&c, 5) && c.is_valid() {
                chosen = Some(c);
                taken = 5;
            }
        }
        if cut {
            sb.window_cut();
        }
        let bits = sb.resolve(&mut chosen, &mut taken);
        ev.extend(sb.take_events().into_iter().flatten());
        (
            chosen.map(|c| c.controller_id),
            chosen.map_or(f64::NAN, |c| c.v),
            bits,
            ev,
        )
    }

    #[test]
    fn no_swap_accepts_the_running_controller_and_a_restart() {
        let mut sb = Switchboard::new(false, &[]);
        assert_eq!(period(&mut sb, 0, &[(1, 1.0)]).0, Some(1));
        assert_eq!(period(&mut sb, 1, &[(3, 2.0)]).0, Some(3));
        assert!(sb.settled(true) && !sb.settled(false));
    }

    #[test]
    fn import_swap_verifies_switches_and_confirms() {
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(true));
        assert_eq!(period(&mut sb, 0, &[(1, 1.0)]).0, Some(1)); // not ready: nothing begins
        sb.ready(7);
        let (id, _, bits, ev) = period(&mut sb, 1, &[(1, 1.0)]);
        assert_eq!((id, ev[0]), (Some(1), Event::Begin { seq: 1 }));
        assert_ne!(bits & trace_bits::HANDOVER, 0);
        // The candidate answers from 2 on; three good periods, then the switch at 5.
        for k in 2..5 {
            let (id, ..) = period(&mut sb, k, &[(1, k as f64), (2, k as f64)]);
            assert_eq!(id, Some(1), "the old controller drives during warm-up");
        }
        let (id, v, bits, ev) = period(&mut sb, 5, &[(1, 5.0), (2, 5.0)]);
        assert_eq!((id, v), (Some(2), 5.0));
        assert_ne!(bits & trace_bits::SWITCH, 0);
        assert_eq!(ev, vec![Event::Switched { seq: 5 }]);
        assert_eq!(sb.figures().jump, 0.0);
        for k in 6..8 {
            assert_eq!(period(&mut sb, k, &[(2, 1.0), (1, 1.0)]).0, Some(2));
        }
        let (_, _, _, ev) = period(&mut sb, 8, &[(2, 1.0), (1, 1.0)]);
        assert!(matches!(
            ev[0],
            Event::Done {
                outcome: Outcome::Confirmed,
                ..
            }
        ));
        assert!(!sb.in_handover());
        // The old one is retired: its late commands are dropped, the new one drives.
        assert_eq!(period(&mut sb, 9, &[(1, 9.0), (2, 3.0)]).1, 3.0);
        assert_eq!(sb.figures().misses_during, 0);
        assert_eq!(sb.figures().switch_seq, Some(5));
    }

    #[test]
    fn a_differing_import_is_abandoned_before_it_drives() {
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(true));
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0)]);
        let (id, _, _, ev) = period(&mut sb, 1, &[(1, 1.0), (2, 1.0 + 1e-6)]);
        assert_eq!(id, Some(1));
        assert!(matches!(
            ev[0],
            Event::Done {
                outcome: Outcome::Abandoned,
                reason: Reason::NotReproduced,
                seq: 1,
                ..
            }
        ));
        // Within 1e-9 relative would have passed.
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(true));
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0)]);
        let (.., ev) = period(&mut sb, 1, &[(1, 1.0), (2, 1.0 + 1e-12)]);
        assert!(ev.is_empty());
    }

    #[test]
    fn nan_after_the_switch_rolls_back_in_the_same_period() {
        let mut sb = Switchboard::new(false, &[]);
        let mut p = plan(false);
        p.warm = 2;
        sb.prepare(p);
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0), (2, 1.5)]);
        period(&mut sb, 1, &[(1, 1.0), (2, 1.5)]);
        let (id, ..) = period(&mut sb, 2, &[(2, 1.5), (1, 1.0)]);
        assert_eq!(id, Some(2));
        assert!((sb.figures().jump - 0.5).abs() < 1e-15);
        let (id, v, bits, ev) = period(&mut sb, 3, &[(2, f64::NAN), (1, 1.25)]);
        assert_eq!(
            (id, v),
            (Some(1), 1.25),
            "the old command of the same period is applied"
        );
        assert_ne!(bits & trace_bits::FALLBACK, 0);
        assert!(matches!(
            ev[0],
            Event::Done {
                outcome: Outcome::RolledBack,
                reason: Reason::InvalidCommand,
                seq: 3,
                ..
            }
        ));
        assert_eq!(sb.figures().misses_during, 0);
        // The abandoned one is dropped from now on.
        assert_eq!(period(&mut sb, 4, &[(2, 9.0), (1, 1.0)]).1, 1.0);
    }

    #[test]
    fn a_silent_candidate_is_abandoned_after_max_misses() {
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(false));
        sb.ready(7);
        let (_, _, bits, _) = period(&mut sb, 0, &[(1, 1.0)]);
        assert_eq!(bits, trace_bits::HANDOVER | trace_bits::CANDIDATE_MISSED);
        let (_, _, bits, ev) = period(&mut sb, 1, &[(1, 1.0)]);
        assert_ne!(
            bits & trace_bits::CANDIDATE_MISSED,
            0,
            "the miss that abandons it"
        );
        assert!(matches!(
            ev[0],
            Event::Done {
                outcome: Outcome::Abandoned,
                reason: Reason::MissedDeadlines,
                ..
            }
        ));
        assert_eq!(sb.figures().candidate_misses, 2);
    }

    /// [`period`] with the plant's wait cut by a stall of its own: the command applied and
    /// the trace bits.
    fn cut_period(sb: &mut Switchboard, k: u64, cmds: &[(u32, f64)]) -> (Option<u32>, u32) {
        let (id, _, bits, _) = period_cut_or_not(sb, k, cmds, true);
        (id, bits)
    }

    #[test]
    fn a_wait_the_plant_overslept_is_not_the_candidates_fault() {
        // Warm-up (max_misses 2): two cut periods with only the old command, then a miss.
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(false));
        sb.ready(7);
        for k in 0..2 {
            let (id, bits) = cut_period(&mut sb, k, &[(1, 1.0)]);
            assert_eq!(id, Some(1));
            assert_eq!(bits & trace_bits::CANDIDATE_MISSED, 0);
        }
        period(&mut sb, 2, &[(1, 1.0)]);
        assert_eq!(sb.figures().candidate_misses, 1);
        assert!(sb.in_handover(), "one miss of the periods it could answer");
        // After the switch a cut period falls back to the old command, and is no miss.
        let mut sb = Switchboard::new(false, &[]);
        let mut p = plan(false);
        p.warm = 1;
        sb.prepare(p);
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0), (2, 1.0)]);
        assert_eq!(period(&mut sb, 1, &[(2, 2.0), (1, 1.0)]).0, Some(2));
        let (id, bits) = cut_period(&mut sb, 2, &[(1, 1.0)]);
        assert_eq!(id, Some(1));
        assert_ne!(bits & trace_bits::FALLBACK, 0);
        assert_eq!(bits & trace_bits::CANDIDATE_MISSED, 0);
        assert_eq!(sb.figures().candidate_misses, 0);
        // The period after is judged again.
        let (_, _, bits, _) = period(&mut sb, 3, &[(1, 1.0)]);
        assert_ne!(bits & trace_bits::CANDIDATE_MISSED, 0);
    }

    #[test]
    fn a_period_the_whole_loop_missed_is_not_the_candidates_fault() {
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(false));
        sb.ready(7);
        for k in 0..5 {
            let (id, _, bits, ev) = period(&mut sb, k, &[]);
            assert_eq!(id, None);
            assert_eq!(bits & trace_bits::CANDIDATE_MISSED, 0);
            assert!(
                ev.iter().all(|e| matches!(e, Event::Begin { .. })),
                "{ev:?}"
            );
        }
        assert_eq!(sb.figures().candidate_misses, 0);
        assert_eq!(sb.figures().misses_during, 5);
        assert!(sb.in_handover());
    }

    #[test]
    fn a_miss_after_the_switch_is_covered_by_the_old_controller() {
        let mut sb = Switchboard::new(false, &[]);
        let mut p = plan(false);
        p.warm = 1;
        p.max_misses = 3;
        sb.prepare(p);
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0), (2, 1.0)]);
        assert_eq!(period(&mut sb, 1, &[(2, 2.0), (1, 1.0)]).0, Some(2));
        let (id, _, bits, _) = period(&mut sb, 2, &[(1, 1.0)]);
        assert_eq!(id, Some(1));
        assert_ne!(bits & trace_bits::FALLBACK, 0);
        assert_ne!(bits & trace_bits::CANDIDATE_MISSED, 0);
        for k in 3..6 {
            period(&mut sb, k, &[(2, 2.0), (1, 1.0)]);
        }
        assert_eq!(sb.active(), Some(2));
        assert_eq!(sb.figures().fallbacks, 1);
        assert_eq!(sb.figures().misses_during, 0);
    }

    /// A skipped period: no command is offered (the plant published no sample).
    fn skipped(sb: &mut Switchboard, k: u64) -> (u32, Vec<Event>) {
        sb.skip_period(k, 1_000 * k);
        let (mut chosen, mut taken) = (None, 0);
        let bits = sb.resolve(&mut chosen, &mut taken);
        assert!(chosen.is_none());
        (bits, sb.take_events().into_iter().flatten().collect())
    }

    #[test]
    fn skipped_periods_neither_count_as_candidate_misses_nor_break_the_row() {
        // Warm-up: a miss, three skipped periods, a miss: two misses in a row of the periods
        // the candidate could answer, so it is abandoned (max_misses 2).
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(false));
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0), (2, 1.0)]);
        assert!(period(&mut sb, 1, &[(1, 1.0)]).3.is_empty());
        for k in 2..5 {
            let (bits, ev) = skipped(&mut sb, k);
            assert_ne!(bits & trace_bits::HANDOVER, 0);
            assert!(ev.is_empty(), "{ev:?}");
        }
        assert_eq!(sb.figures().candidate_misses, 1);
        let (.., ev) = period(&mut sb, 5, &[(1, 1.0)]);
        assert!(matches!(
            ev[0],
            Event::Done {
                outcome: Outcome::Abandoned,
                reason: Reason::MissedDeadlines,
                seq: 5,
                ..
            }
        ));
        assert_eq!(sb.figures().candidate_misses, 2);
        assert_eq!(
            sb.figures().misses_during,
            3,
            "skipped periods are loop misses"
        );

        // Nor are they good periods: warm 3 needs three answered ones; confirm 4 likewise.
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(false));
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0), (2, 1.0)]);
        skipped(&mut sb, 1);
        skipped(&mut sb, 2);
        period(&mut sb, 3, &[(1, 1.0), (2, 1.0)]);
        assert_eq!(
            period(&mut sb, 4, &[(1, 1.0), (2, 1.0)]).0,
            Some(1),
            "still warming up"
        );
        skipped(&mut sb, 5);
        let (bits, ev) = skipped(&mut sb, 6);
        assert_eq!(
            bits & trace_bits::SWITCH,
            0,
            "the switch is a period that ran"
        );
        assert!(ev.is_empty());
        let (id, _, bits, ev) = period(&mut sb, 7, &[(1, 1.0), (2, 2.0)]);
        assert_eq!(id, Some(2));
        assert_ne!(bits & trace_bits::SWITCH, 0);
        assert_eq!(ev, vec![Event::Switched { seq: 7 }]);
        for k in [8, 10, 12] {
            assert!(sb.in_handover());
            let (bits, _) = skipped(&mut sb, k);
            assert_eq!(bits & trace_bits::FALLBACK, 0);
            period(&mut sb, k + 1, &[(1, 1.0), (2, 2.0)]);
        }
        assert!(!sb.in_handover(), "confirmed after 4 driven periods");
        assert_eq!(sb.active(), Some(2));
        let f = sb.figures();
        assert_eq!((f.candidate_misses, f.fallbacks), (0, 0));
        assert_eq!((f.misses_during, f.end_seq), (7, 13));
    }

    #[test]
    fn messages_are_decoded_once_and_unknown_kinds_are_counted() {
        let mut sb = Switchboard::new(false, &[]);
        let mut m = SwapMsg::new(MsgKind::Prepare);
        m.swap_id = 7;
        m.from_id = 1;
        m.to_id = 2;
        m.max_misses = 3;
        m.kind = 99;
        sb.on_message(&m);
        assert_eq!(sb.ignored_messages(), 1);
        assert_eq!(sb.plan().swap_id, 0, "an unknown kind prepares nothing");
        m.kind = MsgKind::Prepare.code();
        sb.on_message(&m);
        let mut r = SwapMsg::new(MsgKind::Ready);
        r.swap_id = 7;
        sb.on_message(&r);
        let mut f = SwapMsg::new(MsgKind::Failed);
        f.swap_id = 7;
        period(&mut sb, 0, &[(1, 1.0)]);
        sb.on_message(&f);
        let e = sb.take_events()[0].unwrap();
        assert!(matches!(
            e,
            Event::Done {
                outcome: Outcome::Abandoned,
                reason: Reason::CandidateFailed,
                ..
            }
        ));
        // The event goes out with its codes encoded.
        let out = event_msg(&e, sb.plan(), sb.figures());
        assert_eq!(
            (out.kind(), out.outcome(), out.reason()),
            (
                Ok(MsgKind::Done),
                Ok(Outcome::Abandoned),
                Ok(Reason::CandidateFailed)
            )
        );
        assert_eq!(sb.ignored_messages(), 1);
    }

    #[test]
    fn no_begin_in_a_skipped_period() {
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(true));
        sb.ready(7);
        assert!(skipped(&mut sb, 0).1.is_empty());
        assert!(!sb.in_handover());
        let (.., ev) = period(&mut sb, 1, &[(1, 1.0)]);
        assert_eq!(ev, vec![Event::Begin { seq: 1 }]);
        // A begin-again asked for (lost state) waits for a period that runs as well.
        sb.need_state(7);
        assert!(skipped(&mut sb, 2).1.is_empty());
        let (.., ev) = period(&mut sb, 3, &[(1, 1.0)]);
        assert_eq!(ev, vec![Event::Begin { seq: 3 }]);
        assert_eq!(sb.figures().begins, 2);
    }

    #[test]
    fn lost_state_begins_again_then_gives_up() {
        let mut sb = Switchboard::new(false, &[]);
        sb.prepare(plan(true));
        sb.ready(7);
        for k in 0..4 {
            // Each NEED_STATE makes the next period begin again.
            let (.., ev) = period(&mut sb, k, &[(1, 1.0)]);
            assert_eq!(ev, vec![Event::Begin { seq: k }]);
            sb.need_state(7);
        }
        let (.., ev) = period(&mut sb, 4, &[(1, 1.0)]);
        assert!(matches!(
            ev[0],
            Event::Done {
                reason: Reason::StateLost,
                ..
            }
        ));
    }

    #[test]
    fn lockstep_waits_at_a_scheduled_swap_until_its_candidate_is_ready() {
        let mut sb = Switchboard::new(true, &[5]);
        assert!(!sb.must_wait(4));
        assert!(sb.must_wait(5));
        let mut p = plan(false);
        p.index = 1;
        p.at_seq = 5;
        sb.prepare(p);
        assert!(sb.must_wait(5));
        sb.ready(7);
        assert!(!sb.must_wait(5));
        let (.., ev) = period(&mut sb, 5, &[(1, 1.0)]);
        assert_eq!(ev, vec![Event::Begin { seq: 5 }]);
        assert!(!sb.must_wait(6));
        // Both commands are awaited in lockstep after the switch.
        let mut sb = Switchboard::new(true, &[]);
        let mut p = plan(false);
        p.warm = 1;
        sb.prepare(p);
        sb.ready(7);
        period(&mut sb, 0, &[(1, 1.0), (2, 1.0)]);
        sb.begin_period(1, 0);
        sb.route(&cmd(2, 1, 1.0), 0);
        assert!(!sb.settled(true));
        sb.route(&cmd(1, 1, 1.0), 0);
        assert!(sb.settled(true));
    }
}
