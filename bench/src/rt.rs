//! The real-time primitives every measurement shares: CLOCK_MONOTONIC in nanoseconds, an
//! absolute-deadline sleep, core pinning, SCHED_FIFO and mlockall — each "if permitted", with
//! the outcome reported instead of assumed.
//!
//! ```
//! let t0 = bench::rt::monotonic_ns();
//! bench::rt::sleep_until_ns(t0 + 100_000);
//! assert!(bench::rt::monotonic_ns() >= t0 + 100_000);
//! ```

use serde::Serialize;

/// The SCHED_FIFO priority of the measured threads; the same as the runtime's nodes use and as
/// the cyclictest figures of the machine notes (`-p 80`).
pub const FIFO_PRIORITY: i32 = 80;

/// CLOCK_MONOTONIC now, in nanoseconds. The same clock in every process of the machine, so a
/// timestamp written by one process can be compared with `now` in another.
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC instant `deadline_ns` (TIMER_ABSTIME), so that a
/// late wake-up never shifts the following deadlines: what cyclictest does.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        // EINTR: a signal arrived; the deadline is absolute, so simply sleep again.
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Pins the calling thread to `core`. Returns whether the kernel accepted it.
pub fn pin_to_core(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// Switches the calling thread to SCHED_FIFO at `priority`. Returns whether it took effect
/// (it needs root or CAP_SYS_NICE / an RLIMIT_RTPRIO; without it the caller goes on at normal
/// priority and the report says so).
pub fn try_sched_fifo(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    rc == 0 && current_policy_is_fifo()
}

/// Back to SCHED_OTHER (for busy-poll measurements that would otherwise be throttled by
/// `sched_rt_runtime_us`).
pub fn sched_other() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `try_sched_fifo`.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

pub fn current_policy_is_fifo() -> bool {
    // SAFETY: querying the calling thread's policy has no preconditions.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}

/// Locks current and future pages in memory so that no page fault lands in a measured period.
/// Returns whether it took effect.
pub fn try_mlockall() -> bool {
    // SAFETY: mlockall has no memory-safety preconditions.
    unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 }
}

/// What the real-time set-up of one measuring thread or process achieved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RtOutcome {
    pub pinned: bool,
    pub sched_fifo: bool,
}

/// Pins to `core` (if given) and asks for SCHED_FIFO (if `fifo`).
pub fn setup_thread(core: Option<usize>, fifo: bool) -> RtOutcome {
    let pinned = core.map(pin_to_core).unwrap_or(false);
    let sched_fifo = if fifo {
        try_sched_fifo(FIFO_PRIORITY)
    } else {
        false
    };
    RtOutcome { pinned, sched_fifo }
}

/// Busy-waits until `deadline_ns` (used only where a measurement must not sleep).
#[inline]
pub fn spin_until_ns(deadline_ns: u64) {
    while monotonic_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back() {
        let mut last = monotonic_ns();
        for _ in 0..10_000 {
            let now = monotonic_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn sleep_until_a_past_deadline_returns() {
        let t0 = monotonic_ns();
        sleep_until_ns(t0.saturating_sub(1_000_000));
        spin_until_ns(t0);
    }

    #[test]
    fn fifo_reports_what_the_kernel_did() {
        // Run on a helper thread so that the test runner's thread keeps its policy.
        let got = std::thread::spawn(|| {
            let took = try_sched_fifo(FIFO_PRIORITY);
            assert_eq!(took, current_policy_is_fifo());
            sched_other();
            assert!(!current_policy_is_fifo());
            took
        })
        .join()
        .unwrap();
        let _ = got;
    }
}
