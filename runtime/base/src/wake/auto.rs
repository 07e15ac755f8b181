//! `auto` lead and spin of the hybrid wake-up, sized from the arrivals the waiter measures.
//!
//! The waiter (the controller) knows, per period, the deadline `D` its sample is due at, the
//! time `stamp` the plant wrote it (both carried by the sample, on the shared
//! CLOCK_MONOTONIC), the time `T = D − lead` it slept to and the time `woke` its sleep
//! returned. Two quantities follow, neither of which depends on the lead in use:
//! - the arrival `a = stamp − D`: how late after its deadline the sample came;
//! - the offset `o = (woke − T) − a`: the waiter's own sleep overshoot minus the arrival. The
//!   wake-up precedes the sample exactly when `lead ≥ o` (`woke − stamp = o − lead`).
//!
//! [`AutoWake`] keeps a fixed-bin histogram of each over a window of [`WINDOW`] periods. At
//! the end of a window it sets
//! - `lead = p90(o)`, so the waiter wakes before 90 % of the samples (a negative
//!   lead sleeps past the deadline: it is worth it when the sample is always later than the
//!   waiter's own wake-up);
//! - `spin = lead + p99.8(a) + margin`, so the spin that starts at `T` covers all but the
//!   latest arrival of the window; at most [`SPIN_BUDGET`] of the period plus `p10(woke − T)`: the spin window is
//!   counted from `T`, and the part the sleep overshoots is not spun, so the CPU budget holds
//!   for the spin actually done after most wake-ups (past the window the waiter blocks);
//!
//! and starts a new window: a burst of late arrivals (a VM stall) sizes one window and is
//! forgotten after it. Until the first window is full it uses conservative start values
//! ([`start_lead_ns`]: the lead a loop without `auto` had by default; [`start_spin_ns`]: the
//! whole spin budget after it, so the first window rarely blocks). The spin only costs while the sample is not there, so its CPU use is about the
//! mean time from the wake-up to the arrival, a few µs per period when the lead is right; the
//! counts of [`WakeReport`] say where the samples were found.
//!
//! No allocation, no I/O, no clock read: every time is given by the caller.
//!
//! ```
//! use hysteron_base::wake::auto::{AutoWake, WINDOW};
//! use hysteron_base::wake::{Found, WaitTrace};
//! let period = 100_000; // 10 kHz
//! let mut w = AutoWake::new(period, None, None);
//! let d0 = 1_000_000_000;
//! for k in 0..WINDOW as u64 {
//!     let d = d0 + k * period;
//!     let (expected, _) = w.plan(d);
//!     let target = expected - w.lead_ns().max(0) as u64;
//!     // The sample comes 6 µs after its deadline, the sleep returns 4 µs late.
//!     let trace = WaitTrace { found: Found::Spinning, slept: Some((target, target + 4_000)) };
//!     w.observe(d, d, d + 6_000, trace, d + 6_500);
//! }
//! // o = 4 − 6 = −2 µs: wake up 2 µs after the deadline (lead −2 µs, within a bin).
//! assert!((w.lead_ns() + 2_000).abs() <= 200, "{}", w.lead_ns());
//! // The spin from there covers arrivals up to 6 µs + margin after the deadline.
//! let end = w.spin_ns() as i64 - w.lead_ns();
//! assert!(end >= 7_000 && end <= 7_200, "{end}");
//! ```

use super::{Found, WaitTrace, WakeStrategy};
use serde::{Deserialize, Serialize};

