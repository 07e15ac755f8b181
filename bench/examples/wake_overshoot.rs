//! How late a bounded wait on an iceoryx2 listener returns when nothing arrives: the timeout
//! overshoot (return time − deadline) of 100 µs and 400 µs waits, for iceoryx2's
//! `Listener::timed_wait` (a socket receive timeout), for the base layer's
//! `wake::wait_for(WakeStrategy::Event, ..)` (a `ppoll` on the listener's descriptor) and, as
//! the floor, a plain `clock_nanosleep` to the same deadline.
//!
//! `cargo run --release -p bench --example wake_overshoot -- [WAITS] [--fifo] [--core N] [--slack1]`
//! (`--slack1`: the timer slack of 1 ns that `rt::apply` sets, instead of the kernel's default
//! 50 µs, which only a SCHED_OTHER thread has; WAITS per row, default 2000; the `timed_wait` rows use a quarter of them, each of those
//! waits lasts several ms on a tick-rounding kernel). A measurement, not a test: it prints.

use bench::hist::Distribution;
use hysteron_base::clock::{now_ns, sleep_until_ns};
use hysteron_base::rt;
use hysteron_base::transport::Svc;
use hysteron_base::wake::{wait_for, WakeStrategy};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

fn measure(name: &str, waits: usize, timeout_ns: u64, mut wait: impl FnMut(u64)) {
    let mut d = Distribution::new(name);
    for _ in 0..waits {
        let deadline = now_ns() + timeout_ns;
        wait(deadline);
        d.record_ns(now_ns().saturating_sub(deadline));
    }
    println!(
        "{name:<44} n={waits:<5} overshoot p50 {:>8.1} µs  p99 {:>8.1} µs  max {:>8.1} µs",
        d.quantile_us(0.5),
        d.quantile_us(0.99),
        d.max_us()
    );
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let waits: usize = args
        .iter()
        .find(|a| a.parse::<usize>().is_ok())
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(2000);
    let fifo = args.iter().any(|a| a == "--fifo");
    let core = args
        .iter()
        .position(|a| a == "--core")
        .and_then(|i| args.get(i + 1))
        .map(|c| c.parse::<usize>())
        .transpose()?;
    let got = rt::apply(
        "wake_overshoot",
        &rt::RtRequest {
            core,
            fifo_priority: if fifo { 80 } else { 0 },
            mlockall: false,
        },
    );
    if !args.iter().any(|a| a == "--slack1") {
        // `rt::apply` sets 1 ns; undo it to see what a thread with the default slack gets.
        rt::set_timer_slack_ns(50_000);
    }
    println!(
        "core {:?}, SCHED_FIFO {}, CONFIG_HZ tick rounding applies to timed_wait only",
        got.core, got.fifo
    );

    set_log_level(LogLevel::Error);
    let node = hysteron_base::transport::node_builder()
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    let name = format!("hysteron-bench/wake-overshoot/{}", std::process::id());
    let event = node
        .service_builder(&ServiceName::new(&name).map_err(|e| anyhow::anyhow!("{e:?}"))?)
        .event()
        .create()
        .map_err(|e| anyhow::anyhow!("event: {e:?}"))?;
    let listener: Listener<Svc> = event
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;

    static NEVER: AtomicBool = AtomicBool::new(false);
    for timeout_us in [100u64, 400] {
        let t = timeout_us * 1000;
        measure(
            &format!("{timeout_us} µs iceoryx2 Listener::timed_wait"),
            (waits / 4).max(1),
            t,
            |deadline| {
                let _ = listener.timed_wait(
                    |_| {},
                    Duration::from_nanos(deadline.saturating_sub(now_ns())),
                );
            },
        );
        measure(
            &format!("{timeout_us} µs wake::wait_for(Event) (ppoll)"),
            waits,
            t,
            |deadline| {
                wait_for(WakeStrategy::Event, &listener, None, deadline, || false);
            },
        );
        measure(
            &format!("{timeout_us} µs clock_nanosleep (timer floor)"),
            waits,
            t,
            |deadline| sleep_until_ns(deadline, &NEVER),
        );
    }
    Ok(())
}
