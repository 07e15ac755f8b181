//! Machine stalls, measured the way rt-tests' `oslat` does: a thread pinned to one core, at
//! SCHED_FIFO if permitted, reads CLOCK_MONOTONIC in a tight loop and records every gap between
//! two consecutive reads longer than [`GAP_FLOOR_NS`]. Such a gap is time the core was taken
//! from the thread (an interrupt, the hypervisor running another vCPU, a kernel thread), and
//! any computation running on that core at that moment is stretched by it.
//!
//! Like the compute rows ([`crate::compute`]), every 20 ms of spinning the thread sleeps 2 ms, so that a SCHED_FIFO spinner never reaches the kernel's
//! real-time throttle (sched_rt_runtime_us = 95 %) and reports its 50 ms pause as a stall. The
//! rest is neither spun time nor a gap: the clock read after waking starts a new slice.
//!
//! [`StallResult::p999_floor_ns`] turns the gaps into the p99.9 a step of a given duration
//! cannot beat on this core, whatever its code does.
//!
//! ```
//! use bench::stalls::{run_stall_probe, StallConfig};
//! let r = run_stall_probe(&StallConfig { duration_s: 0.01, core: None, fifo: false });
//! assert!(r.spun_ns >= 10_000_000);
//! let floor = r.p999_floor_ns(15_000.0).unwrap();
//! println!("{} gaps > 1 µs per s; a 15 µs step's p99.9 floor is {:.1} µs",
//!     r.rate_above_per_s(1_000), floor / 1e3);
//! assert!(floor >= 15_000.0);
//! ```

use crate::compute::{REST_NS, WORK_SLICE_NS};
use crate::hist::Distribution;
use crate::rt::{self, ThreadSetup};
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::rt::sched_other;

/// Gaps between consecutive clock reads at or below this are not recorded. One loop iteration
/// (a vDSO CLOCK_MONOTONIC read and a compare) costs tens of ns on this machine's TSC clock
/// source ([`StallResult::mean_read_ns`] reports it for every run), so 1 µs is far above the
/// read's own cost and every recorded gap is time taken from the thread. On a clock source
/// without a vDSO read (a system call each, about 1 µs) this floor would count the reads
/// themselves: the report says so when the measured read cost comes near it.
pub const GAP_FLOOR_NS: u64 = 1_000;

/// The fixed thresholds the counts are reported at, ns: gaps strictly longer than each.
pub const THRESHOLDS_NS: [u64; 8] = [
    1_000, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000, 1_000_000,
];

/// The tail the floor is for: p99.9, a step's time exceeded by one step in [`TAIL_INVERSE`].
pub const TAIL_INVERSE: f64 = 1000.0;

#[derive(Clone, Debug)]
pub struct StallConfig {
    /// Seconds of spinning (rests not included).
    pub duration_s: f64,
    /// Core to spin on (the controller's, where the compute rows are timed).
    pub core: Option<usize>,
    pub fifo: bool,
}

/// What one spinning run saw.
#[derive(Clone, Debug)]
pub struct StallResult {
    /// Wall time spent spinning, ns: every slice from its first read to its last, gaps
    /// included (a stall is part of the time a step would have been running), rests excluded.
    pub spun_ns: u64,
    /// Clock reads made while spinning.
    pub reads: u64,
    /// Rests taken (each at least `REST_NS`, none of it spun time).
    pub rests: u64,
    /// Every gap longer than [`GAP_FLOOR_NS`].
    pub gaps: Distribution,
    /// Sum of those gaps, ns (exact, for the read cost).
    pub gap_total_ns: u64,
    /// Gaps strictly longer than each of [`THRESHOLDS_NS`] (exact counts, not histogram buckets).
    pub above: [u64; THRESHOLDS_NS.len()],
    pub core: Option<usize>,
    pub rt: ThreadSetup,
}

impl StallResult {
    /// A result from gaps measured elsewhere (or made up, for tests): `spun_ns` of spinning with
    /// these gaps between reads; those at or below [`GAP_FLOOR_NS`] are dropped as the probe
    /// drops them.
    pub fn from_gaps(spun_ns: u64, gaps: impl IntoIterator<Item = u64>) -> StallResult {
        let mut r = StallResult::empty(None, ThreadSetup::default());
        r.spun_ns = spun_ns;
        for g in gaps {
            r.record_gap(g);
        }
        r
    }

