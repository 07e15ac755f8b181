//! The base layer of the hysteron runtime: everything a node process needs below its period
//! and above the kernel and iceoryx2 — the CLOCK_MONOTONIC clock and absolute sleep
//! ([`clock`]), pinning, SCHED_FIFO and mlockall ([`rt`]), SIGINT/SIGTERM ([`signals`]), the
//! one way a node waits for a sample ([`wake`]), the fixed-layout samples ([`samples`], and the
//! swap's own in [`swap`]) and the group's iceoryx2 services ([`transport`]).
//!
//! Nothing here knows the config, the physics or the control laws; the layers above
//! (`hysteron-config`, `hysteron-nodes`, the `hysteron` binary) depend on this crate, never
//! the other way round.

pub mod clock;
pub mod rights;
pub mod rt;
pub mod samples;
pub mod signals;
pub mod swap;
pub mod transport;
pub mod wake;
