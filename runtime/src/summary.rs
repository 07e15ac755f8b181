//! `summary.json` and `report.md` with its plots, both computed from the written `trace.csv`
//! so they always agree with it.
//!
//! [`Summary`] is the file: its field names are the file's keys, kept as they are (keys may be
//! added, never renamed). It is written through `serde_json::Value`, so the keys come out in
//! the same (sorted) order as ever. The node reports inside it are read back as the types the
//! nodes wrote ([`NodeReports`]): a renamed counter is a compile error here, not a `null` in
//! the file.

use crate::config::group::Mode;
use crate::config::RunConfig;
use crate::estimation;
use crate::node::controller::ControllerNodeCounters;
use crate::node::estimator::EstimatorNodeCounters;
use crate::node::plant::PlantNodeCounters;
use crate::node::{report_path, NodeReport};
use crate::record::{read_trace, ErrorStats, Percentiles, RecordStats};
use crate::report::{plot_histogram, plot_lines_marked};
use crate::rowtime::{self, RowClock, TimedRow};
use crate::rt::RtOutcome;
use crate::swap::record::SwapRecord;
use crate::transport::Role;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A node's own report (`nodes/<role>-<instance>.json`), as the node wrote it.
#[derive(Debug, Serialize, Deserialize)]
#[serde(untagged)]
pub enum NodeReports {
    /// The plant's.
    Plant(NodeReport<PlantNodeCounters>),
    /// A controller's (boxed: its wake-up report makes it the largest by far).
    Controller(Box<NodeReport<ControllerNodeCounters>>),
    /// The estimator's.
    Estimator(NodeReport<EstimatorNodeCounters>),
}

impl NodeReports {
    /// Read the report of `role`'s `instance` from the run folder: `None` when the node wrote
    /// none (it was killed); a report that does not parse as its role's type is said on stderr.
    pub fn read(out: &Path, role: Role, instance: u32) -> Option<Self> {
        let path = report_path(out, role.as_str(), instance);
        let text = std::fs::read_to_string(&path).ok()?;
        let parsed = match role {
            Role::Plant => serde_json::from_str(&text).map(NodeReports::Plant),
            Role::Estimator => serde_json::from_str(&text).map(NodeReports::Estimator),
            _ => serde_json::from_str(&text).map(|r| NodeReports::Controller(Box::new(r))),
        };
        parsed
            .map_err(|e| eprintln!("hysteron: warning: {} does not parse: {e}", path.display()))
            .ok()
    }

    /// What the node's real-time set-up achieved.
    pub fn rt(&self) -> &RtOutcome {
        match self {
            NodeReports::Plant(r) => &r.rt,
            NodeReports::Controller(r) => &r.rt,
            NodeReports::Estimator(r) => &r.rt,
        }
    }
}

/// One node in the summary.
#[derive(Debug, Serialize, Deserialize)]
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
    pub report: Option<NodeReports>,
}

/// One restart, as recorded by the supervisor.
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// What was seen: the exit status of a crashed instance, or what made the watchdog kill
    /// a hung one (e.g. `no valid command for 100 periods (100.0 ms)`).
    pub reason: String,
    /// `crashed` (the process ended by itself) | `hung` (alive but silent: the watchdog
    /// killed it).
    #[serde(default)]
    pub cause: String,
    /// Controller: wall time from the last valid command before the outage to the first
    /// valid command of the new instance, µs (`null`: lockstep, an estimator, or the new
    /// instance never drove).
    #[serde(default)]
    pub down_us: Option<f64>,
    /// The same span in periods.
    #[serde(default)]
    pub down_periods: Option<u64>,
}

impl RestartRecord {
    /// `cause` of an instance that ended by itself.
    pub const CRASHED: &'static str = "crashed";
    /// `cause` of an instance the watchdog killed.
    pub const HUNG: &'static str = "hung";
}

