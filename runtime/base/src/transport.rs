//! iceoryx2 plumbing for one group: service names under `hysteron/<group>/`, one catalogue of
//! every service of a group (the swap's included) with its shape, sized for two controllers at
//! once (the live swap), layout attributes checked at connect, stale resource clean-up over
//! the whole catalogue, the list of running groups, and [`TransportError`], whose variants tell
//! the failures apart. Every iceoryx2 node of hysteron is built by [`node_builder`] on
//! [`ipc_config`]: each user's groups live under a per-user root and shared-memory prefix
//! ([`root`]), so `status` lists the caller's groups and users never share a file.
//!
//! ```no_run
//! use hysteron_base::transport::{Endpoint, Qos, Role};
//! use hysteron_base::samples::SensorSample;
//! let ep = Endpoint::new("demo", Role::Launcher, 0).unwrap();
//! let sensor = ep.pubsub::<SensorSample>(&Qos::for_rate(1000.0), true).unwrap();
//! let _sub = sensor.subscriber_builder().create().unwrap();
//! ```

use crate::samples::{
    ActuatorCommand, Control, ExternalAnswer, ExternalObservation, ParameterUpdate, Sample,
    SensorSample, TraceRow,
};
use crate::swap::messages::{Exchange, StateChunk, SwapMsg, MAX_CHUNKS};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::collections::BTreeMap;
use std::sync::OnceLock;
use std::time::Duration;

pub mod root;

/// The iceoryx2 service flavour used everywhere (inter-process, single-threaded ports).
pub type Svc = ipc::Service;
/// A publish-subscribe service of one sample type.
pub type PubSub<T> = PubSubFactory<Svc, T, ()>;
/// An event service (wake-ups).
pub type Event = EventFactory<Svc>;

/// Prefix of every node and service name.
pub const PREFIX: &str = "hysteron";
const LAYOUT_KEY: &str = "hysteron.layout";
const GROUP_KEY: &str = "hysteron.group";

/// Why a transport operation failed, told apart by variant (the text is for people).
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The service exists with another sample layout: a process built from another hysteron.
    #[error(
        "sample layout mismatch on {service}: this process expects {expected} (hash {hash}) but \
         the group was created by a hysteron binary with another layout; rebuild and start every \
         process of the group from the same binary"
    )]
    LayoutMismatch {
        /// Full service name.
        service: String,
        /// The layout descriptor this process was built with.
        expected: &'static str,
        /// Its layout hash (hex).
        hash: String,
    },
    /// A service of the group does not exist: the group is not running.
    #[error(
        "group {group:?} is not running (no service {service}): start it with `hysteron up` \
         (the launcher starts the nodes), see `hysteron status`"
    )]
    NotRunning {
        /// The group.
        group: String,
        /// Full name of the missing service.
        service: String,
    },
    /// A process of the group is alive, or its services exist.
    #[error(
        "group {group:?} is already running: {by} — stop it (Ctrl-C in its terminal, or kill \
         those processes) or choose another name with --set group.name=…"
    )]
    AlreadyRunning {
        /// The group.
        group: String,
        /// What shows it: its live nodes (`plant (pid 12)`, …) or a service that exists.
        by: String,
    },
    /// Resources of dead nodes could not be removed.
    #[error(
        "could not remove stale iceoryx2 resources of dead nodes of group {group:?}: {detail} \
         (files of another user under this user's IPC root or in /dev/shm? remove them or run \
         as that user)"
    )]
    StaleResources {
        /// The group.
        group: String,
        /// iceoryx2's errors, one per node.
        detail: String,
    },
    /// A node, service or attribute name iceoryx2 refuses.
    #[error("invalid {what} {name:?}: {detail}")]
    InvalidName {
        /// `node name`, `service name`, `attribute`.
        what: &'static str,
        /// The name.
        name: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The per-user IPC root cannot be used (another user's directory, a file in its place).
    #[error("cannot use the hysteron IPC directory {path}: {detail}")]
    IpcRoot {
        /// The directory concerned.
        path: String,
        /// What is wrong and the fix.
        detail: String,
    },
    /// Any other iceoryx2 failure, with the operation that failed.
    #[error("cannot {op}: {detail}")]
    Iceoryx {
        /// What was being done (`create iceoryx2 node hysteron/g/plant/1`, …).
        op: String,
        /// iceoryx2's error.
        detail: String,
    },
}

impl TransportError {
    /// An iceoryx2 failure of `op`.
    pub fn iceoryx(op: impl Into<String>, e: impl std::fmt::Debug) -> Self {
        TransportError::Iceoryx {
            op: op.into(),
            detail: format!("{e:?}"),
        }
    }
}

/// Result of a transport operation.
pub type Result<T, E = TransportError> = std::result::Result<T, E>;

/// Who a process is in a group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Role {
    /// `hysteron up`: supervisor and recorder.
    Launcher,
    /// The plant simulator, the clock.
    Plant,
    /// Inverse filter + control law.
    Controller,
    /// Online parameter estimator.
    Estimator,
}

