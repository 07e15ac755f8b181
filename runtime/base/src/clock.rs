//! The fixed-rate clock: absolute deadlines on CLOCK_MONOTONIC.
//!
//! Deadlines sit on the grid `start + k·period`, so the loop never drifts: a late wake-up
//! shortens the next sleep instead of shifting every later period. `clock_nanosleep` with
//! `TIMER_ABSTIME` is the only syscall of the wait.
//!
//! ```
//! use hysteron_base::clock::{now_ns, PeriodicClock};
//! let mut clock = PeriodicClock::new(1_000_000, now_ns()); // 1 kHz
//! let w = clock.wait_next();
//! assert_eq!(w.seq, 0);
//! assert!(now_ns() >= w.deadline_ns);
//! ```

use std::sync::atomic::{AtomicBool, Ordering};

/// CLOCK_MONOTONIC in nanoseconds (vDSO, no syscall on Linux): the harness's clock, so the
/// runtime's stamps and the bench's are the same reading.
#[inline]
pub fn now_ns() -> u64 {
    crate::rt::monotonic_ns()
}

/// Sleep until the absolute CLOCK_MONOTONIC time `deadline_ns`; returns early only when
/// `stop` becomes true while interrupted by a signal.
#[inline]
pub fn sleep_until_ns(deadline_ns: u64, stop: &AtomicBool) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; remaining time is not needed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR || stop.load(Ordering::Relaxed) {
            return;
        }
    }
}

/// Sleep until the absolute CLOCK_MONOTONIC time `deadline_ns`; a signal never cuts it short
/// (the deadline is absolute, so an interrupted sleep simply sleeps again): what cyclictest
/// does, and what the bench's timer loop and pacing use.
///
/// ```
/// use hysteron_base::clock::{now_ns, sleep_until};
/// let t0 = now_ns();
/// sleep_until(t0 + 100_000);
/// assert!(now_ns() >= t0 + 100_000);
/// ```
#[inline]
pub fn sleep_until(deadline_ns: u64) {
    sleep_until_ns(deadline_ns, &NEVER);
}

/// A stop flag nothing sets.
static NEVER: AtomicBool = AtomicBool::new(false);

/// One wake-up of [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Period index.
    pub seq: u64,
    /// The scheduled deadline of this period.
    pub deadline_ns: u64,
    /// How late the thread actually woke up (timer latency).
    pub late_ns: u64,
}

/// Absolute-deadline periodic clock.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicClock {
    period_ns: u64,
    start_ns: u64,
    seq: u64,
}

impl PeriodicClock {
    /// A clock whose period 0 is due at `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        assert!(period_ns > 0, "period must be positive");
        Self {
            period_ns,
            start_ns,
            seq: 0,
        }
    }

    /// The period in ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Deadline of period `seq`.
    pub fn deadline(&self, seq: u64) -> u64 {
        self.start_ns + seq * self.period_ns
    }

    /// Sleep until the next deadline and advance. A wake-up more than a period late still
    /// returns the next grid point (the caller counts it as an overrun); it never skips one,
    /// so the simulated time stays tied to the period count.
    pub fn wait_next(&mut self) -> Wake {
        self.wait_next_or_stop(&NEVER)
    }

    /// Like [`PeriodicClock::wait_next`], but a signal that sets `stop` cuts the sleep short.
    pub fn wait_next_or_stop(&mut self, stop: &AtomicBool) -> Wake {
        let deadline_ns = self.deadline(self.seq);
        sleep_until_ns(deadline_ns, stop);
        let now = now_ns();
        let w = Wake {
            seq: self.seq,
            deadline_ns,
            late_ns: now.saturating_sub(deadline_ns),
        };
        self.seq += 1;
        w
    }

    /// Periods (whole ones) already over at `now_ns` after the wake-up `w`: the grid points
    /// after `w.deadline_ns` that have passed. A plant that skips them moves on with
    /// [`PeriodicClock::skip`].
    pub fn passed_since(&self, w: &Wake, now_ns: u64) -> u64 {
        now_ns.saturating_sub(w.deadline_ns) / self.period_ns
    }

    /// Skip `n` periods: the next wait is for the deadline `n` periods later.
    pub fn skip(&mut self, n: u64) {
        self.seq += n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skipping_moves_the_next_wait_along_the_grid() {
        let mut c = PeriodicClock::new(1_000, 10_000);
        let w = Wake {
            seq: 0,
            deadline_ns: 10_000,
            late_ns: 3_500,
        };
        c.seq = 1;
        assert_eq!(c.passed_since(&w, 13_500), 3);
        c.skip(3);
        assert_eq!(
            c.deadline(c.seq),
            14_000,
            "the next wait is the grid point after now"
        );
    }

    #[test]
    fn deadlines_are_on_a_grid() {
        let c = PeriodicClock::new(250_000, 1_000);
        assert_eq!(c.deadline(0), 1_000);
        assert_eq!(c.deadline(4), 1_001_000);
    }

    #[test]
    fn waits_never_return_before_the_deadline() {
        let start = now_ns();
        let mut c = PeriodicClock::new(200_000, start);
        for k in 0..5 {
            let w = c.wait_next();
            assert_eq!(w.seq, k);
            assert!(now_ns() >= w.deadline_ns);
            assert_eq!(w.deadline_ns, start + k * 200_000);
        }
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a);
    }

    #[test]
    fn monotonic_never_goes_back() {
        let mut last = now_ns();
        for _ in 0..10_000 {
            let now = now_ns();
            assert!(now >= last);
            last = now;
        }
    }

    #[test]
    fn sleep_until_a_past_deadline_returns() {
        let t0 = now_ns();
        sleep_until(t0.saturating_sub(1_000_000));
        sleep_until_ns(t0.saturating_sub(1_000_000), &NEVER);
        assert!(now_ns() >= t0);
    }
}