    fn empty(core: Option<usize>, rt: ThreadSetup) -> StallResult {
        StallResult {
            spun_ns: 0,
            reads: 0,
            rests: 0,
            gaps: Distribution::new(&format!(
                "machine stalls, gaps above {} us{}",
                GAP_FLOOR_NS / 1000,
                core.map(|c| format!(", core {c}")).unwrap_or_default()
            )),
            gap_total_ns: 0,
            above: [0; THRESHOLDS_NS.len()],
            core,
            rt,
        }
    }

    /// Records one gap between consecutive reads: allocation-free (the histogram covers a
    /// second), so it can sit in the spinning loop.
    #[inline]
    fn record_gap(&mut self, gap_ns: u64) {
        if gap_ns <= GAP_FLOOR_NS {
            return;
        }
        self.gaps.record_ns(gap_ns);
        self.gap_total_ns += gap_ns;
        for (count, &threshold) in self.above.iter_mut().zip(THRESHOLDS_NS.iter()) {
            if gap_ns > threshold {
                *count += 1;
            }
        }
    }

    pub fn spun_s(&self) -> f64 {
        self.spun_ns as f64 / 1e9
    }

    /// Gaps strictly longer than `threshold_ns` (one of [`THRESHOLDS_NS`]: exact; any other
    /// value: from the histogram, to its 0.1 % bucket resolution).
    pub fn count_above(&self, threshold_ns: u64) -> u64 {
        match THRESHOLDS_NS.iter().position(|&t| t == threshold_ns) {
            Some(i) => self.above[i],
            None => self.gaps.count_above_ns(threshold_ns),
        }
    }

    /// Gaps longer than `threshold_ns` per second of spinning (0 when nothing was spun).
    pub fn rate_above_per_s(&self, threshold_ns: u64) -> f64 {
        if self.spun_ns == 0 {
            0.0
        } else {
            self.count_above(threshold_ns) as f64 / self.spun_s()
        }
    }

    /// The fixed thresholds with their counts and rates: (threshold ns, count, per s).
    pub fn table(&self) -> Vec<(u64, u64, f64)> {
        THRESHOLDS_NS
            .iter()
            .map(|&t| (t, self.count_above(t), self.rate_above_per_s(t)))
            .collect()
    }

    /// Mean time of one loop iteration without a recorded gap, ns: the clock read's own cost,
    /// which [`GAP_FLOOR_NS`] must sit well above.
    pub fn mean_read_ns(&self) -> f64 {
        let plain = self.reads.saturating_sub(self.gaps.len());
        if plain == 0 {
            0.0
        } else {
            self.spun_ns.saturating_sub(self.gap_total_ns) as f64 / plain as f64
        }
    }

