//! The controller's side of a swap, in every controller process.
//!
//! - As the **running** controller: when `BEGIN` names it as `from` with an export, it writes
//!   its state (`ControlLaw::export_state`) and the estimator updates it has received but
//!   not applied yet ([`PendingUpdates`]) right after the step that answers `BEGIN`'s sample
//!   and *before* publishing that command, so the whole state is in the candidate's queue
//!   before the plant can publish the next sample.
//! - As the **candidate** (started by the launcher with `HYSTERON_SWAP_ID` in its
//!   environment): it announces itself once its ports and real-time set-up are done, answers
//!   nothing until `BEGIN`, then either imports the state exported after sample `seq`, adds
//!   the handed-over updates to its own queue and answers from `seq + 1` (same kind), or answers from `seq` on in shadow. It starts one
//!   SCHED_FIFO priority below the running controller (which shares its core), so its
//!   start-up never delays the command that drives the plant, and takes the configured
//!   priority when the plant confirms the switch.
//!
//! - **Tracking in shadow** (bumpless transfer): a shadow candidate's own commands never reach
//!   the plant, so states that integrate them (L1's predictor and filter, the inverse filter's
//!   hysteresis model, a PI integrator) would drift away from the plant's. Before each shadow
//!   step it keeps its state ([`ControllerSide::before_step`]); when the next sample says
//!   another controller's command was applied (`controller_id`), it goes back to that state and
//!   re-runs the period with `ControlLaw::track` on the field the plant applied
//!   (`field_applied`), so at the switch its state is the one it would have had if it had been
//!   watching the applied command all along. The sample carries the applied field but not the
//!   driving law's u_d, so the laws take their model's output at that field in its place.
//!
//! Nothing here allocates after [`ControllerSide::new`]; the periodic calls are iceoryx2
//! receives, in shadow one state export and (after a period another controller drove) one
//! import per period, and, once per swap, the handover export or import.

pub use crate::controller::period::Gate;
use crate::controller::period::SwapGate;
use crate::pending::{PendingUpdates, MAX_HANDOVER_VALUES};
use crate::{NodeError, TransportResult};
use controllers::{Applied, Command, ControlLaw, Observation};
use hysteron_base::samples::{Sample, SensorSample};
use hysteron_base::swap::channel::{self, ChunkPub, ChunkSub, MsgPub, MsgSub, Services};
use hysteron_base::swap::messages::{
    flags as mflags, kind, outcome, StateChunk, SwapMsg, CHUNK_VALUES, MAX_STATE_VALUES,
};
use hysteron_base::transport::Endpoint;
use hysteron_config::RunConfig;

/// Environment of a candidate: its swap id.
pub const ENV_SWAP_ID: &str = "HYSTERON_SWAP_ID";
/// Environment of a candidate: the SCHED_FIFO priority to take once confirmed (0: none).
pub const ENV_LIVE_PRIORITY: &str = "HYSTERON_SWAP_PRIORITY";

#[derive(Debug, Clone, Copy)]
struct Candidate {
    swap_id: u32,
    /// BEGIN's sequence and whether the state is imported.
    begin: Option<(u64, bool)>,
    imported: bool,
    failed: bool,
    chunk_mask: u32,
    parameter_version: u64,
    /// Values of the exporter's pending estimator updates after the state.
    pending_values: usize,
}

/// Swap ports and buffers of one controller process.
pub struct ControllerSide {
    id: u32,
    _services: Services,
    msg_pub: MsgPub,
    msg_sub: MsgSub,
    chunk_pub: ChunkPub,
    chunk_sub: Option<ChunkSub>,
    state: Vec<f64>,
    state_len: usize,
    export: Option<(u32, u64)>,
    candidate: Option<Candidate>,
    live_priority: i32,
    /// Shadow tracking: the law's state before its step on `prev_obs`.
    snapshot: Vec<f64>,
    snapshot_seq: Option<u64>,
    prev_obs: Observation,
}

fn env_u32(name: &str) -> Option<u32> {
    std::env::var(name).ok()?.parse().ok()
}

