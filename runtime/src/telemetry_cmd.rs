//! `hysteron replay` and `hysteron export`: a finished run folder to a Foxglove viewer, and the
//! MCAP of a run folder recorded without one (from `trace.csv`, `parameters.csv` and
//! `summary.json`, with the same channels and encodings the recorder writes).

use crate::config::{self, group::Mode, Input};
use crate::error::{CliError, Invalid};
use crate::estimation::{read_parameters, PARAMETERS_FILE};
use crate::samples::{parameter_flags, ParameterUpdate, TraceRow, MAX_COEFFICIENTS};
use anyhow::{bail, Context, Result};
use clap::Args;
use hysteron_telemetry::{Event, McapFile, Record, RunShape, DEFAULT_LIVE_ADDR, MCAP_FILE};
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// `hysteron replay RUN_DIR [--live ADDR] [--speed X]`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A run folder (with trace.mcap, or the trace.csv to export one from).
    pub run_dir: PathBuf,
    /// Serve on ADDR (HOST:PORT; port 0: any free port, printed).
    #[arg(long, value_name = "ADDR", default_value = DEFAULT_LIVE_ADDR)]
    pub live: String,
    /// Pace: 2 plays twice as fast as recorded.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start at once instead of waiting for the first client to subscribe.
    #[arg(long)]
    pub no_wait: bool,
}

/// `hysteron export RUN_DIR --mcap`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A run folder.
    pub run_dir: PathBuf,
    /// Write RUN_DIR/trace.mcap (replacing one that is there).
    #[arg(long)]
    pub mcap: bool,
}

/// `hysteron replay`.
pub fn replay(args: &ReplayArgs) -> Result<(), CliError> {
    if !(args.speed.is_finite() && args.speed > 0.0) {
        return Err(CliError::invalid(format!(
            "--speed {} is not a positive number",
            args.speed
        )));
    }
    let mcap = args.run_dir.join(MCAP_FILE);
    if !mcap.exists() {
        eprintln!(
            "hysteron replay: {} has no {MCAP_FILE}: exporting one from its CSV files first",
            args.run_dir.display()
        );
        export_mcap(&args.run_dir).invalid()?;
    }
    crate::signals::install();
    let stats = hysteron_telemetry::replay::serve(
        &mcap,
        &args.live,
        args.speed,
        !args.no_wait,
        |addr| {
            println!(
                "replay: ws://{addr} ({}; Foxglove: open connection, Foxglove WebSocket, this URL)",
                mcap.display()
            );
            if !args.no_wait {
                println!("replay: waiting for a client to subscribe");
            }
        },
        crate::signals::stop_requested,
    )
    .map_err(anyhow::Error::from)?;
    println!("replay: {} messages served", stats.messages);
    Ok(())
}

/// `hysteron export`.
pub fn export(args: &ExportArgs) -> Result<(), CliError> {
    if !args.mcap {
        return Err(CliError::invalid(
            "say which format: --mcap (the only one export writes)",
        ));
    }
    let path = export_mcap(&args.run_dir).invalid()?;
    println!("wrote {}", path.display());
    Ok(())
}

/// One `trace.csv` line as the row the plant published ([`crate::record::CsvRow::trace_row`]);
/// `None` when it is not a row (too few cells, a sequence that is not an integer).
pub fn parse_trace_line(line: &str) -> Option<TraceRow> {
    let row = crate::record::CsvRow::parse(line).ok()?;
    // The summary reads such a sequence as 0; a row exported under a made-up sequence would
    // put it at the wrong time.
    line.split(',').next()?.parse::<u64>().ok()?;
    Some(row.trace_row())
}

