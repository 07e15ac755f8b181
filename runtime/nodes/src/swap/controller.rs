//! The controller's side of a swap, in every controller process: [`ControllerSwap`], an
//! I/O-free state machine the period calls through [`SwapGate`], and [`SwapPorts`], the
//! shell's iceoryx2 ports that feed it the swap messages and state chunks before each period
//! and send what it has to say after the step.
//!
//! - As the **running** controller: when `BEGIN` names it as `from` with an export, it writes
//!   its state (`ControlLaw::export_state`) and the estimator updates it has received but
//!   not applied yet ([`PendingUpdates`]) right after the step that answers `BEGIN`'s sample;
//!   the shell sends them *before* publishing that command, so the whole state is in the
//!   candidate's queue before the plant can publish the next sample.
//! - As the **candidate** (started by the launcher with `HYSTERON_SWAP_ID` in its
//!   environment): it announces itself once its ports and real-time set-up are done, answers
//!   nothing until `BEGIN`, then either imports the state exported after sample `seq`, adds
//!   the handed-over updates to its own queue and answers from `seq + 1` (same kind), or
//!   answers from `seq` on in shadow. It starts one SCHED_FIFO priority below the running
//!   controller (which shares its core), so its start-up never delays the command that drives
//!   the plant, and takes the configured priority when the plant confirms the switch.
//!
//! - **Tracking in shadow**: a shadow candidate's own commands never reach the plant, so
//!   states that integrate them (L1's predictor and filter, the inverse filter's hysteresis
//!   model, a PI integrator) would drift away from the plant's. Before each shadow step it
//!   keeps its state ([`ControllerSwap::before_step`]); when the next sample says the field
//!   applied was not its own command, it goes back to that state and re-runs the period with
//!   `ControlLaw::track` on the field the plant applied (`field_applied`), so its state is
//!   the one it would have had if it had been watching the applied command all along. The
//!   sample carries the applied field but not the driving law's u_d, so the laws take their
//!   model's output at that field in its place.
//! - **Bumpless switch** (conditioning of the incoming controller, the transfer of industrial
//!   PID stations): while the plant says the candidate drives ([`sensor_flags::HANDOVER`]) and
//!   the field it applied last was not the candidate's, the candidate answers with that field
//!   held, v_k = v_applied, and keeps the gap g = v_applied − v_law to its own law. From the
//!   first period it drove on, it answers v_law + g·λⁿ, λ = exp(−ω·T) with ω the law's
//!   [`ControlLaw::handover_bandwidth`] (L1: its filter's), tracking the applied field all
//!   the while, so the first command it drives with equals the applied one and the field
//!   moves to the law's own at that bandwidth. The warm-up before still judges the law's own
//!   commands (the plant compares them with the running controller's).
//!
//! Nothing here allocates after [`ControllerSwap::new`] but the text of a failure; the
//! periodic work is, in shadow and while blending, one state export and (after a period the
//! law did not drive as it asked) one import per period, and, once per swap, the handover
//! export or import.

pub use crate::controller::period::Gate;
use crate::controller::period::SwapGate;
use crate::pending::{PendingUpdates, MAX_HANDOVER_VALUES};
use crate::{NodeError, TransportResult};
use controllers::{Applied, Command, ControlLaw, Observation};
use hysteron_base::samples::{sensor_flags, Sample, SensorSample};
use hysteron_base::swap::channel::{self, ChunkPub, ChunkSub, MsgPub, MsgSub, Services};
use hysteron_base::swap::messages::{
    flags as mflags, MsgKind, Outcome, StateChunk, SwapMsg, CHUNK_VALUES, MAX_STATE_VALUES,
};
use hysteron_base::transport::Endpoint;
use hysteron_config::RunConfig;

/// Environment of a candidate: its swap id.
pub const ENV_SWAP_ID: &str = "HYSTERON_SWAP_ID";
/// Environment of a candidate: the SCHED_FIFO priority to take once confirmed (0: none).
pub const ENV_LIVE_PRIORITY: &str = "HYSTERON_SWAP_PRIORITY";

