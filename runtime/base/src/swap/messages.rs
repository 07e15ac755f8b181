//! The two sample types of the live swap, exchanged over the group's `swap` and `swap_state`
//! services (see [`super::channel`]).
//!
//! - [`SwapMsg`]: the control and status messages of the protocol, broadcast to the launcher,
//!   the plant and the controllers; each reads what concerns it by [`SwapMsg::kind`] and the
//!   ids it carries. Rare (a handful per swap) and small: the plant and the controllers map
//!   every peer's publisher segment (and, with `mlockall`, fault it in) inside their loop.
//! - [`Exchange`]: `hysteron swap` ↔ launcher (request, acceptance, result), on a service of
//!   its own so a swap command's ports never reach the real-time processes.
//! - [`StateChunk`]: a slice of a controller's exported state (`ControlLaw::export_state`),
//!   published by the running controller right after the step named by `BEGIN` and before its
//!   command for that step, so the candidate has the whole state before the next sample.
//!
//! Both carry a layout hash like every sample of [`crate::samples`]: a node built from another
//! version of this file is refused when it opens the service.
//!
//! The wire layout is `#[repr(C)]` structs of plain integers; the codes they carry (`kind`,
//! `code`, `reason`) are decoded once, here, into [`MsgKind`], [`Outcome`] and [`Reason`]
//! ([`SwapMsg::kind`], ...; an unknown code is an [`UnknownCode`] error) and encoded by
//! [`SwapMsg::new`] and the setters, so nothing above this module handles a raw code.
//!
//! ```
//! use hysteron_base::samples::Sample;
//! use hysteron_base::swap::messages::{Exchange, MsgKind, SwapMsg};
//! let mut m = Exchange::new(MsgKind::Request);
//! m.set_text("controller = \"l1\"");
//! assert_eq!(m.text(), "controller = \"l1\"");
//! assert!(m.layout_ok() && SwapMsg::new(MsgKind::Ready).layout_ok());
//! assert_eq!(m.kind(), Ok(MsgKind::Request));
//! m.kind = 99; // a peer of another version: decoded as an error, never a panic
//! assert!(m.kind().is_err());
//! ```

use crate::samples::{layout_hash, Sample};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Bytes of free text a [`SwapMsg`] carries (a candidate's reason for giving up).
pub const TEXT_BYTES: usize = 384;
/// Bytes of free text an [`Exchange`] carries (a request's TOML, a result's JSON).
pub const EXCHANGE_TEXT_BYTES: usize = 4096;
/// Values per [`StateChunk`].
pub const CHUNK_VALUES: usize = 512;
/// Chunks one exported state may take; so at most `CHUNK_VALUES * MAX_CHUNKS` values.
pub const MAX_CHUNKS: usize = 16;
/// Largest controller state a same-kind handover can carry.
pub const MAX_STATE_VALUES: usize = CHUNK_VALUES * MAX_CHUNKS;

/// A wire code (`kind`, `code`, `reason` of a message) that names no value of its enum: a peer
/// built from another version of this file, or a message not meant for this protocol. The
/// reader ignores the message (and counts or reports it); decoding never panics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} code {code}")]
pub struct UnknownCode {
    /// The enum the code should have named.
    pub what: &'static str,
    /// The code on the wire.
    pub code: u32,
}

/// A `#[repr(u32)]` enum of wire codes: `code()` encodes, `TryFrom<u32>` decodes.
macro_rules! wire_codes {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[repr(u32)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $code, )+
        }

        impl $name {
            /// The wire code.
            pub const fn code(self) -> u32 {
                self as u32
            }
        }

        impl TryFrom<u32> for $name {
            type Error = UnknownCode;
            fn try_from(code: u32) -> Result<Self, UnknownCode> {
                match code {
                    $( $code => Ok($name::$variant), )+
                    _ => Err(UnknownCode { what: stringify!($name), code }),
                }
            }
        }
    };
}

