//! The measurement and reporting pieces of `hysteron bench`: compute timing of the
//! real controller, the machine's stalls under a spinning thread (oslat's measurement), the
//! baseline timer loop, the raw iceoryx2 ping-pong, CPU use from `/proc`,
//! HdrHistogram `.hgrm` files, plots, `bench.json` / `bench.md`, and the verdict.
//!
//! The crate starts no process: the `hysteron` binary spawns the ping-pong peer and the loop's
//! launcher and hands their results here.

pub mod compute;
pub mod cpu;
pub mod hgrm;
pub mod hist;
pub mod ipc;
pub mod machine;
pub mod report;
pub mod rt;
pub mod stalls;
pub mod timer;
pub mod trace;
pub mod verdict;
