//! The recorder: trace rows → `trace.csv` (and, through its outlets, `trace.mcap` and the live
//! view), plus the wall-clock distributions (hdrhistogram) that a lockstep trace deliberately
//! leaves out.
//!
//! `trace.csv` has one row per period. In lockstep the timing columns are empty, so two
//! lockstep runs of one config give byte-identical files; the distributions still go to
//! `summary.json`.
//!
//! Fan-out: [`Recorder::push`] counts a row on the caller's thread and hands it to each writer
//! over a bounded `crossbeam` channel, each writer on a thread of its own. The CSV and MCAP
//! writers never drop a row (a full channel blocks the push, as a slow disk blocked it when
//! the CSV was written inline: the plant's trace buffer absorbs it, as before); the live feed
//! never blocks (a full channel drops the row for the viewer and counts it). A writer that
//! failed makes the next push (or `finish`) return its error.
//!
//! ```
//! use runtime::record::Recorder;
//! use runtime::samples::TraceRow;
//! let dir = tempfile::tempdir().unwrap();
//! let mut rec = Recorder::create(&dir.path().join("trace.csv"), true).unwrap();
//! let mut row = TraceRow::new();
//! row.latency_ns = 12_000;
//! rec.push(&row).unwrap();
//! let stats = rec.finish().unwrap();
//! assert_eq!(stats.rows, 1);
//! assert_eq!(stats.latency.len(), 1);
//! ```

use crate::samples::{trace_flags, ParameterUpdate, TraceRow};
use crossbeam_channel::{bounded, Sender};
use hdrhistogram::Histogram;
use hysteron_telemetry::{Event, Live, McapFile, Record};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

/// The columns of `trace.csv`, in order (never renamed; new ones go at the end).
pub const COLUMNS: &str = "seq,t,r,ym,y,ydot,u_d,v,u,sigma,controller_id,latency_us,missed,safe_state,compute_us,wake_late_us,parameter_version,flags";

/// Rows between the recorder and the CSV thread before a push blocks: 16 s at 1 kHz.
const CSV_CAPACITY: usize = 1 << 14;

/// Counts and distributions of one recording.
#[derive(Debug)]
pub struct RecordStats {
    /// Rows written.
    pub rows: u64,
    /// Highest sequence seen + 1 (what the plant published, as far as the recorder knows).
    pub seq_end: u64,
    /// Sequences never received (gaps).
    pub gaps: u64,
    /// Rows with the miss flag.
    pub misses: u64,
    /// Rows in safe state.
    pub safe_state_rows: u64,
    /// Rows with a rejected command.
    pub invalid_commands: u64,
    /// Rows where the plant woke more than a period late.
    pub overruns: u64,
    /// Rows of periods the plant skipped after a stall of its own (`group.overrun = "skip"`).
    pub skipped: u64,
    /// Commands that arrived after their period.
    pub late_commands: u64,
    /// Rows where new estimator coefficients took effect.
    pub parameter_updates: u64,
    /// The last row (flag LAST) arrived.
    pub saw_last: bool,
    /// Sample → command at the plant, ns.
    pub latency: Histogram<u64>,
    /// Controller compute (sample taken → command written), ns.
    pub compute: Histogram<u64>,
    /// Timer wake-up lateness of the plant (the baseline), ns.
    pub wake_late: Histogram<u64>,
}

/// The CSV writer's thread: rows in, `trace.csv` out.
struct CsvThread {
    tx: Option<Sender<TraceRow>>,
    join: Option<JoinHandle<io::Result<()>>>,
}

impl CsvThread {
    fn start(out: BufWriter<File>, timing_columns: bool) -> io::Result<Self> {
        let (tx, rx) = bounded::<TraceRow>(CSV_CAPACITY);
        let join = std::thread::Builder::new()
            .name("trace.csv".into())
            .spawn(move || {
                let mut out = out;
                for row in rx {
                    write_row(&mut out, &row, timing_columns)?;
                }
                out.flush()
            })?;
        Ok(CsvThread {
            tx: Some(tx),
            join: Some(join),
        })
    }

    /// The thread's own error, once it has ended.
    fn end(&mut self) -> io::Result<()> {
        self.tx.take();
        match self.join.take() {
            Some(j) => j
                .join()
                .unwrap_or_else(|_| Err(io::Error::other("the trace.csv writer panicked"))),
            None => Ok(()),
        }
    }

    fn send(&mut self, row: TraceRow) -> io::Result<()> {
        let sent = self.tx.as_ref().is_some_and(|tx| tx.send(row).is_ok());
        if sent {
            return Ok(());
        }
        // The thread ended early: it failed to write; say why.
        self.end()?;
        Err(io::Error::other("the trace.csv writer has stopped"))
    }
}

