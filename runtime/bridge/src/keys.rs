//! The key expressions of a group: `hysteron/<group>/<leaf>`. Published: [`TRACE`],
//! [`PARAMETERS`], [`EVENTS`], [`STATUS`], [`SUMMARY`]; queryables: [`STATUS`], [`SWAP`],
//! [`STOP`]. `docs/zenoh.md` gives every payload.

/// Trace rows, one JSON object per put (decimated by `bridge.trace_every`).
pub const TRACE: &str = "trace";
/// Estimator parameter updates, one per put.
pub const PARAMETERS: &str = "parameters";
/// Node starts and ends, swaps, the bridge's own start, the run's end.
pub const EVENTS: &str = "events";
/// The group's status, published periodically and served as a queryable.
pub const STATUS: &str = "status";
/// The run's summary.json, once, at the end.
pub const SUMMARY: &str = "summary";
/// Queryable: a live swap of the controller.
pub const SWAP: &str = "swap";
/// Queryable: stop the group as Ctrl-C does.
pub const STOP: &str = "stop";

/// `hysteron/<group>/<leaf>`.
pub fn key(group: &str, leaf: &str) -> String {
    format!("hysteron/{group}/{leaf}")
}
