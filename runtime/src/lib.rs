//! The `hysteron` binary's library: the commands (`up`, `check`, `status`, `model`, `bench`,
//! `swap`, `chaos`, `reproduce`), the launcher and its supervision, the recorder,
//! `summary.json` and `report.md`.
//!
//! The layers below are their own crates, so the compiler keeps the direction:
//! `hysteron-base` (clock, real-time set-up, signals, the wait, samples, transport) ←
//! `hysteron-config` (the run config) ← `hysteron-nodes` (the node processes and their
//! periods) ← this crate. They are re-exported under their old paths (`runtime::samples`,
//! `runtime::config`, `runtime::node`, …) for the commands and the tests.
//!
//! See `ARCHITECTURE.md` at the workspace root for the process and sample map.

pub use hysteron_base::{clock, rt, samples, signals, transport, wake};
pub use hysteron_config as config;
pub use hysteron_nodes as node;

pub mod bench_cmd;
pub mod bridge;
pub mod chaos;
pub mod error;
pub mod estimation;
pub mod fit_cmd;
pub mod launcher;
pub mod model_cmd;
pub mod process;
pub mod record;
pub mod remote_cmd;
pub mod report;
pub mod reproduce;
pub mod rowtime;
pub mod schema_cmd;
pub mod summary;
pub mod swap;
pub mod telemetry_cmd;
pub mod util;