/// Periods per sizing window.
pub const WINDOW: u32 = 512;
/// Least observations of the offset in a window for the lead to be re-sized from it (a
/// waiter that mostly found its sample before it slept has little to go on).
pub const MIN_OFFSETS: u32 = WINDOW / 4;
/// The share of samples the wake-up should precede.
pub const LEAD_QUANTILE: f64 = 0.9;
/// The share of arrivals the spin should cover: all but the latest of a window. A spin only
/// costs until its sample comes, so covering a late arrival costs only in the periods that
/// have one, where blocking instead would cost a context switch and a blocking wake-up (at
/// 1 kHz on the loaded VM, covering 99 % left 7 % of the periods blocked, and each blocked
/// period's sample was answered tens to hundreds of µs late).
pub const SPIN_QUANTILE: f64 = 0.998;
/// Added to the offset quantile for the lead: none. The sample becomes visible to the waiter
/// only after its stamp (the plant stamps it, then loans, writes and sends it), so a lead of
/// `p90(o)` already wakes the waiter before the visible sample in more than 90 % of the periods
/// (measured at 10 kHz with a 1 µs margin: the sample was there at the wake-up in 5.7 % of the
/// periods, and each µs of lead is a µs of spin in every period).
pub const LEAD_MARGIN_NS: i64 = 0;
/// Added to the arrival quantile for the spin: the spin must last until the sample is visible,
/// a little after its stamp.
pub const SPIN_MARGIN_NS: i64 = 1_000;
/// Longest spin after the wake-up, as a fraction of the period: the CPU budget of a late
/// sample. The spin costs only until the sample comes, so the cap matters only in the periods
/// of the tail, where blocking instead costs a context switch and a blocking wake-up (tens of
/// µs on the 2-core VM, which the plant spends spinning for the command, and at 10 kHz often
/// a miss). Measured at 10 kHz on the loaded VM (load 9): with a fifth of the period the cap
/// bound (arrivals p99 44 µs), 1.8 % of the periods blocked and the loop missed 254 of 30 000
/// periods against 174 with a fixed 80 µs spin, while the mean spin was 4.6 µs per period.
pub const SPIN_BUDGET: f64 = 0.4;
/// Largest lead (either sign), as a fraction of the period.
pub const MAX_LEAD: f64 = 0.25;
/// Lead a waiter starts with (and had by default before `auto`), µs, at most a quarter period.
pub const START_LEAD_US: f64 = 30.0;
/// Spin of a hybrid wait that does not size itself, with `spin_us = "auto"` (the plant's
/// command wait, the bench's ping-pong baseline), µs, at most half a period: the default
/// before `auto`.
pub const PLAIN_SPIN_US: f64 = 100.0;

const BINS: usize = 512;

/// The conservative lead before the first window: [`START_LEAD_US`], at most a quarter period.
pub fn start_lead_ns(period_ns: u64) -> u64 {
    ((START_LEAD_US * 1e3) as u64).min(period_ns / 4)
}

/// The conservative spin before the first window: the start lead and the whole
/// [`SPIN_BUDGET`] after it.
pub fn start_spin_ns(period_ns: u64) -> u64 {
    start_lead_ns(period_ns) + (SPIN_BUDGET * period_ns as f64) as u64
}

/// [`PLAIN_SPIN_US`], at most half a period.
pub fn plain_spin_ns(period_ns: u64) -> u64 {
    ((PLAIN_SPIN_US * 1e3) as u64).min(period_ns / 2)
}

/// A fixed-bin histogram of ns values: [`BINS`] bins of `bin_ns` from `lo_ns`; values outside
/// are counted in the edge bins.
#[derive(Debug, Clone)]
struct Hist {
    lo_ns: i64,
    bin_ns: i64,
    n: u32,
    counts: [u32; BINS],
}

impl Hist {
    fn new(lo_ns: i64, bin_ns: i64) -> Self {
        Hist {
            lo_ns,
            bin_ns,
            n: 0,
            counts: [0; BINS],
        }
    }

    fn add(&mut self, x: i64) {
        let i = (x.saturating_sub(self.lo_ns).div_euclid(self.bin_ns)).clamp(0, BINS as i64 - 1);
        self.counts[i as usize] = self.counts[i as usize].saturating_add(1);
        self.n = self.n.saturating_add(1);
    }