/// `summary.json`.
#[derive(Debug, Serialize, Deserialize)]
pub struct Summary {
    /// `group.name`.
    pub group: String,
    /// Controller kind.
    pub controller: String,
    /// `realtime` | `lockstep`.
    pub mode: String,
    /// `group.rate_hz`.
    pub rate_hz: f64,
    /// Rows recorded.
    pub cycles: u64,
    /// `cycles` in plant time, s.
    pub duration_s: f64,
    /// `group.duration_s`.
    pub configured_duration_s: f64,
    /// `complete` | `interrupted` | `failed: why`.
    pub outcome: String,
    /// Every node, with its report.
    pub nodes: Vec<NodeSummary>,
    /// y − ym.
    pub tracking: Tracking,
    /// u − u_d.
    pub inversion_error: InversionError,
    /// Deadline misses and what caused them.
    pub deadline: Deadline,
    /// Wall-clock distributions.
    pub latency_us: Latency,
    /// Trace rows published and recorded.
    pub samples: Samples,
    /// Periods in safe state.
    pub safe_state: SafeState,
    /// Estimator coefficient versions the plant saw take effect.
    pub parameters: Parameters,
    /// From `parameters.csv`; `null` without an estimator.
    pub estimator: Option<EstimatorSummary>,
    /// Restarts by the supervisor.
    pub restarts: Vec<RestartRecord>,
    /// Live and scheduled controller swaps.
    pub swaps: Vec<SwapRecord>,
    /// What the start-up clean-up removed.
    pub stale_cleanup: StaleCleanup,
    /// The idle-state bound held while the group ran.
    #[serde(default)]
    pub cpu_dma_latency: IdleBound,
    /// Start, UTC ISO-8601.
    pub started_utc: String,
    /// Wall-clock length of `up`, s.
    pub wall_s: f64,
    /// Run folder.
    pub out_dir: String,
}

/// `cpu_dma_latency`: cores kept out of deep idle (PM QoS) while the group ran.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct IdleBound {
    /// `group.scheduling.cpu_dma_latency_us` (`null`: "off", or lockstep, which has no
    /// deadline to keep).
    pub requested_us: Option<u32>,
    /// The bound was held for the whole run.
    pub held: bool,
    /// Why it was not, with the fix.
    pub refused: Option<String>,
}

/// `tracking`: y − ym over the run (`null` values: no finite error).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Tracking {
    /// RMS.
    pub rmse: Option<f64>,
    /// Largest |e|.
    pub max_abs: Option<f64>,
    /// RMS over the last quarter of the rows.
    pub rmse_last_quarter: Option<f64>,
    /// `y - ym`.
    pub of: String,
}

/// `inversion_error`: u − u_d.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InversionError {
    /// RMS.
    pub rmse: Option<f64>,
    /// Largest |e|.
    pub max_abs: Option<f64>,
    /// RMS over the first tenth (by sequence).
    pub rmse_first_tenth: Option<f64>,
    /// RMS over the last tenth (by sequence).
    pub rmse_last_tenth: Option<f64>,
    /// `u - u_d`.
    pub of: String,
    /// `plant.u_measurable`.
    pub u_measured: bool,
}

/// `deadline`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Deadline {
    /// Period, µs.
    pub period_us: f64,
    /// Rows with the miss flag.
    pub misses: u64,
    /// misses / rows.
    pub miss_rate: f64,
    /// Plant wake-ups more than a period late.
    pub overruns: u64,
    /// Periods the plant skipped after a stall of its own (each also a miss).
    #[serde(default)]
    pub skipped: u64,
    /// Commands after their period.
    pub late_commands: u64,
    /// Commands rejected.
    pub invalid_commands: u64,
}

/// `latency_us`: percentiles, µs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Latency {
    /// Sample → command at the plant.
    pub sensor_to_command: Percentiles,
    /// Controller compute.
    pub controller_compute: Percentiles,
    /// The plant's timer wake-up lateness (the baseline).
    pub timer_wake_late: Percentiles,
    /// Realtime: the figures are wall-clock; lockstep: they are not part of the trace.
    pub wall_clock: bool,
}

/// `samples`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Samples {
    /// Trace rows the plant published.
    pub published: u64,
    /// Rows recorded.
    pub recorded: u64,
    /// published − recorded.
    pub lost: u64,
    /// Sequences never received.
    pub gaps: u64,
}

/// `safe_state`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SafeState {
    /// Rows in safe state.
    pub periods: u64,
    /// Each entry into the safe state, timed from the last valid command before it.
    #[serde(default)]
    pub entries: Vec<SafeStateEntry>,
    /// Largest `after_last_valid_us` of the run (`null`: no entry, or lockstep).
    #[serde(default)]
    pub max_after_last_valid_us: Option<f64>,
    /// Largest `after_last_valid_periods` of the run.
    #[serde(default)]
    pub max_after_last_valid_periods: Option<u64>,
}

