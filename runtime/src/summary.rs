//! `summary.json` (the issue's keys, never renamed; more may be added) and `report.md` with
//! its plots, both computed from the written `trace.csv` so they always agree with it.

use crate::config::group::Mode;
use crate::config::RunConfig;
use crate::estimation;
use crate::record::{read_trace, ErrorStats, Percentiles, RecordStats};
use crate::report::{plot_histogram, plot_lines_marked};
use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// One node in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct NodeSummary {
    /// Role.
    pub name: String,
    /// Pid of the last instance.
    pub pid: u32,
    /// Pids of every instance, in order.
    pub pids: Vec<u32>,
    /// Restarts.
    pub restarts: u32,
    /// The node's own report (counters, real-time set-up), if it wrote one.
    pub report: Option<Value>,
}

/// One restart, as recorded by the supervisor.
#[derive(Debug, Clone, Serialize)]
pub struct RestartRecord {
    /// Role.
    pub node: String,
    /// Instance that ended.
    pub old_instance: u32,
    /// Instance started.
    pub new_instance: u32,
    /// Pid that ended.
    pub old_pid: u32,
    /// Pid started.
    pub new_pid: u32,
    /// Recorder position (next sequence) when the end was noticed.
    pub at_seq: u64,
    /// `at_seq` in plant time.
    pub at_s: f64,
    /// Exit status of the ended instance.
    pub reason: String,
}

/// Run-level facts the launcher knows.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// Run folder.
    pub out: PathBuf,
    /// Start, UTC ISO-8601.
    pub started_utc: String,
    /// Wall-clock length of `up`.
    pub wall_s: f64,
    /// Outcome label.
    pub outcome: String,
    /// Dead nodes cleaned at start.
    pub stale_nodes_removed: usize,
    /// Stale services removed at start.
    pub stale_services_removed: usize,
}

/// Tracking and inversion statistics read back from trace.csv.
#[derive(Debug, Default)]
struct TraceStats {
    rows: u64,
    tracking: ErrorStats,
    tracking_last_quarter: ErrorStats,
    inversion: ErrorStats,
    inversion_first_tenth: ErrorStats,
    inversion_last_tenth: ErrorStats,
}

