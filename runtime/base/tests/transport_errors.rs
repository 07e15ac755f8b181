//! Transport failures are told apart by variant: a caller matches on `TransportError`, never on
//! the message text.

use hysteron_base::samples::{layout_hash, Sample, SensorSample};
use hysteron_base::swap::channel::Services;
use hysteron_base::transport::{cleanup_group, events, Endpoint, Qos, Role, TransportError};
use iceoryx2::prelude::ZeroCopySend;

/// What an older hysteron might have called its sensor sample: same service, other fields.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
struct OldSensorSample {
    layout: u64,
    seq: u64,
}

impl Sample for OldSensorSample {
    const TYPE_NAME: &'static str = "OldSensorSample";
    const LAYOUT_DESCRIPTOR: &'static str = "OldSensorSample{layout:u64;seq:u64;}";
    const LAYOUT_HASH: u64 = layout_hash(Self::LAYOUT_DESCRIPTOR, 16, 8);
    const SERVICE: &'static str = SensorSample::SERVICE;
    fn layout(&self) -> u64 {
        self.layout
    }
}

#[test]
fn layout_mismatch_is_its_own_variant() {
    let group = format!("t-base-layout-{}", std::process::id());
    cleanup_group(&group).unwrap();
    let qos = Qos::for_rate(1000.0);
    let creator = Endpoint::new(&group, Role::Launcher, 0).unwrap();
    let _svc = creator.pubsub::<OldSensorSample>(&qos, true).unwrap();
    let node = Endpoint::new(&group, Role::Controller, 1).unwrap();
    match node.pubsub::<SensorSample>(&qos, false) {
        Err(TransportError::LayoutMismatch {
            service, expected, ..
        }) => {
            assert!(service.contains(&group), "{service}");
            assert_eq!(expected, SensorSample::LAYOUT_DESCRIPTOR);
        }
        Err(other) => panic!("not a layout mismatch: {other}"),
        Ok(_) => panic!("a service of another layout was opened"),
    }
    // Creating it a second time: the group is already running.
    match creator.pubsub::<OldSensorSample>(&qos, true) {
        Err(TransportError::AlreadyRunning { group: g, .. }) => assert_eq!(g, group),
        Err(other) => panic!("not already-running: {other}"),
        Ok(_) => panic!("a service was created twice"),
    }
}

#[test]
fn a_group_that_is_not_running_is_its_own_variant() {
    let group = format!("t-base-absent-{}", std::process::id());
    cleanup_group(&group).unwrap();
    let node = Endpoint::new(&group, Role::Controller, 1).unwrap();
    let qos = Qos::for_rate(1000.0);
    for err in [
        node.pubsub::<SensorSample>(&qos, false).err().unwrap(),
        node.event(events::SENSOR, false).err().unwrap(),
        Services::exchange(&node, false).err().unwrap(),
    ] {
        match err {
            TransportError::NotRunning { group: g, .. } => assert_eq!(g, group),
            other => panic!("not not-running: {other}"),
        }
    }
}

#[test]
fn a_live_node_makes_the_clean_up_say_already_running() {
    let group = format!("t-base-twice-{}", std::process::id());
    cleanup_group(&group).unwrap();
    let _alive = Endpoint::new(&group, Role::Plant, 1).unwrap();
    match cleanup_group(&group) {
        Err(TransportError::AlreadyRunning { group: g, by }) => {
            assert_eq!(g, group);
            assert!(by.contains("plant"), "{by}");
        }
        other => panic!("not already-running: {other:?}"),
    }
}
