//! Latency distributions: an HdrHistogram recorded in nanoseconds, summarized in microseconds.
//!
//! Recording never allocates once the histogram covers the value (it is created with a one
//! second range and only grows for outliers beyond that), so it can sit inside a measured loop.
//!
//! ```
//! use bench::hist::Distribution;
//! let mut d = Distribution::new("example");
//! for ns in [1_000, 2_000, 3_000] { d.record_ns(ns); }
//! let s = d.summary();
//! assert_eq!(s.n, 3);
//! assert!((s.max - 3.0).abs() < 0.01);
//! ```

use hdrhistogram::Histogram;
use serde::Serialize;

/// Three significant digits: 0.1 % resolution, the HdrHistogram default for latency work.
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// Initial trackable range: one second in nanoseconds. Values beyond it resize the histogram
/// (a rare allocation on an outlier that is already a disaster for the loop).
const INITIAL_HIGH_NS: u64 = 1_000_000_000;

/// A named latency distribution, recorded in nanoseconds.
#[derive(Clone, Debug)]
pub struct Distribution {
    pub name: String,
    hist: Histogram<u64>,
}

/// The percentiles the reports print, in microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Summary {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub p9999: f64,
    pub max: f64,
    pub mean: f64,
    pub n: u64,
}

impl Distribution {
    pub fn new(name: &str) -> Distribution {
        let mut hist = Histogram::new_with_bounds(1, INITIAL_HIGH_NS, SIGNIFICANT_DIGITS)
            .expect("static histogram bounds are valid");
        hist.auto(true);
        Distribution {
            name: name.to_string(),
            hist,
        }
    }

    /// Records one value; zero is recorded as the lowest bucket (1 ns) since a latency of
    /// exactly zero only means "below the clock's resolution".
    #[inline]
    pub fn record_ns(&mut self, ns: u64) {
        // `record` grows the histogram for an outlier; only if growing fails (a value beyond
        // what u64 buckets can index) is the value clamped.
        if self.hist.record(ns.max(1)).is_err() {
            self.hist.saturating_record(ns.max(1));
        }
    }

    /// Records a value given in microseconds (as the runtime's trace.csv stores them).
    pub fn record_us(&mut self, us: f64) {
        if us.is_finite() && us >= 0.0 {
            self.record_ns((us * 1000.0).round() as u64);
        }
    }

    pub fn merge(&mut self, other: &Distribution) {
        self.hist
            .add(&other.hist)
            .expect("auto-resizing histograms always accept each other");
    }

    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }

    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Value at quantile `q` in microseconds (0 for an empty distribution).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.hist.is_empty() {
            return 0.0;
        }
        self.hist.value_at_quantile(q) as f64 / 1000.0
    }

    /// The lower edge of the bucket holding quantile `q`, µs: every recorded value at or above
    /// it is "at or above the q-quantile" (the quantile itself is reported as the bucket's
    /// highest equivalent value, which can exceed the raw values in that bucket).
    pub fn quantile_floor_us(&self, q: f64) -> f64 {
        if self.hist.is_empty() {
            return 0.0;
        }
        self.hist.lowest_equivalent(self.hist.value_at_quantile(q)) as f64 / 1000.0
    }

    pub fn max_us(&self) -> f64 {
        if self.hist.is_empty() {
            0.0
        } else {
            self.hist.max() as f64 / 1000.0
        }
    }

    pub fn summary(&self) -> Summary {
        Summary {
            p50: self.quantile_us(0.50),
            p99: self.quantile_us(0.99),
            p999: self.quantile_us(0.999),
            p9999: self.quantile_us(0.9999),
            max: self.max_us(),
            mean: if self.hist.is_empty() {
                0.0
            } else {
                self.hist.mean() / 1000.0
            },
            n: self.hist.len(),
        }
    }

    /// Number of recorded values strictly above `threshold_ns`.
    pub fn count_above_ns(&self, threshold_ns: u64) -> u64 {
        if self.hist.is_empty() {
            return 0;
        }
        let below = self.hist.count_between(0, threshold_ns);
        self.hist.len() - below
    }
}

/// Rounds to 3 decimals for the JSON report: nanosecond resolution in microsecond units.
pub fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_uniform_ramp() {
        let mut d = Distribution::new("ramp");
        for i in 1..=10_000u64 {
            d.record_ns(i * 100); // 0.1 µs .. 1000 µs
        }
        let s = d.summary();
        assert_eq!(s.n, 10_000);
        assert!((s.p50 - 500.0).abs() / 500.0 < 2e-3, "{s:?}");
        assert!((s.p99 - 990.0).abs() / 990.0 < 2e-3, "{s:?}");
        assert!((s.max - 1000.0).abs() / 1000.0 < 2e-3, "{s:?}");
    }

    #[test]
    fn outliers_beyond_a_second_grow_the_histogram() {
        let mut d = Distribution::new("outlier");
        d.record_ns(5_000_000_000);
        assert!((d.max_us() - 5e6).abs() / 5e6 < 2e-3);
    }

    #[test]
    fn counts_above_a_threshold() {
        let mut d = Distribution::new("t");
        for v in [10, 20, 30, 1_000_000, 2_000_000] {
            d.record_ns(v);
        }
        assert_eq!(d.count_above_ns(100_000), 2);
        assert_eq!(d.count_above_ns(5_000_000), 0);
    }

    #[test]
    fn empty_is_all_zero() {
        let d = Distribution::new("e");
        assert_eq!(d.summary(), Summary::default());
    }

    #[test]
    fn merge_adds_counts() {
        let mut a = Distribution::new("a");
        let mut b = Distribution::new("b");
        a.record_us(1.0);
        b.record_us(2.0);
        b.record_us(f64::NAN);
        a.merge(&b);
        assert_eq!(a.len(), 2);
    }
}