    /// The p99.9 that a computation of `step_ns` cannot beat on this core: `d + s`, where
    /// `d = step_ns` and `s` is the smallest gap length with `rate(> s) · d ≤ 1e-3`.
    ///
    /// The model: the stalls arrive as a Poisson process of rate `rate(> s)` per second of
    /// running for those longer than `s`, independent of the step, and `rate · d ≪ 1`, so a
    /// step of duration `d` is stretched by more than `s` with probability
    /// `1 − exp(−rate(> s)·d) ≈ rate(> s)·d`. Its p99.9 is then at least `d + s` for every `s`
    /// with that probability above 1e-3; the smallest `s` where it falls to 1e-3 gives the
    /// floor. For the stalls the probe saw it is a lower bound (the step's own spread, and
    /// several stalls in one step, only add to it); the step runs at another moment, whose
    /// stalls may be fewer or more, so against a measured row it is an estimate, not a bound.
    ///
    /// `s` is read off the recorded gaps themselves, not only the fixed thresholds: with `n`
    /// gaps above [`GAP_FLOOR_NS`] and at most `m = spun · 1e-3 / d` allowed above `s`, `s` is
    /// the (m+1)-th longest gap, taken at the lower edge of its histogram bucket (0.1 %
    /// resolution, so the floor is never overstated). When even the gaps above the floor are
    /// rare enough (`n ≤ m`), `s` is 0: the floor is the step itself. `None` when nothing was
    /// spun.
    pub fn p999_floor_ns(&self, step_ns: f64) -> Option<f64> {
        if self.spun_ns == 0 || !step_ns.is_finite() || step_ns < 0.0 {
            return None;
        }
        let n = self.gaps.len();
        // Gaps allowed above s: count(> s) / spun · d ≤ 1/TAIL_INVERSE. The relative nudge keeps
        // an exact ratio (100.0) from flooring to 99 through rounding.
        let allowed = if step_ns == 0.0 {
            u64::MAX
        } else {
            let m = self.spun_ns as f64 / (TAIL_INVERSE * step_ns);
            (m * (1.0 + 1e-12)).floor().min(u64::MAX as f64) as u64
        };
        if n <= allowed {
            return Some(step_ns);
        }
        // The smallest recorded s with count(> s) ≤ allowed: the first bucket whose cumulative
        // count reaches n − allowed.
        let need = n - allowed;
        let hist = self.gaps.histogram();
        let mut cumulative = 0u64;
        for v in hist.iter_recorded() {
            cumulative += v.count_since_last_iteration();
            if cumulative >= need {
                let s = hist.lowest_equivalent(v.value_iterated_to());
                return Some(step_ns + s as f64);
            }
        }
        // Unreachable: the cumulative count ends at n ≥ need.
        Some(step_ns + hist.max() as f64)
    }
}

/// Spins on a fresh thread (so the caller keeps its own policy and affinity).
pub fn run_stall_probe(cfg: &StallConfig) -> StallResult {
    let cfg = cfg.clone();
    std::thread::Builder::new()
        .name("bench-stalls".into())
        .spawn(move || spin_on_this_thread(&cfg))
        .expect("spawning the stall probe's thread")
        .join()
        .expect("the stall probe's thread does not panic")
}

