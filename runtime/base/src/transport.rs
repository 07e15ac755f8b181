//! iceoryx2 plumbing for one group: service names under `hysteron/<group>/`, QoS sized for
//! two controllers at once (the live swap), layout attributes checked at connect, stale
//! resource clean-up and the list of running groups.
//!
//! ```no_run
//! use hysteron_base::transport::{Endpoint, Qos, Role};
//! use hysteron_base::samples::SensorSample;
//! let ep = Endpoint::new("demo", Role::Launcher, 0).unwrap();
//! let sensor = ep.pubsub::<SensorSample>(&Qos::for_rate(1000.0), true).unwrap();
//! let _sub = sensor.subscriber_builder().create().unwrap();
//! ```

use crate::samples::{ActuatorCommand, Control, ParameterUpdate, Sample, SensorSample, TraceRow};
use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::collections::BTreeMap;
use std::time::Duration;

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

struct PubSubShape {
    publishers: usize,
    subscribers: usize,
    buffer: usize,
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

/// Sizes: a live swap runs two controllers, and a killed process leaves its port behind
/// until its node is cleaned up, so every count has room for both plus one stale.
fn shape<T: Sample>(qos: &Qos) -> PubSubShape {
    match T::SERVICE {
        // plant → controllers (2), estimator, launcher-side tools
        // (the controller keeps 4 and answers the newest; the estimator, at normal priority,
        // keeps ESTIMATOR_SENSOR_BUFFER so a scheduling hiccup does not cost it samples)
        s if s == SensorSample::SERVICE => PubSubShape {
            publishers: 2,
            subscribers: 8,
            buffer: ESTIMATOR_SENSOR_BUFFER,
            history: 0,
            safe_overflow: true,
        },
        // controllers (2 live + stale) → plant
        s if s == ActuatorCommand::SERVICE => PubSubShape {
            publishers: 6,
            subscribers: 2,
            buffer: 8,
            history: 0,
            safe_overflow: true,
        },
        // estimator → controllers (2), plant (lockstep pacing) and the launcher's recorder
        // (`parameters.csv`, which needs the deep buffer); history 1 so a restarted
        // controller starts from the newest coefficients.
        s if s == ParameterUpdate::SERVICE => PubSubShape {
            publishers: 3,
            subscribers: 6,
            buffer: PARAMETER_RECORD_BUFFER,
            history: 1,
            safe_overflow: true,
        },
        s if s == TraceRow::SERVICE => PubSubShape {
            publishers: 2,
            subscribers: 2,
            buffer: qos.trace_buffer,
            history: 0,
            // Flow control is ours (see `lossless_trace`): iceoryx2's blocking back-pressure
            // is not used, so a publisher can never wedge on a slow subscriber.
            safe_overflow: true,
        },
        s if s == Control::SERVICE => PubSubShape {
            publishers: 2,
            subscribers: 4,
            buffer: 8,
            history: 1,
            safe_overflow: true,
        },
        other => panic!("no QoS for service {other}"),
    }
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
    /// All event names, for clean-up.
    pub const ALL: [&str; 5] = [SENSOR, COMMAND, PARAMETERS, CONTROL, READY];
}

/// All publish-subscribe service suffixes, for clean-up.
pub const PUBSUB_SERVICES: [&str; 5] = [
    SensorSample::SERVICE,
    ActuatorCommand::SERVICE,
    ParameterUpdate::SERVICE,
    TraceRow::SERVICE,
    Control::SERVICE,
];

/// `hysteron/<group>/<suffix>`.
pub fn service_name(group: &str, suffix: &str) -> Result<ServiceName> {
    let s = format!("{PREFIX}/{group}/{suffix}");
    s.as_str()
        .try_into()
        .map_err(|e| anyhow!("invalid service name {s:?}: {e:?}"))
}

/// `hysteron/<group>/<role>/<instance>`; `status` and clean-up parse it back.
pub fn node_name(group: &str, role: Role, instance: u32) -> String {
    format!("{PREFIX}/{group}/{}/{instance}", role.as_str())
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
        quiet_iceoryx();
        let name = node_name(group, role, instance);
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

    /// Open (or, for the launcher, create) the publish-subscribe service of `T`. Opening
    /// requires the creator's layout hash: a node built from another version fails here with a
    /// message that says so.
    pub fn pubsub<T: Sample>(&self, qos: &Qos, create: bool) -> Result<PubSub<T>> {
        let name = service_name(&self.group, T::SERVICE)?;
        let sh = shape::<T>(qos);
        let layout = format!("{:016x}", T::LAYOUT_HASH);
        let builder = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(sh.publishers)
            .max_subscribers(sh.subscribers)
            .subscriber_max_buffer_size(sh.buffer)
            .history_size(sh.history)
            .enable_safe_overflow(sh.safe_overflow)
            .max_nodes(16);
        let key = |k: &str| -> Result<AttributeKey> {
            k.try_into()
                .map_err(|e| anyhow!("bad attribute key {k}: {e:?}"))
        };
        let val = |v: &str| -> Result<AttributeValue> {
            v.try_into()
                .map_err(|e| anyhow!("bad attribute value {v}: {e:?}"))
        };
        if create {
            let spec = AttributeSpecifier::new()
                .define(&key(LAYOUT_KEY)?, &val(&layout)?)
                .map_err(|e| anyhow!("{e:?}"))?
                .define(&key(GROUP_KEY)?, &val(&self.group)?)
                .map_err(|e| anyhow!("{e:?}"))?;
            builder.create_with_attributes(&spec).map_err(|e| {
                anyhow!(
                    "cannot create service {}: {e:?} (is group {:?} already running? see `hysteron status`)",
                    name.as_str(),
                    self.group
                )
            })
        } else {
            let verifier = AttributeVerifier::new()
                .require(&key(LAYOUT_KEY)?, &val(&layout)?)
                .map_err(|e| anyhow!("{e:?}"))?;
            builder
                .open_with_attributes(&verifier)
                .map_err(|e| match e {
                    PublishSubscribeOpenError::IncompatibleAttributes
                    | PublishSubscribeOpenError::IncompatibleTypes => anyhow!(
                    "sample layout mismatch on {}: this node expects {} (hash {layout}) but the \
                     group was created by a hysteron binary with another layout; rebuild and start \
                     every node from the same binary",
                    name.as_str(),
                    T::LAYOUT_DESCRIPTOR
                ),
                    PublishSubscribeOpenError::DoesNotExist => anyhow!(
                        "service {} does not exist: start the group with `hysteron up`, nodes are \
                     started by the launcher",
                        name.as_str()
                    ),
                    other => anyhow!("cannot open service {}: {other:?}", name.as_str()),
                })
        }
    }

    /// Open (or create) the event service `suffix`.
    pub fn event(&self, suffix: &str, create: bool) -> Result<Event> {
        let name = service_name(&self.group, suffix)?;
        let builder = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(16)
            .max_listeners(8)
            .event_id_max_value(16)
            .max_nodes(16);
        if create {
            builder
                .create()
                .map_err(|e| anyhow!("cannot create event {}: {e:?}", name.as_str()))
        } else {
            builder
                .open()
                .map_err(|e| anyhow!("cannot open event {}: {e:?}", name.as_str()))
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

/// Every hysteron node on this machine, alive or dead.
pub fn list_nodes() -> Result<Vec<NodeEntry>> {
    quiet_iceoryx();
    let mut out = Vec::new();
    Node::<Svc>::list(Config::global_config(), |state| {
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
    .map_err(|e| anyhow!("cannot list iceoryx2 nodes: {e:?}"))?;
    Ok(out)
}

/// Running groups and their nodes, for `hysteron status`.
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

/// Remove what dead processes of `group` left behind, so a group killed with SIGKILL starts
/// again at once: first the dead nodes (iceoryx2 issue #601), then — only when no process of
/// the group is alive — every service of the group, whose static config could otherwise be
/// incompatible with this binary (#1584). Fails when the group is running.
pub fn cleanup_group(group: &str) -> Result<CleanupReport> {
    quiet_iceoryx();
    let mut report = CleanupReport::default();
    let mut alive = Vec::new();
    let mut failures = Vec::new();
    Node::<Svc>::list(Config::global_config(), |state| {
        match state {
            NodeState::Alive(v) => {
                if let Some(d) = v.details() {
                    if let Some((g, role, _)) = parse_node_name(d.name().as_str()) {
                        if g == group {
                            alive.push(format!("{role} (pid {})", d.process_id().value()));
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
                    match v.blocking_remove_stale_resources(Duration::from_secs(2)) {
                        Ok(()) => report.dead_nodes_removed += 1,
                        Err(e) => failures.push(format!("{e:?}")),
                    }
                }
            }
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("cannot list iceoryx2 nodes: {e:?}"))?;
    if !alive.is_empty() {
        bail!(
            "group {group:?} is already running: {} — stop it (Ctrl-C in its terminal, or kill \
             those pids) or choose another name with --set group.name=…",
            alive.join(", ")
        );
    }
    if !failures.is_empty() {
        bail!(
            "could not remove stale iceoryx2 resources of dead nodes of group {group:?}: {} \
             (another user's files in /dev/shm? remove them or run as that user)",
            failures.join("; ")
        );
    }
    // No process of the group is alive: its services are ours to remove.
    let probe =
        Endpoint::new(group, Role::Launcher, 0).context("cannot create a node for the clean-up")?;
    for suffix in PUBSUB_SERVICES {
        let name = service_name(group, suffix)?;
        // SAFETY: no process of this group is alive (checked above), so nobody uses it.
        if unsafe {
            probe
                .node
                .force_remove_service(&name, MessagingPattern::PublishSubscribe)
        }
        .unwrap_or(false)
        {
            report.services_removed += 1;
        }
    }
    for suffix in events::ALL {
        let name = service_name(group, suffix)?;
        // SAFETY: as above.
        if unsafe {
            probe
                .node
                .force_remove_service(&name, MessagingPattern::Event)
        }
        .unwrap_or(false)
        {
            report.services_removed += 1;
        }
    }
    Ok(report)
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
}
