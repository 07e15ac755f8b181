//! The swap services' ports: `hysteron/<group>/swap` ([`SwapMsg`]: launcher, plant,
//! controllers), `hysteron/<group>/swap_state` ([`StateChunk`], controllers only) and
//! `hysteron/<group>/swap_request` ([`Exchange`]: launcher and `hysteron swap` commands).
//!
//! The services themselves — names, sizes, layout check, clean-up — are entries of the
//! transport's one catalogue ([`crate::transport`]); this module only opens them and builds the
//! swap-specific ports on top. The launcher creates them (`create = true`) next to the group's
//! other services; every other process opens them and must match the creator's layout hash.

use super::messages::{Exchange, StateChunk, SwapMsg, MAX_CHUNKS};
use crate::samples::Sample;
use crate::transport::{Endpoint, PubSub, Qos, Result, Svc, TransportError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use std::time::Duration;

/// Subscriber buffer of the message service (the catalogue's size).
pub const MSG_BUFFER: usize = crate::transport::SWAP_MSG_BUFFER;

/// The swap services' shapes do not depend on the run's QoS (only the trace's does).
const ANY_QOS: Qos = Qos {
    trace_buffer: 0,
    lossless_trace: false,
};

/// The swap message publisher of a process.
pub type MsgPub = Publisher<Svc, SwapMsg, ()>;
/// The swap message subscriber of a process.
pub type MsgSub = Subscriber<Svc, SwapMsg, ()>;
/// A state-chunk publisher.
pub type ChunkPub = Publisher<Svc, StateChunk, ()>;
/// A state-chunk subscriber.
pub type ChunkSub = Subscriber<Svc, StateChunk, ()>;
/// A request/result publisher.
pub type ExchangePub = Publisher<Svc, Exchange, ()>;
/// A request/result subscriber.
pub type ExchangeSub = Subscriber<Svc, Exchange, ()>;

/// The swap services of a group; hold them for as long as their ports are used.
pub struct Services {
    /// `swap`: protocol messages.
    pub msg: PubSub<SwapMsg>,
    /// `swap_state`: exported controller state.
    pub state: PubSub<StateChunk>,
}

impl Services {
    /// Open (plant, controllers) the services of the loop's processes.
    pub fn new(ep: &Endpoint, create: bool) -> Result<Self> {
        Ok(Services {
            msg: ep.pubsub::<SwapMsg>(&ANY_QOS, create)?,
            state: ep.pubsub::<StateChunk>(&ANY_QOS, create)?,
        })
    }

    /// The request service (`create`: the launcher; `hysteron swap` opens it).
    pub fn exchange(ep: &Endpoint, create: bool) -> Result<PubSub<Exchange>> {
        ep.pubsub::<Exchange>(&ANY_QOS, create)
    }

    /// A message publisher.
    pub fn msg_pub(&self) -> Result<MsgPub> {
        msg_pub(&self.msg)
    }

    /// A message subscriber.
    pub fn msg_sub(&self) -> Result<MsgSub> {
        msg_sub(&self.msg)
    }

    /// A chunk publisher.
    pub fn chunk_pub(&self) -> Result<ChunkPub> {
        self.state
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| TransportError::iceoryx("create the swap state publisher", e))
    }

    /// A chunk subscriber that holds a whole exported state.
    pub fn chunk_sub(&self) -> Result<ChunkSub> {
        self.state
            .subscriber_builder()
            .buffer_size(MAX_CHUNKS)
            .create()
            .map_err(|e| TransportError::iceoryx("create the swap state subscriber", e))
    }
}

/// A publisher on a message service.
pub fn msg_pub(svc: &PubSub<SwapMsg>) -> Result<MsgPub> {
    svc.publisher_builder()
        .create()
        .map_err(|e| TransportError::iceoryx("create the swap message publisher", e))
}

/// A subscriber on a message service.
pub fn msg_sub(svc: &PubSub<SwapMsg>) -> Result<MsgSub> {
    svc.subscriber_builder()
        .buffer_size(MSG_BUFFER)
        .create()
        .map_err(|e| TransportError::iceoryx("create the swap message subscriber", e))
}

/// A publisher on the request service.
pub fn exchange_pub(svc: &PubSub<Exchange>) -> Result<ExchangePub> {
    svc.publisher_builder()
        .create()
        .map_err(|e| TransportError::iceoryx("create the swap request publisher", e))
}

/// A subscriber on the request service.
pub fn exchange_sub(svc: &PubSub<Exchange>) -> Result<ExchangeSub> {
    svc.subscriber_builder()
        .buffer_size(crate::transport::SWAP_EXCHANGE_BUFFER)
        .create()
        .map_err(|e| TransportError::iceoryx("create the swap request subscriber", e))
}

/// Send one message; a failure is reported, never fatal to the loop (the protocol's timeouts
/// cover a lost message).
pub fn send<T: Sample>(p: &Publisher<Svc, T, ()>, m: &T) -> bool {
    match p.loan_uninit() {
        Ok(l) => l.write_payload(*m).send().is_ok(),
        Err(_) => false,
    }
}

/// Remove the swap services of `group` left by a killed run. Call only when no process of the
/// group is alive (after [`crate::transport::cleanup_group`] succeeded, which removes them too).
pub fn remove_stale(ep: &Endpoint) -> usize {
    ep.remove_stale_swap_services()
}

/// Remove the resources of dead nodes of `group` (a candidate that crashed leaves its ports
/// behind until this runs). Returns how many were removed.
pub fn remove_dead_nodes(group: &str) -> usize {
    crate::transport::remove_dead_nodes(group, Duration::from_secs(1))
}

/// An iceoryx2 node named `hysteron/<group>/<role>/<instance>` for a process that is not one
/// of the transport's roles (`hysteron swap` is `swap`).
pub fn endpoint(group: &str, role: &str, instance: u32) -> Result<Endpoint> {
    Endpoint::named(group, role, instance)
}
