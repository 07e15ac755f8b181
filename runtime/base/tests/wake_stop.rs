//! A stop request ends a wait: its own test binary, since the stop flag is process-wide and
//! would end the waits of every other test in the same process.

use hysteron_base::clock::now_ns;
use hysteron_base::signals;
use hysteron_base::transport::Svc;
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use iceoryx2::prelude::*;
use std::time::Duration;

#[test]
fn a_stop_request_ends_a_blocked_wait() {
    set_log_level(LogLevel::Error);
    let node = hysteron_base::transport::node_builder()
        .unwrap()
        .create::<Svc>()
        .unwrap();
    let name = format!("hysteron-test/wake-stop/{}", std::process::id());
    let event = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .event()
        .create()
        .unwrap();
    let listener = event.listener_builder().create().unwrap();
    std::thread::scope(|s| {
        s.spawn(|| {
            // Ports are not `Send`: the notifier gets its own node in this thread.
            let node = hysteron_base::transport::node_builder()
                .unwrap()
                .create::<Svc>()
                .unwrap();
            let notifier = node
                .service_builder(&ServiceName::new(&name).unwrap())
                .event()
                .open()
                .unwrap()
                .notifier_builder()
                .create()
                .unwrap();
            std::thread::sleep(Duration::from_millis(20));
            signals::request_stop();
            // The flag is read when the wait wakes: at its next block chunk, or at once here.
            notifier.notify().unwrap();
        });
        let give_up = now_ns() + 10_000_000_000;
        let w = wait_for(WakeStrategy::Event, &listener, None, give_up, || false);
        assert_eq!(w, Waited::Stopped);
    });
}