/// A blend below this many V/m is over: the law's own command is applied as it is.
const BLEND_DONE_V: f64 = 1e-3;

/// Messages one period may have to send (READY or NEED_STATE or FAILED, with room to spare).
const OUTBOX: usize = 4;

#[derive(Debug, Clone, Copy)]
struct Candidate {
    swap_id: u32,
    /// BEGIN's sequence and whether the state is imported.
    begin: Option<(u64, bool)>,
    imported: bool,
    failed: bool,
    chunk_mask: u32,
    /// A chunk of this swap's state said the exporter's state has this many values, not ours.
    foreign_total: Option<u32>,
    parameter_version: u64,
    /// Values of the exporter's pending estimator updates after the state.
    pending_values: usize,
}

/// The state chunks to send after this period's step: the first `values` of
/// [`ControllerSwap::export_values`], `total` of them the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Export {
    pub swap_id: u32,
    pub seq: u64,
    pub parameter_version: u64,
    pub total: usize,
    pub pending_values: usize,
}

/// The gap between the applied field and the law's own command, decaying by `lambda` per
/// period the law drives.
#[derive(Debug, Clone, Copy)]
struct Blend {
    gap: f64,
    lambda: f64,
}

/// The controller's swap state machine (no I/O): fed the swap messages and state chunks that
/// arrived, it gates and conditions the period and queues what to send.
pub struct ControllerSwap {
    id: u32,
    state: Vec<f64>,
    state_len: usize,
    export_request: Option<(u32, u64)>,
    export: Option<Export>,
    candidate: Option<Candidate>,
    take_priority: bool,
    /// Shadow tracking: the law's state before its step on `prev_obs`, and the field it asked
    /// for there.
    snapshot: Vec<f64>,
    snapshot_seq: Option<u64>,
    prev_obs: Observation,
    /// The field the law itself asked for in the period of `prev_obs` (before any blend).
    prev_law_v: f64,
    /// exp(−ω·T) for the law's handover bandwidth ω.
    lambda: f64,
    blend: Option<Blend>,
    outbox: [SwapMsg; OUTBOX],
    outbox_len: usize,
}

fn env_u32(name: &str) -> Option<u32> {
    std::env::var(name).ok()?.parse().ok()
}

impl ControllerSwap {
    /// For controller `instance` around `law` sampled every `period_s`; a candidate of swap
    /// `swap_id` (from the environment in a process).
    pub fn new(law: &dyn ControlLaw, instance: u32, period_s: f64, swap_id: Option<u32>) -> Self {
        let candidate = swap_id.map(|swap_id| Candidate {
            swap_id,
            begin: None,
            imported: false,
            failed: false,
            chunk_mask: 0,
            foreign_total: None,
            parameter_version: 0,
            pending_values: 0,
        });
        let state_len = law.state_len();
        ControllerSwap {
            id: instance,
            // the state, then the pending estimator updates
            state: vec![0.0; state_len.clamp(1, MAX_STATE_VALUES) + MAX_HANDOVER_VALUES],
            state_len,
            export_request: None,
            export: None,
            candidate,
            take_priority: false,
            snapshot: vec![0.0; if candidate.is_some() { state_len } else { 0 }],
            snapshot_seq: None,
            prev_obs: Observation {
                seq: 0,
                t: f64::NAN,
                r: f64::NAN,
                y: f64::NAN,
                ydot: f64::NAN,
                u_measured: f64::NAN,
            },
            prev_law_v: f64::NAN,
            lambda: (-law.handover_bandwidth() * period_s).exp(),
            blend: None,
            outbox: [SwapMsg::new(MsgKind::Ready); OUTBOX],
            outbox_len: 0,
        }
    }

    /// True for a process started as a swap candidate that has not been confirmed yet.
    pub fn is_candidate(&self) -> bool {
        self.candidate.is_some()
    }