fn spin_on_this_thread(cfg: &StallConfig) -> StallResult {
    let setup = rt::setup_thread(cfg.core, cfg.fifo);
    let mut r = StallResult::empty(cfg.core, setup);
    let budget_ns = (cfg.duration_s.max(0.0) * 1e9) as u64;
    let mut spun = 0u64;
    let mut reads = 0u64;
    let mut slice_start = now_ns();
    let mut prev = slice_start;
    loop {
        let t = now_ns();
        reads += 1;
        r.record_gap(t - prev);
        prev = t;
        let in_slice = t - slice_start;
        if spun + in_slice >= budget_ns {
            spun += in_slice;
            break;
        }
        if in_slice >= WORK_SLICE_NS {
            spun += in_slice;
            r.rests += 1;
            sleep_until(t + REST_NS);
            // The rest is not a gap: the next slice starts at the first read after it.
            slice_start = now_ns();
            prev = slice_start;
        }
    }
    if setup.sched_fifo {
        sched_other();
    }
    r.spun_ns = spun;
    r.reads = reads;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One second of spinning with 1000 gaps of 1.5 µs, 100 of 10 µs, 10 of 40 µs and one of
    /// 80 µs (every value the lower edge of its histogram bucket, so the floors are exact).
    fn synthetic() -> StallResult {
        let gaps = std::iter::repeat_n(1_500, 1000)
            .chain(std::iter::repeat_n(10_000, 100))
            .chain(std::iter::repeat_n(40_000, 10))
            .chain([80_000])
            // Below the floor: dropped.
            .chain(std::iter::repeat_n(900, 5000));
        StallResult::from_gaps(1_000_000_000, gaps)
    }

    #[test]
    fn the_floor_is_the_step_plus_the_gap_that_one_step_in_a_thousand_meets() {
        let r = synthetic();
        assert_eq!(r.gaps.len(), 1111);
        // d = 0.5 µs: 2000 gaps allowed above s, only 1111 exist: the step alone.
        assert_eq!(r.p999_floor_ns(500.0), Some(500.0));
        // d = 1 µs: at most 1000 above s; 1111 above 1 µs, 111 above 1.5 µs.
        assert_eq!(r.p999_floor_ns(1_000.0), Some(1_000.0 + 1_500.0));
        // d = 5 µs: 200 allowed, 111 above 1.5 µs.
        assert_eq!(r.p999_floor_ns(5_000.0), Some(5_000.0 + 1_500.0));
        // d = 10 µs: exactly 100 allowed, 111 above 1.5 µs, 11 above 10 µs.
        assert_eq!(r.p999_floor_ns(10_000.0), Some(10_000.0 + 10_000.0));
        // d = 100 µs: 10 allowed, 11 above 10 µs, 1 above 40 µs. Between the fixed thresholds
        // (20 and 50 µs): read off the gaps, not rounded up to 50 µs.
        assert_eq!(r.p999_floor_ns(100_000.0), Some(100_000.0 + 40_000.0));
        // d = 1 ms: 1 allowed, 1 above 40 µs.
        assert_eq!(r.p999_floor_ns(1_000_000.0), Some(1_000_000.0 + 40_000.0));
        // d = 2 ms: none allowed: the longest gap.
        assert_eq!(r.p999_floor_ns(2_000_000.0), Some(2_000_000.0 + 80_000.0));
        // Nothing spun: no floor.
        assert_eq!(StallResult::from_gaps(0, [5_000]).p999_floor_ns(1e3), None);
    }

    #[test]
    fn counts_and_rates_at_the_fixed_thresholds() {
        let r = synthetic();
        let table = r.table();
        let counts: Vec<u64> = table.iter().map(|&(_, c, _)| c).collect();
        assert_eq!(counts, [1111, 111, 111, 11, 11, 1, 0, 0]);
        assert_eq!(table[0].2, 1111.0);
        assert_eq!(r.rate_above_per_s(10_000), 11.0);
        assert_eq!(r.gap_total_ns, 1_500_000 + 1_000_000 + 400_000 + 80_000);
    }

    #[test]
    fn a_short_real_run_spins_its_time_and_counts_consistently() {
        let t0 = now_ns();
        let r = run_stall_probe(&StallConfig {
            duration_s: 0.05,
            core: Some(0),
            fifo: false,
        });
        let wall = now_ns() - t0;
        assert!(r.spun_ns >= 50_000_000, "{}", r.spun_ns);
        // The rests are not spun time: 50 ms in 20 ms slices rests at most twice (fewer when
        // a stall carries a slice past the budget), and the run's wall time holds every rest
        // beside the spun time.
        assert!(r.rests <= 2, "{} rests", r.rests);
        assert!(
            wall >= r.spun_ns + r.rests * REST_NS,
            "wall {wall} spun {} rests {}",
            r.spun_ns,
            r.rests
        );
        // The loop stops at the first read past its budget: over it by at most the last gap.
        assert!(
            r.spun_ns as f64 <= 50_000_000.0 + r.gaps.max_us() * 1e3 + GAP_FLOOR_NS as f64,
            "{}",
            r.spun_ns
        );
        assert!(r.rt.pinned);
        assert!(r.reads > 1000, "{} reads", r.reads);
        let counts: Vec<u64> = r.table().iter().map(|&(_, c, _)| c).collect();
        assert!(counts.windows(2).all(|w| w[0] >= w[1]), "{counts:?}");
        assert_eq!(counts[0], r.gaps.len());
        assert!(r.gap_total_ns <= r.spun_ns);
        // The read costs far less than the floor (it is what the floor is chosen above).
        assert!(
            r.mean_read_ns() > 0.0 && r.mean_read_ns() < GAP_FLOOR_NS as f64 / 4.0,
            "{} ns a read",
            r.mean_read_ns()
        );
        let floor = r.p999_floor_ns(10_000.0).unwrap();
        assert!(floor >= 10_000.0);
        if !r.gaps.is_empty() {
            assert!(floor <= 10_000.0 + r.gaps.max_us() * 1e3, "{floor}");
        }
        // A longer step has a floor at least as high.
        assert!(r.p999_floor_ns(100_000.0).unwrap() >= floor);
    }
}