fn analyze(path: &Path, rows: u64) -> Result<TraceStats> {
    let mut s = TraceStats::default();
    let quarter_from = rows - rows / 4;
    // the tenths of issue 6, by sequence as the estimator's prediction-error tenths
    let tenth = (rows / 10).max(1);
    let mut i = 0u64;
    read_trace(path, |r| {
        let e = r.y - r.ym;
        s.tracking.push(e);
        if i >= quarter_from {
            s.tracking_last_quarter.push(e);
        }
        s.inversion.push(r.u - r.u_d);
        if r.seq < tenth {
            s.inversion_first_tenth.push(r.u - r.u_d);
        }
        if r.seq + tenth >= rows {
            s.inversion_last_tenth.push(r.u - r.u_d);
        }
        i += 1;
    })?;
    s.rows = i;
    Ok(s)
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn node_counter(nodes: &[NodeSummary], name: &str, key: &str) -> Option<u64> {
    nodes
        .iter()
        .find(|n| n.name == name)?
        .report
        .as_ref()?
        .get("counters")?
        .get(key)?
        .as_u64()
}

/// The `estimator` block (issue 6's keys; null without an estimator), from `parameters.csv`.
fn estimator_block(
    cfg: &RunConfig,
    out: &Path,
    cycles: u64,
    nodes: &[NodeSummary],
) -> Result<Value> {
    let path = out.join(estimation::PARAMETERS_FILE);
    if !cfg.estimator_enabled() || !path.exists() {
        return Ok(Value::Null);
    }
    let rows = estimation::read_parameters(&path)?;
    let tenths = estimation::ErrorTenths::of(&rows, cycles);
    let published: Vec<&estimation::ParameterRow> =
        rows.iter().filter(|r| !r.coefficients.is_empty()).collect();
    let opt = |x: Option<f64>| x.map_or(Value::Null, num);
    Ok(json!({
        "updates": published.len(),
        "prediction_error_rms_first_tenth": opt(tenths.first_rms),
        "prediction_error_rms_last_tenth": opt(tenths.last_rms),
        "prediction_error_rms": opt(tenths.all_rms),
        "prediction_error_samples": tenths.samples,
        "coefficients_final": published.last().map(|r| r.coefficients.clone()).unwrap_or_default(),
        "version_final": published.last().map_or(0, |r| r.version),
        "samples_missed": node_counter(nodes, "estimator", "samples_missed"),
        "of": "û - u (a priori, eq. (6.7))",
        "file": estimation::PARAMETERS_FILE,
    }))
}

/// Build and write `summary.json`; returns it.
pub fn write(
    cfg: &RunConfig,
    info: &RunInfo,
    stats: &RecordStats,
    nodes: &[NodeSummary],
    restarts: &[RestartRecord],
) -> Result<Value> {
    let g = &cfg.group;
    let trace = analyze(&info.out.join("trace.csv"), stats.rows)?;
    let published = node_counter(nodes, "plant", "trace_published").unwrap_or(stats.seq_end);
    let recorded = stats.rows;
    let period_us = 1e6 / g.rate_hz;
    let miss_rate = if recorded == 0 {
        0.0
    } else {
        stats.misses as f64 / recorded as f64
    };
    let lat = |h| serde_json::to_value(Percentiles::of(h)).expect("serializable");
    let estimator = estimator_block(cfg, &info.out, recorded, nodes)?;
    let realtime = g.mode == Mode::Realtime;
    let v = json!({
        "group": g.name,
        "controller": cfg.controller.kind.name(),
        "mode": g.mode.name(),
        "rate_hz": g.rate_hz,
        "cycles": recorded,
        "duration_s": recorded as f64 / g.rate_hz,
        "configured_duration_s": g.duration_s,
        "outcome": info.outcome,
        "nodes": nodes,
        "tracking": {
            "rmse": num(trace.tracking.rmse()),
            "max_abs": num(trace.tracking.max_abs()),
            "rmse_last_quarter": num(trace.tracking_last_quarter.rmse()),
            "of": "y - ym",
        },
        "inversion_error": {
            "rmse": num(trace.inversion.rmse()),
            "max_abs": num(trace.inversion.max_abs()),
            "rmse_first_tenth": num(trace.inversion_first_tenth.rmse()),
            "rmse_last_tenth": num(trace.inversion_last_tenth.rmse()),
            "of": "u - u_d",
            "u_measured": cfg.plant.u_measurable,
        },
        "deadline": {
            "period_us": period_us,
            "misses": stats.misses,
            "miss_rate": miss_rate,
            "overruns": stats.overruns,
            "late_commands": stats.late_commands,
            "invalid_commands": stats.invalid_commands,
        },
        "latency_us": {
            "sensor_to_command": lat(&stats.latency),
            "controller_compute": lat(&stats.compute),
            "timer_wake_late": lat(&stats.wake_late),
            "wall_clock": realtime,
        },
        "samples": {
            "published": published,
            "recorded": recorded,
            "lost": published.saturating_sub(recorded),
            "gaps": stats.gaps,
        },
        "safe_state": { "periods": stats.safe_state_rows },
        "parameters": { "versions_applied": stats.parameter_updates },
        "estimator": estimator,
        "restarts": restarts,
        "stale_cleanup": {
            "dead_nodes_removed": info.stale_nodes_removed,
            "services_removed": info.stale_services_removed,
        },
        "started_utc": info.started_utc,
        "wall_s": info.wall_s,
        "out_dir": info.out.display().to_string(),
    });
    let path = info.out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&v)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(v)
}

