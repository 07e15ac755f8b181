//! The swap services of a group: `hysteron/<group>/swap` ([`SwapMsg`]: launcher, plant,
//! controllers), `hysteron/<group>/swap_state` ([`StateChunk`], controllers only) and
//! `hysteron/<group>/swap_request` ([`Exchange`]: launcher and `hysteron swap` commands),
//! sized for the two controllers of a handover plus stale ports of processes that died, and
//! their clean-up.
//!
//! Sizes matter here: a process maps (and, under `mlockall`, faults in) the data segment of
//! every publisher it receives from, on its first `receive` after that publisher appeared —
//! inside the plant's and the controllers' loops. A segment is about payload × subscribers ×
//! buffer, so the services the loop reads are kept small, and the swap command's traffic goes
//! to a service the loop never reads.
//!
//! The launcher creates them (`create = true`) next to the group's other services; every other
//! process opens them and must match the creator's layout hash.

use super::messages::{Exchange, StateChunk, SwapMsg, MAX_CHUNKS};
use crate::samples::Sample;
use crate::transport::{service_name, Endpoint, PubSub, Svc, PREFIX};
use anyhow::{anyhow, Result};
use iceoryx2::node::NodeView;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use std::time::Duration;

const LAYOUT_KEY: &str = "hysteron.layout";

/// Subscriber buffer of the message service: a swap is a handful of messages and every party
/// drains at least every few ms.
pub const MSG_BUFFER: usize = 8;

/// Ports of the message service: launcher, plant, two live controllers, and stale ports of
/// processes killed before their node was cleaned.
const MSG_PORTS: usize = 6;
/// Ports of the state service: the two controllers of a handover and stale ones.
const STATE_PORTS: usize = 4;
/// Ports of the request service: the launcher and concurrent `hysteron swap` commands.
const EXCHANGE_PORTS: usize = 10;
/// Subscriber buffer of the request service.
const EXCHANGE_BUFFER: usize = 8;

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

fn open_or_create<T: Sample>(
    ep: &Endpoint,
    create: bool,
    ports: usize,
    buffer: usize,
) -> Result<PubSub<T>> {
    let name = service_name(&ep.group, T::SERVICE)?;
    let layout = format!("{:016x}", T::LAYOUT_HASH);
    let builder = ep
        .node
        .service_builder(&name)
        .publish_subscribe::<T>()
        .max_publishers(ports)
        .max_subscribers(ports)
        .subscriber_max_buffer_size(buffer)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_nodes(16);
    let key: AttributeKey = LAYOUT_KEY
        .try_into()
        .map_err(|e| anyhow!("bad attribute key: {e:?}"))?;
    let val: AttributeValue = layout
        .as_str()
        .try_into()
        .map_err(|e| anyhow!("bad attribute value: {e:?}"))?;
    if create {
        let spec = AttributeSpecifier::new()
            .define(&key, &val)
            .map_err(|e| anyhow!("{e:?}"))?;
        builder
            .create_with_attributes(&spec)
            .map_err(|e| anyhow!("cannot create service {}: {e:?}", name.as_str()))
    } else {
        let verifier = AttributeVerifier::new()
            .require(&key, &val)
            .map_err(|e| anyhow!("{e:?}"))?;
        builder
            .open_with_attributes(&verifier)
            .map_err(|e| match e {
                PublishSubscribeOpenError::IncompatibleAttributes
                | PublishSubscribeOpenError::IncompatibleTypes => anyhow!(
                    "sample layout mismatch on {}: this process expects {} (hash {layout}); start \
                 every process of the group from the same hysteron binary",
                    name.as_str(),
                    T::LAYOUT_DESCRIPTOR
                ),
                PublishSubscribeOpenError::DoesNotExist => anyhow!(
                    "group {:?} is not running (no service {}); start it with `hysteron up`, see \
                 `hysteron status`",
                    ep.group,
                    name.as_str()
                ),
                other => anyhow!("cannot open service {}: {other:?}", name.as_str()),
            })
    }
}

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
            msg: open_or_create::<SwapMsg>(ep, create, MSG_PORTS, MSG_BUFFER)?,
            state: open_or_create::<StateChunk>(ep, create, STATE_PORTS, MAX_CHUNKS)?,
        })
    }

    /// The request service (`create`: the launcher; `hysteron swap` opens it).
    pub fn exchange(ep: &Endpoint, create: bool) -> Result<PubSub<Exchange>> {
        open_or_create::<Exchange>(ep, create, EXCHANGE_PORTS, EXCHANGE_BUFFER)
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
            .map_err(|e| anyhow!("swap state publisher: {e:?}"))
    }

    /// A chunk subscriber that holds a whole exported state.
    pub fn chunk_sub(&self) -> Result<ChunkSub> {
        self.state
            .subscriber_builder()
            .buffer_size(MAX_CHUNKS)
            .create()
            .map_err(|e| anyhow!("swap state subscriber: {e:?}"))
    }
}

