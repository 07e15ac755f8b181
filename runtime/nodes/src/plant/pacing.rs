//! The plant's time: when period k starts, and which periods a stall of the plant itself
//! skips.
//!
//! Lockstep: a period starts when the previous one ended (its peers pace the loop), so
//! nothing is ever late. Realtime: period k starts at its point on the absolute grid
//! ([`PeriodicClock`]); a wake-up more than a period late is a timer overrun of the plant.
//! With `group.overrun = "skip"` the periods already over when the plant runs again are
//! skipped ([`Pacer::overdue`], then [`Pacer::skip`]): the shell records them as skipped
//! ([`super::PlantPeriod::skip`]) and goes on at the grid point it is in. With `"catch_up"`
//! every period runs, back to back until the loop is on its grid again.
//!
//! Everything but [`Pacer::wait`] (the clock's sleep) is pure: no clock read, the caller passes
//! the time.

use hysteron_base::clock::{now_ns, PeriodicClock, Wake};
use hysteron_base::signals;
use hysteron_config::group::{Mode, Overrun};
use hysteron_config::RunConfig;

/// When the plant's periods start.
pub(crate) struct Pacer {
    clock: PeriodicClock,
    period_ns: u64,
    cycles: u64,
    lockstep: bool,
    /// Realtime, `group.overrun = "skip"`: after a stall, go on at the next grid point.
    skip_overruns: bool,
}

impl Pacer {
    /// The pacing of `cfg`'s group for a run of `cycles` periods.
    pub(crate) fn new(cfg: &RunConfig, cycles: u64) -> Self {
        let g = &cfg.group;
        Pacer {
            clock: PeriodicClock::new(g.period_ns(), 0),
            period_ns: g.period_ns(),
            cycles,
            lockstep: g.mode == Mode::Lockstep,
            skip_overruns: g.mode == Mode::Realtime && g.overrun == Overrun::Skip,
        }
    }

    /// The run starts at `now_ns`: period 0 is due two periods (at least 1 ms) later, so every
    /// node is waiting already.
    pub(crate) fn start(&mut self, now_ns: u64) {
        let start_ns = now_ns + (2 * self.period_ns).max(1_000_000);
        self.clock = PeriodicClock::new(self.period_ns, start_ns);
    }

    /// Wait for the start of the next period, `k`: realtime, its grid point (a stop cuts the
    /// sleep short); lockstep, now.
    pub(crate) fn wait(&mut self, k: u64) -> Wake {
        if self.lockstep {
            Wake {
                seq: k,
                deadline_ns: now_ns(),
                late_ns: 0,
            }
        } else {
            let w = self.clock.wait_next_or_stop(&signals::STOP);
            debug_assert_eq!(
                w.seq, k,
                "the clock counts the periods the shell runs and skips"
            );
            w
        }
    }

    /// Periods from `start.seq` on that are already over at `now_ns`, to skip: realtime with
    /// `overrun = "skip"` only (0 otherwise), and never the last period (it always runs, so the
    /// record ends as usual).
    pub(crate) fn overdue(&self, start: &Wake, now_ns: u64) -> u64 {
        if !self.skip_overruns {
            return 0;
        }
        let last = self.cycles.saturating_sub(1);
        self.clock
            .passed_since(start, now_ns)
            .min(last.saturating_sub(start.seq))
    }

    /// The `n` periods from `start.seq` on were skipped: the start of the period after them,
    /// as late as the plant is at `now_ns`.
    pub(crate) fn skip(&mut self, start: &Wake, n: u64, now_ns: u64) -> Wake {
        self.clock.skip(n);
        let seq = start.seq + n;
        let deadline_ns = self.clock.deadline(seq);
        Wake {
            seq,
            deadline_ns,
            late_ns: now_ns.saturating_sub(deadline_ns),
        }
    }

    /// Deadline of period `k` on the grid.
    pub(crate) fn deadline(&self, k: u64) -> u64 {
        self.clock.deadline(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pacer(mode: &str, overrun: &str, cycles: u64) -> Pacer {
        let sets = [
            format!("group.mode={mode}"),
            format!("group.overrun={overrun}"),
        ];
        let cfg = hysteron_config::load(&hysteron_config::Input::Embedded, &sets)
            .unwrap()
            .config;
        Pacer::new(&cfg, cycles)
    }

    fn wake(seq: u64, deadline_ns: u64, now_ns: u64) -> Wake {
        Wake {
            seq,
            deadline_ns,
            late_ns: now_ns - deadline_ns,
        }
    }

    #[test]
    fn skip_goes_on_at_the_grid_point_the_plant_is_in() {
        let mut p = pacer("realtime", "skip", 100);
        p.start(0);
        let period = p.period_ns;
        let d = |k: u64| p.deadline(k);
        assert_eq!(d(0), (2 * period).max(1_000_000));
        // Woke for period 3 within its period: nothing to skip.
        let (d3, d5) = (d(3), d(5));
        assert_eq!(p.overdue(&wake(3, d3, d3 + period - 1), d3 + period - 1), 0);
        // 2.5 periods late: periods 3 and 4 are over, 5 runs, 0.5 of a period late.
        let now = d3 + 5 * period / 2;
        let w = wake(3, d3, now);
        assert_eq!(p.overdue(&w, now), 2);
        let next = p.skip(&w, 2, now);
        assert_eq!(next, wake(5, d5, now));
        assert_eq!(p.overdue(&next, now), 0);
        // The last period always runs.
        let d97 = p.deadline(97);
        let now = d97 + 10 * period;
        assert_eq!(p.overdue(&wake(97, d97, now), now), 2);
        let d99 = p.deadline(99);
        assert_eq!(
            p.overdue(&wake(99, d99, d99 + 5 * period), d99 + 5 * period),
            0
        );
    }

    #[test]
    fn catch_up_and_lockstep_skip_nothing() {
        for (mode, overrun) in [("realtime", "catch_up"), ("lockstep", "skip")] {
            let mut p = pacer(mode, overrun, 100);
            p.start(0);
            let d = p.deadline(3);
            assert_eq!(
                p.overdue(&wake(3, d, d + 50 * p.period_ns), d + 50 * p.period_ns),
                0
            );
        }
    }
}