wire_codes! {
    /// What a [`SwapMsg`] or an [`Exchange`] is ([`SwapMsg::kind`], [`Exchange::kind`]).
    /// Direction in brackets: L launcher, P plant, A running controller, B candidate
    /// controller, C the `hysteron swap` command.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum MsgKind {
        /// [C → L] Swap request; `text` = the `SwapSpec` of the config as TOML.
        Request = 1,
        /// [L → C] The request was taken: `swap_id`, `to_id` of the new process.
        Accepted = 2,
        /// [L → C] Final answer: `code` = an [`Outcome`], `text` = the swap record as JSON or
        /// the reason the request was refused.
        Result = 3,
        /// [L → P] A candidate is being started: ids, handover mode, periods, `seq` = first
        /// sequence the handover may begin at (scheduled swaps), `index` = scheduled swap + 1.
        Prepare = 4,
        /// [B → P, L] The candidate has its ports, its real-time set-up and a law of
        /// `state_len` values; it is reading samples.
        Ready = 5,
        /// [P → A, B, L] Handover begins at sample `seq`: with `flags & EXPORT` the running
        /// controller exports its state after answering `seq` and the candidate answers from
        /// `seq + 1`; in shadow the candidate answers from `seq`.
        Begin = 6,
        /// [B → P] The exported state did not arrive whole before the next sample: begin again.
        NeedState = 7,
        /// [B → P, L] The candidate cannot go on (`text` = why).
        Failed = 8,
        /// [P → L, B] The new controller drove the plant for the first time at `seq`; `values`
        /// hold the jump (see [`value`]).
        Switched = 9,
        /// [P → L, A, B] The handover ended: `code` = an [`Outcome`], `reason` why when it
        /// was not confirmed, `values` and `counts` the figures.
        Done = 10,
        /// [L → P] Give up this swap (candidate died, timed out, run ending).
        Abort = 11,
    }
}

/// Bits of [`SwapMsg::flags`].
pub mod flags {
    /// Same-kind handover: the running controller exports its state.
    pub const EXPORT: u32 = 1;
    /// The candidate's config equals the running one: its commands must reproduce the running
    /// controller's to 1e-9 relative while it warms up.
    pub const EXPECT_IDENTICAL: u32 = 2;
}

wire_codes! {
    /// How a swap ended ([`SwapMsg::outcome`] of `DONE`, [`Exchange::outcome`] of `RESULT`).
    /// Serialized (summary.json's `swaps[].outcome`, `hysteron swap --json`) as its
    /// [`Outcome::label`].
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
    #[serde(rename_all = "snake_case")]
    pub enum Outcome {
        /// The new controller drives the plant; the old one was stopped.
        Confirmed = 1,
        /// Abandoned before the switch: the old controller never stopped driving. (The
        /// default: a swap record that says nothing else never drove.)
        #[default]
        Abandoned = 2,
        /// Abandoned after the switch: the old controller took over again at once.
        RolledBack = 3,
        /// The request was refused before anything started (invalid, busy).
        Refused = 4,
        /// The run ended before the handover did.
        Interrupted = 5,
    }
}

impl Outcome {
    /// Label used in summary.json and on the command line (the serde name).
    pub const fn label(self) -> &'static str {
        match self {
            Outcome::Confirmed => "confirmed",
            Outcome::Abandoned => "abandoned",
            Outcome::RolledBack => "rolled_back",
            Outcome::Refused => "refused",
            Outcome::Interrupted => "interrupted",
        }
    }
}

impl core::fmt::Display for Outcome {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.label())
    }
}

wire_codes! {
    /// Why a handover was not confirmed ([`SwapMsg::reason`] of `DONE`).
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
    pub enum Reason {
        /// None (confirmed).
        None = 0,
        /// The candidate sent a non-finite command (`counts[SEQ]`, `values[VALUE]`).
        InvalidCommand = 1,
        /// The candidate missed `counts[MISSES]` deadlines in a row.
        MissedDeadlines = 2,
        /// Same config, imported state, yet a command differed (`values[VALUE]` relative).
        NotReproduced = 3,
        /// The exported state never arrived whole.
        StateLost = 4,
        /// The candidate reported a failure (its `FAILED` text says what).
        CandidateFailed = 5,
        /// The launcher aborted (its record says why).
        Aborted = 6,
    }
}