    /// A candidate tells the plant and the launcher it is ready (after the real-time set-up,
    /// before the loop).
    pub fn announce(&mut self) {
        if let Some(c) = &self.candidate {
            let mut m = SwapMsg::new(MsgKind::Ready);
            m.swap_id = c.swap_id;
            m.to_id = self.id;
            m.state_len = self.state_len as u64;
            self.send(m);
        }
    }

    fn send(&mut self, m: SwapMsg) {
        // Full only if one period had more to say than the protocol ever does: the oldest
        // message stays, the newest is dropped (the plant's timeouts cover a lost one).
        if self.outbox_len < OUTBOX {
            self.outbox[self.outbox_len] = m;
            self.outbox_len += 1;
        }
    }

    fn tell(&mut self, kind: MsgKind, swap_id: u32, seq: u64, text: &str) {
        let mut m = SwapMsg::new(kind);
        m.swap_id = swap_id;
        m.to_id = self.id;
        m.seq = seq;
        m.set_text(text);
        self.send(m);
    }

    /// The messages to send, oldest first; empties the outbox.
    pub fn take_outbox(&mut self) -> &[SwapMsg] {
        let n = std::mem::take(&mut self.outbox_len);
        &self.outbox[..n]
    }

    /// The state to send after this period's step, if it exported one; see
    /// [`ControllerSwap::export_values`].
    pub fn take_export(&mut self) -> Option<Export> {
        self.export.take()
    }

    /// The exported state, then the pending updates handed over with it.
    pub fn export_values(&self, e: &Export) -> &[f64] {
        &self.state[..e.total + e.pending_values]
    }

    /// True once, when this process has been confirmed as the running controller: the shell
    /// raises it to its live priority.
    pub fn take_priority(&mut self) -> bool {
        std::mem::take(&mut self.take_priority)
    }

    /// A swap message that arrived (layout checked here).
    pub fn offer_message(&mut self, m: &SwapMsg) {
        if !m.layout_ok() {
            return;
        }
        match m.kind() {
            Ok(MsgKind::Begin) => {
                if m.from_id == self.id && m.flags & mflags::EXPORT != 0 {
                    self.export_request = Some((m.swap_id, m.seq));
                }
                if let Some(c) = &mut self.candidate {
                    if m.to_id == self.id && m.swap_id == c.swap_id {
                        c.begin = Some((m.seq, m.flags & mflags::EXPORT != 0));
                        c.chunk_mask = 0;
                        c.foreign_total = None;
                    }
                }
            }
            Ok(MsgKind::Done) => {
                if let Some(c) = &mut self.candidate {
                    if m.swap_id == c.swap_id {
                        if m.outcome() == Ok(Outcome::Confirmed) {
                            self.candidate = None;
                            self.take_priority = true;
                        } else {
                            c.failed = true;
                        }
                    }
                }
            }
            _ => {}
        }
    }

    /// True while this candidate waits for the state its BEGIN asked for (only then are the
    /// chunks worth receiving).
    pub fn wants_state(&self) -> bool {
        matches!(
            self.candidate,
            Some(Candidate {
                begin: Some((_, true)),
                imported: false,
                failed: false,
                ..
            })
        )
    }

    /// A chunk of an exported state that arrived; kept when it is one of the state this
    /// candidate's BEGIN asked for (offer the messages that came with it first).
    pub fn offer_chunk(&mut self, ch: &StateChunk) {
        let Some(c) = self.candidate.as_mut() else {
            return;
        };
        let Some((seq, true)) = c.begin else {
            return;
        };
        if !ch.layout_ok()
            || ch.swap_id != c.swap_id
            || ch.seq != seq
            || ch.pending_values as usize > MAX_HANDOVER_VALUES
        {
            return;
        }
        let n = self.state_len;
        if ch.total as usize != n {
            c.foreign_total = Some(ch.total);
            return;
        }
        let (off, len) = (ch.offset as usize, ch.len as usize);
        let all = n + ch.pending_values as usize;
        if off % CHUNK_VALUES != 0
            || len > CHUNK_VALUES
            || off + len > all
            || all > self.state.len()
        {
            return;
        }
        if c.chunk_mask != 0 && c.pending_values != ch.pending_values as usize {
            c.chunk_mask = 0; // chunks of another export of this sample: start over
        }
        self.state[off..off + len].copy_from_slice(&ch.data[..len]);
        c.chunk_mask |= 1 << (off / CHUNK_VALUES);
        c.parameter_version = ch.parameter_version;
        c.pending_values = ch.pending_values as usize;
    }

