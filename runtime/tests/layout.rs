//! A node built with another sample layout gets a clear error at connect, not garbage.

use iceoryx2::prelude::ZeroCopySend;
use runtime::samples::{Sample, SensorSample};
use runtime::transport::{cleanup_group, Endpoint, Qos, Role};

/// What an older hysteron might have called its sensor sample: same service, other fields.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
struct OldSensorSample {
    layout: u64,
    seq: u64,
    y: f64,
}

impl Sample for OldSensorSample {
    const TYPE_NAME: &'static str = "OldSensorSample";
    const LAYOUT_DESCRIPTOR: &'static str = "OldSensorSample{layout:u64;seq:u64;y:f64;}";
    const LAYOUT_HASH: u64 = runtime::samples::layout_hash(Self::LAYOUT_DESCRIPTOR, 24, 8);
    const SERVICE: &'static str = SensorSample::SERVICE;
    fn layout(&self) -> u64 {
        self.layout
    }
}

#[test]
fn a_foreign_layout_is_refused_at_connect() {
    let group = format!("t-layout-{}", std::process::id());
    cleanup_group(&group).unwrap();
    let qos = Qos::for_rate(1000.0);
    let creator = Endpoint::new(&group, Role::Launcher, 0).unwrap();
    let _svc = creator.pubsub::<OldSensorSample>(&qos, true).unwrap();

    let node = Endpoint::new(&group, Role::Controller, 1).unwrap();
    let err = match node.pubsub::<SensorSample>(&qos, false) {
        Ok(_) => panic!("a service of another layout was opened"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("layout mismatch"), "{err}");
    assert!(err.contains("SensorSample"), "{err}");

    // the same layout connects
    let _ok = node.pubsub::<OldSensorSample>(&qos, false).unwrap();
}

#[test]
fn a_running_group_cannot_be_started_twice() {
    let group = format!("t-twice-{}", std::process::id());
    cleanup_group(&group).unwrap();
    let _alive = Endpoint::new(&group, Role::Plant, 1).unwrap();
    let err = cleanup_group(&group).unwrap_err().to_string();
    assert!(err.contains("already running"), "{err}");
    assert!(err.contains("plant"), "{err}");
}