/// Indices into [`SwapMsg::values`].
pub mod value {
    /// |v_new − v_old| at the first period the new controller drove, V/m.
    pub const JUMP: usize = 0;
    /// The same, relative to max(|v_new|, |v_old|).
    pub const JUMP_REL: usize = 1;
    /// Largest |v_new − v_old| during the warm-up, V/m.
    pub const WARM_MAX_DIFF: usize = 2;
    /// A value that explains the reason (the invalid v, the relative mismatch).
    pub const VALUE: usize = 3;
}

/// Indices into [`SwapMsg::counts`].
pub mod count {
    /// Loop deadline misses (no valid command applied) from BEGIN to the end.
    pub const MISSES_DURING: usize = 0;
    /// Deadlines the candidate missed (its command absent in time), counted whether or not
    /// the old controller covered them.
    pub const CANDIDATE_MISSES: usize = 1;
    /// Periods the old controller's command was applied after the switch (fallback).
    pub const FALLBACKS: usize = 2;
    /// Sequence of BEGIN.
    pub const BEGIN_SEQ: usize = 3;
    /// Sequence at which the handover ended.
    pub const END_SEQ: usize = 4;
    /// CLOCK_MONOTONIC deadline of the switch period, ns (0: no switch).
    pub const SWITCH_DEADLINE_NS: usize = 5;
    /// The sequence a reason refers to.
    pub const SEQ: usize = 6;
    /// Times BEGIN was issued (a lost state begins again).
    pub const BEGINS: usize = 7;
}

/// One message of the swap protocol.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hysteron::SwapMsg")]
#[repr(C)]
pub struct SwapMsg {
    /// Layout hash of the writer.
    pub layout: u64,
    /// A [`MsgKind`] code: read it with [`SwapMsg::kind`].
    pub kind: u32,
    /// Launcher-assigned swap number, from 1.
    pub swap_id: u32,
    /// Controller instance being replaced.
    pub from_id: u32,
    /// Controller instance taking over.
    pub to_id: u32,
    /// See [`flags`].
    pub flags: u32,
    /// An [`Outcome`] code (`DONE`), 0 otherwise: read it with [`SwapMsg::outcome`].
    pub code: u32,
    /// A [`Reason`] code: read it with [`SwapMsg::reason`].
    pub reason: u32,
    /// Scheduled swap index + 1 (0: live request).
    pub index: u32,
    /// Warm-up periods (verification for an import, shadow otherwise).
    pub warm_periods: u32,
    /// Periods the new controller must drive before the old one is stopped.
    pub confirm_periods: u32,
    /// Deadlines in a row the candidate may miss before it is abandoned.
    pub max_misses: u32,
    /// Length of `text` in bytes.
    pub text_len: u32,
    /// Sensor sequence the message names.
    pub seq: u64,
    /// CLOCK_MONOTONIC time the message was written, ns.
    pub stamp_ns: u64,
    /// Exported state length (READY).
    pub state_len: u64,
    /// Figures, see [`value`].
    pub values: [f64; 4],
    /// Counts, see [`count`].
    pub counts: [u64; 8],
    /// UTF-8 text, `text_len` bytes.
    pub text: [u8; TEXT_BYTES],
}

/// A slice of an exported controller state.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hysteron::StateChunk")]
#[repr(C)]
pub struct StateChunk {
    /// Layout hash of the writer.
    pub layout: u64,
    /// The swap this state is for.
    pub swap_id: u32,
    /// Controller instance that exported it.
    pub from_id: u32,
    /// The state is the one after the step that answered this sequence.
    pub seq: u64,
    /// Estimator parameter version in use by the exporter.
    pub parameter_version: u64,
    /// Total values of the state.
    pub total: u32,
    /// Index of this chunk's first value.
    pub offset: u32,
    /// Values in this chunk.
    pub len: u32,
    /// Values after the `total` of the state: the exporter's estimator updates received but
    /// not yet in effect (the nodes' `PendingUpdates::write_to`), so the
    /// candidate applies the same coefficients at the same boundaries.
    pub pending_values: u32,
    /// The values (state, then pending updates); only the first `len` are meaningful.
    pub data: [f64; CHUNK_VALUES],
}

