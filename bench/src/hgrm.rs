//! HdrHistogram's percentile-distribution text format (`.hgrm`), written by hand from the
//! histogram's quantile iteration so that the files load in the tools users already have
//! (HdrHistogram's plotter, HistogramLogAnalyzer, wrk2-style scripts).
//!
//! The layout follows `AbstractHistogram.outputPercentileDistribution` of the Java reference
//! implementation exactly: a `%12s %14s %10s %14s` header and a blank line, one
//! `%12.{d}f %2.12f %10d %14.2f` row per quantile tick (5 ticks per half distance), the 100 %
//! row without the `1/(1-Percentile)` column, then the `#[Mean ...]`, `#[Max ...]` and
//! `#[Buckets ...]` footer. Values are recorded in nanoseconds and printed in microseconds
//! (scaling ratio 1000), as cyclictest-style tools do.
//!
//! ```
//! use bench::{hist::Distribution, hgrm};
//! let mut d = Distribution::new("demo");
//! for ns in 1..=1000u64 { d.record_ns(ns * 1000); }
//! let text = hgrm::percentile_distribution(&d, 1000.0);
//! assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)\n\n"));
//! assert!(text.contains("#[Max     =     1000.447, Total count    =         1000]"));
//! ```

use std::fmt::Write as _;

use crate::hist::Distribution;

/// Quantile ticks per half distance to 100 %: the Java default of `outputPercentileDistribution`.
pub const TICKS_PER_HALF_DISTANCE: u32 = 5;

/// `subBucketCount` as the Java implementation derives it from the significant digits:
/// the smallest power of two holding 2·10^digits distinct values.
fn sub_bucket_count(significant_digits: u8) -> u64 {
    let largest_single_unit = 2.0 * 10f64.powi(significant_digits as i32);
    let magnitude = largest_single_unit.log2().ceil() as u32;
    let half_magnitude = magnitude.max(1) - 1;
    1u64 << (half_magnitude + 1)
}

/// The percentile distribution of `dist` with values divided by `scaling_ratio`
/// (1000 turns the recorded nanoseconds into microseconds).
pub fn percentile_distribution(dist: &Distribution, scaling_ratio: f64) -> String {
    let hist = dist.histogram();
    let digits = hist.sigfig() as usize;
    let mut out = String::new();
    let _ = write!(
        out,
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    if !hist.is_empty() {
        let mut total: u64 = 0;
        for v in hist.iter_quantiles(TICKS_PER_HALF_DISTANCE) {
            total += v.count_since_last_iteration();
            let value = v.value_iterated_to() as f64 / scaling_ratio;
            let q = v.quantile_iterated_to();
            if q != 1.0 {
                let _ = writeln!(
                    out,
                    "{value:>12.digits$} {q:>2.12} {total:>10} {:>14.2}",
                    1.0 / (1.0 - q)
                );
            } else {
                let _ = writeln!(out, "{value:>12.digits$} {q:>2.12} {total:>10}");
            }
        }
    }
    let (mean, stdev, max) = if hist.is_empty() {
        (0.0, 0.0, 0.0)
    } else {
        (
            hist.mean() / scaling_ratio,
            hist.stdev() / scaling_ratio,
            hist.max() as f64 / scaling_ratio,
        )
    };
    let _ = writeln!(
        out,
        "#[Mean    = {mean:>12.digits$}, StdDeviation   = {stdev:>12.digits$}]"
    );
    let _ = writeln!(
        out,
        "#[Max     = {max:>12.digits$}, Total count    = {:>12}]",
        hist.len()
    );
    let _ = writeln!(
        out,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        hist.buckets(),
        sub_bucket_count(hist.sigfig())
    );
    out
}

/// A file name safe on every file system: lowercase, `[a-z0-9._-]` only.
pub fn file_stem(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect();
    while s.contains("__") {
        s = s.replace("__", "_");
    }
    s.trim_matches('_').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sub_buckets_match_the_java_reference() {
        // Java: 3 digits -> 2048, 2 -> 256, 1 -> 32, 5 -> 262144.
        assert_eq!(sub_bucket_count(3), 2048);
        assert_eq!(sub_bucket_count(2), 256);
        assert_eq!(sub_bucket_count(1), 32);
        assert_eq!(sub_bucket_count(5), 262_144);
    }

    #[test]
    fn rows_are_monotone_and_close_at_the_total() {
        let mut d = Distribution::new("x");
        for i in 0..10_000u64 {
            d.record_ns(1_000 + (i * 7919) % 50_000);
        }
        let text = percentile_distribution(&d, 1000.0);
        let rows: Vec<Vec<&str>> = text
            .lines()
            .skip(2)
            .take_while(|l| !l.starts_with('#'))
            .map(|l| l.split_whitespace().collect())
            .collect();
        assert!(rows.len() > 20);
        let mut last_value = 0.0;
        let mut last_q = -1.0;
        let mut last_count = 0u64;
        for r in &rows[..rows.len() - 1] {
            assert_eq!(r.len(), 4, "{r:?}");
        }
        for r in &rows {
            let v: f64 = r[0].parse().unwrap();
            let q: f64 = r[1].parse().unwrap();
            let c: u64 = r[2].parse().unwrap();
            assert!(v >= last_value && q > last_q && c >= last_count, "{r:?}");
            (last_value, last_q, last_count) = (v, q, c);
        }
        let last = rows.last().unwrap();
        assert_eq!(last.len(), 3, "the 100 % row has no 1/(1-p) column");
        assert_eq!(last[1], "1.000000000000");
        assert_eq!(last[2], "10000");
        assert!(text.contains("Total count    =        10000]"));
    }

    #[test]
    fn exact_layout_of_a_small_histogram() {
        // One value: the Java implementation prints a 0 % row and the 100 % row.
        let mut d = Distribution::new("one");
        d.record_ns(2_000);
        let text = percentile_distribution(&d, 1000.0);
        let expected = "       Value     Percentile TotalCount 1/(1-Percentile)\n\n\
                        \x20      2.000 0.000000000000          1           1.00\n\
                        \x20      2.000 1.000000000000          1\n\
                        #[Mean    =        2.000, StdDeviation   =        0.000]\n\
                        #[Max     =        2.000, Total count    =            1]\n";
        assert!(text.starts_with(expected), "got:\n{text}");
        assert!(text.ends_with(&format!(
            "#[Buckets = {:>12}, SubBuckets     =         2048]\n",
            d.histogram().buckets()
        )));
    }

    #[test]
    fn empty_distribution_still_has_header_and_footer() {
        let d = Distribution::new("e");
        let text = percentile_distribution(&d, 1000.0);
        assert!(text.starts_with("       Value"));
        assert!(text.contains("Total count    =            0]"));
    }

    #[test]
    fn stems_are_safe() {
        assert_eq!(
            file_stem("compute L1 32x32/thermal"),
            "compute_l1_32x32_thermal"
        );
        assert_eq!(file_stem("loop-1000Hz latency"), "loop-1000hz_latency");
    }
}
