//! `hysteron chaos [CONFIG] [--faults LIST] [--out DIR]`: run a group in realtime and inject
//! faults one after another, with recovery in between, then measure from the record what each
//! did to the loop in **wall-clock** time: the plant's largest lateness, the safe state's entry
//! after the last valid command, the time until a valid command came again, misses, skipped
//! periods, restarts and rows lost.
//!
//! The suite drives the binary from outside, as an operator would: it starts `hysteron up`,
//! finds the nodes through iceoryx2's node list, and signals them (or starts a live swap whose
//! candidate is made to fail, or sets the estimator's fault windows in the environment of the
//! `up` it starts, see [`crate::node::estimator::fault`]). The record it reads is the run's
//! own `trace.csv`, `summary.json` and node reports; nothing is measured in-process.
//!
//! What "handled" means differs by fault; each fault's doc says what the suite checks, and a
//! fault that is not handled makes the suite fail (exit 1):
//! - a controller that turns faulty once it drives alone (`nan`, `inf`, `stall`, `late`,
//!   `stale`): every faulty command is a miss (`nan`/`inf` also counted invalid, `late`/`stale`
//!   counted late by the plant), the plant is safe after `plant.silent_periods`, the watchdog
//!   restarts the controller, and a valid command comes again: "recovered";
//! - a duplicate command, a flooding estimator, bad coefficients: the loop keeps its valid
//!   commands (no safe state, no restart) and the controller counts what it dropped or
//!   rejected.
//!
//! Wall-clock time in the trace: the plant's period k starts at `k·T + wake_late_k` after its
//! grid origin, a command is taken `latency` after that, and a missing one is decided when the
//! command window closes (`command_window·T` after the start). Every figure below is a
//! difference of such times, so the grid origin never matters.
//!
//! ```no_run
//! use runtime::chaos::{run, ChaosArgs};
//! let args = ChaosArgs { config: None, faults: Some("kill-controller".into()), out: None,
//!     sets: vec![], gap_s: 3.0 };
//! std::process::exit(run(&args).unwrap());
//! ```

use crate::config::swap::{Fault as CandidateFault, FaultKind};
use crate::config::{self, Input};
use crate::error::CliError;
use crate::node::estimator::fault::{
    EstimatorFault, FaultWindow, ENV_FAULT as ENV_ESTIMATOR_FAULT,
};
use crate::rowtime::{self, RowClock, TimedRow};
use crate::samples::trace_flags;
use crate::summary::NodeReports;
use crate::transport;
use crate::transport::Role;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Seconds of normal running before the first fault (the baseline lateness is taken there).
const LEAD_S: f64 = 2.0;
/// Seconds after the last fault.
const TAIL_S: f64 = 2.0;
/// How long a stopped (SIGSTOP) controller or estimator stays stopped.
const STOP_S: f64 = 1.0;
/// How long a stopped plant stays stopped (a VM stall).
const PLANT_STOP_S: f64 = 0.2;
/// How long the CPU hog runs on the controller's core.
const HOG_S: f64 = 1.0;
/// How long an estimator fault lasts.
const ESTIMATOR_FAULT_S: f64 = 1.0;
/// A fault's window in the record opens this long before the suite's clock says it was
/// injected: the suite's time zero (every node listed) and the plant's first period are tens
/// of ms apart, in either direction.
const WINDOW_MARGIN_S: f64 = 0.25;

/// Arguments of `hysteron chaos`.
#[derive(Debug, Clone, clap::Args)]
pub struct ChaosArgs {
    /// Config file (default: the embedded configs/default.toml); run in realtime whatever its mode.
    pub config: Option<PathBuf>,
    /// Comma-separated faults, in order (default: all). See `--faults help`.
    #[arg(long)]
    pub faults: Option<String>,
    /// Report folder (default: runs/chaos-<UTC timestamp>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override a config key, as for `hysteron up` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Seconds between two faults (recovery time).
    #[arg(long, default_value_t = 3.0)]
    pub gap_s: f64,
}

/// One fault of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fault {
    /// SIGKILL of the controller.
    KillController,
    /// SIGSTOP of the controller for 1 s, then SIGCONT (a hung node).
    StopController,
    /// SIGKILL of the estimator.
    KillEstimator,
    /// SIGSTOP of the estimator for 1 s.
    StopEstimator,
    /// SIGSTOP of the plant for 0.2 s (the plant's own stall: a VM pause).
    StopPlant,
    /// A busy loop pinned to the controller's core for 1 s, at normal priority.
    HogControllerCore,
    /// A controller that sends NaN: swapped in live, it turns to NaN once it drives.
    NanController,
    /// A controller that stops answering while alive: swapped in live, it stalls once it drives.
    StallController,
    /// A controller whose commands leave 0.6 period after the sample (past the command
    /// window): swapped in live, late once it drives. Handled: recovered, the plant counted
    /// late commands.
    LateController,
    /// A controller that sends +∞: handled as NaN (invalid commands counted, recovered).
    InfController,
    /// A controller that answers each sample with the previous sample's sequence. Handled:
    /// recovered, the plant counted late commands.
    StaleController,
    /// A controller that sends each command twice. Handled: no safe state, no restart.
    DuplicateController,
    /// An estimator that publishes 32 extra versions per sample for 1 s. Handled: no safe
    /// state, no restart, the controller counted the updates its queue dropped.
    FloodEstimator,
    /// An estimator that publishes a negative, NaN, +∞ or absurd (1e12) coefficient vector
    /// every sample for 1 s. Handled: no safe state, no restart, the controller counted the
    /// rejections.
    BadCoefficientsEstimator,
    /// SIGKILL of the new controller in the middle of a live swap.
    KillDuringSwap,
    /// SIGKILL of `hysteron up` itself, in a short run of its own: no node may outlive it,
    /// and the next `up` of the group must start (cleaning what the dead one left).
    KillLauncher,
    /// The run folder on a 256 KiB tmpfs the suite mounts, in a run of its own: `up` must end
    /// with an error naming the file, non-zero, with the rows before it readable.
    RecordDirFull,
}