/// One entry into the safe state.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SafeStateEntry {
    /// Sequence of the first safe row.
    pub at_seq: u64,
    /// Wall time from the last valid command to the safe-state decision (the first safe row's
    /// start plus the command window), µs (`null`: lockstep, or no valid command before).
    pub after_last_valid_us: Option<f64>,
    /// The same span in periods (`null`: no valid command before).
    pub after_last_valid_periods: Option<u64>,
}

/// `parameters`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Parameters {
    /// Rows where new coefficients took effect.
    pub versions_applied: u64,
}

/// `estimator`: the updates in `parameters.csv` and the a-priori prediction error.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EstimatorSummary {
    /// Coefficient publications.
    pub updates: u64,
    /// RMS over the first tenth of the run.
    pub prediction_error_rms_first_tenth: Option<f64>,
    /// RMS over the last tenth.
    pub prediction_error_rms_last_tenth: Option<f64>,
    /// RMS over the run.
    pub prediction_error_rms: Option<f64>,
    /// Samples with a prediction error.
    pub prediction_error_samples: u64,
    /// Θ̂ of the last publication.
    pub coefficients_final: Vec<f64>,
    /// Its version.
    pub version_final: u64,
    /// The estimator node's `samples_missed` (null: no report).
    pub samples_missed: Option<u64>,
    /// What the error is.
    pub of: String,
    /// `parameters.csv`.
    pub file: String,
}

/// `stale_cleanup`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StaleCleanup {
    /// Dead nodes removed at start.
    pub dead_nodes_removed: usize,
    /// Services removed at start.
    pub services_removed: usize,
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
    /// The idle-state bound.
    pub cpu_dma_latency: IdleBound,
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
    timed: Vec<TimedRow>,
}

fn analyze(path: &Path, rows: u64) -> Result<TraceStats> {
    let mut s = TraceStats::default();
    let quarter_from = rows - rows / 4;
    // tenths by sequence, split as the estimator's prediction-error tenths are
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
        s.timed.push(r.timed());
        i += 1;
    })?;
    s.rows = i;
    Ok(s)
}

/// A figure, `None` (`null` in the file, `–` in the report) when it is not finite.
fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn node_report<'a>(nodes: &'a [NodeSummary], name: &str) -> Option<&'a NodeReports> {
    nodes.iter().find(|n| n.name == name)?.report.as_ref()
}

/// The `estimator` block (`None` without an estimator), from `parameters.csv`.
fn estimator_block(
    cfg: &RunConfig,
    out: &Path,
    cycles: u64,
    nodes: &[NodeSummary],
) -> Result<Option<EstimatorSummary>> {
    let path = out.join(estimation::PARAMETERS_FILE);
    if !cfg.estimator_enabled() || !path.exists() {
        return Ok(None);
    }
    let rows = estimation::read_parameters(&path)?;
    let tenths = estimation::ErrorTenths::of(&rows, cycles);
    let published: Vec<&estimation::ParameterRow> =
        rows.iter().filter(|r| !r.coefficients.is_empty()).collect();
    let samples_missed = match node_report(nodes, "estimator") {
        Some(NodeReports::Estimator(r)) => Some(r.counters.samples_missed),
        _ => None,
    };
    Ok(Some(EstimatorSummary {
        updates: published.len() as u64,
        prediction_error_rms_first_tenth: tenths.first_rms.and_then(finite),
        prediction_error_rms_last_tenth: tenths.last_rms.and_then(finite),
        prediction_error_rms: tenths.all_rms.and_then(finite),
        prediction_error_samples: tenths.samples,
        coefficients_final: published
            .last()
            .map(|r| r.coefficients.clone())
            .unwrap_or_default(),
        version_final: published.last().map_or(0, |r| r.version),
        samples_missed,
        of: "û - u (a priori, eq. (6.7))".into(),
        file: estimation::PARAMETERS_FILE.into(),
    }))
}

impl Tracking {
    fn of(trace: &TraceStats) -> Tracking {
        Tracking {
            rmse: finite(trace.tracking.rmse()),
            max_abs: finite(trace.tracking.max_abs()),
            rmse_last_quarter: finite(trace.tracking_last_quarter.rmse()),
            of: "y - ym".into(),
        }
    }
}

