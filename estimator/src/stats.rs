//! RMS of a signal over the first and the last tenth of a run of known length, accumulated
//! sample by sample without storing the signal (the figures `summary.json` reports as
//! `prediction_error_rms_first_tenth` / `_last_tenth`).
//!
//! ```
//! use estimator::stats::TenthsRms;
//! let mut s = TenthsRms::new(100);
//! for k in 0..100 {
//!     s.push(if k < 50 { 1.0 } else { 0.1 });
//! }
//! assert_eq!(s.first_tenth_rms(), Some(1.0));
//! assert!((s.last_tenth_rms().unwrap() - 0.1).abs() < 1e-15);
//! ```

/// Accumulator of Σx² over samples `[0, n/10)` and `[n − n/10, n)` of a run of `n` samples,
/// plus the whole run. Non-finite samples are counted apart and left out of the sums.
#[derive(Clone, Debug)]
pub struct TenthsRms {
    total: u64,
    tenth: u64,
    index: u64,
    first: (f64, u64),
    last: (f64, u64),
    all: (f64, u64),
    non_finite: u64,
}

impl TenthsRms {
    /// `total` is the expected number of samples of the run (`duration_s · rate_hz`). A tenth
    /// is at least one sample.
    pub fn new(total: u64) -> Self {
        Self {
            total,
            tenth: (total / 10).max(1),
            index: 0,
            first: (0.0, 0),
            last: (0.0, 0),
            all: (0.0, 0),
            non_finite: 0,
        }
    }

    pub fn push(&mut self, x: f64) {
        let k = self.index;
        self.index += 1;
        if !x.is_finite() {
            self.non_finite += 1;
            return;
        }
        let sq = x * x;
        self.all.0 += sq;
        self.all.1 += 1;
        if k < self.tenth {
            self.first.0 += sq;
            self.first.1 += 1;
        }
        if k + self.tenth >= self.total && k < self.total {
            self.last.0 += sq;
            self.last.1 += 1;
        }
    }

    fn rms((sum, n): (f64, u64)) -> Option<f64> {
        (n > 0).then(|| (sum / n as f64).sqrt())
    }

    pub fn first_tenth_rms(&self) -> Option<f64> {
        Self::rms(self.first)
    }

    /// `None` until the last tenth of the configured length has been reached.
    pub fn last_tenth_rms(&self) -> Option<f64> {
        Self::rms(self.last)
    }

    pub fn rms_all(&self) -> Option<f64> {
        Self::rms(self.all)
    }

    pub fn samples(&self) -> u64 {
        self.index
    }

    pub fn non_finite(&self) -> u64 {
        self.non_finite
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_the_first_and_last_tenth() {
        let mut s = TenthsRms::new(20);
        for k in 0..20 {
            s.push(k as f64);
        }
        // first tenth = samples 0, 1; last tenth = samples 18, 19
        assert_eq!(s.first_tenth_rms(), Some((0.5f64).sqrt()));
        assert_eq!(
            s.last_tenth_rms(),
            Some(((18.0f64 * 18.0 + 19.0 * 19.0) / 2.0).sqrt())
        );
        s.push(f64::NAN);
        assert_eq!(s.non_finite(), 1);
    }

    #[test]
    fn short_run_has_no_last_tenth_yet() {
        let mut s = TenthsRms::new(1000);
        s.push(1.0);
        assert_eq!(s.last_tenth_rms(), None);
    }
}