impl Fault {
    /// Every fault, in the suite's order (see [`schedule`] for the spacing).
    pub const ALL: [Fault; 17] = [
        Fault::KillController,
        Fault::StopController,
        Fault::KillEstimator,
        Fault::StopEstimator,
        Fault::StopPlant,
        Fault::HogControllerCore,
        Fault::NanController,
        Fault::InfController,
        Fault::StallController,
        // between the controller restarts: at most 3 in the default 10 s window
        Fault::FloodEstimator,
        Fault::BadCoefficientsEstimator,
        Fault::LateController,
        Fault::StaleController,
        Fault::DuplicateController,
        Fault::KillDuringSwap,
        Fault::RecordDirFull,
        Fault::KillLauncher,
    ];

    /// The name used on the command line and in the report.
    pub fn name(self) -> &'static str {
        match self {
            Fault::KillController => "kill-controller",
            Fault::StopController => "stop-controller",
            Fault::KillEstimator => "kill-estimator",
            Fault::StopEstimator => "stop-estimator",
            Fault::StopPlant => "stop-plant",
            Fault::HogControllerCore => "hog-controller-core",
            Fault::NanController => "nan-controller",
            Fault::StallController => "stall-controller",
            Fault::LateController => "late-controller",
            Fault::InfController => "inf-controller",
            Fault::StaleController => "stale-controller",
            Fault::DuplicateController => "duplicate-controller",
            Fault::FloodEstimator => "flood-estimator",
            Fault::BadCoefficientsEstimator => "bad-coefficients-estimator",
            Fault::KillDuringSwap => "kill-during-swap",
            Fault::KillLauncher => "kill-launcher",
            Fault::RecordDirFull => "record-dir-full",
        }
    }

    fn parse(s: &str) -> Option<Fault> {
        Fault::ALL.into_iter().find(|f| f.name() == s)
    }

    /// Run in a group of its own after the main run (it ends the launcher).
    fn own_run(self) -> bool {
        matches!(self, Fault::KillLauncher | Fault::RecordDirFull)
    }

    fn needs_estimator(self) -> bool {
        matches!(
            self,
            Fault::KillEstimator
                | Fault::StopEstimator
                | Fault::FloodEstimator
                | Fault::BadCoefficientsEstimator
        )
    }

    /// The estimator's fault window of this fault, if it is one.
    fn estimator_window(self) -> Option<FaultWindow> {
        match self {
            Fault::FloodEstimator => Some(FaultWindow::Flood),
            Fault::BadCoefficientsEstimator => Some(FaultWindow::BadCoefficients),
            _ => None,
        }
    }

    /// The `--fault` of a candidate that turns faulty once it drives alone.
    fn candidate_fault(self) -> Option<FaultKind> {
        Some(match self {
            Fault::NanController => FaultKind::Nan,
            Fault::StallController => FaultKind::Stall,
            Fault::LateController => FaultKind::Late,
            Fault::InfController => FaultKind::Inf,
            Fault::StaleController => FaultKind::StaleSeq,
            Fault::DuplicateController => FaultKind::Duplicate,
            _ => return None,
        })
    }

    /// The verdict on what the record shows, for the faults whose outcome alone does not say
    /// it was handled; `None` for the others. `Err`: why it was not.
    fn handled(self, r: &FaultRecord, run: &RunCounts) -> Option<Result<(), String>> {
        // The loop kept its commands: no node was found hung, and no outage came near the
        // watchdog's bound. A few short outages are this VM's: a 2-core VM shared with other
        // work stalls the plant for tens of ms now and then (OVERRUN rows), and the safe state
        // follows after `plant.silent_periods` misses whatever the fault.
        let calm = || -> Result<(), String> {
            // half the watchdog's bound (50 periods with the watchdog off)
            let bound = if run.watchdog_periods > 0 {
                run.watchdog_periods / 2
            } else {
                50
            };
            if r.longest_outage_periods >= bound {
                return Err(format!(
                    "an outage of {} periods (bound {bound})",
                    r.longest_outage_periods
                ));
            }
            if !r.restarts.is_empty() {
                return Err(format!("a node was restarted ({})", r.restarts.join("; ")));
            }
            Ok(())
        };
        let recovered = || -> Result<(), String> {
            if r.outcome != "recovered" {
                return Err("no valid command came again".into());
            }
            Ok(())
        };
        // The fault must also have been seen where it lands: `n` of it counted.
        let counted = |n: u64, none: &str| if n > 0 { Ok(()) } else { Err(none.to_string()) };
        Some(match self {
            Fault::LateController | Fault::StaleController => recovered()
                .and_then(|()| counted(run.late_commands, "the plant counted no late command")),
            Fault::InfController => recovered()
                .and_then(|()| counted(r.invalid_commands, "the plant counted no invalid command")),
            Fault::DuplicateController => calm(),
            Fault::FloodEstimator => calm().and_then(|()| {
                counted(
                    run.updates_dropped,
                    "the controller counted no dropped update",
                )
            }),
            Fault::BadCoefficientsEstimator => calm().and_then(|()| {
                counted(
                    run.updates_rejected,
                    "the controller counted no rejected update",
                )
            }),
            _ => return None,
        })
    }
}

/// Whole-run counts the per-fault verdicts use (the record has them per run, not per period).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RunCounts {
    /// Commands the plant received after their period (`deadline.late_commands`).
    pub late_commands: u64,
    /// Estimator updates the controllers' queues dropped (every instance that wrote a report).
    pub updates_dropped: u64,
    /// Estimator updates the controllers rejected (malformed or refused by the law).
    pub updates_rejected: u64,
    /// Estimator updates applied.
    pub updates_applied: u64,
    /// Updates the estimators' injected faults published.
    pub updates_injected: u64,
    /// `group.watchdog_periods`.
    pub watchdog_periods: u64,
}

/// Parse `--faults`: names separated by commas; `None` is every fault.
pub fn parse_faults(list: Option<&str>) -> Result<Vec<Fault>, String> {
    let Some(list) = list else {
        return Ok(Fault::ALL.to_vec());
    };
    let names: Vec<&str> = Fault::ALL.iter().map(|f| f.name()).collect();
    list.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            Fault::parse(s)
                .ok_or_else(|| format!("unknown fault {s:?}; give any of: {}", names.join(", ")))
        })
        .collect()
}