    /// The upper edge of the bin holding the `q` quantile (conservative by at most one bin),
    /// `None` when empty.
    fn quantile(&self, q: f64) -> Option<i64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((q * self.n as f64).ceil() as u64).clamp(1, self.n as u64);
        let mut seen = 0u64;
        for (i, c) in self.counts.iter().enumerate() {
            seen += *c as u64;
            if seen >= rank {
                return Some(self.lo_ns + (i as i64 + 1) * self.bin_ns);
            }
        }
        Some(self.lo_ns + BINS as i64 * self.bin_ns)
    }

    fn clear(&mut self) {
        self.n = 0;
        self.counts = [0; BINS];
    }
}

/// Sizes the hybrid wake-up of a periodic waiter (see the module doc). A lead or spin given
/// as a number stays as given; the arrivals are measured and reported either way.
#[derive(Debug, Clone)]
pub struct AutoWake {
    period_ns: u64,
    lead_auto: bool,
    spin_auto: bool,
    lead_ns: i64,
    spin_ns: u64,
    win_offset: Hist,
    win_arrival: Hist,
    win_overshoot: Hist,
    run_offset: Hist,
    run_arrival: Hist,
    run_overshoot: Hist,
    counts: [u64; 4],
    periods: u64,
    spun_ns: u64,
    windows: u64,
    /// Smallest and largest lead and spin the windows chose (`None` before the first).
    ranges: Option<((i64, i64), (u64, u64))>,
}

impl AutoWake {
    /// For a loop of `period_ns`; `lead_ns` / `spin_ns` `None` is `auto`, a number is fixed.
    pub fn new(period_ns: u64, lead_ns: Option<u64>, spin_ns: Option<u64>) -> Self {
        let p = period_ns.max(BINS as u64) as i64;
        // Offsets within ±P/4 (the lead's range) are resolved to P/1024, arrivals and
        // overshoots within [0, P) to P/512 (at 20 kHz on the loaded VM a quarter of the
        // samples came more than P/2 after their deadline); the rest land in the edge bins.
        let bin = (p / 1024).max(1);
        let lead = lead_ns.map_or(start_lead_ns(period_ns) as i64, |l| l as i64);
        let spin = spin_ns.unwrap_or(start_spin_ns(period_ns));
        AutoWake {
            period_ns,
            lead_auto: lead_ns.is_none(),
            spin_auto: spin_ns.is_none(),
            lead_ns: lead,
            spin_ns: spin,
            win_offset: Hist::new(-p / 4, bin),
            win_arrival: Hist::new(0, 2 * bin),
            win_overshoot: Hist::new(0, 2 * bin),
            run_offset: Hist::new(-p / 4, bin),
            run_arrival: Hist::new(0, 2 * bin),
            run_overshoot: Hist::new(0, 2 * bin),
            counts: [0; 4],
            periods: 0,
            spun_ns: 0,
            windows: 0,
            ranges: None,
        }
    }

    /// The lead in use, ns (negative: the wake-up is after the deadline).
    pub fn lead_ns(&self) -> i64 {
        self.lead_ns
    }

    /// The spin in use, ns.
    pub fn spin_ns(&self) -> u64 {
        self.spin_ns
    }

    /// The wait for the sample due at `deadline_ns`: the time to pass as the expected arrival
    /// and the strategy (a negative lead moves the expected time instead).
    pub fn plan(&self, deadline_ns: u64) -> (u64, WakeStrategy) {
        let (expected, lead) = if self.lead_ns >= 0 {
            (deadline_ns, self.lead_ns as u64)
        } else {
            (deadline_ns.saturating_add(self.lead_ns.unsigned_abs()), 0)
        };
        (
            expected,
            WakeStrategy::Hybrid {
                lead_ns: lead,
                spin_ns: self.spin_ns,
            },
        )
    }

    /// The strategy when the arrival is not known (the first sample, lockstep): spin from now.
    pub fn unplanned(&self) -> WakeStrategy {
        WakeStrategy::Hybrid {
            lead_ns: self.lead_ns.max(0) as u64,
            spin_ns: self.spin_ns,
        }
    }

