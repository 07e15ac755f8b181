//! The launcher's side of the estimator: every [`ParameterUpdate`] it receives goes to
//! `parameters.csv`, and the `estimator` block of `summary.json` and its two plots are
//! computed from that file (as the tracking figures are from `trace.csv`).
//!
//! The prediction error reaches the launcher inside the updates: each carries the cumulative
//! Σe² and sample count of its estimator instance up to `source_seq`. The increments between
//! two updates of one instance are the error of the samples in between, so an update the
//! launcher misses (buffer overflow) costs resolution, not data, and a restart only starts a
//! new instance's sums. A tenth of the run (by sequence) collects the increments whose
//! interval ends inside it.
//!
//! ```
//! use runtime::estimation::{ParameterRecorder, read_parameters, ErrorTenths};
//! use runtime::samples::ParameterUpdate;
//! let dir = std::env::temp_dir().join(format!("hysteron-est-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("parameters.csv");
//! let mut rec = ParameterRecorder::create(&path, 2).unwrap();
//! for k in 1..=100u64 {
//!     let mut p = ParameterUpdate::new();
//!     p.estimator_instance = 1;
//!     p.source_seq = k;
//!     // error 1 for the first 50 samples, 0.1 after
//!     p.prediction_error_samples = k;
//!     p.prediction_error_sq_sum = k.min(50) as f64 + (k.saturating_sub(50)) as f64 * 0.01;
//!     rec.push(&p).unwrap();
//! }
//! rec.finish().unwrap();
//! let rows = read_parameters(&path).unwrap();
//! let t = ErrorTenths::of(&rows, 101);
//! assert_eq!(t.first_rms, Some(1.0));
//! assert!((t.last_rms.unwrap() - 0.1).abs() < 1e-12);
//! ```

use crate::samples::{parameter_flags, ParameterUpdate, Sample};
use std::fs::File;
use std::io::{self, BufRead, BufWriter, Write};
use std::path::Path;

/// File name in the run folder.
pub const PARAMETERS_FILE: &str = "parameters.csv";

/// Fixed columns of `parameters.csv`, then one column `c<i>` per Galerkin coefficient
/// (empty in acknowledgement-only rows).
pub const FIXED_COLUMNS: &str = "instance,version,source_seq,effective_seq,ack_only,prediction_error_sq_sum,prediction_error_samples";

/// Writes `parameters.csv` as updates arrive.
pub struct ParameterRecorder {
    out: BufWriter<File>,
    rows: u64,
    rejected: u64,
}

impl ParameterRecorder {
    /// Create `path` with a header for `n` coefficients.
    pub fn create(path: &Path, n: usize) -> io::Result<Self> {
        let mut out = BufWriter::with_capacity(1 << 16, File::create(path)?);
        write!(out, "{FIXED_COLUMNS}")?;
        for i in 0..n {
            write!(out, ",c{i}")?;
        }
        writeln!(out)?;
        Ok(Self {
            out,
            rows: 0,
            rejected: 0,
        })
    }

    /// Append one update; a foreign layout or malformed coefficients are counted, not written.
    pub fn push(&mut self, p: &ParameterUpdate) -> io::Result<()> {
        let ack = p.flags & parameter_flags::ACK_ONLY != 0;
        let coefficients = if ack { Some(&[][..]) } else { p.coefficients() };
        let Some(c) = coefficients.filter(|_| p.layout_ok()) else {
            self.rejected += 1;
            return Ok(());
        };
        write!(
            self.out,
            "{},{},{},{},{},{},{}",
            p.estimator_instance,
            p.version,
            p.source_seq,
            p.effective_seq,
            ack as u8,
            p.prediction_error_sq_sum,
            p.prediction_error_samples
        )?;
        for x in c {
            write!(self.out, ",{x}")?;
        }
        writeln!(self.out)?;
        self.rows += 1;
        Ok(())
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flush; returns (rows, rejected updates).
    pub fn finish(mut self) -> io::Result<(u64, u64)> {
        self.out.flush()?;
        Ok((self.rows, self.rejected))
    }
}

/// One row of `parameters.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterRow {
    /// Estimator instance.
    pub instance: u32,
    /// Coefficient version (0 in acknowledgements before the first publication).
    pub version: u64,
    /// Sample the update was computed from.
    pub source_seq: u64,
    /// First sample the controller applies it to.
    pub effective_seq: u64,
    /// Cumulative Σe² of the instance.
    pub sq_sum: f64,
    /// Cumulative sample count of the instance.
    pub samples: u64,
    /// Coefficients (empty: acknowledgement only).
    pub coefficients: Vec<f64>,
}