/// The events summary.json records (restarts, swaps that drove).
fn summary_events(out: &Path, rate_hz: f64) -> Vec<Event> {
    let Ok(text) = std::fs::read_to_string(out.join("summary.json")) else {
        return Vec::new();
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Vec::new();
    };
    let mut events = Vec::new();
    if let Some(rs) = v.get("restarts").and_then(|r| r.as_array()) {
        for r in rs {
            if let Ok(rec) = serde_json::from_value::<crate::summary::RestartRecord>(r.clone()) {
                events.push(crate::launcher::restart_event(&rec));
            }
        }
    }
    if let Some(ss) = v.get("swaps").and_then(|r| r.as_array()) {
        for s in ss {
            if let Ok(rec) = serde_json::from_value::<crate::swap::record::SwapRecord>(s.clone()) {
                events.extend(crate::launcher::swap_event(&rec, rate_hz));
            }
        }
    }
    events
}

/// Write `out/trace.mcap` from the run folder's CSV files; returns its path.
pub fn export_mcap(out: &Path) -> Result<PathBuf> {
    let trace = out.join("trace.csv");
    if !trace.exists() {
        bail!("{} is not a run folder: it has no trace.csv", out.display());
    }
    let cfg_path = out.join("config.toml");
    let cfg = config::load(&Input::File(cfg_path.clone()), &[])
        .with_context(|| format!("cannot read the run's config {}", cfg_path.display()))?
        .config;
    let shape = RunShape {
        lockstep: cfg.group.mode == Mode::Lockstep,
    };
    let path = out.join(MCAP_FILE);
    let mut mcap = McapFile::create(&path, shape, cfg.group.rate_hz)?;
    let file = std::io::BufReader::new(
        std::fs::File::open(&trace).with_context(|| format!("cannot open {}", trace.display()))?,
    );
    for (i, line) in file.lines().enumerate().skip(1) {
        let line = line?;
        let row = parse_trace_line(&line)
            .with_context(|| format!("{}: line {} is not a trace row", trace.display(), i + 1))?;
        mcap.send(Record::Row(row))?;
    }
    let params = out.join(PARAMETERS_FILE);
    if params.exists() {
        for p in read_parameters(&params)? {
            let mut u = ParameterUpdate::new();
            u.estimator_instance = p.instance;
            u.version = p.version;
            u.source_seq = p.source_seq;
            u.effective_seq = p.effective_seq;
            u.prediction_error_sq_sum = p.sq_sum;
            u.prediction_error_samples = p.samples;
            let n = p.coefficients.len().min(MAX_COEFFICIENTS);
            u.len = n as u32;
            u.coefficients[..n].copy_from_slice(&p.coefficients[..n]);
            u.flags = if n == 0 { parameter_flags::ACK_ONLY } else { 0 };
            mcap.send(Record::Update(Box::new(u)))?;
        }
    }
    for e in summary_events(out, cfg.group.rate_hz) {
        mcap.send(Record::Event(e))?;
    }
    crate::launcher::attach_run_files(&mcap, out)?;
    mcap.finish()?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::trace_flags;

    #[test]
    fn a_line_that_is_no_row_is_refused() {
        assert!(
            parse_trace_line("seq,t,r,ym,y,ydot,u_d,v,u,sigma,controller_id,l,missed").is_none()
        );
        assert!(parse_trace_line("1,0.001,0").is_none());
        assert!(parse_trace_line("1,0.001,0,0,0,0,0,0,0,0,0,,0").is_some());
    }

    #[test]
    fn a_written_row_parses_back_to_itself() {
        let mut row = TraceRow::new();
        row.seq = 42;
        row.t = 0.042;
        row.y = 1.5e-6;
        row.ym = f64::NAN;
        row.latency_ns = 12_345;
        row.compute_ns = 678;
        row.wake_late_ns = 9_001;
        row.parameter_version = 3;
        row.controller_id = 2;
        row.flags = trace_flags::MISSED | trace_flags::PARAMETERS_APPLIED;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.csv");
        let mut rec = crate::record::Recorder::create(&p, true).unwrap();
        rec.push(&row).unwrap();
        rec.finish().unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let back = parse_trace_line(text.lines().nth(1).unwrap()).unwrap();
        assert!(back.ym.is_nan());
        row.ym = back.ym;
        // The CSV has no late-command count: it comes back 0.
        assert_eq!(format!("{back:?}"), format!("{row:?}"));
    }
}