    /// One period: the wait planned for `due_ns` (see [`Self::plan`]) got a sample with
    /// `deadline_ns` and `stamp_ns`, found as `trace` says, taken at `taken_ns`. Only a sample
    /// due at `due_ns` (not a later one after a stall) is measured.
    pub fn observe(
        &mut self,
        due_ns: u64,
        deadline_ns: u64,
        stamp_ns: u64,
        trace: WaitTrace,
        taken_ns: u64,
    ) {
        self.periods += 1;
        self.counts[trace.found as usize] += 1;
        if let Some((target, woke)) = trace.slept {
            let spun = match trace.found {
                Found::Spinning => taken_ns.saturating_sub(woke),
                Found::Blocked => target.saturating_add(self.spin_ns).saturating_sub(woke),
                _ => 0,
            };
            self.spun_ns = self.spun_ns.saturating_add(spun);
        }
        if deadline_ns != due_ns {
            return;
        }
        let arrival = stamp_ns as i64 - deadline_ns as i64;
        self.win_arrival.add(arrival);
        self.run_arrival.add(arrival);
        if let Some((target, woke)) = trace.slept {
            // o = (woke − T) − a, with T = D − lead: lead-free.
            let overshoot = woke as i64 - target as i64;
            let offset = overshoot - arrival;
            self.win_offset.add(offset);
            self.run_offset.add(offset);
            self.win_overshoot.add(overshoot);
            self.run_overshoot.add(overshoot);
        }
        if self.win_arrival.n >= WINDOW {
            self.resize();
        }
    }

    /// End of a window: size lead and spin from it, start the next.
    fn resize(&mut self) {
        let p = self.period_ns as f64;
        let max_lead = (MAX_LEAD * p) as i64;
        if self.lead_auto && self.win_offset.n >= MIN_OFFSETS {
            if let Some(q) = self.win_offset.quantile(LEAD_QUANTILE) {
                self.lead_ns = (q + LEAD_MARGIN_NS).clamp(-max_lead, max_lead);
            }
        }
        if self.spin_auto {
            if let Some(q) = self.win_arrival.quantile(SPIN_QUANTILE) {
                // The window's lower edge (no edge when nothing slept: no overshoot to spare).
                let unspun = match self.win_overshoot.quantile(0.1) {
                    Some(w) if self.win_overshoot.n >= MIN_OFFSETS => w - self.win_overshoot.bin_ns,
                    _ => 0,
                };
                let budget = (SPIN_BUDGET * p) as i64 + unspun.max(0);
                self.spin_ns = (self.lead_ns + q + SPIN_MARGIN_NS).clamp(0, budget) as u64;
            }
        }
        self.win_offset.clear();
        self.win_arrival.clear();
        self.win_overshoot.clear();
        self.windows += 1;
        let (l, s) = (self.lead_ns, self.spin_ns);
        let ((l0, l1), (s0, s1)) = self.ranges.unwrap_or(((l, l), (s, s)));
        self.ranges = Some(((l0.min(l), l1.max(l)), (s0.min(s), s1.max(s))));
    }

    /// What was chosen and seen, for the node report.
    pub fn report(&self) -> WakeReport {
        let us = |ns: i64| ns as f64 / 1e3;
        let q = |h: &Hist, f: f64| h.quantile(f).map(us);
        let ((l0, l1), (s0, s1)) = self
            .ranges
            .unwrap_or(((self.lead_ns, self.lead_ns), (self.spin_ns, self.spin_ns)));
        WakeReport {
            lead: Sizing::of(self.lead_auto),
            spin: Sizing::of(self.spin_auto),
            lead_us: us(self.lead_ns),
            spin_us: us(self.spin_ns as i64),
            lead_us_range: [us(l0), us(l1)],
            spin_us_range: [us(s0 as i64), us(s1 as i64)],
            windows: self.windows,
            arrival_us: Quantiles {
                p50: q(&self.run_arrival, 0.5),
                p90: q(&self.run_arrival, 0.9),
                p99: q(&self.run_arrival, 0.99),
                p999: q(&self.run_arrival, 0.999),
            },
            offset_us: Quantiles {
                p50: q(&self.run_offset, 0.5),
                p90: q(&self.run_offset, 0.9),
                p99: q(&self.run_offset, 0.99),
                p999: q(&self.run_offset, 0.999),
            },
            overshoot_us: Quantiles {
                p50: q(&self.run_overshoot, 0.5),
                p90: q(&self.run_overshoot, 0.9),
                p99: q(&self.run_overshoot, 0.99),
                p999: q(&self.run_overshoot, 0.999),
            },
            resolution_us: us(self.run_arrival.bin_ns),
            periods: self.periods,
            at_start: self.counts[Found::AtStart as usize],
            at_wake: self.counts[Found::AtWake as usize],
            in_spin: self.counts[Found::Spinning as usize],
            blocked: self.counts[Found::Blocked as usize],
            spin_us_mean: if self.periods == 0 {
                0.0
            } else {
                self.spun_ns as f64 / self.periods as f64 / 1e3
            },
        }
    }
}