impl Drop for CsvThread {
    /// A recorder dropped without `finish` (a failed run) still leaves every row it took.
    fn drop(&mut self) {
        let _ = self.end();
    }
}

/// The writers beside `trace.csv` a recorder fans each row out to.
#[derive(Default)]
pub struct Outlets {
    /// `trace.mcap`, never dropping.
    pub mcap: Option<McapFile>,
    /// The live view, dropping for a slow viewer.
    pub live: Option<Live>,
}

/// Writes `trace.csv` (and its outlets) as rows arrive.
pub struct Recorder {
    csv: CsvThread,
    outlets: Outlets,
    path: PathBuf,
    stats: RecordStats,
    next_seq: u64,
}

fn histogram() -> Histogram<u64> {
    // 1 ns .. 100 s at 3 significant digits.
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("static bounds are valid")
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn telemetry_io(e: hysteron_telemetry::TelemetryError) -> io::Error {
    io::Error::other(e.to_string())
}

/// One row of `trace.csv`, as it has always been written.
fn write_row(o: &mut impl Write, row: &TraceRow, timing_columns: bool) -> io::Result<()> {
    let missed = row.has(trace_flags::MISSED);
    let safe = row.has(trace_flags::SAFE_STATE);
    write!(
        o,
        "{},{},{},{},{},{},{},{},{},{},{},",
        row.seq,
        row.t,
        row.r,
        row.ym,
        row.y,
        row.ydot,
        row.u_d,
        row.v,
        row.u,
        row.sigma,
        row.controller_id
    )?;
    if timing_columns && row.latency_ns != u64::MAX {
        write!(o, "{}", us(row.latency_ns))?;
    }
    write!(o, ",{},{},", missed as u8, safe as u8)?;
    if timing_columns {
        if row.compute_ns != u64::MAX {
            write!(o, "{}", us(row.compute_ns))?;
        }
        write!(o, ",{}", us(row.wake_late_ns))?;
    } else {
        write!(o, ",")?;
    }
    writeln!(o, ",{},{}", row.parameter_version, row.flags)
}

impl Recorder {
    /// Create `path`; `timing_columns = false` (lockstep) leaves the wall-clock columns empty.
    pub fn create(path: &Path, timing_columns: bool) -> io::Result<Self> {
        Self::create_with(path, timing_columns, Outlets::default())
    }

    /// [`Self::create`], each row also going to `outlets`.
    pub fn create_with(path: &Path, timing_columns: bool, outlets: Outlets) -> io::Result<Self> {
        let mut out = BufWriter::with_capacity(1 << 16, File::create(path)?);
        writeln!(out, "{COLUMNS}")?;
        Ok(Recorder {
            csv: CsvThread::start(out, timing_columns)?,
            outlets,
            path: path.to_path_buf(),
            stats: RecordStats {
                rows: 0,
                seq_end: 0,
                gaps: 0,
                misses: 0,
                safe_state_rows: 0,
                invalid_commands: 0,
                overruns: 0,
                skipped: 0,
                late_commands: 0,
                parameter_updates: 0,
                saw_last: false,
                latency: histogram(),
                compute: histogram(),
                wake_late: histogram(),
            },
            next_seq: 0,
        })
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.stats.rows
    }

    /// Deadline misses so far.
    pub fn misses(&self) -> u64 {
        self.stats.misses
    }

    /// The row flagged LAST has arrived: the plant has published everything.
    pub fn saw_last(&self) -> bool {
        self.stats.saw_last
    }

    /// Highest sequence + 1 seen so far.
    pub fn seq_end(&self) -> u64 {
        self.stats.seq_end
    }

    /// The live view, when one is served.
    pub fn live(&self) -> Option<&Live> {
        self.outlets.live.as_ref()
    }

    /// Append one row; rows must come in sequence order (gaps are counted, not filled).
    pub fn push(&mut self, row: &TraceRow) -> io::Result<()> {
        let s = &mut self.stats;
        if row.seq > self.next_seq {
            s.gaps += row.seq - self.next_seq;
        }
        self.next_seq = self.next_seq.max(row.seq + 1);
        s.seq_end = s.seq_end.max(row.seq + 1);
        s.rows += 1;
        s.misses += row.has(trace_flags::MISSED) as u64;
        s.safe_state_rows += row.has(trace_flags::SAFE_STATE) as u64;
        s.invalid_commands += row.has(trace_flags::INVALID_COMMAND) as u64;
        s.overruns += row.has(trace_flags::OVERRUN) as u64;
        s.skipped += row.has(trace_flags::SKIPPED) as u64;
        s.parameter_updates += row.has(trace_flags::PARAMETERS_APPLIED) as u64;
        s.late_commands += row.late_commands as u64;
        s.saw_last |= row.has(trace_flags::LAST);
        if row.latency_ns != u64::MAX {
            let _ = s.latency.record(row.latency_ns.max(1));
        }
        if row.compute_ns != u64::MAX {
            let _ = s.compute.record(row.compute_ns.max(1));
        }
        let _ = s.wake_late.record(row.wake_late_ns.max(1));

        self.csv.send(*row)?;
        self.fan_out(Record::Row(*row))
    }

    /// An estimator update, for the outlets (`parameters.csv` is the estimation module's).
    pub fn push_update(&mut self, p: &ParameterUpdate) -> io::Result<()> {
        if self.outlets.mcap.is_none() && self.outlets.live.is_none() {
            return Ok(());
        }
        self.fan_out(Record::Update(Box::new(*p)))
    }

    /// A restart or a swap, for the outlets.
    pub fn push_event(&mut self, e: Event) -> io::Result<()> {
        self.fan_out(Record::Event(e))
    }

    fn fan_out(&mut self, r: Record) -> io::Result<()> {
        if let Some(live) = &self.outlets.live {
            live.offer(r.clone());
        }
        if let Some(m) = &mut self.outlets.mcap {
            m.send(r).map_err(telemetry_io)?;
        }
        Ok(())
    }

    /// Flush `trace.csv` and return the counts with the outlets, still open (a run adds its
    /// events and attachments before it closes them).
    pub fn finish_parts(mut self) -> io::Result<(RecordStats, Outlets)> {
        self.csv.end()?;
        Ok((self.stats, self.outlets))
    }

    /// Flush and return the counts; the outlets are closed.
    pub fn finish(self) -> io::Result<RecordStats> {
        let (stats, outlets) = self.finish_parts()?;
        if let Some(m) = outlets.mcap {
            m.finish().map_err(telemetry_io)?;
        }
        if let Some(l) = outlets.live {
            l.finish();
        }
        Ok(stats)
    }
}

/// Percentiles of a latency histogram, µs (summary.json's keys; never renamed).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Percentiles {
    /// Number of values.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th.
    pub p999: f64,
    /// 99.99th.
    pub p9999: f64,
    /// Maximum.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Percentiles {
    /// From a histogram of ns values; zeros when empty.
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Percentiles {
                count: 0,
                p50: 0.0,
                p99: 0.0,
                p999: 0.0,
                p9999: 0.0,
                max: 0.0,
                mean: 0.0,
            };
        }
        Percentiles {
            count: h.len(),
            p50: us(h.value_at_quantile(0.5)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            p9999: us(h.value_at_quantile(0.9999)),
            max: us(h.max()),
            mean: h.mean() / 1e3,
        }
    }
}