impl Role {
    /// Name used in node names, reports and `status`.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Launcher => "launcher",
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Estimator => "estimator",
        }
    }

    /// Parse [`Role::as_str`].
    pub fn parse(s: &str) -> Option<Role> {
        Some(match s {
            "launcher" => Role::Launcher,
            "plant" => Role::Plant,
            "controller" => Role::Controller,
            "estimator" => Role::Estimator,
            _ => return None,
        })
    }

    /// Event id a node sends on the `ready` event once all its ports exist.
    pub fn ready_id(self) -> usize {
        match self {
            Role::Launcher => 0,
            Role::Plant => 1,
            Role::Controller => 2,
            Role::Estimator => 3,
        }
    }
}

/// Quality of service derived from the config, identical in every process of a group (an
/// opener's settings are requirements that must match what the creator chose).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Recorder buffer in samples: the launcher runs at normal priority and may be
    /// descheduled; this much slack is kept before a trace row would be overwritten.
    pub trace_buffer: usize,
    /// Lockstep: the plant never runs more than half the recorder's buffer ahead of what the
    /// launcher acknowledged (`Control` RECORDED), so no row is lost however fast the loop
    /// goes. Realtime: the plant never waits for the recorder; an overwritten row is lost and
    /// counted.
    pub lossless_trace: bool,
}

impl Qos {
    /// Two seconds of trace rows, within [1024, 65536]; lossy (realtime).
    pub fn for_rate(rate_hz: f64) -> Self {
        let two_seconds = (rate_hz * 2.0).ceil() as usize;
        Qos {
            trace_buffer: two_seconds.clamp(1024, 65_536),
            lossless_trace: false,
        }
    }

    /// [`Qos::for_rate`], lossless in lockstep (the config's `GroupConfig::qos`).
    pub fn for_mode(rate_hz: f64, lockstep: bool) -> Self {
        Qos {
            lossless_trace: lockstep,
            ..Qos::for_rate(rate_hz)
        }
    }
}

/// Subscriber buffer of a publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Buffer {
    /// This many samples.
    Fixed(usize),
    /// The run's [`Qos::trace_buffer`].
    Trace,
}

/// The shape of one publish-subscribe service, identical in every process of a group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PubSubShape {
    publishers: usize,
    subscribers: usize,
    buffer: Buffer,
    history: usize,
    safe_overflow: bool,
}

/// Sensor samples the estimator keeps. It runs at normal priority beside two real-time
/// processes on two cores and must see every sample: a skipped turning point of the field
/// desynchronizes its hysteresis model from the actuator for good (311 samples were lost in
/// realtime with a buffer of 4). 2048 are 0.2 s at 10 kHz, about 1.7 MB of shared memory.
pub const ESTIMATOR_SENSOR_BUFFER: usize = 2048;

/// Subscriber buffer of the launcher's parameter recorder: in lockstep the estimator answers
/// every sample and the loop runs flat out, so the launcher (normal priority, polling every
/// few ms) needs tens of ms of updates in hand. Only the service maximum: the nodes keep 64.
pub const PARAMETER_RECORD_BUFFER: usize = 4096;