/// How a lead or spin was set.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sizing {
    /// Sized from the measured arrivals.
    #[default]
    Auto,
    /// As configured.
    Fixed,
}

impl Sizing {
    fn of(auto: bool) -> Self {
        if auto {
            Sizing::Auto
        } else {
            Sizing::Fixed
        }
    }
}

/// Quantiles of a measured distribution, µs (upper bin edges; `None`: nothing measured).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quantiles {
    /// Median.
    pub p50: Option<f64>,
    /// 90th percentile.
    pub p90: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// 99.9th percentile.
    pub p999: Option<f64>,
}

/// The hybrid wake-up of a run as [`AutoWake`] sized and saw it (the controller's report).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WakeReport {
    /// `auto` (sized from the arrivals) or `fixed` (as configured).
    pub lead: Sizing,
    /// `auto` or `fixed`.
    pub spin: Sizing,
    /// Lead at the end, µs before the deadline (negative: after it).
    pub lead_us: f64,
    /// Spin at the end, µs from the wake-up time.
    pub spin_us: f64,
    /// Smallest and largest lead the windows chose, µs (the start value before the first).
    pub lead_us_range: [f64; 2],
    /// Smallest and largest spin the windows chose, µs.
    pub spin_us_range: [f64; 2],
    /// Sizing windows completed.
    pub windows: u64,
    /// The sample's arrival: how long after its deadline the plant wrote it, over the run.
    pub arrival_us: Quantiles,
    /// The waiter's sleep overshoot minus the arrival, over the run: a lead at least this
    /// wakes the waiter before the sample.
    pub offset_us: Quantiles,
    /// The waiter's sleep overshoot (how late its sleep returned), over the run.
    pub overshoot_us: Quantiles,
    /// Bin width of the arrival and overshoot distributions, µs (the offset's is half of it).
    pub resolution_us: f64,
    /// Periods waited for.
    pub periods: u64,
    /// Periods whose sample was there before the wait began (the waiter came late).
    pub at_start: u64,
    /// Periods whose sample was there at the wake-up.
    pub at_wake: u64,
    /// Periods whose sample came during the spin.
    pub in_spin: u64,
    /// Periods whose sample came after the spin, in the blocking wait.
    pub blocked: u64,
    /// Mean time spun per period, µs (about the wake-up's CPU cost beyond its sleep).
    pub spin_us_mean: f64,
}

impl Sizing {
    /// `auto` | `fixed`.
    pub fn as_str(self) -> &'static str {
        match self {
            Sizing::Auto => "auto",
            Sizing::Fixed => "fixed",
        }
    }
}