impl Sample for SwapMsg {
    const TYPE_NAME: &'static str = "hysteron::SwapMsg";
    const LAYOUT_DESCRIPTOR: &'static str = "SwapMsg{layout:u64;kind:u32;swap_id:u32;from_id:u32;to_id:u32;flags:u32;code:u32;reason:u32;index:u32;warm_periods:u32;confirm_periods:u32;max_misses:u32;text_len:u32;seq:u64;stamp_ns:u64;state_len:u64;values:[f64;4];counts:[u64;8];text:[u8;384];}";
    const LAYOUT_HASH: u64 = layout_hash(
        Self::LAYOUT_DESCRIPTOR,
        core::mem::size_of::<Self>(),
        core::mem::align_of::<Self>(),
    );
    const SERVICE: &'static str = "swap";
    fn layout(&self) -> u64 {
        self.layout
    }
}

impl Sample for StateChunk {
    const TYPE_NAME: &'static str = "hysteron::StateChunk";
    const LAYOUT_DESCRIPTOR: &'static str = "StateChunk{layout:u64;swap_id:u32;from_id:u32;seq:u64;parameter_version:u64;total:u32;offset:u32;len:u32;pending_values:u32;data:[f64;512];}";
    const LAYOUT_HASH: u64 = layout_hash(
        Self::LAYOUT_DESCRIPTOR,
        core::mem::size_of::<Self>(),
        core::mem::align_of::<Self>(),
    );
    const SERVICE: &'static str = "swap_state";
    fn layout(&self) -> u64 {
        self.layout
    }
}

impl SwapMsg {
    /// An empty message of `kind` with the right layout word.
    pub fn new(kind: MsgKind) -> Self {
        SwapMsg {
            layout: Self::LAYOUT_HASH,
            kind: kind.code(),
            swap_id: 0,
            from_id: 0,
            to_id: 0,
            flags: 0,
            code: 0,
            reason: Reason::None.code(),
            index: 0,
            warm_periods: 0,
            confirm_periods: 0,
            max_misses: 0,
            text_len: 0,
            seq: 0,
            stamp_ns: crate::clock::now_ns(),
            state_len: 0,
            values: [f64::NAN; 4],
            counts: [0; 8],
            text: [0; TEXT_BYTES],
        }
    }

    /// What this message is.
    pub fn kind(&self) -> Result<MsgKind, UnknownCode> {
        MsgKind::try_from(self.kind)
    }

    /// How the swap ended (`DONE`).
    pub fn outcome(&self) -> Result<Outcome, UnknownCode> {
        Outcome::try_from(self.code)
    }

    /// Set the outcome (`DONE`).
    pub fn set_outcome(&mut self, o: Outcome) {
        self.code = o.code();
    }

    /// Why the swap was not confirmed (`DONE`).
    pub fn reason(&self) -> Result<Reason, UnknownCode> {
        Reason::try_from(self.reason)
    }

    /// Set the reason.
    pub fn set_reason(&mut self, r: Reason) {
        self.reason = r.code();
    }

    /// Store `s`, cut at [`TEXT_BYTES`] on a character boundary.
    pub fn set_text(&mut self, s: &str) {
        self.text_len = put_text(&mut self.text, s);
    }

    /// The text (empty when malformed).
    pub fn text(&self) -> &str {
        get_text(&self.text, self.text_len)
    }
}

fn put_text(buf: &mut [u8], s: &str) -> u32 {
    let mut n = s.len().min(buf.len());
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&s.as_bytes()[..n]);
    n as u32
}

fn get_text(buf: &[u8], len: u32) -> &str {
    let n = (len as usize).min(buf.len());
    std::str::from_utf8(&buf[..n]).unwrap_or("")
}