/// Subscriber buffer of the swap message service: a swap is a handful of messages and every
/// party drains at least every few ms.
pub const SWAP_MSG_BUFFER: usize = 8;
/// Subscriber buffer of the swap request service.
pub const SWAP_EXCHANGE_BUFFER: usize = 8;

/// Most nodes that may use one service of a group.
const MAX_NODES: usize = 16;

/// The catalogue: every publish-subscribe service of a group with its shape. Creation, opening
/// and [`cleanup_group`] all read it, so a service cannot be created without being cleaned up.
///
/// Sizes: a live swap runs two controllers, and a killed process leaves its port behind until
/// its node is cleaned up, so every count has room for both plus one stale. The swap services
/// are sized small on purpose: a process maps (and, under `mlockall`, faults in) the data
/// segment of every publisher it receives from, on its first `receive` after that publisher
/// appeared — inside the plant's and the controllers' loops. A segment is about payload ×
/// subscribers × buffer, so the services the loop reads are kept small, and the swap command's
/// traffic goes to a service the loop never reads (`swap_request`).
const PUBSUB_CATALOGUE: [(&str, PubSubShape); 10] = [
    // plant → controllers (2), estimator, launcher-side tools (the controller keeps 4 and
    // answers the newest; the estimator, at normal priority, keeps ESTIMATOR_SENSOR_BUFFER so
    // a scheduling hiccup does not cost it samples)
    (
        SensorSample::SERVICE,
        PubSubShape {
            publishers: 2,
            subscribers: 8,
            buffer: Buffer::Fixed(ESTIMATOR_SENSOR_BUFFER),
            history: 0,
            safe_overflow: true,
        },
    ),
    // controllers (2 live + stale) → plant
    (
        ActuatorCommand::SERVICE,
        PubSubShape {
            publishers: 6,
            subscribers: 2,
            buffer: Buffer::Fixed(8),
            history: 0,
            safe_overflow: true,
        },
    ),
    // estimator → controllers (2), plant (lockstep pacing), the launcher's recorder
    // (`parameters.csv`, which needs the deep buffer) and the Zenoh bridge; history 1 so a
    // restarted controller starts from the newest coefficients.
    (
        ParameterUpdate::SERVICE,
        PubSubShape {
            publishers: 3,
            subscribers: 7,
            buffer: Buffer::Fixed(PARAMETER_RECORD_BUFFER),
            history: 1,
            safe_overflow: true,
        },
    ),
    // plant → the launcher's recorder and the Zenoh bridge (one live, one a killed bridge
    // left until its successor removes it). Flow control is ours (see `Qos::lossless_trace`):
    // iceoryx2's blocking back-pressure is not used, so a publisher can never wedge on a slow
    // subscriber, and a bridge only ever loses its own rows.
    (
        TraceRow::SERVICE,
        PubSubShape {
            publishers: 2,
            subscribers: 3,
            buffer: Buffer::Trace,
            history: 0,
            safe_overflow: true,
        },
    ),
    // launcher ↔ plant
    (
        Control::SERVICE,
        PubSubShape {
            publishers: 2,
            subscribers: 4,
            buffer: Buffer::Fixed(8),
            history: 1,
            safe_overflow: true,
        },
    ),
    // swap protocol messages: launcher, plant, two live controllers and stale ports
    (
        SwapMsg::SERVICE,
        PubSubShape {
            publishers: 6,
            subscribers: 6,
            buffer: Buffer::Fixed(SWAP_MSG_BUFFER),
            history: 0,
            safe_overflow: true,
        },
    ),
    // exported controller state: the two controllers of a handover and stale ones
    (
        StateChunk::SERVICE,
        PubSubShape {
            publishers: 4,
            subscribers: 4,
            buffer: Buffer::Fixed(MAX_CHUNKS),
            history: 0,
            safe_overflow: true,
        },
    ),
    // swap requests and results: the launcher and concurrent `hysteron swap` commands
    (
        Exchange::SERVICE,
        PubSubShape {
            publishers: 10,
            subscribers: 10,
            buffer: Buffer::Fixed(SWAP_EXCHANGE_BUFFER),
            history: 0,
            safe_overflow: true,
        },
    ),
    // controller nodes of kind "external" (2 live + stale) → their programs, and back; each
    // message names its instance. Small: the program answers one observation at a time.
    (
        ExternalObservation::SERVICE,
        PubSubShape {
            publishers: 4,
            subscribers: 4,
            buffer: Buffer::Fixed(8),
            history: 0,
            safe_overflow: true,
        },
    ),
    (
        ExternalAnswer::SERVICE,
        PubSubShape {
            publishers: 4,
            subscribers: 4,
            buffer: Buffer::Fixed(8),
            history: 0,
            safe_overflow: true,
        },
    ),
];

