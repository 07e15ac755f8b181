//! The real-time set-up of one measuring thread: pinned to a core and SCHED_FIFO at the nodes'
//! priority, each "if permitted", with the outcome reported instead of assumed. The primitives
//! (CLOCK_MONOTONIC, the absolute sleep, pinning, SCHED_FIFO, mlockall) are the runtime's own,
//! from `hysteron_base::{clock, rt}`: the harness measures what the nodes run.
//!
//! ```
//! let got = bench::rt::setup_thread(None, false);
//! assert_eq!(got, bench::rt::ThreadSetup::default());
//! ```

use hysteron_base::clock::now_ns;
use hysteron_base::rt::{pin_to_core, try_sched_fifo};
use serde::Serialize;

/// The SCHED_FIFO priority of the measured threads; the same as the runtime's nodes use and as
/// the cyclictest figures of the machine notes (`-p 80`).
pub const FIFO_PRIORITY: i32 = 80;

/// What the set-up of one measuring thread achieved (the nodes' `hysteron_base::rt::RtOutcome`
/// is the per-process report with reasons; this is the two facts a measurement row carries).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ThreadSetup {
    pub pinned: bool,
    pub sched_fifo: bool,
}

/// Pins to `core` (if given) and asks for SCHED_FIFO at [`FIFO_PRIORITY`] (if `fifo`).
pub fn setup_thread(core: Option<usize>, fifo: bool) -> ThreadSetup {
    let pinned = core.map(pin_to_core).unwrap_or(false);
    let sched_fifo = fifo && try_sched_fifo(FIFO_PRIORITY);
    ThreadSetup { pinned, sched_fifo }
}

/// Busy-waits until `deadline_ns` (used only where a measurement must not sleep).
#[inline]
pub fn spin_until_ns(deadline_ns: u64) {
    while now_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spin_until_a_deadline_passes_it() {
        let t0 = now_ns();
        spin_until_ns(t0 + 50_000);
        assert!(now_ns() >= t0 + 50_000);
    }

    #[test]
    fn fifo_setup_reports_what_the_kernel_did() {
        // Run on a helper thread so that the test runner's thread keeps its policy.
        std::thread::spawn(|| {
            let got = setup_thread(None, true);
            assert_eq!(got.sched_fifo, hysteron_base::rt::current_policy_is_fifo());
            assert!(!got.pinned);
            hysteron_base::rt::sched_other();
        })
        .join()
        .unwrap();
    }
}