impl ControllerSide {
    /// Open the swap ports. Call after the node's own ports exist and before its real-time
    /// set-up: a candidate locks its memory here at normal priority (the later `mlockall` of
    /// the set-up then finds nothing left to fault in while it holds the shared core).
    pub fn new(
        ep: &Endpoint,
        cfg: &RunConfig,
        law: &dyn ControlLaw,
        instance: u32,
    ) -> Result<Self, NodeError> {
        let services = Services::new(ep, false).transport()?;
        let candidate = env_u32(ENV_SWAP_ID).map(|swap_id| Candidate {
            swap_id,
            begin: None,
            imported: false,
            failed: false,
            chunk_mask: 0,
            parameter_version: 0,
            pending_values: 0,
        });
        if candidate.is_some() && cfg.group.scheduling.mlockall {
            // A refusal is reported again by the real-time set-up.
            hysteron_base::rt::try_mlockall();
        }
        let state_len = law.state_len();
        let chunk_sub = if candidate.is_some() {
            Some(services.chunk_sub().transport()?)
        } else {
            None
        };
        Ok(ControllerSide {
            id: instance,
            msg_pub: services.msg_pub().transport()?,
            msg_sub: services.msg_sub().transport()?,
            chunk_pub: services.chunk_pub().transport()?,
            chunk_sub,
            _services: services,
            // the state, then the pending estimator updates
            state: vec![0.0; state_len.clamp(1, MAX_STATE_VALUES) + MAX_HANDOVER_VALUES],
            state_len,
            export: None,
            candidate,
            live_priority: env_u32(ENV_LIVE_PRIORITY).unwrap_or(0) as i32,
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
        })
    }

    /// True for a process started as a swap candidate that has not been confirmed yet.
    pub fn is_candidate(&self) -> bool {
        self.candidate.is_some()
    }

    /// A candidate tells the plant and the launcher it is ready (call after the real-time
    /// set-up, before the loop).
    pub fn announce(&mut self) {
        if let Some(c) = &self.candidate {
            let mut m = SwapMsg::new(kind::READY);
            m.swap_id = c.swap_id;
            m.to_id = self.id;
            m.state_len = self.state_len as u64;
            channel::send(&self.msg_pub, &m);
        }
    }

    fn tell(&self, kind: u32, swap_id: u32, seq: u64, text: &str) {
        let mut m = SwapMsg::new(kind);
        m.swap_id = swap_id;
        m.to_id = self.id;
        m.seq = seq;
        m.set_text(text);
        channel::send(&self.msg_pub, &m);
    }

    fn take_messages(&mut self) {
        while let Ok(Some(m)) = self.msg_sub.receive() {
            if !m.layout_ok() {
                continue;
            }
            match m.kind {
                kind::BEGIN => {
                    if m.from_id == self.id && m.flags & mflags::EXPORT != 0 {
                        self.export = Some((m.swap_id, m.seq));
                    }
                    if let Some(c) = &mut self.candidate {
                        if m.to_id == self.id && m.swap_id == c.swap_id {
                            c.begin = Some((m.seq, m.flags & mflags::EXPORT != 0));
                            c.chunk_mask = 0;
                        }
                    }
                }
                kind::DONE => {
                    if let Some(c) = &mut self.candidate {
                        if m.swap_id == c.swap_id {
                            if m.code == outcome::CONFIRMED {
                                self.candidate = None;
                                if self.live_priority > 0 {
                                    // Once, when this process takes over.
                                    hysteron_base::rt::try_sched_fifo(self.live_priority);
                                }
                            } else {
                                c.failed = true;
                            }
                        }
                    }
                }
                _ => {}
            }
        }
    }

    /// Take chunks of the state exported after `seq`; true once it is whole.
    fn take_chunks(&mut self, swap_id: u32, seq: u64) -> Result<bool, String> {
        let Some(sub) = &self.chunk_sub else {
            return Ok(false);
        };
        let Some(c) = self.candidate.as_mut() else {
            return Ok(false);
        };
        let n = self.state_len;
        while let Ok(Some(ch)) = sub.receive() {
            if !ch.layout_ok()
                || ch.swap_id != swap_id
                || ch.seq != seq
                || ch.pending_values as usize > MAX_HANDOVER_VALUES
            {
                continue;
            }
            if ch.total as usize != n {
                return Err(format!(
                    "the running controller exported {} state values, this one has {n} (another \
                     inverse model or filter order?); swap with handover = \"shadow\"",
                    ch.total
                ));
            }
            let (off, len) = (ch.offset as usize, ch.len as usize);
            let all = n + ch.pending_values as usize;
            if off % CHUNK_VALUES != 0 || len > CHUNK_VALUES || off + len > all {
                continue;
            }
            if c.chunk_mask != 0 && c.pending_values != ch.pending_values as usize {
                c.chunk_mask = 0; // chunks of another export of this sample: start over
            }
            self.state[off..off + len].copy_from_slice(&ch.data[..len]);
            c.chunk_mask |= 1 << (off / CHUNK_VALUES);
            c.parameter_version = ch.parameter_version;
            c.pending_values = ch.pending_values as usize;
        }
        let chunks = (n + c.pending_values).div_ceil(CHUNK_VALUES).max(1);
        Ok(c.chunk_mask == (1u32 << chunks) - 1)
    }