fn shape(suffix: &str) -> Option<PubSubShape> {
    PUBSUB_CATALOGUE
        .iter()
        .find(|(s, _)| *s == suffix)
        .map(|(_, sh)| *sh)
}

/// Event services of a group.
pub mod events {
    /// Plant → controllers and estimator: a sensor sample is there.
    pub const SENSOR: &str = "sensor";
    /// Controllers → plant: a command is there.
    pub const COMMAND: &str = "command";
    /// Estimator → controllers and plant: an update (or lockstep acknowledgement) is there.
    pub const PARAMETERS: &str = "parameters";
    /// Launcher → plant: a control message is there.
    pub const CONTROL: &str = "control";
    /// Nodes → launcher: all ports of the node exist (event id = role).
    pub const READY: &str = "ready";
    /// Controller node → external program: an observation is there.
    pub const EXTERNAL_OBSERVATION: &str = "external_observation";
    /// External program → controller node: an answer is there.
    pub const EXTERNAL_ANSWER: &str = "external_answer";
    /// All event names: the event part of the catalogue, for clean-up.
    pub const ALL: [&str; 7] = [
        SENSOR,
        COMMAND,
        PARAMETERS,
        CONTROL,
        READY,
        EXTERNAL_OBSERVATION,
        EXTERNAL_ANSWER,
    ];
}

/// Every publish-subscribe service suffix of a group (the swap's included), for clean-up.
pub const PUBSUB_SERVICES: [&str; PUBSUB_CATALOGUE.len()] = {
    let mut out = [""; PUBSUB_CATALOGUE.len()];
    let mut i = 0;
    while i < out.len() {
        out[i] = PUBSUB_CATALOGUE[i].0;
        i += 1;
    }
    out
};

/// `hysteron/<group>/<suffix>`.
pub fn service_name(group: &str, suffix: &str) -> Result<ServiceName> {
    let s = format!("{PREFIX}/{group}/{suffix}");
    s.as_str()
        .try_into()
        .map_err(|e| TransportError::InvalidName {
            what: "service name",
            name: s.clone(),
            detail: format!("{e:?}"),
        })
}

/// `hysteron/<group>/<role>/<instance>`; `status` and clean-up parse it back.
pub fn node_name(group: &str, role: Role, instance: u32) -> String {
    named_node(group, role.as_str(), instance)
}

fn named_node(group: &str, role: &str, instance: u32) -> String {
    format!("{PREFIX}/{group}/{role}/{instance}")
}

fn invalid_attribute(v: &str, e: impl std::fmt::Debug) -> TransportError {
    TransportError::InvalidName {
        what: "attribute",
        name: v.to_string(),
        detail: format!("{e:?}"),
    }
}

fn attr_key(k: &str) -> Result<AttributeKey> {
    k.try_into().map_err(|e| invalid_attribute(k, e))
}

fn attr_val(v: &str) -> Result<AttributeValue> {
    v.try_into().map_err(|e| invalid_attribute(v, e))
}