/// `hysteron swap` ↔ launcher: `REQUEST`, `ACCEPTED`, `RESULT`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("hysteron::Exchange")]
#[repr(C)]
pub struct Exchange {
    /// Layout hash of the writer.
    pub layout: u64,
    /// A [`MsgKind`] code ([`MsgKind::Request`], [`MsgKind::Accepted`] or
    /// [`MsgKind::Result`]): read it with [`Exchange::kind`].
    pub kind: u32,
    /// An [`Outcome`] code (RESULT), 0 otherwise: read it with [`Exchange::outcome`].
    pub code: u32,
    /// Launcher's swap number (ACCEPTED, RESULT).
    pub swap_id: u32,
    /// Instance of the new controller process.
    pub to_id: u32,
    /// Request id chosen by `hysteron swap`.
    pub request: u64,
    /// CLOCK_MONOTONIC time the message was written, ns.
    pub stamp_ns: u64,
    /// Length of `text` in bytes.
    pub text_len: u32,
    /// Explicit padding.
    pub reserved: u32,
    /// UTF-8 text: the request's TOML, the result's JSON, or why it was refused.
    pub text: [u8; EXCHANGE_TEXT_BYTES],
}

impl Sample for Exchange {
    const TYPE_NAME: &'static str = "hysteron::Exchange";
    const LAYOUT_DESCRIPTOR: &'static str = "Exchange{layout:u64;kind:u32;code:u32;swap_id:u32;to_id:u32;request:u64;stamp_ns:u64;text_len:u32;reserved:u32;text:[u8;4096];}";
    const LAYOUT_HASH: u64 = layout_hash(
        Self::LAYOUT_DESCRIPTOR,
        core::mem::size_of::<Self>(),
        core::mem::align_of::<Self>(),
    );
    const SERVICE: &'static str = "swap_request";
    fn layout(&self) -> u64 {
        self.layout
    }
}

impl Exchange {
    /// An empty message of `kind`.
    pub fn new(kind: MsgKind) -> Self {
        Exchange {
            layout: Self::LAYOUT_HASH,
            kind: kind.code(),
            code: 0,
            swap_id: 0,
            to_id: 0,
            request: 0,
            stamp_ns: crate::clock::now_ns(),
            text_len: 0,
            reserved: 0,
            text: [0; EXCHANGE_TEXT_BYTES],
        }
    }

    /// What this message is.
    pub fn kind(&self) -> Result<MsgKind, UnknownCode> {
        MsgKind::try_from(self.kind)
    }

    /// The answer (`RESULT`).
    pub fn outcome(&self) -> Result<Outcome, UnknownCode> {
        Outcome::try_from(self.code)
    }

    /// Set the answer (`RESULT`).
    pub fn set_outcome(&mut self, o: Outcome) {
        self.code = o.code();
    }

    /// Store `s`, cut at [`EXCHANGE_TEXT_BYTES`] on a character boundary.
    pub fn set_text(&mut self, s: &str) {
        self.text_len = put_text(&mut self.text, s);
    }

    /// The text (empty when malformed).
    pub fn text(&self) -> &str {
        get_text(&self.text, self.text_len)
    }
}

impl StateChunk {
    /// An empty chunk with the right layout word.
    pub fn new() -> Self {
        StateChunk {
            layout: Self::LAYOUT_HASH,
            swap_id: 0,
            from_id: 0,
            seq: 0,
            parameter_version: 0,
            total: 0,
            offset: 0,
            len: 0,
            pending_values: 0,
            data: [0.0; CHUNK_VALUES],
        }
    }
}