/// Plots and `report.md`.
pub fn write_report(
    cfg: &RunConfig,
    out: &Path,
    summary: &Value,
    stats: &RecordStats,
    restarts: &[RestartRecord],
) -> Result<()> {
    let rows = stats.rows.max(1);
    let stride = rows.div_ceil(4000).max(1);
    let mut s = crate::report::Series::default();
    let mut err = Vec::new();
    let mut inv = Vec::new();
    let mut i = 0u64;
    read_trace(&out.join("trace.csv"), |r| {
        if i.is_multiple_of(stride) {
            s.t.push(r.t);
            s.r.push(r.r);
            s.ym.push(r.ym);
            s.y.push(r.y);
            s.u_d.push(r.u_d);
            s.u.push(r.u);
            s.v.push(r.v);
            err.push(r.y - r.ym);
            inv.push(r.u - r.u_d);
        }
        i += 1;
    })?;
    let marks: Vec<f64> = restarts
        .iter()
        .map(|r| r.at_s)
        .chain(crate::swap::record::marks(summary))
        .collect();
    let plots = [
        (
            "tracking.png",
            "Output y, desired output ym and reference r",
        ),
        ("tracking_error.png", "Tracking error y − ym"),
        (
            "actuator.png",
            "Desired actuator output u_d and actuator output u",
        ),
        ("field.png", "Applied field v"),
        ("inversion_error.png", "Inversion error u − u_d"),
        ("latency.png", "Sensor → command latency"),
    ];
    plot_lines_marked(
        &out.join(plots[0].0),
        plots[0].1,
        "t (s)",
        "",
        &s.t,
        &[("y", &s.y), ("ym", &s.ym), ("r", &s.r)],
        &marks,
    )?;
    plot_lines_marked(
        &out.join(plots[1].0),
        plots[1].1,
        "t (s)",
        "",
        &s.t,
        &[("y − ym", &err)],
        &marks,
    )?;
    plot_lines_marked(
        &out.join(plots[2].0),
        plots[2].1,
        "t (s)",
        "",
        &s.t,
        &[("u_d", &s.u_d), ("u", &s.u)],
        &marks,
    )?;
    plot_lines_marked(
        &out.join(plots[3].0),
        plots[3].1,
        "t (s)",
        "V/m",
        &s.t,
        &[("v", &s.v)],
        &marks,
    )?;
    plot_lines_marked(
        &out.join(plots[4].0),
        plots[4].1,
        "t (s)",
        "",
        &s.t,
        &[("u − u_d", &inv)],
        &marks,
    )?;
    plot_histogram(&out.join(plots[5].0), plots[5].1, &stats.latency)?;
    let estimator_plots = estimation::write_plots(out, cfg.group.rate_hz, &marks)?;

    let f = |p: &[&str]| {
        let mut v = summary;
        for k in p {
            v = &v[*k];
        }
        match v {
            Value::Number(n) => {
                let x = n.as_f64().unwrap_or(0.0);
                if n.is_u64() {
                    format!("{}", n)
                } else if (1e-2..1e5).contains(&x.abs()) {
                    format!("{x:.4}")
                } else {
                    format!("{x:.4e}")
                }
            }
            Value::String(s) => s.clone(),
            Value::Null => "–".into(),
            other => other.to_string(),
        }
    };
    let mut md = String::new();
    md.push_str(&format!(
        "# hysteron run `{}`\n\n{} controller, {} mode, {} Hz, {} periods ({} s), outcome **{}**.\n\n",
        f(&["group"]),
        f(&["controller"]),
        f(&["mode"]),
        cfg.group.rate_hz,
        f(&["cycles"]),
        f(&["duration_s"]),
        f(&["outcome"]),
    ));
    md.push_str("| figure | value |\n|---|---|\n");
    for (label, path) in [
        ("tracking RMSE (y − ym)", &["tracking", "rmse"][..]),
        ("tracking max abs(y − ym)", &["tracking", "max_abs"]),
        (
            "tracking RMSE, last quarter",
            &["tracking", "rmse_last_quarter"],
        ),
        ("inversion RMSE (u − u_d)", &["inversion_error", "rmse"]),
        (
            "inversion max abs(u − u_d)",
            &["inversion_error", "max_abs"],
        ),
        (
            "deadline misses (no valid command in the window)",
            &["deadline", "misses"],
        ),
        (
            "timer overruns (plant woke > 1 period late)",
            &["deadline", "overruns"],
        ),
        ("miss rate", &["deadline", "miss_rate"]),
        (
            "latency p50 (µs)",
            &["latency_us", "sensor_to_command", "p50"],
        ),
        (
            "latency p99 (µs)",
            &["latency_us", "sensor_to_command", "p99"],
        ),
        (
            "latency p99.9 (µs)",
            &["latency_us", "sensor_to_command", "p999"],
        ),
        (
            "latency p99.99 (µs)",
            &["latency_us", "sensor_to_command", "p9999"],
        ),
        (
            "latency max (µs)",
            &["latency_us", "sensor_to_command", "max"],
        ),
        (
            "timer wake-up p50 (µs, baseline)",
            &["latency_us", "timer_wake_late", "p50"],
        ),
        (
            "timer wake-up p99 (µs, baseline)",
            &["latency_us", "timer_wake_late", "p99"],
        ),
        (
            "timer wake-up p99.9 (µs, baseline)",
            &["latency_us", "timer_wake_late", "p999"],
        ),
        (
            "timer wake-up max (µs, baseline)",
            &["latency_us", "timer_wake_late", "max"],
        ),
        ("samples published", &["samples", "published"]),
        ("samples recorded", &["samples", "recorded"]),
        ("samples lost", &["samples", "lost"]),
        ("safe-state periods", &["safe_state", "periods"]),
        (
            "inversion RMSE, first tenth",
            &["inversion_error", "rmse_first_tenth"],
        ),
        (
            "inversion RMSE, last tenth",
            &["inversion_error", "rmse_last_tenth"],
        ),
        ("estimator updates", &["estimator", "updates"]),
        (
            "prediction error RMS (û − u), first tenth",
            &["estimator", "prediction_error_rms_first_tenth"],
        ),
        (
            "prediction error RMS (û − u), last tenth",
            &["estimator", "prediction_error_rms_last_tenth"],
        ),
    ] {
        md.push_str(&format!("| {label} | {} |\n", f(path)));
    }
    if cfg.group.mode == Mode::Lockstep {
        md.push_str("\nLockstep: the timing figures are wall-clock and not part of the deterministic trace.\n");
    }
    if !restarts.is_empty() {
        md.push_str("\n## Restarts\n\n| node | at seq | at s | reason | pid → pid |\n|---|---|---|---|---|\n");
        for r in restarts {
            md.push_str(&format!(
                "| {} | {} | {:.3} | {} | {} → {} |\n",
                r.node, r.at_seq, r.at_s, r.reason, r.old_pid, r.new_pid
            ));
        }
        md.push_str("\nRestarts are marked by vertical lines in the plots.\n");
    }
    md.push_str(&crate::swap::record::report_section(summary));
    md.push_str("\n## Plots\n\n");
    for (file, title) in plots.into_iter().chain(estimator_plots) {
        md.push_str(&format!("### {title}\n\n![{title}]({file})\n\n"));
    }
    std::fs::write(out.join("report.md"), md)?;
    Ok(())
}

/// A few lines on stdout.
pub fn print(v: &Value) {
    let p = |a: &str, b: &str| v[a][b].clone();
    let lat = &v["latency_us"]["sensor_to_command"];
    println!(
        "hysteron: group {} ({} controller, {} mode): {} cycles, {} misses, {} timer overruns, outcome {}",
        v["group"].as_str().unwrap_or(""),
        v["controller"].as_str().unwrap_or(""),
        v["mode"].as_str().unwrap_or(""),
        v["cycles"],
        p("deadline", "misses"),
        p("deadline", "overruns"),
        v["outcome"].as_str().unwrap_or("")
    );
    println!(
        "  latency µs: p50 {} p99 {} p99.9 {} p99.99 {} max {}",
        lat["p50"], lat["p99"], lat["p999"], lat["p9999"], lat["max"]
    );
    println!(
        "  samples: published {} recorded {} lost {};  tracking rmse {}",
        p("samples", "published"),
        p("samples", "recorded"),
        p("samples", "lost"),
        p("tracking", "rmse")
    );
    println!("  record: {}", v["out_dir"].as_str().unwrap_or(""));
}