impl WakeReport {
    /// One line for people: what lead and spin were used, what arrivals were seen, where the
    /// samples were found.
    pub fn describe(&self) -> String {
        let pct = |n: u64| {
            if self.periods == 0 {
                0.0
            } else {
                100.0 * n as f64 / self.periods as f64
            }
        };
        let f = |x: Option<f64>| x.map_or_else(|| "–".to_string(), |v| format!("{v:.1}"));
        let a = &self.arrival_us;
        format!(
            "hybrid, lead {} {:.1} µs before the deadline (chosen {:.1} to {:.1}), spin {} {:.1} µs ({:.1} to {:.1}), {} sizing windows; \
             sample written {} / {} / {} µs after its deadline (p50 / p99 / p99.9), sleep overshoot minus arrival p90 {} µs; \
             of {} periods the sample was there at the wake-up in {:.1} %, came during the spin in {:.1} %, after it (blocked) in {:.1} %, \
             before the wait began in {:.1} %; mean spin {:.1} µs per period",
            self.lead.as_str(),
            self.lead_us,
            self.lead_us_range[0],
            self.lead_us_range[1],
            self.spin.as_str(),
            self.spin_us,
            self.spin_us_range[0],
            self.spin_us_range[1],
            self.windows,
            f(a.p50),
            f(a.p99),
            f(a.p999),
            f(self.offset_us.p90),
            self.periods,
            pct(self.at_wake),
            pct(self.in_spin),
            pct(self.blocked),
            pct(self.at_start),
            self.spin_us_mean,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 100_000;

    /// Run `n` periods of `w` in which the sample comes `arrival(k)` after its deadline and
    /// the sleep returns `overshoot(k)` late.
    fn run(w: &mut AutoWake, n: u64, arrival: impl Fn(u64) -> u64, overshoot: impl Fn(u64) -> u64) {
        let d0 = 1_000_000_000u64;
        for k in 0..n {
            let d = d0 + k * P;
            let (expected, s) = w.plan(d);
            let WakeStrategy::Hybrid { lead_ns, spin_ns } = s else {
                panic!("{s:?}")
            };
            let target = expected - lead_ns;
            let woke = target + overshoot(k);
            let stamp = d + arrival(k);
            let found = if stamp <= woke {
                Found::AtWake
            } else if stamp <= target + spin_ns {
                Found::Spinning
            } else {
                Found::Blocked
            };
            let trace = WaitTrace {
                found,
                slept: Some((target, woke)),
            };
            w.observe(d, d, stamp, trace, stamp.max(woke));
        }
    }

    #[test]
    fn starts_conservative_until_a_window_is_seen() {
        let mut w = AutoWake::new(P, None, None);
        assert_eq!(w.lead_ns(), 25_000);
        assert_eq!(w.spin_ns(), 65_000);
        run(&mut w, WINDOW as u64 - 1, |_| 5_000, |_| 3_000);
        assert_eq!((w.lead_ns(), w.spin_ns()), (25_000, 65_000));
        run(&mut w, 1, |_| 5_000, |_| 3_000);
        assert!(w.lead_ns() < 1_000, "{}", w.lead_ns());
        assert_eq!(w.report().windows, 1);
        let m = AutoWake::new(1_000_000, None, None);
        assert_eq!((m.lead_ns(), m.spin_ns()), (30_000, 430_000));
    }

    #[test]
    fn lead_wakes_before_ninety_percent_and_spin_covers_ninety_nine() {
        let mut w = AutoWake::new(P, None, None);
        // Arrivals 5..15 µs after the deadline, spread evenly; the sleep returns 4 µs late.
        run(
            &mut w,
            4 * WINDOW as u64,
            |k| 5_000 + (k * 7919 % 10_000),
            |_| 4_000,
        );
        // o = 4 − a ∈ (−11, −1]: p90 ≈ −2 µs.
        let lead = w.lead_ns();
        assert!((-2_500..=-1_500).contains(&lead), "{lead}");
        // The spin covers arrivals up to p99.8 (15 µs) + margin past the deadline.
        let end = w.spin_ns() as i64 - lead;
        assert!((15_000..=16_500).contains(&end), "{end}");
        let r = w.report();
        // In the last windows nearly every sample came after the wake-up, none blocked more
        // than the 1 % the spin leaves out.
        assert!(r.blocked <= r.periods / 50, "{r:?}");
        assert!(r.lead_us < 0.0 && r.lead == Sizing::Auto);
    }

    /// The spin done after a wake-up `overshoot` late is within a bin under the budget.
    fn at_budget(w: &AutoWake, overshoot: u64) -> bool {
        let budget = (SPIN_BUDGET * P as f64) as u64;
        let spun = w.spin_ns() - overshoot;
        (budget - 200..=budget).contains(&spun)
    }

    #[test]
    fn spin_is_capped_by_the_budget_counted_from_the_wake_up() {
        // Arrivals spread over the whole command window.
        let spread = |k: u64| 1_000 + (k % 50) * 1_000;
        let mut w = AutoWake::new(P, None, None);
        run(&mut w, WINDOW as u64, spread, |_| 1_000);
        assert!(at_budget(&w, 1_000), "{}", w.spin_ns());
        // A sleep that returns 5 µs late leaves the spin its whole budget after it.
        let mut w = AutoWake::new(P, None, None);
        run(&mut w, WINDOW as u64, spread, |_| 5_000);
        assert!(at_budget(&w, 5_000), "{}", w.spin_ns());
    }

    #[test]
    fn a_stall_burst_is_forgotten_after_its_window() {
        let mut w = AutoWake::new(P, None, None);
        run(&mut w, WINDOW as u64, |_| 5_000, |_| 3_000);
        let (lead, spin) = (w.lead_ns(), w.spin_ns());
        // A burst: the samples 5 to 55 µs late for a window.
        run(
            &mut w,
            WINDOW as u64,
            |k| 5_000 + (k % 50) * 1_000,
            |_| 3_000,
        );
        assert!(at_budget(&w, 3_000), "{}", w.spin_ns());
        let burst = w.spin_ns();
        // Quiet again: back where it was after one window.
        run(&mut w, WINDOW as u64, |_| 5_000, |_| 3_000);
        assert_eq!((w.lead_ns(), w.spin_ns()), (lead, spin));
        let r = w.report();
        assert_eq!(r.spin_us_range[1], burst as f64 / 1e3);
    }

    #[test]
    fn fixed_numbers_stay_as_given_and_are_still_measured() {
        let mut w = AutoWake::new(P, Some(20_000), Some(40_000));
        assert_eq!(
            w.plan(5_000_000),
            (
                5_000_000,
                WakeStrategy::Hybrid {
                    lead_ns: 20_000,
                    spin_ns: 40_000
                }
            )
        );
        run(&mut w, 3 * WINDOW as u64, |_| 5_000, |_| 3_000);
        assert_eq!((w.lead_ns(), w.spin_ns()), (20_000, 40_000));
        let r = w.report();
        assert_eq!((r.lead, r.spin), (Sizing::Fixed, Sizing::Fixed));
        assert_eq!(r.periods, 3 * WINDOW as u64);
        assert!(
            r.arrival_us.p50.is_some_and(|a| (5.0..5.2).contains(&a)),
            "{r:?}"
        );
        // Woke 20 − 3 = 17 µs before the deadline and spun until the sample, 22 µs later.
        assert!((r.spin_us_mean - 22.0).abs() < 0.01, "{}", r.spin_us_mean);
        assert_eq!(r.in_spin, r.periods);
    }

    #[test]
    fn a_negative_lead_moves_the_expected_time() {
        let mut w = AutoWake::new(P, None, Some(10_000));
        run(&mut w, WINDOW as u64, |_| 10_000, |_| 2_000);
        assert!(w.lead_ns() < 0);
        let (expected, s) = w.plan(1_000_000);
        assert_eq!(expected, 1_000_000 + w.lead_ns().unsigned_abs());
        assert_eq!(
            s,
            WakeStrategy::Hybrid {
                lead_ns: 0,
                spin_ns: 10_000
            }
        );
    }

    #[test]
    fn a_later_sample_than_the_one_due_is_counted_not_measured() {
        let mut w = AutoWake::new(P, None, None);
        let trace = WaitTrace {
            found: Found::AtStart,
            slept: None,
        };
        w.observe(1_000_000, 1_300_000, 1_305_000, trace, 1_400_000);
        let r = w.report();
        assert_eq!((r.periods, r.at_start), (1, 1));
        assert_eq!(r.arrival_us.p50, None);
    }
}