/// What one fault did, in wall-clock time and in periods.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRecord {
    /// The fault's name.
    pub fault: &'static str,
    /// Plant time the fault was injected at, s (from the suite's clock; ±10 ms).
    pub injected_at_s: f64,
    /// Median plant wake-up lateness in the second before the fault, µs (the normal noise).
    pub lateness_p50_before_us: f64,
    /// Largest plant wake-up lateness from the fault to the next one, µs.
    pub lateness_max_us: f64,
    /// Periods whose wake-up was more than one period late.
    pub overruns: u64,
    /// Periods without a valid command.
    pub misses: u64,
    /// The longest run of them.
    pub longest_outage_periods: u64,
    /// Periods the plant skipped after a stall of its own.
    pub skipped: u64,
    /// Commands the plant rejected (NaN/Inf, out of range).
    pub invalid_commands: u64,
    /// Safe state entered this long after the last valid command, µs of wall time.
    pub safe_state_after_us: Option<f64>,
    /// … and this many periods.
    pub safe_state_after_periods: Option<u64>,
    /// A valid command again this long after the last valid one before the outage, µs.
    pub valid_again_after_us: Option<f64>,
    /// Restarts in the window, with the launcher's reason.
    pub restarts: Vec<String>,
    /// Rows missing from the record in the window (sequence gaps).
    pub rows_lost: u64,
    /// `no effect`, `recovered`, `not recovered`, or `skipped (why)`.
    pub outcome: String,
}

/// The whole suite's result (`chaos.json`).
#[derive(Debug, Serialize)]
pub struct ChaosReport {
    /// The config run.
    pub config: String,
    /// Loop rate, Hz.
    pub rate_hz: f64,
    /// `plant.silent_periods`: the safe state's budget in periods.
    pub silent_periods: u64,
    /// The run folder the figures come from.
    pub run_dir: String,
    /// The run's outcome as `hysteron up` reported it (exit code).
    pub up_exit_code: Option<i32>,
    /// Rows lost in the whole run (`samples.lost` of summary.json).
    pub rows_lost_total: u64,
    /// Whole-run counts of the plant and the controllers.
    pub counts: RunCounts,
    /// One record per fault, in order.
    pub faults: Vec<FaultRecord>,
}

/// Run the suite; returns the exit code (0: every fault recovered or had no effect, 1: one did
/// not or the run failed); invalid arguments or config are a [`CliError`] (exit 2).
pub fn run(args: &ChaosArgs) -> Result<i32, CliError> {
    let faults = parse_faults(args.faults.as_deref())
        .map_err(|e| CliError::invalid(format!("--faults: {e}")))?;
    if !(args.gap_s.is_finite() && args.gap_s >= 1.0) {
        crate::invalid!(
            "--gap-s {}: give at least 1 s between faults so the loop recovers",
            args.gap_s
        );
    }
    let input = match &args.config {
        Some(p) => Input::File(p.clone()),
        None => Input::Embedded,
    };
    let group = format!("chaos-{}", std::process::id());
    let mut sets = args.sets.clone();
    sets.extend([
        "group.mode=realtime".to_string(),
        format!("group.name={group}"),
    ]);
    // The restart budgets decide the schedule, the schedule the run's length.
    let probe = config::load(
        &input,
        &[&sets[..], &["group.duration_s=3600".into()]].concat(),
    )?;
    let in_run: Vec<Fault> = faults.iter().copied().filter(|f| !f.own_run()).collect();
    let at = schedule(&in_run, args.gap_s, &probe.config.group);
    let duration = at.last().map_or(LEAD_S, |t| t + args.gap_s) + TAIL_S;
    sets.push(format!("group.duration_s={duration}"));
    let loaded = config::load(&input, &sets)?;
    Ok(run_suite(args, &faults, &at, &loaded, &sets)?)
}

/// The node a fault makes the launcher restart, if any.
fn restarts(f: Fault) -> Option<Role> {
    match f {
        Fault::KillController | Fault::StopController => Some(Role::Controller),
        Fault::KillEstimator | Fault::StopEstimator => Some(Role::Estimator),
        f => f
            .candidate_fault()
            .filter(|k| *k != FaultKind::Duplicate)
            .map(|_| Role::Controller),
    }
}

/// Plant time of each in-run fault: `gap_s` apart from [`LEAD_S`] on, except that a fault
/// whose node the launcher restarts waits, a gap at a time, until fewer than that node's
/// `group.restart.<node>.max` restarts of the suite fall within its `window_s` (and a second's
/// margin for the restart's own delay). The suite measures what each fault does to the loop;
/// spending the restart budget would end the run instead (a policy `hysteron up` has its own
/// tests for).
pub fn schedule(faults: &[Fault], gap_s: f64, g: &config::group::GroupConfig) -> Vec<f64> {
    let mut at: Vec<f64> = Vec::with_capacity(faults.len());
    for (i, &f) in faults.iter().enumerate() {
        let mut t = at.last().map_or(LEAD_S, |p| p + gap_s);
        if let Some(role) = restarts(f) {
            let p = match role {
                Role::Controller => &g.restart.controller,
                _ => &g.restart.estimator,
            };
            if p.max > 0 {
                let earlier: Vec<f64> = (0..i)
                    .filter(|&j| restarts(faults[j]) == Some(role))
                    .map(|j| at[j])
                    .collect();
                while earlier
                    .iter()
                    .filter(|&&e| e > t - p.window_s - 1.0)
                    .count()
                    >= p.max as usize
                {
                    t += gap_s;
                }
            }
        }
        at.push(t);
    }
    at
}