/// The iceoryx2 config of every node of this process: iceoryx2's defaults (config files
/// iceoryx2 would look up are not read, so every process of a user agrees) with the root path
/// and file prefix of [`root::location`], whose directories are created 0700 on first use.
/// Built once per process; a failure names the directory and the fix.
pub fn ipc_config() -> Result<&'static Config> {
    static CONFIG: OnceLock<std::result::Result<Config, root::RootProblem>> = OnceLock::new();
    CONFIG
        .get_or_init(|| {
            let loc = root::location();
            loc.prepare()?;
            let bad = |what: &str, v: &str| root::RootProblem {
                path: loc.root.display().to_string(),
                detail: format!(
                    "iceoryx2 refuses {v:?} as its {what}; set {} to a shorter plain path",
                    root::ROOT_ENV
                ),
            };
            // iceoryx2 joins file names to the root path as text: it must end in '/'.
            let root_str = format!("{}/", loc.root.display());
            let root_path =
                Path::new(root_str.as_bytes()).map_err(|_| bad("root path", &root_str))?;
            let prefix = FileName::new(loc.prefix.as_bytes())
                .map_err(|_| bad("file prefix", &loc.prefix))?;
            let mut config = Config::default();
            config.global.set_root_path(&root_path);
            config.global.prefix = prefix;
            Ok(config)
        })
        .as_ref()
        .map_err(|p| TransportError::IpcRoot {
            path: p.path.clone(),
            detail: p.detail.clone(),
        })
}

/// A node builder on [`ipc_config`] with iceoryx2's signal handling off (it stays ours,
/// [`crate::signals`]): the one way any hysteron process (nodes, launcher, status, swap,
/// bench, tests) makes an iceoryx2 node.
pub fn node_builder() -> Result<NodeBuilder> {
    quiet_iceoryx();
    Ok(NodeBuilder::new()
        .config(ipc_config()?)
        .signal_handling_mode(SignalHandlingMode::Disabled))
}

/// One process's iceoryx2 node in a group.
pub struct Endpoint {
    /// The group name.
    pub group: String,
    /// The iceoryx2 node owning every port of this process.
    pub node: Node<Svc>,
}

impl Endpoint {
    /// Create this process's node. Signal handling stays ours ([`crate::signals`]).
    pub fn new(group: &str, role: Role, instance: u32) -> Result<Self> {
        Self::named(group, role.as_str(), instance)
    }

    /// A node named `hysteron/<group>/<role>/<instance>` for a process that is not one of the
    /// [`Role`]s (`hysteron swap` is `swap`).
    pub fn named(group: &str, role: &str, instance: u32) -> Result<Self> {
        quiet_iceoryx();
        let name = named_node(group, role, instance);
        let node_name = NodeName::new(&name).map_err(|e| TransportError::InvalidName {
            what: "node name",
            name: name.clone(),
            detail: format!("{e:?}"),
        })?;
        let node = node_builder()?
            .name(&node_name)
            .create::<Svc>()
            .map_err(|e| TransportError::iceoryx(format!("create iceoryx2 node {name}"), e))?;
        Ok(Endpoint {
            group: group.to_string(),
            node,
        })
    }

