//! How a node waits for its next sample.
//!
//! Measured on this machine (see the shared notes): a blocking wait on an iceoryx2 listener
//! costs tens of µs because an idle vCPU is slow to wake; a busy spin under SCHED_FIFO is
//! fastest but gets throttled (the kernel keeps 5 % of each second for others) and burns a
//! core. [`WakeStrategy::Hybrid`] — sleep until just before the sample is due, spin a bounded
//! window, then block — gets close to the spin's latency at a CPU cost of about window/period.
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
use std::time::Duration;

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

/// Wait until `poll()` returns true, `give_up_ns` (absolute CLOCK_MONOTONIC) passes or a stop
/// is requested. `expected_ns` is when the data should arrive (`None`: unknown, so no
/// pre-sleep). `poll` must not block; it is the iceoryx2 `receive` of the caller.
pub fn wait_for<F: FnMut() -> bool>(
    strategy: WakeStrategy,
    listener: &Listener<Svc>,
    expected_ns: Option<u64>,
    give_up_ns: u64,
    mut poll: F,
) -> Waited {
    if poll() {
        return Waited::Got;
    }
    match strategy {
        WakeStrategy::Busy => loop {
            if poll() {
                return Waited::Got;
            }
            if signals::stop_requested() {
                return Waited::Stopped;
            }
            if now_ns() >= give_up_ns {
                return Waited::TimedOut;
            }
            core::hint::spin_loop();
        },
        WakeStrategy::Hybrid { lead_ns, spin_ns } => {
            let spin_from = match expected_ns {
                Some(e) => {
                    let wake = e.saturating_sub(lead_ns).min(give_up_ns);
                    if now_ns() < wake {
                        sleep_until_ns(wake, &signals::STOP);
                    }
                    wake
                }
                None => now_ns(),
            };
            let spin_end = spin_from.saturating_add(spin_ns).min(give_up_ns);
            loop {
                if poll() {
                    return Waited::Got;
                }
                if signals::stop_requested() {
                    return Waited::Stopped;
                }
                if now_ns() >= spin_end {
                    break;
                }
                core::hint::spin_loop();
            }
            block(listener, give_up_ns, poll)
        }
        WakeStrategy::Event => block(listener, give_up_ns, poll),
    }
}

fn block<F: FnMut() -> bool>(listener: &Listener<Svc>, give_up_ns: u64, mut poll: F) -> Waited {
    loop {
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
        let chunk = (give_up_ns - now).min(MAX_BLOCK_NS);
        // A notification always follows the sample it announces, so data that arrived between
        // `poll` and here leaves a pending event and the wait returns at once.
        let _ = listener.timed_wait(|_| {}, Duration::from_nanos(chunk));
    }
}