impl InversionError {
    fn of(trace: &TraceStats, u_measured: bool) -> InversionError {
        InversionError {
            rmse: finite(trace.inversion.rmse()),
            max_abs: finite(trace.inversion.max_abs()),
            rmse_first_tenth: finite(trace.inversion_first_tenth.rmse()),
            rmse_last_tenth: finite(trace.inversion_last_tenth.rmse()),
            of: "u - u_d".into(),
            u_measured,
        }
    }
}

impl Summary {
    /// The summary of a finished run, from its trace.csv and parameters.csv.
    pub fn build(
        cfg: &RunConfig,
        info: &RunInfo,
        stats: &RecordStats,
        nodes: Vec<NodeSummary>,
        restarts: &[RestartRecord],
        swaps: Vec<SwapRecord>,
    ) -> Result<Summary> {
        let g = &cfg.group;
        let trace = analyze(&info.out.join("trace.csv"), stats.rows)?;
        let published = match node_report(&nodes, "plant") {
            Some(NodeReports::Plant(r)) => r.counters.trace_published,
            _ => stats.seq_end,
        };
        let recorded = stats.rows;
        let miss_rate = if recorded == 0 {
            0.0
        } else {
            stats.misses as f64 / recorded as f64
        };
        let estimator = estimator_block(cfg, &info.out, recorded, &nodes)?;
        let clock = RowClock::new(g.rate_hz, g.command_window);
        let restarts = restarts
            .iter()
            .map(|r| {
                let mut r = r.clone();
                if r.node == Role::Controller.as_str() {
                    let down = rowtime::outage_until_instance(&clock, &trace.timed, r.new_instance);
                    r.down_us = down.and_then(|d| d.us);
                    r.down_periods = down.map(|d| d.periods);
                }
                r
            })
            .collect();
        let entries: Vec<SafeStateEntry> = rowtime::safe_state_entries(&clock, &trace.timed)
            .into_iter()
            .map(|(at_seq, span)| SafeStateEntry {
                at_seq,
                after_last_valid_us: span.and_then(|s| s.us),
                after_last_valid_periods: span.map(|s| s.periods),
            })
            .collect();
        Ok(Summary {
            group: g.name.clone(),
            controller: cfg.controller.kind.name().into(),
            mode: g.mode.name().into(),
            rate_hz: g.rate_hz,
            cycles: recorded,
            duration_s: recorded as f64 / g.rate_hz,
            configured_duration_s: g.duration_s,
            outcome: info.outcome.clone(),
            nodes,
            tracking: Tracking::of(&trace),
            inversion_error: InversionError::of(&trace, cfg.plant.u_measurable),
            deadline: Deadline {
                period_us: 1e6 / g.rate_hz,
                misses: stats.misses,
                miss_rate,
                overruns: stats.overruns,
                skipped: stats.skipped,
                late_commands: stats.late_commands,
                invalid_commands: stats.invalid_commands,
            },
            latency_us: Latency {
                sensor_to_command: Percentiles::of(&stats.latency),
                controller_compute: Percentiles::of(&stats.compute),
                timer_wake_late: Percentiles::of(&stats.wake_late),
                wall_clock: g.mode == Mode::Realtime,
            },
            samples: Samples {
                published,
                recorded,
                lost: published.saturating_sub(recorded),
                gaps: stats.gaps,
            },
            safe_state: SafeState {
                periods: stats.safe_state_rows,
                max_after_last_valid_us: entries
                    .iter()
                    .filter_map(|e| e.after_last_valid_us)
                    .reduce(f64::max),
                max_after_last_valid_periods: entries
                    .iter()
                    .filter_map(|e| e.after_last_valid_periods)
                    .max(),
                entries,
            },
            parameters: Parameters {
                versions_applied: stats.parameter_updates,
            },
            estimator,
            restarts,
            swaps,
            stale_cleanup: StaleCleanup {
                dead_nodes_removed: info.stale_nodes_removed,
                services_removed: info.stale_services_removed,
            },
            cpu_dma_latency: info.cpu_dma_latency.clone(),
            started_utc: info.started_utc.clone(),
            wall_s: info.wall_s,
            out_dir: info.out.display().to_string(),
        })
    }