/// One parsed row of `trace.csv`: every column, read by the one parser of the file
/// ([`CsvRow::parse`]); the summary and the plots read these fields, the MCAP export the
/// [`TraceRow`] they give back ([`CsvRow::trace_row`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsvRow {
    /// Sequence (0 when the cell is not an integer).
    pub seq: u64,
    /// Plant time.
    pub t: f64,
    /// Reference.
    pub r: f64,
    /// Desired output.
    pub ym: f64,
    /// Position.
    pub y: f64,
    /// Velocity.
    pub ydot: f64,
    /// Desired actuator output.
    pub u_d: f64,
    /// Applied field.
    pub v: f64,
    /// Actuator output.
    pub u: f64,
    /// σ.
    pub sigma: f64,
    /// Latency, µs (NaN when empty).
    pub latency_us: f64,
    /// Miss flag.
    pub missed: bool,
    /// Safe state.
    pub safe_state: bool,
    /// Controller id.
    pub controller_id: u32,
    /// The controller's compute time, µs (NaN when empty or missing).
    pub compute_us: f64,
    /// The plant's wake-up lateness, µs (NaN when empty: lockstep).
    pub wake_late_us: f64,
    /// Estimator parameter version (0 when the column is missing).
    pub parameter_version: u64,
    /// `trace_flags` bits (0 when the column is missing).
    pub flags: u32,
    /// The line has a flags column (a file of an older version has not): without it,
    /// [`CsvRow::trace_row`] takes the bits the missed and safe-state columns give.
    pub has_flags: bool,
}