    /// True once the state exported for this candidate's BEGIN is whole.
    fn state_whole(&self) -> Result<bool, String> {
        let Some(c) = &self.candidate else {
            return Ok(false);
        };
        if let Some(total) = c.foreign_total {
            return Err(format!(
                "the running controller exported {total} state values, this one has {} (another \
                 inverse model or filter order?); swap with handover = \"shadow\"",
                self.state_len
            ));
        }
        let chunks = (self.state_len + c.pending_values)
            .div_ceil(CHUNK_VALUES)
            .max(1);
        Ok(c.chunk_mask == (1u32 << chunks) - 1)
    }

    /// Before the law steps on sample `s` (after the messages and chunks that came with it,
    /// before the estimator updates received for it are queued): import a state and the
    /// exporter's pending updates into `pending`, decide whether to answer.
    pub fn gate<L: ControlLaw + ?Sized>(
        &mut self,
        law: &mut L,
        s: &SensorSample,
        pending: &mut PendingUpdates,
    ) -> Gate {
        let Some(c) = self.candidate else {
            // A confirmed candidate blending its way to its own law keeps tracking.
            if self.blend.is_some() {
                self.track_previous(law, s);
            }
            return Gate::Answer {
                parameter_version: None,
            };
        };
        if c.failed {
            return Gate::Skip;
        }
        let Some((begin, import)) = c.begin else {
            return Gate::Skip;
        };
        if !import {
            return if s.seq >= begin {
                self.track_previous(law, s);
                Gate::Answer {
                    parameter_version: None,
                }
            } else {
                Gate::Skip
            };
        }
        if c.imported {
            return Gate::Answer {
                parameter_version: None,
            };
        }
        if s.seq <= begin {
            return Gate::Skip;
        }
        self.import(law, s, c.swap_id, begin, pending)
    }

    /// A same-kind candidate at the sample after `begin`: import the state exported after
    /// `begin` and the exporter's pending estimator updates, or fail, or ask for a new BEGIN
    /// when the state did not come whole in time.
    fn import<L: ControlLaw + ?Sized>(
        &mut self,
        law: &mut L,
        s: &SensorSample,
        swap_id: u32,
        begin: u64,
        pending: &mut PendingUpdates,
    ) -> Gate {
        if self.state_len + MAX_HANDOVER_VALUES > MAX_STATE_VALUES {
            let why = format!(
                "this controller's state has {} values, a handover carries at most {}; swap with \
                 handover = \"shadow\"",
                self.state_len,
                MAX_STATE_VALUES - MAX_HANDOVER_VALUES
            );
            self.fail(swap_id, s.seq, &why);
            return Gate::Skip;
        }
        let whole = match self.state_whole() {
            Ok(w) => w,
            Err(why) => {
                self.fail(swap_id, s.seq, &why);
                return Gate::Skip;
            }
        };
        if !whole || s.seq != begin + 1 {
            // The state did not come whole before the next sample, or this process missed
            // that sample: the states would not line up. Ask for a new BEGIN.
            self.tell(MsgKind::NeedState, swap_id, s.seq, "");
            if let Some(c) = &mut self.candidate {
                c.begin = None;
            }
            return Gate::Skip;
        }
        // The version and the pending values were set by `offer_chunk`.
        let Some(Candidate {
            parameter_version: v,
            pending_values: m,
            ..
        }) = self.candidate
        else {
            return Gate::Skip;
        };
        let n = self.state_len;
        if !pending.seed_from(&self.state[n..n + m], v) {
            self.fail(
                swap_id,
                s.seq,
                "the estimator updates handed over with the state were malformed",
            );
            return Gate::Skip;
        }
        match law.import_state(&self.state[..n]) {
            Ok(()) => {
                if let Some(c) = &mut self.candidate {
                    c.imported = true;
                }
                Gate::Answer {
                    parameter_version: Some(v),
                }
            }
            Err(e) => {
                self.fail(
                    swap_id,
                    s.seq,
                    &format!("the exported state was rejected: {e}"),
                );
                Gate::Skip
            }
        }
    }