    /// Before the law steps on sample `s` (and before the estimator updates received for it
    /// are queued): take messages, import a state and the exporter's pending updates into
    /// `pending`, decide whether to answer.
    pub fn gate<L: ControlLaw + ?Sized>(
        &mut self,
        law: &mut L,
        s: &SensorSample,
        pending: &mut PendingUpdates,
    ) -> Gate {
        self.take_messages();
        let Some(c) = self.candidate else {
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
            self.fail(swap_id, s.seq, &format!(
                "this controller's state has {} values, a handover carries at most {}; swap with handover = \"shadow\"",
                self.state_len, MAX_STATE_VALUES - MAX_HANDOVER_VALUES
            ));
            return Gate::Skip;
        }
        let whole = match self.take_chunks(swap_id, begin) {
            Ok(w) => w,
            Err(why) => {
                self.fail(swap_id, s.seq, &why);
                return Gate::Skip;
            }
        };
        if !whole || s.seq != begin + 1 {
            // The state did not come whole before the next sample, or this process missed
            // that sample: the states would not line up. Ask for a new BEGIN.
            self.tell(kind::NEED_STATE, swap_id, s.seq, "");
            if let Some(c) = &mut self.candidate {
                c.begin = None;
            }
            return Gate::Skip;
        }
        // The version and the pending values were set by `take_chunks`.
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

    /// Shadow: the previous period was driven by another controller (or by none: the plant
    /// held its field), so re-run it in tracking mode on the field the plant applied. Only when
    /// the state before that step was kept and the sample is the next one (a skipped sample
    /// leaves the state as it is).
    fn track_previous<L: ControlLaw + ?Sized>(&mut self, law: &mut L, s: &SensorSample) {
        let Some(q) = self.snapshot_seq.take() else {
            return;
        };
        if q + 1 != s.seq || s.controller_id == self.id || !s.field_applied.is_finite() {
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
    /// in shadow, keep the state so the period can be re-run on the applied command.
    pub fn before_step<L: ControlLaw + ?Sized>(&mut self, law: &L, obs: &Observation) {
        if !self.shadowing() || self.snapshot.len() != law.state_len() {
            self.snapshot_seq = None;
            return;
        }
        law.export_state(&mut self.snapshot);
        self.snapshot_seq = Some(obs.seq);
        self.prev_obs = *obs;
    }

    fn fail(&mut self, swap_id: u32, seq: u64, why: &str) {
        self.tell(kind::FAILED, swap_id, seq, why);
        if let Some(c) = &mut self.candidate {
            c.failed = true;
        }
    }

    /// After the law stepped on `s` and before its command is published: export the state
    /// with the estimator updates still `pending` when asked to (the running controller).
    pub fn after_step<L: ControlLaw + ?Sized>(
        &mut self,
        law: &L,
        s: &SensorSample,
        _cmd: &mut Command,
        parameter_version: u64,
        pending: &PendingUpdates,
    ) {
        if let Some((swap_id, seq)) = self.export {
            if seq == s.seq {
                self.export_state(law, swap_id, seq, parameter_version, pending);
            }
            if seq <= s.seq {
                self.export = None;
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
            self.tell(kind::FAILED, swap_id, seq, &format!(
                "the running controller's state has {n} values, a handover carries at most {}; swap with handover = \"shadow\"",
                MAX_STATE_VALUES - MAX_HANDOVER_VALUES
            ));
            return;
        }
        law.export_state(&mut self.state[..n]);
        // Updates received, not in effect yet: the candidate cannot be sure to have them all
        // (a slow start, the service's history of one), and one missing is a command that
        // differs from the next boundary on.
        let m = pending.write_to(&mut self.state[n..]);
        let all = n + m;
        let mut off = 0;
        while off < all.max(1) {
            let len = (all - off).min(CHUNK_VALUES);
            if let Ok(loan) = self.chunk_pub.loan_uninit() {
                let mut ch = StateChunk {
                    swap_id,
                    from_id: self.id,
                    seq,
                    parameter_version,
                    total: n as u32,
                    offset: off as u32,
                    len: len as u32,
                    pending_values: m as u32,
                    ..StateChunk::new()
                };
                ch.data[..len].copy_from_slice(&self.state[off..off + len]);
                let _ = loan.write_payload(ch).send();
            }
            off += CHUNK_VALUES;
        }
    }
}

impl SwapGate for ControllerSide {
    fn gate<L: ControlLaw + ?Sized>(
        &mut self,
        law: &mut L,
        s: &SensorSample,
        pending: &mut PendingUpdates,
    ) -> Gate {
        ControllerSide::gate(self, law, s, pending)
    }
    fn before_step<L: ControlLaw + ?Sized>(&mut self, law: &L, obs: &Observation) {
        ControllerSide::before_step(self, law, obs)
    }
    fn after_step<L: ControlLaw + ?Sized>(
        &mut self,
        law: &L,
        s: &SensorSample,
        cmd: &mut Command,
        parameter_version: u64,
        pending: &PendingUpdates,
    ) {
        ControllerSide::after_step(self, law, s, cmd, parameter_version, pending)
    }
}
