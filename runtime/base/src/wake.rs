//! How a node waits for its next sample.
//!
//! Measured on this machine (see the shared notes): a blocking wait on an iceoryx2 listener
//! costs tens of µs because an idle vCPU is slow to wake; a busy spin under SCHED_FIFO is
//! fastest but gets throttled (the kernel keeps 5 % of each second for others) and burns a
//! core. [`WakeStrategy::Hybrid`] — sleep until just before the sample is due, spin a bounded
//! window, then block — gets close to the spin's latency at a CPU cost of about window/period.
//!
//! Contract: a bounded wait ends within the timer's wake-up latency of its give-up time, as a
//! `clock_nanosleep` to the same instant would. The blocking part is a `ppoll` on the
//! listener's descriptor, not iceoryx2's `Listener::timed_wait`: that one is a socket receive
//! timeout (`SO_RCVTIMEO`), which Linux rounds up to scheduler ticks (4 ms at this kernel's
//! `CONFIG_HZ=250`), so every period that ended by its timeout took 7–10 ms of wall time.
//! Timeout overshoot (return − deadline) of a wait nothing ends, measured 2026-12-12 on the
//! 2-core VM while other builds loaded it (load average 6):
//!
//! | wait | 100 µs: p50 / p99 / max | 400 µs: p50 / p99 / max |
//! |---|---|---|
//! | `timed_wait`, SCHED_FIFO 80, pinned | 7 901 / 8 397 / 39 060 µs | 7 602 / 8 032 / 55 804 µs |
//! | this wait, SCHED_FIFO 80, pinned | 22.7 / 49.2 / 249 µs | 31.5 / 1 981 / 2 148 µs |
//! | `clock_nanosleep`, SCHED_FIFO 80, pinned | 19.9 / 57.5 / 183 µs | 27.9 / 1 325 / 36 176 µs |
//! | `timed_wait`, SCHED_OTHER | 7 905 / 11 919 / 11 928 µs | 7 602 / 7 668 / 7 684 µs |
//! | this wait, SCHED_OTHER, 50 µs slack | 73.4 / 97.9 / 266 µs | 87.7 / 174 / 5 722 µs |
//! | this wait, SCHED_OTHER, 1 ns slack | 21.8 / 42.3 / 6 713 µs | 33.4 / 74.8 / 6 824 µs |
//! | `clock_nanosleep`, SCHED_OTHER, 1 ns slack | 19.7 / 62.8 / 8 626 µs | 32.6 / 70.9 / 8 372 µs |
//!
//! So this wait is as precise as the timer itself (its tails are the loaded VM's, shared with
//! `clock_nanosleep`), and [`crate::rt::apply`] sets a 1 ns timer slack so a node refused
//! SCHED_FIFO does not add the default 50 µs. Rerun with
//! `cargo run --release -p bench --example wake_overshoot -- 2000 --fifo --core 1` (and without
//! `--fifo`, with and without `--slack1`); compare rows of one run only.
//!
//! ```
//! use hysteron_base::wake::WakeStrategy;
//! let s = WakeStrategy::Hybrid { lead_ns: 20_000, spin_ns: 100_000 };
//! assert_eq!(s.spin_window_ns(), 100_000);
//! ```

use crate::clock::{now_ns, sleep_until_ns};
use crate::signals;
use crate::transport::Svc;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::FileDescriptorBased;

pub mod auto;

/// Longest single block, so a stop request is seen promptly even without a wake-up.
const MAX_BLOCK_NS: u64 = 50_000_000;

/// `group.wake.strategy`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WakeStrategy {
    /// Block on the iceoryx2 listener only.
    Event,
    /// Spin until data or give-up (costs a whole core; throttled under SCHED_FIFO).
    Busy,
    /// Sleep until `expected − lead`, spin up to `spin` past that, then block.
    Hybrid {
        /// How long before the expected arrival to stop sleeping.
        lead_ns: u64,
        /// Length of the spin window.
        spin_ns: u64,
    },
}

impl WakeStrategy {
    /// Length of the spin window (0 for `Event`, unbounded for `Busy`).
    pub fn spin_window_ns(&self) -> u64 {
        match self {
            WakeStrategy::Event => 0,
            WakeStrategy::Busy => u64::MAX,
            WakeStrategy::Hybrid { spin_ns, .. } => *spin_ns,
        }
    }
}

/// Outcome of [`wait_for`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// `poll` returned true.
    Got,
    /// `give_up_ns` passed.
    TimedOut,
    /// A stop was requested (SIGINT/SIGTERM).
    Stopped,
}

/// Where in the wait `poll` first returned true, for a caller that sizes its wake-up from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Found {
    /// At the first poll, before any sleep: the data was there when the wait began.
    AtStart,
    /// At the first poll after the sleep (hybrid; also when the wake-up time had already
    /// passed, so there was nothing to sleep): the data came before the wake-up.
    AtWake,
    /// Later in the spin.
    Spinning,
    /// In the blocking wait after the spin; also a wait that did not get its data.
    Blocked,
}