    /// True while this process answers in shadow (a candidate of a cross-kind swap that has
    /// begun and is not confirmed, abandoned or importing).
    fn shadowing(&self) -> bool {
        matches!(
            self.candidate,
            Some(Candidate {
                begin: Some((_, false)),
                failed: false,
                ..
            })
        )
    }

    /// The previous period was not driven by the command this law asked for (another
    /// controller drove, the plant held its field, or a blend changed it): re-run it in
    /// tracking mode on the field the plant applied. Only when the state before that step was
    /// kept and the sample is the next one (a skipped sample leaves the state as it is).
    fn track_previous<L: ControlLaw + ?Sized>(&mut self, law: &mut L, s: &SensorSample) {
        let Some(q) = self.snapshot_seq.take() else {
            return;
        };
        let own = s.controller_id == self.id && s.field_applied == self.prev_law_v;
        if q + 1 != s.seq || own || !s.field_applied.is_finite() {
            return;
        }
        if law.import_state(&self.snapshot).is_err() {
            return; // its own export: refused only if the law changed underneath; keep going
        }
        law.track(
            &self.prev_obs,
            &Applied {
                v: s.field_applied,
                u_d: f64::NAN,
            },
        );
    }

    /// Right before the law steps on `obs` (after the estimator updates due at this sample):
    /// in shadow and while blending, keep the state so the period can be re-run on the
    /// applied command.
    pub fn before_step<L: ControlLaw + ?Sized>(&mut self, law: &L, obs: &Observation) {
        let tracking = self.shadowing() || self.blend.is_some();
        if !tracking || self.snapshot.len() != law.state_len() {
            self.snapshot_seq = None;
            return;
        }
        law.export_state(&mut self.snapshot);
        self.snapshot_seq = Some(obs.seq);
        self.prev_obs = *obs;
    }

    fn fail(&mut self, swap_id: u32, seq: u64, why: &str) {
        self.tell(MsgKind::Failed, swap_id, seq, why);
        if let Some(c) = &mut self.candidate {
            c.failed = true;
        }
    }

    /// The command the plant gets for `s`, the law having asked for `cmd.v`: held at the
    /// applied field until the candidate drives, then blended into the law's own (see the
    /// module's "Bumpless switch").
    fn condition(&mut self, s: &SensorSample, cmd: &mut Command) {
        let drives = s.flags & sensor_flags::HANDOVER != 0;
        if !cmd.v.is_finite() {
            self.blend = None; // an invalid command is the plant's to judge, never hidden
            return;
        }
        if s.controller_id == self.id {
            // It drove the last period: the gap decays at the law's handover bandwidth.
            if let Some(b) = &mut self.blend {
                b.gap *= b.lambda;
                if b.gap.abs() < BLEND_DONE_V {
                    self.blend = None;
                } else {
                    cmd.v += b.gap;
                }
            }
        } else if drives && self.shadowing() && s.field_applied.is_finite() {
            self.blend = Some(Blend {
                gap: s.field_applied - cmd.v,
                lambda: self.lambda,
            });
            cmd.v = s.field_applied;
        }
    }

