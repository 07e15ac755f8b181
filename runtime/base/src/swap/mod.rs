//! The samples and services of a live swap (the protocol is described in the `hysteron`
//! binary's `swap` module): [`messages`] are the fixed-layout samples, [`channel`] opens the
//! group's swap services.

pub mod channel;
pub mod messages;

/// Bits the swap adds to `TraceRow::flags` (high bits, clear of the runtime's own).
pub mod trace_bits {
    /// A handover is under way this period (BEGIN to its end).
    pub const HANDOVER: u32 = 1 << 16;
    /// The first period the new controller's command was applied.
    pub const SWITCH: u32 = 1 << 17;
    /// The old controller's command was applied because the new one's was missing or invalid.
    pub const FALLBACK: u32 = 1 << 18;
    /// The new controller's command was due and did not come within the window while the old
    /// one's did: a deadline the candidate missed (its `max_misses` in a row abandon it).
    pub const CANDIDATE_MISSED: u32 = 1 << 19;
}