/// Read `parameters.csv` back.
pub fn read_parameters(path: &Path) -> io::Result<Vec<ParameterRow>> {
    let bad = |line: usize, what: &str| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{}: line {line}: {what}", path.display()),
        )
    };
    let mut rows = Vec::new();
    for (i, line) in io::BufReader::new(File::open(path)?).lines().enumerate() {
        let line = line?;
        if i == 0 {
            continue;
        }
        let c: Vec<&str> = line.split(',').collect();
        if c.len() < 7 {
            return Err(bad(i + 1, "fewer than 7 columns"));
        }
        let int = |s: &str| s.parse::<u64>().map_err(|_| bad(i + 1, "not an integer"));
        let float = |s: &str| s.parse::<f64>().map_err(|_| bad(i + 1, "not a number"));
        rows.push(ParameterRow {
            instance: int(c[0])? as u32,
            version: int(c[1])?,
            source_seq: int(c[2])?,
            effective_seq: int(c[3])?,
            sq_sum: float(c[5])?,
            samples: int(c[6])?,
            coefficients: c[7..].iter().map(|s| float(s)).collect::<io::Result<_>>()?,
        });
    }
    Ok(rows)
}

/// An increment of the prediction error: the samples of one instance in (previous update,
/// `end_seq`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorIncrement {
    /// Sequence of the update that closed the interval.
    pub end_seq: u64,
    /// Σe² over the interval.
    pub sq_sum: f64,
    /// Samples in the interval.
    pub samples: u64,
}

/// The increments between consecutive updates of each instance, in arrival order.
pub fn increments(rows: &[ParameterRow]) -> Vec<ErrorIncrement> {
    // (instance, source_seq, Σe², n) of each instance's newest update
    let mut last: Vec<(u32, u64, f64, u64)> = Vec::new();
    let mut out = Vec::new();
    for r in rows {
        let prev = match last.iter_mut().find(|l| l.0 == r.instance) {
            Some(l) => l,
            None => {
                last.push((r.instance, 0, 0.0, 0));
                last.last_mut().expect("pushed")
            }
        };
        // cumulative per instance: an older update arriving late adds nothing
        if r.samples > prev.3 || (r.samples == prev.3 && r.source_seq > prev.1) {
            let inc = ErrorIncrement {
                end_seq: r.source_seq,
                sq_sum: (r.sq_sum - prev.2).max(0.0),
                samples: r.samples - prev.3,
            };
            if inc.samples > 0 {
                out.push(inc);
            }
            *prev = (r.instance, r.source_seq, r.sq_sum, r.samples);
        }
    }
    out
}

/// Prediction-error RMS over the first and the last tenth of a run of `cycles` samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorTenths {
    /// RMS over samples [0, cycles/10).
    pub first_rms: Option<f64>,
    /// RMS over samples [cycles − cycles/10, cycles).
    pub last_rms: Option<f64>,
    /// RMS over the whole run.
    pub all_rms: Option<f64>,
    /// Samples with a prediction error the recorder saw.
    pub samples: u64,
}

