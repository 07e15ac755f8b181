//! A group's Zenoh bridge: the telemetry of a running group on key expressions under
//! `hysteron/<group>/…` and its `status`, `swap` and `stop` as queryables, for other hosts
//! (a workstation watching several real-time stages). The loop stays local: the bridge is a
//! process of its own beside the recorder ([`bridge`]), and the remote commands are Zenoh
//! clients ([`remote`]). Payloads are JSON, one object per put, built from the samples' field
//! tables ([`json`]); `docs/zenoh.md` documents the wire.

pub mod bridge;
pub mod json;
pub mod keys;
pub mod remote;
pub mod session;

/// Why the bridge or a remote command failed.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The config, an endpoint or a credentials file cannot be used.
    #[error("{0}")]
    Config(String),
    /// The group's iceoryx2 services.
    #[error(transparent)]
    Transport(#[from] hysteron_base::transport::TransportError),
    /// Zenoh refused an operation.
    #[error("cannot {op}: {detail}")]
    Zenoh {
        /// What was being done.
        op: String,
        /// Zenoh's error.
        detail: String,
    },
}