    /// Open (or, for the launcher, create) the publish-subscribe service of `T`, shaped as the
    /// catalogue says. Opening requires the creator's layout hash: a node built from another
    /// version fails with [`TransportError::LayoutMismatch`].
    pub fn pubsub<T: Sample>(&self, qos: &Qos, create: bool) -> Result<PubSub<T>> {
        let name = service_name(&self.group, T::SERVICE)?;
        // A sample type outside the catalogue is a programming error, found by the first test.
        let sh = shape(T::SERVICE)
            .unwrap_or_else(|| panic!("service {} is not in the catalogue", T::SERVICE));
        let buffer = match sh.buffer {
            Buffer::Fixed(n) => n,
            Buffer::Trace => qos.trace_buffer,
        };
        let layout = format!("{:016x}", T::LAYOUT_HASH);
        let builder = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(sh.publishers)
            .max_subscribers(sh.subscribers)
            .subscriber_max_buffer_size(buffer)
            .history_size(sh.history)
            .enable_safe_overflow(sh.safe_overflow)
            .max_nodes(MAX_NODES);
        let layout_key = attr_key(LAYOUT_KEY)?;
        let layout_val = attr_val(&layout)?;
        if create {
            let spec = AttributeSpecifier::new()
                .define(&layout_key, &layout_val)
                .map_err(|e| TransportError::iceoryx("define the layout attribute", e))?
                .define(&attr_key(GROUP_KEY)?, &attr_val(&self.group)?)
                .map_err(|e| TransportError::iceoryx("define the group attribute", e))?;
            builder.create_with_attributes(&spec).map_err(|e| match e {
                PublishSubscribeCreateError::AlreadyExists => TransportError::AlreadyRunning {
                    group: self.group.clone(),
                    by: format!(
                        "its service {} exists (see `hysteron status`)",
                        name.as_str()
                    ),
                },
                other => {
                    TransportError::iceoryx(format!("create service {}", name.as_str()), other)
                }
            })
        } else {
            let verifier = AttributeVerifier::new()
                .require(&layout_key, &layout_val)
                .map_err(|e| TransportError::iceoryx("require the layout attribute", e))?;
            builder
                .open_with_attributes(&verifier)
                .map_err(|e| match e {
                    PublishSubscribeOpenError::IncompatibleAttributes
                    | PublishSubscribeOpenError::IncompatibleTypes => {
                        TransportError::LayoutMismatch {
                            service: name.as_str().to_string(),
                            expected: T::LAYOUT_DESCRIPTOR,
                            hash: layout.clone(),
                        }
                    }
                    PublishSubscribeOpenError::DoesNotExist => TransportError::NotRunning {
                        group: self.group.clone(),
                        service: name.as_str().to_string(),
                    },
                    other => {
                        TransportError::iceoryx(format!("open service {}", name.as_str()), other)
                    }
                })
        }
    }

    /// Open (or create) the event service `suffix` (one of [`events::ALL`]).
    pub fn event(&self, suffix: &str, create: bool) -> Result<Event> {
        let name = service_name(&self.group, suffix)?;
        let builder = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(16)
            .max_listeners(8)
            .event_id_max_value(16)
            .max_nodes(MAX_NODES);
        if create {
            builder.create().map_err(|e| match e {
                EventCreateError::AlreadyExists => TransportError::AlreadyRunning {
                    group: self.group.clone(),
                    by: format!("its event {} exists (see `hysteron status`)", name.as_str()),
                },
                other => TransportError::iceoryx(format!("create event {}", name.as_str()), other),
            })
        } else {
            builder.open().map_err(|e| match e {
                EventOpenError::DoesNotExist => TransportError::NotRunning {
                    group: self.group.clone(),
                    service: name.as_str().to_string(),
                },
                other => TransportError::iceoryx(format!("open event {}", name.as_str()), other),
            })
        }
    }

    /// Remove by force the services `suffixes` of this group (`pattern`: their messaging
    /// pattern); returns how many existed.
    ///
    /// # Safety
    /// No process of the group may be alive: nobody may use these services.
    unsafe fn force_remove(&self, suffixes: &[&str], pattern: MessagingPattern) -> usize {
        let mut removed = 0;
        for suffix in suffixes {
            if let Ok(name) = service_name(&self.group, suffix) {
                // SAFETY: the caller guarantees that no process of the group is alive.
                if unsafe { self.node.force_remove_service(&name, pattern) }.unwrap_or(false) {
                    removed += 1;
                }
            }
        }
        removed
    }

    /// Remove the swap services of this group left by a killed run; returns how many existed.
    /// Call only when no process of the group is alive (after [`cleanup_group`] succeeded,
    /// which removes them too).
    pub fn remove_stale_swap_services(&self) -> usize {
        // SAFETY: the caller's contract, as documented.
        unsafe {
            self.force_remove(
                &[SwapMsg::SERVICE, StateChunk::SERVICE, Exchange::SERVICE],
                MessagingPattern::PublishSubscribe,
            )
        }
    }
}