    /// After the law stepped on `s` and before its command is published: condition the
    /// command (bumpless switch), export the state with the estimator updates still `pending`
    /// when asked to (the running controller).
    pub fn after_step<L: ControlLaw + ?Sized>(
        &mut self,
        law: &L,
        s: &SensorSample,
        cmd: &mut Command,
        parameter_version: u64,
        pending: &PendingUpdates,
    ) {
        self.prev_law_v = cmd.v;
        self.condition(s, cmd);
        if let Some((swap_id, seq)) = self.export_request {
            if seq == s.seq {
                self.export_state(law, swap_id, seq, parameter_version, pending);
            }
            if seq <= s.seq {
                self.export_request = None;
            }
        }
    }

    fn export_state<L: ControlLaw + ?Sized>(
        &mut self,
        law: &L,
        swap_id: u32,
        seq: u64,
        parameter_version: u64,
        pending: &PendingUpdates,
    ) {
        let n = law.state_len();
        if n + MAX_HANDOVER_VALUES > self.state.len().min(MAX_STATE_VALUES) {
            let why = format!(
                "the running controller's state has {n} values, a handover carries at most {}; \
                 swap with handover = \"shadow\"",
                MAX_STATE_VALUES - MAX_HANDOVER_VALUES
            );
            self.tell(MsgKind::Failed, swap_id, seq, &why);
            return;
        }
        law.export_state(&mut self.state[..n]);
        // Updates received, not in effect yet: the candidate cannot be sure to have them all
        // (a slow start, the service's history of one), and one missing is a command that
        // differs from the next boundary on.
        let m = pending.write_to(&mut self.state[n..]);
        self.export = Some(Export {
            swap_id,
            seq,
            parameter_version,
            total: n,
            pending_values: m,
        });
    }
}

impl SwapGate for ControllerSwap {
    fn gate<L: ControlLaw + ?Sized>(
        &mut self,
        law: &mut L,
        s: &SensorSample,
        pending: &mut PendingUpdates,
    ) -> Gate {
        ControllerSwap::gate(self, law, s, pending)
    }
    fn before_step<L: ControlLaw + ?Sized>(&mut self, law: &L, obs: &Observation) {
        ControllerSwap::before_step(self, law, obs)
    }
    fn after_step<L: ControlLaw + ?Sized>(
        &mut self,
        law: &L,
        s: &SensorSample,
        cmd: &mut Command,
        parameter_version: u64,
        pending: &PendingUpdates,
    ) {
        ControllerSwap::after_step(self, law, s, cmd, parameter_version, pending)
    }
}

/// The swap ports of one controller process, around its [`ControllerSwap`].
pub struct SwapPorts {
    _services: Services,
    msg_pub: MsgPub,
    msg_sub: MsgSub,
    chunk_pub: ChunkPub,
    chunk_sub: Option<ChunkSub>,
    live_priority: i32,
}

impl SwapPorts {
    /// Open the swap ports and build the swap side for `law` (a candidate when the launcher
    /// put a swap id in the environment). Call after the node's own ports exist and before
    /// its real-time set-up: a candidate locks its memory here at normal priority (the later
    /// `mlockall` of the set-up then finds nothing left to fault in while it holds the shared
    /// core).
    pub fn open(
        ep: &Endpoint,
        cfg: &RunConfig,
        law: &dyn ControlLaw,
        instance: u32,
    ) -> Result<(Self, ControllerSwap), NodeError> {
        let services = Services::new(ep, false).transport()?;
        let swap_id = env_u32(ENV_SWAP_ID);
        if swap_id.is_some() && cfg.group.scheduling.mlockall {
            // A refusal is reported again by the real-time set-up.
            hysteron_base::rt::try_mlockall();
        }
        let chunk_sub = match swap_id {
            Some(_) => Some(services.chunk_sub().transport()?),
            None => None,
        };
        let ports = SwapPorts {
            msg_pub: services.msg_pub().transport()?,
            msg_sub: services.msg_sub().transport()?,
            chunk_pub: services.chunk_pub().transport()?,
            chunk_sub,
            _services: services,
            live_priority: env_u32(ENV_LIVE_PRIORITY).unwrap_or(0) as i32,
        };
        let side = ControllerSwap::new(law, instance, cfg.group.period_s(), swap_id);
        Ok((ports, side))
    }