fn run_suite(
    args: &ChaosArgs,
    faults: &[Fault],
    at: &[f64],
    loaded: &config::Loaded,
    sets: &[String],
) -> Result<i32> {
    let group = &loaded.config.group.name;
    let cfg = &loaded.config;
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(&cfg.record.dir).join(format!(
            "chaos-{}",
            crate::util::utc_stamp(crate::util::unix_now())
        ))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let run_dir = out.join("run");
    let exe = std::env::current_exe().context("cannot find the hysteron binary")?;
    let (own, faults): (Vec<Fault>, Vec<Fault>) = faults.iter().partition(|f| f.own_run());
    let mut report = if faults.is_empty() {
        ChaosReport {
            config: loaded_name(args),
            rate_hz: cfg.group.rate_hz,
            silent_periods: cfg.plant.silent_periods as u64,
            run_dir: String::new(),
            up_exit_code: None,
            rows_lost_total: 0,
            counts: RunCounts::default(),
            faults: Vec::new(),
        }
    } else {
        main_run(args, &faults, at, loaded, sets, &out, &run_dir, &exe)?
    };
    // Last, each in a short run of its own: kill-launcher after record-dir-full, so a
    // launcher that is gone is the suite's very last act.
    for f in [Fault::RecordDirFull, Fault::KillLauncher] {
        if own.contains(&f) {
            let dir = out.join(f.name());
            std::fs::create_dir_all(&dir)?;
            eprintln!(
                "chaos: {} (a run of its own in {})",
                f.name(),
                dir.display()
            );
            report
                .faults
                .push(own_run_fault(f, args, sets, group, &dir, &exe));
        }
    }
    std::fs::write(
        out.join("chaos.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    std::fs::write(out.join("chaos.md"), markdown(&report))?;
    print!("{}", table(&report));
    println!("report: {}", out.join("chaos.md").display());
    let bad = report
        .faults
        .iter()
        .any(|f| f.outcome.starts_with("not recovered") || f.outcome.starts_with("not handled"));
    Ok(i32::from(
        bad || report.up_exit_code.is_some_and(|c| c != 0),
    ))
}

/// The suite's main run: one `hysteron up` with `faults` injected one after another.
#[allow(clippy::too_many_arguments)]
fn main_run(
    args: &ChaosArgs,
    faults: &[Fault],
    at: &[f64],
    loaded: &config::Loaded,
    sets: &[String],
    out: &Path,
    run_dir: &Path,
    exe: &Path,
) -> Result<ChaosReport> {
    let cfg = &loaded.config;
    let group = &cfg.group.name;
    let duration = cfg.group.duration_s;
    let mut up = Command::new(exe);
    up.arg("up");
    if let Some(p) = &args.config {
        up.arg(p);
    }
    up.arg("--out").arg(run_dir);
    for s in sets {
        up.arg("--set").arg(s);
    }
    // The estimator faults are windows of plant time, set before the run starts.
    let windows: Vec<(FaultWindow, u64, u64)> = faults
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let at = at[i];
            let seq = |t: f64| (t * cfg.group.rate_hz).round() as u64;
            Some((f.estimator_window()?, seq(at), seq(at + ESTIMATOR_FAULT_S)))
        })
        .collect();
    if !windows.is_empty() {
        up.env(ENV_ESTIMATOR_FAULT, EstimatorFault::encode(&windows));
    }
    let log = std::fs::File::create(out.join("up.log"))?;
    let mut child = up
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .context("cannot start hysteron up")?;
    eprintln!(
        "chaos: group {group}, {} faults, {duration} s at {} Hz, record in {}",
        faults.len(),
        cfg.group.rate_hz,
        run_dir.display()
    );
    let started = wait_running(group, cfg.estimator_enabled(), &mut child)?;
    let mut injected = Vec::with_capacity(faults.len());
    for (i, &fault) in faults.iter().enumerate() {
        sleep_until(started, at[i]);
        let t = started.elapsed().as_secs_f64();
        let skipped = if fault.needs_estimator() && !cfg.estimator_enabled() {
            Some("the config runs no estimator".to_string())
        } else {
            inject(fault, group, cfg, exe)
                .err()
                .map(|e| format!("{e:#}"))
        };
        eprintln!(
            "chaos: {:>6.2} s {}{}",
            t,
            fault.name(),
            skipped
                .as_deref()
                .map(|w| format!(": not injected ({w})"))
                .unwrap_or_default()
        );
        injected.push((fault, t, skipped));
    }
    let status = child.wait().context("waiting for hysteron up")?;
    analyze(
        run_dir,
        cfg,
        &loaded_name(args),
        status.code(),
        &injected,
        args.gap_s,
    )
}

/// A record with only an outcome: the figures of a fault that ran in a run of its own.
fn bare_record(fault: Fault, outcome: String) -> FaultRecord {
    FaultRecord {
        fault: fault.name(),
        injected_at_s: f64::NAN,
        lateness_p50_before_us: f64::NAN,
        lateness_max_us: f64::NAN,
        overruns: 0,
        misses: 0,
        longest_outage_periods: 0,
        skipped: 0,
        invalid_commands: 0,
        safe_state_after_us: None,
        safe_state_after_periods: None,
        valid_again_after_us: None,
        restarts: Vec::new(),
        rows_lost: 0,
        outcome,
    }
}

/// `hysteron up` of `group` into `run`, with the suite's overrides plus `extra`.
fn up_command(
    exe: &Path,
    args: &ChaosArgs,
    sets: &[String],
    run: &Path,
    extra: &[String],
) -> Command {
    let mut up = Command::new(exe);
    up.arg("up");
    if let Some(p) = &args.config {
        up.arg(p);
    }
    up.arg("--out").arg(run);
    for s in sets.iter().chain(extra) {
        up.arg("--set").arg(s);
    }
    up
}

/// A process is alive (a zombie is not: it only waits to be reaped).
fn pid_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

fn own_run_fault(
    fault: Fault,
    args: &ChaosArgs,
    sets: &[String],
    group: &str,
    dir: &Path,
    exe: &Path,
) -> FaultRecord {
    let r = match fault {
        Fault::KillLauncher => kill_launcher(args, sets, &format!("{group}-kl"), dir, exe),
        _ => record_dir_full(args, sets, &format!("{group}-full"), dir, exe),
    };
    bare_record(fault, r.unwrap_or_else(|e| format!("not handled ({e:#})")))
}