/// A node found by [`list_nodes`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeEntry {
    /// Group name.
    pub group: String,
    /// Role in the group.
    pub role: String,
    /// Instance number.
    pub instance: u32,
    /// Process id.
    pub pid: i32,
    /// Process alive.
    pub alive: bool,
}

fn parse_node_name(name: &str) -> Option<(String, String, u32)> {
    let rest = name.strip_prefix(PREFIX)?.strip_prefix('/')?;
    let mut parts = rest.rsplitn(3, '/');
    let instance = parts.next()?.parse().ok()?;
    let role = parts.next()?.to_string();
    let group = parts.next()?.to_string();
    Some((group, role, instance))
}

/// The operation named when listing nodes fails: it names the directory listed.
fn list_op() -> String {
    format!(
        "list iceoryx2 nodes under {}",
        root::location().root.display()
    )
}

/// Every hysteron node of the calling user (under its [`ipc_config`] root), alive or dead.
pub fn list_nodes() -> Result<Vec<NodeEntry>> {
    quiet_iceoryx();
    let config = ipc_config()?;
    let mut out = Vec::new();
    Node::<Svc>::list(config, |state| {
        let (view_details, alive) = match &state {
            NodeState::Alive(v) => (v.details().clone(), true),
            NodeState::Dead(v) => (v.details().clone(), false),
            _ => (None, false),
        };
        if let Some(d) = view_details {
            if let Some((group, role, instance)) = parse_node_name(d.name().as_str()) {
                out.push(NodeEntry {
                    group,
                    role,
                    instance,
                    pid: d.process_id().value(),
                    alive,
                });
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::iceoryx(list_op(), e))?;
    Ok(out)
}

/// The calling user's running groups and their nodes, for `hysteron status`.
pub fn running_groups() -> Result<BTreeMap<String, Vec<NodeEntry>>> {
    let mut map: BTreeMap<String, Vec<NodeEntry>> = BTreeMap::new();
    for n in list_nodes()?.into_iter().filter(|n| n.alive) {
        map.entry(n.group.clone()).or_default().push(n);
    }
    for v in map.values_mut() {
        v.sort_by(|a, b| (&a.role, a.instance).cmp(&(&b.role, b.instance)));
    }
    Ok(map)
}

/// What [`cleanup_group`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes of the group whose resources were removed.
    pub dead_nodes_removed: usize,
    /// Services of the group removed by force (left behind by a killed group).
    pub services_removed: usize,
}

/// What a pass over the nodes of one group found.
struct GroupNodes {
    /// Live nodes: `role (pid N)`.
    alive: Vec<String>,
    /// Dead nodes whose stale resources were removed.
    dead_removed: usize,
    /// iceoryx2's errors for dead nodes that could not be removed.
    failures: Vec<String>,
}

/// List the nodes of `group`, removing the stale resources of its dead ones (each within
/// `timeout`): a SIGKILLed process leaves them behind
/// (<https://github.com/eclipse-iceoryx/iceoryx2/issues/601>).
fn sweep_group(group: &str, timeout: Duration) -> Result<GroupNodes> {
    quiet_iceoryx();
    let mut found = GroupNodes {
        alive: Vec::new(),
        dead_removed: 0,
        failures: Vec::new(),
    };
    let config = ipc_config()?;
    Node::<Svc>::list(config, |state| {
        match state {
            NodeState::Alive(v) => {
                if let Some(d) = v.details() {
                    if let Some((g, role, _)) = parse_node_name(d.name().as_str()) {
                        if g == group {
                            found
                                .alive
                                .push(format!("{role} (pid {})", d.process_id().value()));
                        }
                    }
                }
            }
            NodeState::Dead(v) => {
                let ours = v
                    .details()
                    .as_ref()
                    .and_then(|d| parse_node_name(d.name().as_str()))
                    .is_some_and(|(g, _, _)| g == group);
                if ours {
                    match v.blocking_remove_stale_resources(timeout) {
                        Ok(()) => found.dead_removed += 1,
                        Err(e) => found.failures.push(format!("{e:?}")),
                    }
                }
            }
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::iceoryx(list_op(), e))?;
    Ok(found)
}

/// Remove the resources of dead nodes of `group` while the group runs (a swap candidate that
/// crashed leaves its ports behind until this runs). Returns how many were removed; failures
/// are left for the next [`cleanup_group`].
pub fn remove_dead_nodes(group: &str, timeout: Duration) -> usize {
    sweep_group(group, timeout).map_or(0, |f| f.dead_removed)
}

/// Remove what dead processes of `group` left behind, so a group killed with SIGKILL starts
/// again at once: first the dead nodes
/// (<https://github.com/eclipse-iceoryx/iceoryx2/issues/601>), then — only when no process of
/// the group is alive — every service of the group's catalogue, whose static config could
/// otherwise be incompatible with this binary
/// (<https://github.com/eclipse-iceoryx/iceoryx2/issues/1584>). Fails with
/// [`TransportError::AlreadyRunning`] when a process of the group is alive.
pub fn cleanup_group(group: &str) -> Result<CleanupReport> {
    let found = sweep_group(group, Duration::from_secs(2))?;
    if !found.alive.is_empty() {
        return Err(TransportError::AlreadyRunning {
            group: group.to_string(),
            by: found.alive.join(", "),
        });
    }
    if !found.failures.is_empty() {
        return Err(TransportError::StaleResources {
            group: group.to_string(),
            detail: found.failures.join("; "),
        });
    }
    let probe = Endpoint::new(group, Role::Launcher, 0)?;
    // SAFETY: no process of this group is alive (checked above), so nobody uses its services.
    let services_removed = unsafe {
        probe.force_remove(&PUBSUB_SERVICES, MessagingPattern::PublishSubscribe)
            + probe.force_remove(&events::ALL, MessagingPattern::Event)
    };
    Ok(CleanupReport {
        dead_nodes_removed: found.dead_removed,
        services_removed,
    })
}

/// Quieten iceoryx2's own logger: our errors say what went wrong in our terms.
pub fn quiet_iceoryx() {
    set_log_level(LogLevel::Error);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_names_round_trip() {
        let n = node_name("my-group_1", Role::Controller, 3);
        assert_eq!(
            parse_node_name(&n),
            Some(("my-group_1".into(), "controller".into(), 3))
        );
        assert_eq!(parse_node_name("other/x/y/1"), None);
        assert_eq!(parse_node_name("hysteron/g/plant/notanumber"), None);
    }

    #[test]
    fn trace_buffer_scales_with_rate() {
        assert_eq!(Qos::for_rate(100.0).trace_buffer, 1024);
        assert_eq!(Qos::for_rate(10_000.0).trace_buffer, 20_000);
        assert_eq!(Qos::for_rate(1e9).trace_buffer, 65_536);
    }

    #[test]
    fn roles_round_trip() {
        for r in [
            Role::Launcher,
            Role::Plant,
            Role::Controller,
            Role::Estimator,
        ] {
            assert_eq!(Role::parse(r.as_str()), Some(r));
        }
    }

    #[test]
    fn the_catalogue_holds_every_sample_service_once() {
        let mut all = PUBSUB_SERVICES.to_vec();
        for s in [
            SensorSample::SERVICE,
            ActuatorCommand::SERVICE,
            ParameterUpdate::SERVICE,
            TraceRow::SERVICE,
            Control::SERVICE,
            SwapMsg::SERVICE,
            StateChunk::SERVICE,
            Exchange::SERVICE,
        ] {
            assert!(shape(s).is_some(), "{s} has no shape");
        }
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), PUBSUB_SERVICES.len(), "a suffix appears twice");
        // Events share the pub/sub names (`sensor` announces a `sensor` sample); iceoryx2
        // keeps the two messaging patterns apart, so only uniqueness within each matters.
        let mut ev = events::ALL.to_vec();
        ev.sort_unstable();
        ev.dedup();
        assert_eq!(ev.len(), events::ALL.len(), "an event appears twice");
    }
}