/// What [`wait_observed`] saw besides its outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitTrace {
    /// Where the data was found.
    pub found: Found,
    /// Hybrid with a known arrival: the wake-up time it slept to and the clock when the sleep
    /// returned (absolute CLOCK_MONOTONIC ns); `None` when it did not sleep.
    pub slept: Option<(u64, u64)>,
}

/// Wait until `poll()` returns true, `give_up_ns` (absolute CLOCK_MONOTONIC) passes or a stop
/// is requested. `expected_ns` is when the data should arrive (`None`: unknown, so no
/// pre-sleep). `poll` must not block; it is the iceoryx2 `receive` of the caller.
pub fn wait_for<F: FnMut() -> bool>(
    strategy: WakeStrategy,
    listener: &Listener<Svc>,
    expected_ns: Option<u64>,
    give_up_ns: u64,
    poll: F,
) -> Waited {
    wait_observed(strategy, listener, expected_ns, give_up_ns, poll).0
}

/// [`wait_for`], also saying where the data was found and, after a sleep, when the sleep
/// returned: one clock read more than [`wait_for`] (vDSO, no syscall), nothing else.
pub fn wait_observed<F: FnMut() -> bool>(
    strategy: WakeStrategy,
    listener: &Listener<Svc>,
    expected_ns: Option<u64>,
    give_up_ns: u64,
    mut poll: F,
) -> (Waited, WaitTrace) {
    let trace = |found, slept| WaitTrace { found, slept };
    if poll() {
        return (Waited::Got, trace(Found::AtStart, None));
    }
    match strategy {
        WakeStrategy::Busy => loop {
            if poll() {
                return (Waited::Got, trace(Found::Spinning, None));
            }
            if signals::stop_requested() {
                return (Waited::Stopped, trace(Found::Blocked, None));
            }
            if now_ns() >= give_up_ns {
                return (Waited::TimedOut, trace(Found::Blocked, None));
            }
            core::hint::spin_loop();
        },
        WakeStrategy::Hybrid { lead_ns, spin_ns } => {
            let mut slept = None;
            let spin_from = match expected_ns {
                Some(e) => {
                    let wake = e.saturating_sub(lead_ns).min(give_up_ns);
                    if now_ns() < wake {
                        sleep_until_ns(wake, &signals::STOP);
                        slept = Some((wake, now_ns()));
                    }
                    wake
                }
                None => now_ns(),
            };
            let spin_end = spin_from.saturating_add(spin_ns).min(give_up_ns);
            let mut found = Found::AtWake;
            loop {
                if poll() {
                    return (Waited::Got, trace(found, slept));
                }
                found = Found::Spinning;
                if signals::stop_requested() {
                    return (Waited::Stopped, trace(Found::Blocked, slept));
                }
                if now_ns() >= spin_end {
                    break;
                }
                core::hint::spin_loop();
            }
            (
                block(listener, give_up_ns, poll),
                trace(Found::Blocked, slept),
            )
        }
        WakeStrategy::Event => (
            block(listener, give_up_ns, poll),
            trace(Found::Blocked, None),
        ),
    }
}

/// Block on `listener` until `poll()` is true, `give_up_ns` passes or a stop is requested.
///
/// The timeout is a `ppoll` on the listener's file descriptor (an hrtimer with a ns timeout),
/// never iceoryx2's `Listener::timed_wait`: that one is a socket receive timeout
/// (`SO_RCVTIMEO`), which the kernel rounds up to scheduler ticks (see the module doc).
///
/// Each round first drains the listener (`try_wait`), then polls, then sleeps in `ppoll`. A
/// notifier sends its datagram only when the listener's state is idle, and always after the
/// sample it announces is published; the drain resets that state, so a sample published after
/// the poll either finds the state idle (its datagram makes the fd readable and ends the
/// `ppoll`) or was published before the poll (which took it). Draining also keeps the fd from
/// staying readable for notifications whose samples were already taken, which would turn the
/// `ppoll` into a spin.
fn block<F: FnMut() -> bool>(listener: &Listener<Svc>, give_up_ns: u64, mut poll: F) -> Waited {
    // SAFETY: the descriptor belongs to `listener`, which outlives this call; it is neither
    // stored nor closed here.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    loop {
        // A failed drain (EINTR from a signal) only means the next `ppoll` may return at once.
        let _ = listener.try_wait(|_| {});
        if poll() {
            return Waited::Got;
        }
        if signals::stop_requested() {
            return Waited::Stopped;
        }
        let now = now_ns();
        if now >= give_up_ns {
            return Waited::TimedOut;
        }
        ppoll_readable(fd, (give_up_ns - now).min(MAX_BLOCK_NS));
    }
}