/// A µs cell back to the row's ns (`none` when it holds no finite value).
fn ns(us: f64, none: u64) -> u64 {
    if us.is_finite() {
        (us * 1e3).round() as u64
    } else {
        none
    }
}

impl CsvRow {
    /// Columns a line has at least (through `missed`); later ones, which files of older
    /// versions lack, read as their defaults.
    pub const MIN_COLUMNS: usize = 13;

    /// One line of `trace.csv` (not its header), its cells in the order of [`COLUMNS`];
    /// `Err(n)`: the line has only `n` cells.
    pub fn parse(line: &str) -> Result<CsvRow, usize> {
        let c: Vec<&str> = line.split(',').collect();
        if c.len() < Self::MIN_COLUMNS {
            return Err(c.len());
        }
        let cell = |i: usize| c.get(i).map_or(f64::NAN, |s| num(s));
        let flags = c.get(17).and_then(|s| s.parse().ok());
        Ok(CsvRow {
            seq: c[0].parse().unwrap_or(0),
            t: num(c[1]),
            r: num(c[2]),
            ym: num(c[3]),
            y: num(c[4]),
            ydot: num(c[5]),
            u_d: num(c[6]),
            v: num(c[7]),
            u: num(c[8]),
            sigma: num(c[9]),
            controller_id: c[10].parse().unwrap_or(0),
            latency_us: num(c[11]),
            missed: c[12] == "1",
            safe_state: c.get(13).is_some_and(|s| *s == "1"),
            compute_us: cell(14),
            wake_late_us: cell(15),
            parameter_version: c.get(16).and_then(|s| s.parse().ok()).unwrap_or(0),
            flags: flags.unwrap_or(0),
            has_flags: flags.is_some(),
        })
    }

    /// The row the plant published, as far as the file keeps it: the wall-clock columns, µs,
    /// back in ns (an empty latency or compute time is `u64::MAX`, "none"; an empty wake-up
    /// lateness 0); the late-command count, which the file has not, 0.
    pub fn trace_row(&self) -> TraceRow {
        let mut row = TraceRow::new();
        row.seq = self.seq;
        row.t = self.t;
        row.r = self.r;
        row.ym = self.ym;
        row.y = self.y;
        row.ydot = self.ydot;
        row.u_d = self.u_d;
        row.v = self.v;
        row.u = self.u;
        row.sigma = self.sigma;
        row.controller_id = self.controller_id;
        row.latency_ns = ns(self.latency_us, u64::MAX);
        row.compute_ns = ns(self.compute_us, u64::MAX);
        row.wake_late_ns = ns(self.wake_late_us, 0);
        row.parameter_version = self.parameter_version;
        row.flags = if self.has_flags {
            self.flags
        } else {
            (if self.missed { trace_flags::MISSED } else { 0 })
                | (if self.safe_state {
                    trace_flags::SAFE_STATE
                } else {
                    0
                })
        };
        row
    }

    /// The columns wall-clock figures need.
    pub fn timed(&self) -> crate::rowtime::TimedRow {
        crate::rowtime::TimedRow {
            seq: self.seq,
            latency_us: self.latency_us,
            wake_late_us: self.wake_late_us,
            missed: self.missed,
            safe: self.safe_state,
            controller_id: self.controller_id,
            flags: self.flags,
        }
    }
}

/// One numeric `trace.csv` cell: empty (no value) or unparsable is NaN.
pub(crate) fn num(s: &str) -> f64 {
    if s.is_empty() {
        f64::NAN
    } else {
        s.parse().unwrap_or(f64::NAN)
    }
}

/// Read `trace.csv` back row by row (the summary is computed from the record itself, so the
/// two can never disagree).
pub fn read_trace(path: &Path, mut f: impl FnMut(&CsvRow)) -> io::Result<u64> {
    use std::io::BufRead;
    let file = io::BufReader::new(File::open(path)?);
    let mut n = 0;
    for (i, line) in file.lines().enumerate() {
        let line = line?;
        if i == 0 {
            continue;
        }
        let row = CsvRow::parse(&line).map_err(|cells| {
            io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{}: line {} has {cells} columns", path.display(), i + 1),
            )
        })?;
        f(&row);
        n += 1;
    }
    Ok(n)
}

/// Every whole row of `trace.csv`, for readers that judge what was recorded: a last line cut
/// off (the disk filled up while it was written) is left out, where [`read_trace`] refuses
/// the file.
pub fn whole_rows(path: &Path) -> io::Result<Vec<CsvRow>> {
    let text = std::fs::read_to_string(path)?;
    Ok(text
        .lines()
        .skip(1)
        .filter_map(|l| CsvRow::parse(l).ok())
        .filter(|r| r.has_flags)
        .collect())
}

