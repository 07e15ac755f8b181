//! The hysteron runtime: fixed-layout samples over iceoryx2 shared memory, the fixed-rate
//! clock, the plant/controller/estimator node processes and the `hysteron` launcher.
//!
//! See `ARCHITECTURE.md` at the workspace root for the process and sample map.

pub mod bench_cmd;
pub mod clock;
pub mod config;
pub mod estimation;
pub mod launcher;
pub mod model_cmd;
pub mod node;
pub mod record;
pub mod report;
pub mod rt;
pub mod samples;
pub mod signals;
pub mod summary;
pub mod swap;
pub mod transport;
pub mod util;
pub mod wake;