/// Sleep until `fd` is readable, `timeout_ns` passed or a signal arrived (EINTR: the caller's
/// loop looks at the stop flag). Relative timeout, hrtimer-backed: a SCHED_FIFO thread wakes
/// within its wake-up latency of it; a SCHED_OTHER thread may add its timer slack
/// (`prctl(PR_SET_TIMERSLACK)`, 50 µs by default), as it would in `clock_nanosleep`.
#[inline]
fn ppoll_readable(fd: libc::c_int, timeout_ns: u64) {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: one valid pollfd, a valid timespec, no signal mask change (null).
    unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::port::notifier::Notifier;
    use iceoryx2::prelude::*;
    use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
    use std::sync::Arc;
    use std::time::Duration;

    struct Pair {
        _node: Node<Svc>,
        name: String,
        listener: Listener<Svc>,
        notifier: Notifier<Svc>,
    }

    /// A notifier on `name` with its own node (ports are not `Send`: one per thread).
    fn notifier_on(name: &str) -> (Node<Svc>, Notifier<Svc>) {
        let node = crate::transport::node_builder()
            .unwrap()
            .create::<Svc>()
            .unwrap();
        let event = node
            .service_builder(&ServiceName::new(name).unwrap())
            .event()
            .open()
            .unwrap();
        let n = event.notifier_builder().create().unwrap();
        (node, n)
    }

    /// A listener and a notifier on a fresh event service of this test process.
    fn pair() -> Pair {
        static N: AtomicU32 = AtomicU32::new(0);
        set_log_level(LogLevel::Error);
        let node = crate::transport::node_builder()
            .unwrap()
            .create::<Svc>()
            .unwrap();
        let name = format!(
            "hysteron-test/wake/{}/{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let event = node
            .service_builder(&ServiceName::new(&name).unwrap())
            .event()
            .create()
            .unwrap();
        Pair {
            listener: event.listener_builder().create().unwrap(),
            notifier: event.notifier_builder().create().unwrap(),
            _node: node,
            name,
        }
    }

    #[test]
    fn times_out_at_give_up_never_before() {
        let p = pair();
        for strategy in [
            WakeStrategy::Event,
            WakeStrategy::Busy,
            WakeStrategy::Hybrid {
                lead_ns: 20_000,
                spin_ns: 50_000,
            },
        ] {
            let give_up = now_ns() + 300_000;
            let w = wait_for(strategy, &p.listener, Some(give_up), give_up, || false);
            assert_eq!(w, Waited::TimedOut, "{strategy:?}");
            assert!(now_ns() >= give_up, "{strategy:?}");
        }
    }

    #[test]
    fn data_already_there_is_got_without_waiting() {
        let p = pair();
        let w = wait_for(WakeStrategy::Event, &p.listener, None, u64::MAX, || true);
        assert_eq!(w, Waited::Got);
    }

    #[test]
    fn a_notification_from_another_thread_ends_the_wait() {
        let p = pair();
        let ready = Arc::new(AtomicBool::new(false));
        std::thread::scope(|s| {
            let r = ready.clone();
            let name = p.name.clone();
            s.spawn(move || {
                let (_node, notifier) = notifier_on(&name);
                std::thread::sleep(Duration::from_millis(5));
                r.store(true, Ordering::SeqCst);
                notifier.notify().unwrap();
            });
            let give_up = now_ns() + 10_000_000_000;
            let w = wait_for(WakeStrategy::Event, &p.listener, None, give_up, || {
                ready.load(Ordering::SeqCst)
            });
            // Got, not TimedOut: the ppoll woke on the datagram.
            assert_eq!(w, Waited::Got);
        });
    }

    #[test]
    fn a_sample_that_arrives_between_poll_and_block_is_not_lost() {
        // A poll finds nothing and the sample with its notification arrives right after it,
        // before the wait sleeps: at the first poll, and at the one just before `ppoll`. The
        // wait must return Got (long before its 10 s give-up).
        let p = pair();
        for strategy in [
            WakeStrategy::Event,
            WakeStrategy::Hybrid {
                lead_ns: 0,
                spin_ns: 0,
            },
        ] {
            for arrive_at in 1..=3 {
                let mut polls = 0;
                let mut arrived = false;
                let give_up = now_ns() + 10_000_000_000;
                let w = wait_for(strategy, &p.listener, None, give_up, || {
                    polls += 1;
                    if arrived {
                        return true;
                    }
                    if polls == arrive_at {
                        arrived = true;
                        p.notifier.notify().unwrap();
                    }
                    false
                });
                assert_eq!(w, Waited::Got, "{strategy:?} arrive at poll {arrive_at}");
            }
        }
    }

    #[test]
    fn stale_notifications_do_not_make_a_timeout_return_early() {
        // Notifications whose samples were already taken leave the descriptor readable until
        // drained: the wait drains them and still sleeps until give-up.
        let p = pair();
        for _ in 0..3 {
            p.notifier.notify().unwrap();
        }
        let give_up = now_ns() + 2_000_000;
        let w = wait_for(WakeStrategy::Event, &p.listener, None, give_up, || false);
        assert_eq!(w, Waited::TimedOut);
        assert!(now_ns() >= give_up);
        // And the notifications were consumed: nothing left to try_wait.
        let mut left = 0;
        p.listener.try_wait(|_| left += 1).unwrap();
        assert_eq!(left, 0);
    }
}