/// A publisher on a message service.
pub fn msg_pub(svc: &PubSub<SwapMsg>) -> Result<MsgPub> {
    svc.publisher_builder()
        .create()
        .map_err(|e| anyhow!("swap message publisher: {e:?}"))
}

/// A subscriber on a message service.
pub fn msg_sub(svc: &PubSub<SwapMsg>) -> Result<MsgSub> {
    svc.subscriber_builder()
        .buffer_size(MSG_BUFFER)
        .create()
        .map_err(|e| anyhow!("swap message subscriber: {e:?}"))
}

/// A publisher on the request service.
pub fn exchange_pub(svc: &PubSub<Exchange>) -> Result<ExchangePub> {
    svc.publisher_builder()
        .create()
        .map_err(|e| anyhow!("swap request publisher: {e:?}"))
}

/// A subscriber on the request service.
pub fn exchange_sub(svc: &PubSub<Exchange>) -> Result<ExchangeSub> {
    svc.subscriber_builder()
        .buffer_size(EXCHANGE_BUFFER)
        .create()
        .map_err(|e| anyhow!("swap request subscriber: {e:?}"))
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
/// group is alive (after [`crate::transport::cleanup_group`] succeeded).
pub fn remove_stale(ep: &Endpoint) -> usize {
    let mut n = 0;
    for suffix in [SwapMsg::SERVICE, StateChunk::SERVICE, Exchange::SERVICE] {
        if let Ok(name) = service_name(&ep.group, suffix) {
            // SAFETY: no process of this group is alive (the caller checked), so nobody uses it.
            if unsafe {
                ep.node
                    .force_remove_service(&name, MessagingPattern::PublishSubscribe)
            }
            .unwrap_or(false)
            {
                n += 1;
            }
        }
    }
    n
}

/// Remove the resources of dead nodes of `group` (a candidate that crashed leaves its ports
/// behind until this runs). Returns how many were removed.
pub fn remove_dead_nodes(group: &str) -> usize {
    let prefix = format!("{PREFIX}/{group}/");
    let mut removed = 0;
    let _ = Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::Dead(v) = state {
            let ours = v
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().starts_with(&prefix));
            if ours
                && v.blocking_remove_stale_resources(Duration::from_secs(1))
                    .is_ok()
            {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    });
    removed
}

/// An iceoryx2 node named `hysteron/<group>/<role>/<instance>` for a process that is not one
/// of the transport's roles (`hysteron swap` is `swap`).
pub fn endpoint(group: &str, role: &str, instance: u32) -> Result<Endpoint> {
    let name = format!("{PREFIX}/{group}/{role}/{instance}");
    let node_name =
        NodeName::new(&name).map_err(|e| anyhow!("invalid node name {name:?}: {e:?}"))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow!("cannot create iceoryx2 node {name}: {e:?}"))?;
    Ok(Endpoint {
        group: group.to_string(),
        node,
    })
}