/// SIGKILL of `hysteron up`: every node gone within 2 s, then a 1 s run of the same group.
fn kill_launcher(
    args: &ChaosArgs,
    sets: &[String],
    group: &str,
    dir: &Path,
    exe: &Path,
) -> Result<String> {
    let first = [format!("group.name={group}"), "group.duration_s=30".into()];
    let log = std::fs::File::create(dir.join("up-killed.log"))?;
    let mut child = up_command(exe, args, sets, &dir.join("killed"), &first)
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .context("cannot start hysteron up")?;
    let estimator = config::load(
        &match &args.config {
            Some(p) => Input::File(p.clone()),
            None => Input::Embedded,
        },
        &[sets, &first[..]].concat(),
    )?
    .config
    .estimator_enabled();
    wait_running(group, estimator, &mut child)?;
    std::thread::sleep(Duration::from_millis(500));
    let pids: Vec<i32> = nodes(group)
        .iter()
        .filter(|n| n.role != "launcher")
        .map(|n| n.pid)
        .collect();
    let killed = Instant::now();
    child.kill().context("SIGKILL of hysteron up")?;
    let _ = child.wait();
    let gone_after = loop {
        let alive: Vec<i32> = pids.iter().copied().filter(|p| pid_alive(*p)).collect();
        if alive.is_empty() {
            break killed.elapsed();
        }
        if killed.elapsed() > Duration::from_secs(2) {
            for p in &alive {
                let _ = signal(*p, libc::SIGKILL);
            }
            return Ok(format!(
                "not recovered: nodes {alive:?} still alive 2 s after the launcher was killed"
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let next = dir.join("next");
    let o = up_command(
        exe,
        args,
        sets,
        &next,
        &[format!("group.name={group}"), "group.duration_s=1".into()],
    )
    .output()
    .context("cannot run the next hysteron up")?;
    if !o.status.success() {
        return Ok(format!(
            "not recovered: {} nodes gone {} ms after the kill, but the next up failed ({}): {}",
            pids.len(),
            gone_after.as_millis(),
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ));
    }
    let cleaned = std::fs::read_to_string(next.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .map(|v| {
            format!(
                "{} dead nodes and {} services",
                v["stale_cleanup"]["dead_nodes_removed"], v["stale_cleanup"]["services_removed"]
            )
        })
        .unwrap_or_else(|| "? (no summary)".into());
    Ok(format!(
        "recovered: all {} nodes gone {} ms after the kill; the next 1 s up of the group succeeded and cleaned {cleaned}",
        pids.len(),
        gone_after.as_millis()
    ))
}

/// The run folder on a 256 KiB tmpfs: `up` must fail naming the file, rows before readable.
fn record_dir_full(
    args: &ChaosArgs,
    sets: &[String],
    group: &str,
    dir: &Path,
    exe: &Path,
) -> Result<String> {
    let mnt = dir.join("tmpfs");
    std::fs::create_dir_all(&mnt)?;
    let m = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
        .arg(&mnt)
        .output();
    match m {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            return Ok(format!(
                "skipped (cannot mount a tmpfs here: {})",
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
        Err(e) => return Ok(format!("skipped (cannot run mount: {e})")),
    }
    let run = mnt.join("run");
    let o = up_command(
        exe,
        args,
        sets,
        &run,
        &[format!("group.name={group}"), "group.duration_s=20".into()],
    )
    .output();
    let verdict = (|| -> Result<String> {
        let o = o.context("cannot run hysteron up")?;
        let err = String::from_utf8_lossy(&o.stderr);
        let line = err
            .lines()
            .find(|l| l.contains("trace.csv"))
            .unwrap_or("")
            .trim()
            .to_string();
        let rows = read_trace(&run.join("trace.csv")).map(|r| r.len());
        let orphans = nodes(group).len();
        Ok(match (o.status.code(), rows) {
            (Some(c), Ok(n)) if c != 0 && !line.is_empty() && orphans == 0 => format!(
                "handled: exit {c}, {n} rows readable, error: {}",
                line.chars().take(160).collect::<String>()
            ),
            (c, rows) => format!(
                "not handled: exit {c:?}, rows {:?}, {orphans} nodes left, stderr: {}",
                rows.map_err(|e| e.to_string()),
                err.trim()
            ),
        })
    })();
    let _ = Command::new("umount").arg(&mnt).status();
    verdict
}

fn loaded_name(args: &ChaosArgs) -> String {
    args.config
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| "configs/default.toml (embedded)".into())
}

fn sleep_until(started: Instant, at_s: f64) {
    let now = started.elapsed().as_secs_f64();
    if at_s > now {
        std::thread::sleep(Duration::from_secs_f64(at_s - now));
    }
}

/// Waits until every node of the group is listed; the returned instant is then (within the
/// poll interval and the START hand-shake) the plant's time zero.
fn wait_running(group: &str, estimator: bool, child: &mut Child) -> Result<Instant> {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(s) = child.try_wait()? {
            bail!("hysteron up ended before the group ran ({s}); see up.log in the report folder");
        }
        let want = if estimator { 3 } else { 2 };
        let live = nodes(group).iter().filter(|n| n.role != "launcher").count();
        if live >= want {
            return Ok(Instant::now());
        }
        if Instant::now() > until {
            bail!("group {group} did not start within 30 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn nodes(group: &str) -> Vec<transport::NodeEntry> {
    transport::list_nodes()
        .unwrap_or_default()
        .into_iter()
        .filter(|n| n.group == group && n.alive)
        .collect()
}

/// The pid of the newest live instance of `role`.
fn pid_of(group: &str, role: &str) -> Result<i32> {
    nodes(group)
        .into_iter()
        .filter(|n| n.role == role)
        .max_by_key(|n| n.instance)
        .map(|n| n.pid)
        .with_context(|| format!("no live {role} in group {group}"))
}

fn signal(pid: i32, sig: libc::c_int) -> Result<()> {
    // SAFETY: kill(2) with a pid read from iceoryx2's node list.
    if unsafe { libc::kill(pid, sig) } != 0 {
        bail!("kill({pid}, {sig}): {}", std::io::Error::last_os_error());
    }
    Ok(())
}

fn stop_for(pid: i32, seconds: f64) -> Result<()> {
    signal(pid, libc::SIGSTOP)?;
    std::thread::sleep(Duration::from_secs_f64(seconds));
    // The watchdog may have killed it meanwhile: then there is nothing to continue.
    let _ = signal(pid, libc::SIGCONT);
    Ok(())
}

fn inject(fault: Fault, group: &str, cfg: &config::RunConfig, exe: &Path) -> Result<()> {
    match fault {
        Fault::KillLauncher | Fault::RecordDirFull => {
            bail!("{} runs in a group of its own", fault.name())
        }
        Fault::KillController => signal(pid_of(group, "controller")?, libc::SIGKILL),
        Fault::StopController => stop_for(pid_of(group, "controller")?, STOP_S),
        Fault::KillEstimator => signal(pid_of(group, "estimator")?, libc::SIGKILL),
        Fault::StopEstimator => stop_for(pid_of(group, "estimator")?, STOP_S),
        Fault::StopPlant => stop_for(pid_of(group, "plant")?, PLANT_STOP_S),
        Fault::HogControllerCore => {
            let core = cfg.group.cores.controller.core();
            let hog = std::thread::spawn(move || {
                if let Some(c) = core {
                    hysteron_base::rt::pin_to_core(c);
                }
                let end = Instant::now() + Duration::from_secs_f64(HOG_S);
                while Instant::now() < end {
                    std::hint::spin_loop();
                }
            });
            hog.join()
                .map_err(|_| anyhow::anyhow!("the hog thread panicked"))
        }
        Fault::NanController
        | Fault::StallController
        | Fault::LateController
        | Fault::InfController
        | Fault::StaleController
        | Fault::DuplicateController => {
            // A candidate of the running kind that turns faulty once it drives alone: after
            // its warm-up and confirmation (a few hundred periods), plus a margin.
            let kind = fault.candidate_fault().expect("a candidate fault");
            let after = swap_budget_periods(cfg) + 200;
            swap(exe, group, cfg, &CandidateFault::new(kind, after).encode())
        }
        Fault::FloodEstimator | Fault::BadCoefficientsEstimator => {
            // Its window was set when the run started: the estimator must be there for it.
            pid_of(group, "estimator").map(|_| ())
        }
        Fault::KillDuringSwap => {
            let mut swap = Command::new(exe)
                .args(["swap", "--group", group, "--controller"])
                .arg(cfg.controller.kind.name())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .context("cannot start hysteron swap")?;
            let until = Instant::now() + Duration::from_secs(10);
            let candidate = loop {
                let controllers: Vec<_> = nodes(group)
                    .into_iter()
                    .filter(|n| n.role == "controller")
                    .collect();
                if controllers.len() >= 2 {
                    break controllers.into_iter().max_by_key(|n| n.instance);
                }
                if Instant::now() > until || swap.try_wait()?.is_some() {
                    break None;
                }
                std::thread::sleep(Duration::from_millis(2));
            };
            let Some(c) = candidate else {
                let _ = swap.kill();
                bail!("the swap's candidate never appeared");
            };
            // Mid-handover: the candidate has connected and is warming up.
            std::thread::sleep(Duration::from_millis(50));
            signal(c.pid, libc::SIGKILL)?;
            let _ = swap.wait();
            Ok(())
        }
    }
}

/// Warm-up plus confirmation periods of a live swap of the running kind with default options.
fn swap_budget_periods(cfg: &config::RunConfig) -> u64 {
    crate::swap::config::SwapSpec::live(cfg.controller.kind).budget_periods(cfg.controller.kind)
}

fn swap(exe: &Path, group: &str, cfg: &config::RunConfig, fault: &str) -> Result<()> {
    let status = Command::new(exe)
        .args(["swap", "--group", group, "--controller"])
        .arg(cfg.controller.kind.name())
        .arg("--fault")
        .arg(fault)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .context("cannot run hysteron swap")?;
    if !status.success() {
        bail!("the faulty candidate was not swapped in ({status})");
    }
    Ok(())
}

fn read_trace(path: &Path) -> Result<Vec<TimedRow>> {
    let rows = crate::record::whole_rows(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    Ok(rows.iter().map(|r| r.timed()).collect())
}

#[derive(serde::Deserialize)]
struct SummaryView {
    #[serde(default)]
    restarts: Vec<RestartView>,
    samples: SamplesView,
    deadline: DeadlineView,
}

#[derive(serde::Deserialize)]
struct DeadlineView {
    late_commands: u64,
}

/// The run's counts: the plant's from the summary, the controllers' and estimators' from every
/// node report in `run_dir/nodes/` (a killed instance wrote none).
fn run_counts(run_dir: &Path, summary: &SummaryView, watchdog_periods: u64) -> RunCounts {
    let mut c = RunCounts {
        late_commands: summary.deadline.late_commands,
        watchdog_periods,
        ..RunCounts::default()
    };
    let Ok(dir) = std::fs::read_dir(run_dir.join("nodes")) else {
        return c;
    };
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(instance) = name
            .strip_suffix(".json")
            .and_then(|n| n.rsplit_once('-'))
            .and_then(|(_, i)| i.parse().ok())
        else {
            continue;
        };
        let role = if name.starts_with("controller-") {
            Role::Controller
        } else if name.starts_with("estimator-") {
            Role::Estimator
        } else {
            continue;
        };
        match NodeReports::read(run_dir, role, instance) {
            Some(NodeReports::Controller(r)) => {
                c.updates_dropped += r.counters.parameter_updates_dropped;
                c.updates_rejected += r.counters.parameter_updates_rejected;
                c.updates_applied += r.counters.parameter_updates_applied;
            }
            Some(NodeReports::Estimator(r)) => c.updates_injected += r.counters.updates_injected,
            _ => {}
        }
    }
    c
}

#[derive(serde::Deserialize)]
struct RestartView {
    at_seq: u64,
    node: String,
    reason: String,
}

#[derive(serde::Deserialize)]
struct SamplesView {
    lost: u64,
}

fn analyze(
    run_dir: &Path,
    cfg: &config::RunConfig,
    config_name: &str,
    up_exit_code: Option<i32>,
    injected: &[(Fault, f64, Option<String>)],
    gap_s: f64,
) -> Result<ChaosReport> {
    let rows = read_trace(&run_dir.join("trace.csv"))?;
    let summary: SummaryView = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join("summary.json"))
            .context("the run wrote no summary.json")?,
    )
    .context("summary.json")?;
    let counts = run_counts(run_dir, &summary, cfg.group.watchdog_periods);
    let rate = cfg.group.rate_hz;
    let clock = RowClock::new(rate, cfg.group.command_window);
    let mut faults = Vec::with_capacity(injected.len());
    for (i, (fault, at_s, skipped)) in injected.iter().enumerate() {
        let seq_at = |t: f64| ((t - WINDOW_MARGIN_S).max(0.0) * rate) as u64;
        let from = seq_at(*at_s);
        let to = injected
            .get(i + 1)
            .map(|(_, t, _)| seq_at(*t))
            .unwrap_or(seq_at(at_s + gap_s));
        let before: Vec<f64> = rows
            .iter()
            .filter(|r| r.seq + rate as u64 >= from && r.seq < from)
            .map(|r| r.wake_late_us)
            .collect();
        let lo = rows.partition_point(|r| r.seq < from);
        let hi = rows.partition_point(|r| r.seq < to);
        let w = &rows[lo..hi];
        let mut rec = FaultRecord {
            fault: fault.name(),
            injected_at_s: *at_s,
            lateness_p50_before_us: median(before),
            lateness_max_us: w.iter().map(|r| r.wake_late_us).fold(0.0, f64::max),
            overruns: w
                .iter()
                .filter(|r| r.flags & trace_flags::OVERRUN != 0)
                .count() as u64,
            misses: w.iter().filter(|r| r.missed).count() as u64,
            longest_outage_periods: longest_run(w, |r| r.missed),
            skipped: w
                .iter()
                .filter(|r| r.flags & trace_flags::SKIPPED != 0)
                .count() as u64,
            invalid_commands: w
                .iter()
                .filter(|r| r.flags & trace_flags::INVALID_COMMAND != 0)
                .count() as u64,
            safe_state_after_us: None,
            safe_state_after_periods: None,
            valid_again_after_us: None,
            restarts: summary
                .restarts
                .iter()
                .filter(|r| r.at_seq >= from && r.at_seq < to)
                .map(|r| format!("{}: {}", r.node, r.reason))
                .collect(),
            rows_lost: w
                .windows(2)
                .map(|p| p[1].seq.saturating_sub(p[0].seq + 1))
                .sum(),
            outcome: String::new(),
        };
        if let Some(why) = skipped {
            rec.outcome = format!("skipped ({why})");
            faults.push(rec);
            continue;
        }
        // The outage: the run of missed periods that put the plant in its safe state (or, when
        // it never got there, the longest run of misses), and the valid command before it.
        let outage = outage(w);
        if let Some((first_miss, end)) = outage {
            if let Some(lv) = rowtime::last_valid_before(rows.as_slice(), lo + first_miss) {
                if let Some(s) = w[first_miss..end].iter().find(|r| r.safe) {
                    let span = clock.to_safe_state(lv, s);
                    rec.safe_state_after_us = span.us;
                    rec.safe_state_after_periods = Some(span.periods);
                }
                if let Some(v) = w.get(end) {
                    rec.valid_again_after_us = clock.between_commands(lv, v).us;
                }
            }
            rec.outcome = if rec.valid_again_after_us.is_some() {
                "recovered".into()
            } else {
                "not recovered".into()
            };
        } else {
            rec.outcome = "no effect".into();
        }
        match fault.handled(&rec, &counts) {
            Some(Ok(())) => rec.outcome.push_str(", handled"),
            Some(Err(why)) => rec.outcome = format!("not handled ({}: {why})", rec.outcome),
            None => {}
        }
        faults.push(rec);
    }
    Ok(ChaosReport {
        config: config_name.to_string(),
        rate_hz: rate,
        silent_periods: cfg.plant.silent_periods as u64,
        run_dir: run_dir.display().to_string(),
        up_exit_code,
        rows_lost_total: summary.samples.lost,
        counts,
        faults,
    })
}

/// The outage of a window, as `[first, end)` indices of its missed rows: the first run of
/// misses that reaches the safe state, else the longest run; `None` without a miss.
fn outage(w: &[TimedRow]) -> Option<(usize, usize)> {
    let mut longest: Option<(usize, usize)> = None;
    let mut i = 0;
    while i < w.len() {
        if !w[i].missed {
            i += 1;
            continue;
        }
        let start = i;
        while i < w.len() && w[i].missed {
            i += 1;
        }
        if w[start..i].iter().any(|r| r.safe) {
            return Some((start, i));
        }
        if longest.is_none_or(|(a, b)| i - start > b - a) {
            longest = Some((start, i));
        }
    }
    longest
}

/// The longest run of rows with `p`.
fn longest_run(w: &[TimedRow], p: impl Fn(&TimedRow) -> bool) -> u64 {
    let (mut best, mut cur) = (0, 0);
    for r in w {
        cur = if p(r) { cur + 1 } else { 0 };
        best = best.max(cur);
    }
    best
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.0}")).unwrap_or_else(|| "–".into())
}

fn table(r: &ChaosReport) -> String {
    let mut s = "| fault | lateness p50 before µs | lateness max µs | misses | skipped | safe state after µs (periods) | valid again after µs | restarts | rows lost | outcome |\n|---|---|---|---|---|---|---|---|---|---|\n"
        .to_string();
    for f in &r.faults {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} ({}) | {} | {} | {} | {} |\n",
            f.fault,
            opt(finite(f.lateness_p50_before_us)),
            opt(finite(f.lateness_max_us)),
            f.misses,
            f.skipped,
            opt(f.safe_state_after_us),
            f.safe_state_after_periods
                .map(|p| p.to_string())
                .unwrap_or_else(|| "–".into()),
            opt(f.valid_again_after_us),
            if f.restarts.is_empty() {
                "0".to_string()
            } else {
                f.restarts.join("; ")
            },
            f.rows_lost,
            f.outcome
        ));
    }
    s
}

fn markdown(r: &ChaosReport) -> String {
    format!(
        "# hysteron chaos\n\nConfig {}, realtime at {} Hz; safe state budget \
         `plant.silent_periods` = {} periods. Run record: `{}` (`hysteron up` exit code {}), \
         rows lost in the whole run: {}. Whole run: {} late commands at the plant; \
         estimator updates at the controllers {} applied, {} dropped (queue full), {} rejected; \
         {} injected by estimator faults.\n\nWall-clock figures are taken from the plant's own \
         record: a period starts `k·T + wake_late` after the grid origin, a command is taken \
         `latency` later, a miss is decided when the command window closes.\n\n{}",
        r.config,
        r.rate_hz,
        r.silent_periods,
        r.run_dir,
        r.up_exit_code
            .map(|c| c.to_string())
            .unwrap_or_else(|| "none (killed)".into()),
        r.rows_lost_total,
        r.counts.late_commands,
        r.counts.updates_applied,
        r.counts.updates_dropped,
        r.counts.updates_rejected,
        r.counts.updates_injected,
        table(r)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse_by_name_and_refuse_unknown_ones() {
        assert_eq!(parse_faults(None).unwrap().len(), Fault::ALL.len());
        assert_eq!(
            parse_faults(Some("kill-controller, stop-plant")).unwrap(),
            vec![Fault::KillController, Fault::StopPlant]
        );
        let e = parse_faults(Some("kill-everything")).unwrap_err();
        assert!(
            e.contains("kill-everything") && e.contains("stop-controller"),
            "{e}"
        );
    }

    fn row(seq: u64, missed: bool, safe: bool) -> TimedRow {
        TimedRow {
            seq,
            controller_id: 1,
            latency_us: 10.0,
            missed,
            safe,
            wake_late_us: 5.0,
            flags: 0,
        }
    }

    #[test]
    fn the_outage_is_the_run_of_misses_that_reached_the_safe_state() {
        let rows = [
            row(0, false, false),
            row(1, true, false), // a stray miss
            row(2, false, false),
            row(3, true, false),
            row(4, true, true),
            row(5, true, true),
            row(6, false, false),
        ];
        assert_eq!(outage(&rows), Some((3, 6)));
        let rows = [
            row(0, true, false),
            row(1, false, false),
            row(2, true, false),
            row(3, true, false),
        ];
        assert_eq!(
            outage(&rows),
            Some((2, 4)),
            "the longest run when none is safe"
        );
        let rows = [row(0, false, false)];
        assert_eq!(outage(&rows), None);
    }

    #[test]
    fn handled_needs_the_counts_and_no_restart_or_long_outage() {
        let run = RunCounts {
            late_commands: 5,
            updates_dropped: 7,
            updates_rejected: 0,
            watchdog_periods: 100,
            ..RunCounts::default()
        };
        let mut r = bare_record(Fault::FloodEstimator, "no effect".into());
        assert_eq!(Fault::FloodEstimator.handled(&r, &run), Some(Ok(())));
        let e = Fault::BadCoefficientsEstimator.handled(&r, &run).unwrap();
        assert!(e.unwrap_err().contains("no rejected update"));
        r.longest_outage_periods = 50;
        assert!(Fault::DuplicateController
            .handled(&r, &run)
            .unwrap()
            .unwrap_err()
            .contains("outage of 50"));
        r.longest_outage_periods = 3;
        r.restarts = vec!["estimator: hung".into()];
        assert!(Fault::FloodEstimator.handled(&r, &run).unwrap().is_err());
        // a faulty controller must have been recovered from, with the plant's counts
        let mut r = bare_record(Fault::LateController, "recovered".into());
        assert_eq!(Fault::LateController.handled(&r, &run), Some(Ok(())));
        assert!(Fault::InfController.handled(&r, &run).unwrap().is_err());
        r.invalid_commands = 3;
        assert_eq!(Fault::InfController.handled(&r, &run), Some(Ok(())));
        r.outcome = "not recovered".into();
        assert!(Fault::StaleController.handled(&r, &run).unwrap().is_err());
        assert_eq!(Fault::NanController.handled(&r, &run), None);
    }

    #[test]
    fn the_schedule_keeps_each_nodes_restarts_within_its_budget() {
        let g = config::load(&Input::Embedded, &[]).unwrap().config.group;
        assert_eq!(
            (g.restart.controller.max, g.restart.controller.window_s),
            (3, 10.0)
        );
        let all: Vec<Fault> = Fault::ALL.into_iter().filter(|f| !f.own_run()).collect();
        let at = schedule(&all, 3.0, &g);
        assert_eq!(at[0], LEAD_S);
        assert_eq!(
            at.last(),
            Some(&(LEAD_S + 3.0 * (all.len() - 1) as f64)),
            "the suite's order needs no delay"
        );
        assert!(at.windows(2).all(|w| w[1] - w[0] >= 3.0));
        for role in [Role::Controller, Role::Estimator] {
            let t: Vec<f64> = all
                .iter()
                .zip(&at)
                .filter(|(f, _)| restarts(**f) == Some(role))
                .map(|(_, &t)| t)
                .collect();
            // any max + 1 of them span more than the window (and the margin)
            assert!(t.windows(4).all(|w| w[3] - w[0] > 11.0), "{role:?}: {t:?}");
        }
        // faults that restart nothing keep the plain gap
        let calm = [
            Fault::StopPlant,
            Fault::FloodEstimator,
            Fault::DuplicateController,
        ];
        assert_eq!(schedule(&calm, 3.0, &g), vec![2.0, 5.0, 8.0]);
    }

    #[test]
    fn median_ignores_non_finite() {
        assert_eq!(median(vec![3.0, f64::NAN, 1.0, 2.0]), 2.0);
        assert!(median(vec![]).is_nan());
    }
}