/// RMS and max |·| accumulator over finite values.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorStats {
    n: u64,
    sum_sq: f64,
    max_abs: f64,
}

impl ErrorStats {
    /// Add one error value; non-finite values are skipped.
    pub fn push(&mut self, e: f64) {
        if e.is_finite() {
            self.n += 1;
            self.sum_sq += e * e;
            self.max_abs = self.max_abs.max(e.abs());
        }
    }
    /// Root mean square (NaN when empty).
    pub fn rmse(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }
    /// Largest |e| (NaN when empty).
    pub fn max_abs(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.max_abs
        }
    }
    /// Values counted.
    pub fn count(&self) -> u64 {
        self.n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A trace.csv path in a folder removed when the returned guard drops.
    fn tmp() -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("trace.csv");
        (d, p)
    }

    #[test]
    fn rows_round_trip_and_gaps_are_counted() {
        let (_dir, p) = tmp();
        let mut rec = Recorder::create(&p, true).unwrap();
        for seq in [0u64, 1, 3] {
            let mut row = TraceRow::new();
            row.seq = seq;
            row.t = seq as f64 * 1e-3;
            row.y = 0.5;
            row.ym = 0.25;
            row.latency_ns = 10_000 + seq;
            if seq == 3 {
                row.flags = trace_flags::MISSED | trace_flags::LAST;
                row.latency_ns = u64::MAX;
            }
            rec.push(&row).unwrap();
        }
        let s = rec.finish().unwrap();
        assert_eq!((s.rows, s.gaps, s.misses, s.seq_end), (3, 1, 1, 4));
        assert!(s.saw_last);
        assert_eq!(s.latency.len(), 2);
        let mut seen = Vec::new();
        read_trace(&p, |r| seen.push(*r)).unwrap();
        assert_eq!(seen.len(), 3);
        assert_eq!(seen[1].t, 1e-3);
        assert!(seen[2].missed);
        assert!(seen[2].latency_us.is_nan());
        assert_eq!(seen[0].latency_us, 10.0);
    }

    #[test]
    fn a_line_of_an_older_version_reads_with_defaults_and_a_short_one_is_refused() {
        // Through safe_state only: no compute, wake-up, version or flags columns.
        let r = CsvRow::parse("7,0.007,0,0,1e-6,0,,0.5,0,,2,,1,1").unwrap();
        assert_eq!(
            (r.seq, r.controller_id, r.flags, r.has_flags),
            (7, 2, 0, false)
        );
        assert!(r.missed && r.safe_state && r.compute_us.is_nan() && r.wake_late_us.is_nan());
        assert!(r.u_d.is_nan() && r.sigma.is_nan());
        let t = r.trace_row();
        assert_eq!(t.flags, trace_flags::MISSED | trace_flags::SAFE_STATE);
        assert_eq!((t.latency_ns, t.compute_ns), (u64::MAX, u64::MAX));
        assert_eq!((t.wake_late_ns, t.parameter_version), (0, 0));
        assert_eq!((t.y, t.v), (1e-6, 0.5));
        // A flags column, when there is one, is the row's flags.
        let r = CsvRow::parse("7,0.007,0,0,0,0,0,0,0,0,2,12.5,1,0,3,0.25,4,33").unwrap();
        let t = r.trace_row();
        assert_eq!((t.flags, t.latency_ns, t.compute_ns), (33, 12_500, 3_000));
        assert_eq!((t.wake_late_ns, t.parameter_version), (250, 4));
        assert_eq!(CsvRow::parse("1,2,3"), Err(3));
    }

    #[test]
    fn lockstep_rows_carry_no_wall_clock() {
        let (_dir, p) = tmp();
        let mut rec = Recorder::create(&p, false).unwrap();
        let mut row = TraceRow::new();
        row.latency_ns = 1234;
        row.compute_ns = 55;
        row.wake_late_ns = 77;
        rec.push(&row).unwrap();
        rec.finish().unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let line = text.lines().nth(1).unwrap();
        assert!(!line.contains("1.234"), "{line}");
        assert_eq!(line.split(',').count(), COLUMNS.split(',').count());
    }

    #[test]
    fn error_stats() {
        let mut e = ErrorStats::default();
        for x in [3.0, -4.0, f64::NAN] {
            e.push(x);
        }
        assert_eq!(e.count(), 2);
        assert!((e.rmse() - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(e.max_abs(), 4.0);
        assert!(ErrorStats::default().rmse().is_nan());
    }
}