impl ErrorTenths {
    /// From the rows of `parameters.csv`.
    pub fn of(rows: &[ParameterRow], cycles: u64) -> Self {
        let tenth = (cycles / 10).max(1);
        let (mut first, mut last, mut all) = ((0.0, 0u64), (0.0, 0u64), (0.0, 0u64));
        for inc in increments(rows) {
            all.0 += inc.sq_sum;
            all.1 += inc.samples;
            if inc.end_seq < tenth {
                first.0 += inc.sq_sum;
                first.1 += inc.samples;
            }
            if inc.end_seq + tenth >= cycles {
                last.0 += inc.sq_sum;
                last.1 += inc.samples;
            }
        }
        let rms = |(s, n): (f64, u64)| (n > 0).then(|| (s / n as f64).sqrt());
        Self {
            first_rms: rms(first),
            last_rms: rms(last),
            all_rms: rms(all),
            samples: all.1,
        }
    }
}

/// The estimator's plots for `report.md`: the coefficients over time (from the sample they
/// take effect at) and the prediction-error RMS between consecutive updates (log₁₀, since it
/// falls by orders of magnitude). Returns (file, title) of each plot written; none without
/// `parameters.csv`.
pub fn write_plots(
    out: &Path,
    rate_hz: f64,
    marks: &[f64],
) -> anyhow::Result<Vec<(&'static str, &'static str)>> {
    let path = out.join(PARAMETERS_FILE);
    if !path.exists() {
        return Ok(Vec::new());
    }
    let rows = read_parameters(&path)?;
    let published: Vec<&ParameterRow> =
        rows.iter().filter(|r| !r.coefficients.is_empty()).collect();
    let mut plots = Vec::new();
    if !published.is_empty() {
        let stride = published.len().div_ceil(4000).max(1);
        let n = published
            .iter()
            .map(|r| r.coefficients.len())
            .max()
            .unwrap_or(0);
        let kept: Vec<&&ParameterRow> = published.iter().step_by(stride).collect();
        let t: Vec<f64> = kept
            .iter()
            .map(|r| r.effective_seq as f64 / rate_hz)
            .collect();
        let columns: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                kept.iter()
                    .map(|r| r.coefficients.get(i).copied().unwrap_or(f64::NAN))
                    .collect()
            })
            .collect();
        let names: Vec<String> = (0..n).map(|i| format!("Θ̂{}", i + 1)).collect();
        let series: Vec<(&str, &[f64])> = names
            .iter()
            .zip(&columns)
            .map(|(name, c)| (name.as_str(), c.as_slice()))
            .collect();
        let plot = ("coefficients.png", "Galerkin coefficients Θ̂ (6.8) in use");
        crate::report::plot_lines_marked(
            &out.join(plot.0),
            plot.1,
            "t (s)",
            "",
            &t,
            &series,
            marks,
        )?;
        plots.push(plot);
    }
    let inc = increments(&rows);
    if !inc.is_empty() {
        // bins of whole increments, at most 4000 points
        let per_bin = inc.len().div_ceil(4000).max(1);
        let (mut t, mut log_rms) = (Vec::new(), Vec::new());
        for bin in inc.chunks(per_bin) {
            let (s, k) = bin
                .iter()
                .fold((0.0, 0u64), |(s, k), i| (s + i.sq_sum, k + i.samples));
            let rms = (s / k as f64).sqrt();
            t.push(bin[bin.len() - 1].end_seq as f64 / rate_hz);
            log_rms.push(if rms > 0.0 { rms.log10() } else { f64::NAN });
        }
        let plot = (
            "prediction_error.png",
            "Prediction error û − u (6.7): log₁₀ RMS between updates",
        );
        crate::report::plot_lines_marked(
            &out.join(plot.0),
            plot.1,
            "t (s)",
            "log₁₀ |û − u|",
            &t,
            &[("log₁₀ RMS(û − u)", &log_rms)],
            marks,
        )?;
        plots.push(plot);
    }
    Ok(plots)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(instance: u32, seq: u64, sq_sum: f64, samples: u64) -> ParameterRow {
        ParameterRow {
            instance,
            version: 0,
            source_seq: seq,
            effective_seq: seq + 2,
            sq_sum,
            samples,
            coefficients: vec![],
        }
    }

    #[test]
    fn lost_updates_cost_resolution_not_data() {
        // every 10th sample's update arrives: the sums still cover every sample
        let rows: Vec<_> = (1..=10)
            .map(|i| row(1, i * 10, (i * 10) as f64 * 4.0, i * 10))
            .collect();
        let t = ErrorTenths::of(&rows, 101);
        assert_eq!(t.samples, 100);
        assert_eq!(t.all_rms, Some(2.0));
        assert_eq!(t.first_rms, None, "no update closes inside [0, 10)");
        assert_eq!(t.last_rms, Some(2.0));
    }

    #[test]
    fn a_restart_starts_new_sums_and_late_rows_add_nothing() {
        let rows = vec![
            row(1, 5, 5.0, 5),
            row(2, 60, 0.0, 1),
            row(1, 4, 4.0, 4), // older update of instance 1, received late
            row(2, 99, 0.04, 40),
        ];
        let inc = increments(&rows);
        assert_eq!(inc.len(), 3);
        assert_eq!(inc[0].samples, 5);
        assert_eq!(inc[2].samples, 39);
        let t = ErrorTenths::of(&rows, 100);
        assert_eq!(t.first_rms, Some(1.0));
        assert!((t.last_rms.unwrap() - (0.04f64 / 39.0).sqrt()).abs() < 1e-15);
    }

    #[test]
    fn plots_are_written_from_the_file() {
        // A fresh folder: one left by an earlier run whose process had this pid holds a
        // parameters.csv, and then there is something to plot.
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        assert!(write_plots(dir, 1000.0, &[]).unwrap().is_empty());
        let mut rec = ParameterRecorder::create(&dir.join(PARAMETERS_FILE), 3).unwrap();
        for k in 1..200u64 {
            let mut p = ParameterUpdate::new();
            p.flags = 0;
            p.len = 3;
            p.version = k;
            p.source_seq = k * 10;
            p.effective_seq = k * 10 + 2;
            p.coefficients[..3].copy_from_slice(&[0.6, 1.0 / k as f64, 0.3]);
            p.estimator_instance = 1;
            p.prediction_error_samples = k * 10;
            p.prediction_error_sq_sum = (1.0 - 1.0 / k as f64) * 1e-2;
            rec.push(&p).unwrap();
        }
        rec.finish().unwrap();
        let plots = write_plots(dir, 1000.0, &[0.5]).unwrap();
        assert_eq!(plots.len(), 2);
        for (file, _) in plots {
            assert!(std::fs::metadata(dir.join(file)).unwrap().len() > 1000);
        }
    }

    #[test]
    fn csv_round_trip_and_malformed_updates_are_counted() {
        let dir = std::env::temp_dir().join(format!("hysteron-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(PARAMETERS_FILE);
        let mut rec = ParameterRecorder::create(&path, 2).unwrap();
        let mut p = ParameterUpdate::new();
        p.flags = 0;
        p.len = 2;
        p.version = 3;
        p.coefficients[..2].copy_from_slice(&[0.25, 0.5]);
        p.prediction_error_sq_sum = 1.5;
        p.prediction_error_samples = 7;
        rec.push(&p).unwrap();
        rec.push(&ParameterUpdate::new()).unwrap();
        p.coefficients[0] = f64::NAN;
        rec.push(&p).unwrap();
        assert_eq!(rec.finish().unwrap(), (2, 1));
        let rows = read_parameters(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].coefficients, vec![0.25, 0.5]);
        assert_eq!((rows[0].version, rows[0].samples), (3, 7));
        assert!(rows[1].coefficients.is_empty());
    }
}