    /// Before a period: the messages, then the chunks, that arrived.
    pub fn receive(&self, side: &mut ControllerSwap) {
        while let Ok(Some(m)) = self.msg_sub.receive() {
            side.offer_message(&m);
        }
        if let Some(sub) = self.chunk_sub.as_ref().filter(|_| side.wants_state()) {
            while let Ok(Some(ch)) = sub.receive() {
                side.offer_chunk(&ch);
            }
        }
    }

    /// After the step, before the command goes out: the messages and the exported state.
    pub fn send(&self, side: &mut ControllerSwap) {
        if let Some(e) = side.take_export() {
            self.send_state(side.id, &e, side.export_values(&e));
        }
        for m in side.take_outbox() {
            channel::send(&self.msg_pub, m);
        }
        if side.take_priority() && self.live_priority > 0 {
            // Once, when this process takes over.
            hysteron_base::rt::try_sched_fifo(self.live_priority);
        }
    }

    fn send_state(&self, from_id: u32, e: &Export, values: &[f64]) {
        let all = values.len();
        let mut off = 0;
        while off < all.max(1) {
            let len = (all - off).min(CHUNK_VALUES);
            if let Ok(loan) = self.chunk_pub.loan_uninit() {
                let mut ch = StateChunk {
                    swap_id: e.swap_id,
                    from_id,
                    seq: e.seq,
                    parameter_version: e.parameter_version,
                    total: e.total as u32,
                    offset: off as u32,
                    len: len as u32,
                    pending_values: e.pending_values as u32,
                    ..StateChunk::new()
                };
                ch.data[..len].copy_from_slice(&values[off..off + len]);
                let _ = loan.write_payload(ch).send();
            }
            off += CHUNK_VALUES;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::period::ControllerPeriod;
    use controllers::{ControllerKind, ParamUpdateError, StateError};

    /// A law whose state is the count of periods x and whose command is 100·x; tracking on an
    /// applied field v sets x to v/100 (its command would have been the applied one).
    struct Counter {
        x: f64,
        nan: bool,
    }

    impl ControlLaw for Counter {
        fn kind(&self) -> ControllerKind {
            ControllerKind::Pi
        }
        fn step(&mut self, _: &Observation) -> Command {
            self.x += 1.0;
            Command {
                v: if self.nan { f64::NAN } else { 100.0 * self.x },
                u_d: self.x,
                ym: 0.0,
                sigma: f64::NAN,
            }
        }
        fn track(&mut self, _: &Observation, applied: &Applied) {
            self.x = applied.v / 100.0;
        }
        fn reset(&mut self) {
            self.x = 0.0;
        }
        fn state_len(&self) -> usize {
            1
        }
        fn export_state(&self, out: &mut [f64]) {
            out[0] = self.x;
        }
        fn import_state(&mut self, state: &[f64]) -> Result<(), StateError> {
            self.x = state[0];
            Ok(())
        }
        fn apply_parameters(&mut self, _: &[f64]) -> Result<(), ParamUpdateError> {
            Ok(())
        }
    }

    const SELF: u32 = 7;
    const OLD: u32 = 3;
    const T: f64 = 1e-3;

    fn begin_shadow(side: &mut ControllerSwap, seq: u64) {
        let mut m = SwapMsg::new(MsgKind::Begin);
        m.swap_id = 1;
        m.from_id = OLD;
        m.to_id = SELF;
        m.seq = seq;
        side.offer_message(&m);
    }

    /// One period on sample `seq`: the command the plant gets.
    fn period(
        p: &mut ControllerPeriod<&mut Counter>,
        side: &mut ControllerSwap,
        seq: u64,
        handover: bool,
        applied_by: u32,
        field_applied: f64,
    ) -> f64 {
        let s = SensorSample {
            seq,
            t: seq as f64 * T,
            flags: if handover { sensor_flags::HANDOVER } else { 0 },
            controller_id: applied_by,
            field_applied,
            ..SensorSample::new()
        };
        p.begin(&s, 1, 0, side).unwrap();
        p.step(side).map(|c| c.v).unwrap_or(f64::NAN)
    }

    #[test]
    fn a_shadow_candidate_holds_the_applied_field_at_the_switch_then_blends_into_its_law() {
        let mut law = Counter { x: 0.0, nan: false };
        let mut side = ControllerSwap::new(&law, SELF, T, Some(1));
        let mut p = ControllerPeriod::new(&mut law, SELF);
        begin_shadow(&mut side, 10);
        assert!(
            period(&mut p, &mut side, 9, false, OLD, 900.0).is_nan(),
            "before BEGIN"
        );
        // Warm-up: the old controller drives; the candidate answers with its own law (the
        // plant judges it), its state tracking the applied field from the second period on.
        assert_eq!(period(&mut p, &mut side, 10, false, OLD, 1000.0), 100.0);
        assert_eq!(period(&mut p, &mut side, 11, false, OLD, 5000.0), 5100.0);
        // The plant says the candidate drives: the applied field held, not the law's 6100.
        assert_eq!(period(&mut p, &mut side, 12, true, OLD, 6000.0), 6000.0);
        // It drove: the law tracks the field it was given (x = 60, its command 6100), and
        // the gap of −100 decays by λ = exp(−ω·T) per period.
        let lambda = (-controllers::DEFAULT_HANDOVER_BANDWIDTH * T).exp();
        let mut applied = 6000.0;
        let mut gap = -100.0;
        for seq in 13..40 {
            let v = period(&mut p, &mut side, seq, seq < 20, SELF, applied);
            gap *= lambda;
            let law_v = applied + 100.0;
            assert!(
                (v - (law_v + gap)).abs() < 1e-9,
                "seq {seq}: {v} vs {}",
                law_v + gap
            );
            applied = v;
        }
        // Confirmed: the blend goes on until the gap is gone, then the law drives as it is.
        let mut done = SwapMsg::new(MsgKind::Done);
        done.swap_id = 1;
        done.set_outcome(Outcome::Confirmed);
        side.offer_message(&done);
        assert!(!side.is_candidate() && side.take_priority());
        for seq in 40..400 {
            applied = period(&mut p, &mut side, seq, false, SELF, applied);
        }
        let last = period(&mut p, &mut side, 400, false, SELF, applied);
        assert_eq!(
            last,
            applied + 100.0,
            "no blend left: the law's own command"
        );
        assert!(side.take_outbox().is_empty() && side.take_export().is_none());
    }

    #[test]
    fn a_candidate_fallen_back_on_holds_again_and_an_invalid_command_is_never_hidden() {
        let mut law = Counter { x: 0.0, nan: false };
        let mut side = ControllerSwap::new(&law, SELF, T, Some(1));
        let mut p = ControllerPeriod::new(&mut law, SELF);
        begin_shadow(&mut side, 0);
        assert_eq!(period(&mut p, &mut side, 0, true, OLD, 2000.0), 2000.0);
        // Its command missed the period: the plant fell back on the old controller's field.
        assert_eq!(period(&mut p, &mut side, 1, true, OLD, 2500.0), 2500.0);
        let mut law = Counter { x: 0.0, nan: true };
        let mut side = ControllerSwap::new(&law, SELF, T, Some(1));
        let mut p = ControllerPeriod::new(&mut law, SELF);
        begin_shadow(&mut side, 0);
        assert!(period(&mut p, &mut side, 0, true, OLD, 2000.0).is_nan());
    }

    #[test]
    fn the_running_controller_is_never_conditioned() {
        let mut law = Counter { x: 0.0, nan: false };
        let mut side = ControllerSwap::new(&law, OLD, T, None);
        let mut p = ControllerPeriod::new(&mut law, OLD);
        for seq in 0..5 {
            let v = period(&mut p, &mut side, seq, seq > 2, SELF, 12345.0);
            assert_eq!(v, 100.0 * (seq + 1) as f64);
        }
    }
}
