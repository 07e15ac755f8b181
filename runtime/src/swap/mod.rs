//! Swapping a controller process live: `hysteron swap` while `hysteron up` runs, and
//! `[[swap]]` entries of the config.
//!
//! The protocol, between the launcher (L), the plant (P), the running controller (A) and the
//! new one (B):
//!
//! 1. L starts B (one SCHED_FIFO priority below A, which shares its core) and tells P what is
//!    coming (`PREPARE`).
//! 2. B opens the group's services and announces itself (`READY`). P names the sample at
//!    which the handover begins (`BEGIN` k, published before sample k). Same kind: A exports
//!    its state, with the estimator updates it holds that are not in effect yet, right after
//!    answering k and before publishing that command, B imports both and answers from k + 1 — bumpless: with the same config its commands are bit-identical to
//!    A's, and P checks that (1e-9 relative) for `verify_periods`. Another kind: B answers
//!    from k in shadow, for `shadow_periods`.
//! 3. P switches the accepted command source at the next sample boundary after the warm-up:
//!    from then on B's commands drive, A's are held as a fallback for the same period.
//! 4. After `confirm_periods` good periods P confirms (`DONE`); L stops A. The trace marks the
//!    periods ([`trace_bits`]), summary.json lists the swaps, the plots mark the switches.
//!
//! Failure: B does not start, does not connect, misses `max_misses` deadlines in a row,
//! sends a non-finite command, or (same config) does not reproduce A — B is abandoned and A,
//! which never stopped computing, keeps or takes back the plant in the same period; `hysteron
//! swap` exits non-zero with the reason.
//!
//! Files: [`messages`] (samples), [`channel`] (services), [`config`] (`[[swap]]`), [`plant`],
//! [`controller`], [`supervisor`] (launcher), [`record`], [`cli`].

pub use hysteron_base::swap::{channel, messages, trace_bits};
pub use hysteron_config::swap as config;
pub use hysteron_nodes::swap::{controller, plant};

pub mod cli;
pub mod record;
pub mod supervisor;