impl Default for StateChunk {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descriptors_match_the_layout() {
        // The descriptor is written by hand (the samples macro is private to that module):
        // check it names every field with its size, so an edit of one without the other fails.
        let size = |d: &str| -> usize {
            // Fields end at ';' outside brackets ("[f64;4]" has one inside).
            let mut fields = Vec::new();
            let (mut depth, mut start) = (0, d.find('{').unwrap() + 1);
            for (i, ch) in d.char_indices() {
                match ch {
                    '[' => depth += 1,
                    ']' => depth -= 1,
                    ';' if depth == 0 => {
                        fields.push(&d[start..i]);
                        start = i + 1;
                    }
                    _ => {}
                }
            }
            fields
                .into_iter()
                .filter_map(|f| f.split_once(':').map(|(_, t)| t))
                .map(|t| match t {
                    "u64" | "f64" => 8,
                    "u32" => 4,
                    t if t.starts_with('[') => {
                        let (ty, n) = t[1..t.len() - 1].split_once(';').unwrap();
                        let n: usize = n.parse().unwrap();
                        n * match ty {
                            "u8" => 1,
                            "u32" => 4,
                            _ => 8,
                        }
                    }
                    other => panic!("type {other}"),
                })
                .sum()
        };
        assert_eq!(
            size(SwapMsg::LAYOUT_DESCRIPTOR),
            core::mem::size_of::<SwapMsg>()
        );
        assert_eq!(
            size(StateChunk::LAYOUT_DESCRIPTOR),
            core::mem::size_of::<StateChunk>()
        );
        assert_eq!(
            size(Exchange::LAYOUT_DESCRIPTOR),
            core::mem::size_of::<Exchange>()
        );
        assert_ne!(SwapMsg::LAYOUT_HASH, StateChunk::LAYOUT_HASH);
        assert_ne!(
            SwapMsg::LAYOUT_HASH,
            crate::samples::ActuatorCommand::LAYOUT_HASH
        );
    }

    #[test]
    fn text_is_cut_on_a_char_boundary() {
        let mut m = SwapMsg::new(MsgKind::Failed);
        let long = "é".repeat(TEXT_BYTES);
        m.set_text(&long);
        assert!(m.text_len as usize <= TEXT_BYTES);
        assert!(m.text().chars().all(|c| c == 'é'));
        m.text_len = 7; // cuts 'é' in half: malformed reads as empty, never garbage
        assert_eq!(m.text(), "");
    }

    #[test]
    fn codes_round_trip_and_unknown_codes_are_errors() {
        for code in 0..16 {
            if let Ok(k) = MsgKind::try_from(code) {
                assert_eq!(k.code(), code);
            }
            if let Ok(o) = Outcome::try_from(code) {
                assert_eq!(o.code(), code);
                let json = serde_json::to_string(&o).unwrap();
                assert_eq!(json, format!("\"{}\"", o.label()));
                assert_eq!(serde_json::from_str::<Outcome>(&json).unwrap(), o);
            }
            if let Ok(r) = Reason::try_from(code) {
                assert_eq!(r.code(), code);
            }
        }
        // The codes of the wire (what peers of this version send) are fixed.
        assert_eq!((MsgKind::Request.code(), MsgKind::Abort.code()), (1, 11));
        assert_eq!(
            (Outcome::Confirmed.code(), Outcome::Interrupted.code()),
            (1, 5)
        );
        assert_eq!((Reason::None.code(), Reason::Aborted.code()), (0, 6));
        assert_eq!(Outcome::RolledBack.label(), "rolled_back");

        let mut m = SwapMsg::new(MsgKind::Done);
        assert_eq!(m.reason(), Ok(Reason::None));
        assert!(m.outcome().is_err(), "no outcome set");
        m.set_outcome(Outcome::RolledBack);
        m.set_reason(Reason::InvalidCommand);
        assert_eq!(
            (m.kind(), m.outcome(), m.reason()),
            (
                Ok(MsgKind::Done),
                Ok(Outcome::RolledBack),
                Ok(Reason::InvalidCommand)
            )
        );
        m.kind = 0;
        m.code = 6;
        m.reason = 7;
        assert_eq!(
            m.kind(),
            Err(UnknownCode {
                what: "MsgKind",
                code: 0
            })
        );
        assert!(m.outcome().is_err() && m.reason().is_err());
        assert_eq!(m.reason().unwrap_err().to_string(), "unknown Reason code 7");
    }
}