    /// Write `<out>/summary.json` (keys sorted, as `serde_json::Value` orders them).
    pub fn write(&self, out: &Path) -> Result<()> {
        let path = out.join("summary.json");
        let v = serde_json::to_value(self)?;
        std::fs::write(&path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("cannot write {}", path.display()))
    }

    /// Plant times of the restarts and the switches, for the vertical marks on the plots.
    pub fn marks(&self) -> Vec<f64> {
        self.restarts
            .iter()
            .map(|r| r.at_s)
            .chain(crate::swap::record::marks(&self.swaps, self.rate_hz))
            .collect()
    }
}

/// A figure of report.md: integers as they are, other numbers to 4 digits, `–` for none.
trait Cell {
    fn cell(&self) -> String;
}

impl Cell for u64 {
    fn cell(&self) -> String {
        self.to_string()
    }
}

impl Cell for f64 {
    fn cell(&self) -> String {
        if (1e-2..1e5).contains(&self.abs()) {
            format!("{self:.4}")
        } else {
            format!("{self:.4e}")
        }
    }
}

impl<T: Cell> Cell for Option<T> {
    fn cell(&self) -> String {
        self.as_ref().map_or_else(|| "–".into(), Cell::cell)
    }
}

/// The plots of report.md: file and title.
const PLOTS: [(&str, &str); 6] = [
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

/// Named series of one plot.
type Lines<'a> = Vec<(&'a str, &'a [f64])>;

/// The trace plots (the first five of [`PLOTS`]), decimated to at most 4000 points.
fn write_trace_plots(out: &Path, rows: u64, marks: &[f64]) -> Result<()> {
    let stride = rows.max(1).div_ceil(4000).max(1);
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
    // (y label, lines) of each plot
    let series: [(&str, Lines); 5] = [
        ("", vec![("y", &s.y), ("ym", &s.ym), ("r", &s.r)]),
        ("", vec![("y − ym", &err)]),
        ("", vec![("u_d", &s.u_d), ("u", &s.u)]),
        ("V/m", vec![("v", &s.v)]),
        ("", vec![("u − u_d", &inv)]),
    ];
    for ((file, title), (ylabel, lines)) in PLOTS.iter().zip(&series) {
        plot_lines_marked(&out.join(file), title, "t (s)", ylabel, &s.t, lines, marks)?;
    }
    Ok(())
}

/// The figure table of report.md.
fn figures(s: &Summary) -> Vec<(&'static str, String)> {
    let (t, inv, d) = (&s.tracking, &s.inversion_error, &s.deadline);
    let (lat, wake) = (
        &s.latency_us.sensor_to_command,
        &s.latency_us.timer_wake_late,
    );
    let est = s.estimator.as_ref();
    vec![
        ("tracking RMSE (y − ym)", t.rmse.cell()),
        ("tracking max abs(y − ym)", t.max_abs.cell()),
        ("tracking RMSE, last quarter", t.rmse_last_quarter.cell()),
        ("inversion RMSE (u − u_d)", inv.rmse.cell()),
        ("inversion max abs(u − u_d)", inv.max_abs.cell()),
        (
            "deadline misses (no valid command in the window)",
            d.misses.cell(),
        ),
        (
            "timer overruns (plant woke > 1 period late)",
            d.overruns.cell(),
        ),
        (
            "periods skipped after a stall of the plant",
            d.skipped.cell(),
        ),
        ("miss rate", d.miss_rate.cell()),
        ("latency p50 (µs)", lat.p50.cell()),
        ("latency p99 (µs)", lat.p99.cell()),
        ("latency p99.9 (µs)", lat.p999.cell()),
        ("latency p99.99 (µs)", lat.p9999.cell()),
        ("latency max (µs)", lat.max.cell()),
        ("timer wake-up p50 (µs, baseline)", wake.p50.cell()),
        ("timer wake-up p99 (µs, baseline)", wake.p99.cell()),
        ("timer wake-up p99.9 (µs, baseline)", wake.p999.cell()),
        ("timer wake-up max (µs, baseline)", wake.max.cell()),
        ("samples published", s.samples.published.cell()),
        ("samples recorded", s.samples.recorded.cell()),
        ("samples lost", s.samples.lost.cell()),
        ("safe-state periods", s.safe_state.periods.cell()),
        ("inversion RMSE, first tenth", inv.rmse_first_tenth.cell()),
        ("inversion RMSE, last tenth", inv.rmse_last_tenth.cell()),
        ("estimator updates", est.map(|e| e.updates).cell()),
        (
            "prediction error RMS (û − u), first tenth",
            est.and_then(|e| e.prediction_error_rms_first_tenth).cell(),
        ),
        (
            "prediction error RMS (û − u), last tenth",
            est.and_then(|e| e.prediction_error_rms_last_tenth).cell(),
        ),
    ]
}

/// Plots and `report.md`.
pub fn write_report(
    cfg: &RunConfig,
    out: &Path,
    summary: &Summary,
    stats: &RecordStats,
) -> Result<()> {
    let marks = summary.marks();
    write_trace_plots(out, stats.rows, &marks)?;
    plot_histogram(&out.join(PLOTS[5].0), PLOTS[5].1, &stats.latency)?;
    let estimator_plots = estimation::write_plots(out, cfg.group.rate_hz, &marks)?;

    let mut md = String::new();
    md.push_str(&format!(
        "# hysteron run `{}`\n\n{} controller, {} mode, {} Hz, {} periods ({} s), outcome **{}**.\n\n",
        summary.group,
        summary.controller,
        summary.mode,
        cfg.group.rate_hz,
        summary.cycles.cell(),
        summary.duration_s.cell(),
        summary.outcome,
    ));
    md.push_str("| figure | value |\n|---|---|\n");
    for (label, value) in figures(summary) {
        md.push_str(&format!("| {label} | {value} |\n"));
    }
    if cfg.group.mode == Mode::Lockstep {
        md.push_str("\nLockstep: the timing figures are wall-clock and not part of the deterministic trace.\n");
    } else if let Some(NodeReports::Controller(r)) = node_report(&summary.nodes, "controller") {
        if let Some(w) = &r.counters.wake {
            md.push_str(&format!("\nController wake-up: {}.\n", w.describe()));
        }
    }
    if !summary.restarts.is_empty() {
        md.push_str("\n## Restarts\n\n| node | at seq | at s | cause | reason | down µs (periods) | pid → pid |\n|---|---|---|---|---|---|---|\n");
        for r in &summary.restarts {
            md.push_str(&format!(
                "| {} | {} | {:.3} | {} | {} | {} ({}) | {} → {} |\n",
                r.node,
                r.at_seq,
                r.at_s,
                r.cause,
                r.reason,
                r.down_us.map(|x| x.round()).cell(),
                r.down_periods.cell(),
                r.old_pid,
                r.new_pid
            ));
        }
        md.push_str("\nRestarts are marked by vertical lines in the plots.\n");
    }
    md.push_str(&crate::swap::record::report_section(&summary.swaps));
    md.push_str("\n## Plots\n\n");
    for (file, title) in PLOTS.into_iter().chain(estimator_plots) {
        md.push_str(&format!("### {title}\n\n![{title}]({file})\n\n"));
    }
    std::fs::write(out.join("report.md"), md)?;
    Ok(())
}

/// A value as summary.json writes it (`null` for none, numbers as serde_json prints them).
fn json<T: Serialize>(x: &T) -> String {
    serde_json::to_string(x).unwrap_or_default()
}

/// A few lines on stdout.
pub fn print(s: &Summary) {
    let lat = &s.latency_us.sensor_to_command;
    println!(
        "hysteron: group {} ({} controller, {} mode): {} cycles, {} misses, {} timer overruns, {} skipped, outcome {}",
        s.group, s.controller, s.mode, s.cycles, s.deadline.misses, s.deadline.overruns, s.deadline.skipped, s.outcome
    );
    println!(
        "  latency µs: p50 {} p99 {} p99.9 {} p99.99 {} max {}",
        json(&lat.p50),
        json(&lat.p99),
        json(&lat.p999),
        json(&lat.p9999),
        json(&lat.max)
    );
    println!(
        "  samples: published {} recorded {} lost {};  tracking rmse {}",
        s.samples.published,
        s.samples.recorded,
        s.samples.lost,
        json(&s.tracking.rmse)
    );
    println!("  record: {}", s.out_dir);
}
