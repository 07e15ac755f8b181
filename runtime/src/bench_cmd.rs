//! `hysteron bench`: the latency harness. In one run, on the cores the config gives
//! the plant and the controller, it measures
//! 1. **compute** — one inversion-plus-control step of the real L1 controller for each
//!    quadrature size, kernel and inverse, pinned on the controller's core while a plant process
//!    steps the real simulator on the other, then, under the same load, the machine's stalls on
//!    that core (oslat's spinning clock reads), which put a floor under the rows' p99.9;
//! 2. **baselines** — the absolute-deadline timer loop (cyclictest's measurement) and the raw
//!    iceoryx2 ping-pong between two processes (event, busy-poll and the runtime's hybrid
//!    wake-up), back to back and paced at each rate;
//! 3. **loop** — `hysteron up` at each rate across the real plant, controller and estimator
//!    processes, with their CPU use from `/proc`;
//!
//! then writes `bench.json`, `bench.md`, PNG plots and one `.hgrm` per distribution, and exits
//! 1 when the verdict fails at any rate (the reason is printed).
//!
//! The two-process pieces need a second process: `hysteron bench-peer` (hidden) is the
//! ping-pong responder or the plant load, started from [`std::env::current_exe`].
//!
//! ```no_run
//! use clap::Parser;
//! #[derive(Parser)]
//! struct Cli { #[command(flatten)] bench: runtime::bench_cmd::BenchArgs }
//! let cli = Cli::parse_from(["hysteron", "--rate", "1000", "--duration", "1"]);
//! let code = runtime::bench_cmd::run(&cli.bench).unwrap();
//! std::process::exit(code);
//! ```

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use bench::compute::{self, ComputeRun};
use bench::cpu::TreeSampler;
use bench::ipc::{self, PingPongConfig, PingPongResult, WakeMode};
use bench::machine::MachineInfo;
use bench::report::{
    self, loop_label, BenchResults, ComputeResult, LoopOutcome, LoopResult, MachineStalls,
    PlantStepResult,
};
use bench::stalls::{self, StallConfig};
use bench::timer::{self, TimerConfig};
use bench::verdict::{self, VerdictInputs};

use crate::config::group::{WakeKind, WakeTime};
use crate::config::{self, RunConfig};
use crate::summary::NodeReports;
use crate::transport::Role;
use crate::wake::auto;

/// Seconds per part and rate by default: enough for p99.9 at 1 kHz (3000 periods), short
/// enough for a quick look (the whole run takes about a minute).
pub const DEFAULT_DURATION_S: f64 = 3.0;
/// Seconds per part and rate with `--long`.
pub const LONG_DURATION_S: f64 = 60.0;
pub const DEFAULT_COMPUTE_SAMPLES: usize = 20_000;
pub const LONG_COMPUTE_SAMPLES: usize = 500_000;
pub const DEFAULT_RATES_HZ: [f64; 2] = [1000.0, 10_000.0];
/// Longest the stall probe spins, s: at this machine's rates 3 s hold about a hundred gaps
/// above 100 µs and thousands above 1 µs, enough for the floors of the compute rows.
const STALLS_MAX_S: f64 = 3.0;
/// The back-to-back ping-pong collects hundreds of thousands of round trips per second; more
/// than 2 s adds nothing.
const BACK_TO_BACK_MAX_S: f64 = 2.0;

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Run config whose plant, controller, cores and wake-up are measured (default: the
    /// embedded configs/default.toml).
    #[arg(long, value_name = "CONFIG")]
    pub config: Option<PathBuf>,
    /// Loop rate to measure, Hz; repeat for several (default: 1000 and 10000).
    #[arg(long = "rate", value_name = "HZ")]
    pub rates: Vec<f64>,
    /// Seconds per part and rate (default 3; 60 with --long).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Report folder (default: runs/bench-<UTC timestamp>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Soak preset: 60 s per part and rate, 500000 compute samples per variant.
    #[arg(long)]
    pub long: bool,
    /// Timed steps per compute variant (default 20000; 500000 with --long).
    #[arg(long, value_name = "N")]
    pub compute_samples: Option<usize>,
    /// Override a config key by its dotted path, as for `hysteron up` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerRole {
    /// Answer ping-pong samples (the IPC baseline's second process).
    PingPong,
    /// Step the real plant simulator at a rate (the other core's load while compute is timed).
    PlantLoad,
}

/// The hidden `hysteron bench-peer`: the second process of the two-process measurements.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchPeerArgs {
    #[arg(long, value_enum)]
    pub role: PeerRole,
    /// Ping-pong: the service tag the initiator opened.
    #[arg(long, default_value = "")]
    pub tag: String,
    /// Ping-pong: event | poll | hybrid.
    #[arg(long, default_value = "event")]
    pub mode: String,
    #[arg(long, default_value_t = 30.0)]
    pub lead_us: f64,
    #[arg(long, default_value_t = 100.0)]
    pub spin_us: f64,
    /// Ping-pong: the initiator's pacing (absent: back to back). Plant load: its rate.
    #[arg(long)]
    pub rate: Option<f64>,
    #[arg(long)]
    pub core: Option<usize>,
    #[arg(long)]
    pub fifo: bool,
    #[arg(long)]
    pub mlockall: bool,
    /// Plant load: the `[plant]` table as JSON.
    #[arg(long)]
    pub plant: Option<PathBuf>,
    /// Longest the peer lives, s (it also ends when the bench stops it or goes away).
    #[arg(long, default_value_t = 600.0)]
    pub duration: f64,
}

/// What the run will do, resolved from the arguments.
#[derive(Debug, Clone)]
struct Plan {
    rates: Vec<f64>,
    duration_s: f64,
    compute_samples: usize,
    out: PathBuf,
    plant_core: Option<usize>,
    controller_core: Option<usize>,
    fifo: bool,
    mlockall: bool,
    /// The ping-pong baseline's wake-up; for the loop, the configured numbers (an `auto`
    /// lead or spin: the controller's start value, which the loop sizes itself).
    wake: WakeMode,
    wake_kind: WakeKind,
    /// `group.wake.lead_us` / `spin_us` as configured (`auto` ones are not passed on).
    wake_times: (WakeTime, WakeTime),
    /// `group.command_window`: the fraction of the period the plant waits for the command.
    command_window: f64,
    exe: PathBuf,
}

fn say(msg: impl AsRef<str>) {
    eprintln!("bench: {}", msg.as_ref());
}

pub fn run(args: &BenchArgs) -> Result<i32> {
    let loaded = match config::load_path(args.config.as_deref(), &args.sets) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("{e}");
            return Ok(2);
        }
    };
    let cfg = &loaded.config;
    let rates = if args.rates.is_empty() {
        DEFAULT_RATES_HZ.to_vec()
    } else {
        args.rates.clone()
    };
    for r in &rates {
        if !(r.is_finite() && *r > 0.0 && *r <= 100_000.0) {
            eprintln!(
                "invalid --rate {r}: give a rate in Hz, 0 < rate <= 100000 (e.g. --rate 1000)"
            );
            return Ok(2);
        }
    }
    let duration_s = args.duration.unwrap_or(if args.long {
        LONG_DURATION_S
    } else {
        DEFAULT_DURATION_S
    });
    if !(duration_s.is_finite() && duration_s > 0.0) {
        eprintln!("invalid --duration {duration_s}: give seconds > 0 (e.g. --duration 3)");
        return Ok(2);
    }
    let compute_samples = args.compute_samples.unwrap_or(if args.long {
        LONG_COMPUTE_SAMPLES
    } else {
        DEFAULT_COMPUTE_SAMPLES
    });
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "bench-{}",
            crate::util::utc_stamp(crate::util::unix_now())
        ))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let wake_cfg = cfg.group.wake;
    let plan = Plan {
        rates,
        duration_s,
        compute_samples: compute_samples.max(1),
        out,
        plant_core: cfg.group.cores.plant.core(),
        controller_core: cfg.group.cores.controller.core(),
        fifo: cfg.group.scheduling.fifo_priority > 0,
        mlockall: cfg.group.scheduling.mlockall,
        wake: match wake_cfg.strategy {
            WakeKind::Event => WakeMode::Event,
            WakeKind::Busy => WakeMode::Poll,
            WakeKind::Hybrid => WakeMode::Hybrid {
                lead_ns: wake_cfg
                    .lead_us
                    .fixed_ns()
                    .unwrap_or((auto::START_LEAD_US * 1e3) as u64),
                spin_ns: wake_cfg
                    .spin_us
                    .fixed_ns()
                    .unwrap_or((auto::PLAIN_SPIN_US * 1e3) as u64),
            },
        },
        wake_kind: wake_cfg.strategy,
        wake_times: (wake_cfg.lead_us, wake_cfg.spin_us),
        command_window: cfg.group.command_window,
        exe: std::env::current_exe().context("finding the hysteron executable")?,
    };

    let locked = plan.mlockall && hysteron_base::rt::try_mlockall();
    // The timer baseline and the IPC ping-pong run under the same idle-state bound as the
    // loops (each `hysteron up` holds its own), so the baseline stays a fair cyclictest.
    let (_idle_hold, idle) = crate::launcher::hold_idle_states(&cfg.group);
    let mut results = BenchResults::empty(&command_line());
    results.config = match &args.config {
        Some(p) => p.display().to_string(),
        None => "configs/default.toml (embedded)".into(),
    };
    if !args.sets.is_empty() {
        results.config += &format!(" with --set {}", args.sets.join(" --set "));
    }
    results.duration_s = plan.duration_s;
    results.command_window = plan.command_window;
    say(format!(
        "rates {:?} Hz, {} s per part, {} compute samples per variant, report in {}",
        plan.rates,
        plan.duration_s,
        plan.compute_samples,
        plan.out.display()
    ));

    measure_compute(cfg, &plan, &mut results);
    measure_timers(&plan, &mut results);
    measure_ipc(&plan, &mut results);
    measure_loops(args, cfg, &plan, &mut results);

    let fifo_took = results.timers.iter().any(|t| t.rt.sched_fifo);
    results.machine = MachineInfo::probe(fifo_took, locked);
    if plan.fifo && !fifo_took {
        results.warnings.push(
            "SCHED_FIFO was requested but not granted (run as root or give CAP_SYS_NICE): every figure is at normal priority".into(),
        );
    }
    if let Some(why) = idle.refused {
        results.warnings.push(why);
    }
    if plan.mlockall && !locked {
        results
            .warnings
            .push("mlockall was requested but did not take effect (RLIMIT_MEMLOCK)".into());
    }
    judge(&plan, &mut results);

    let written = report::write_all(&results, &plan.out)?;
    print_summary(&results, &written);
    Ok(if results.verdicts.iter().all(|v| v.pass) {
        0
    } else {
        1
    })
}

fn command_line() -> String {
    let mut args: Vec<String> = std::env::args().collect();
    if let Some(first) = args.first_mut() {
        if let Some(name) = Path::new(first.as_str()).file_name() {
            *first = name.to_string_lossy().into_owned();
        }
    }
    args.join(" ")
}

// ---------------------------------------------------------------------------------------------
// compute

fn measure_compute(cfg: &RunConfig, plan: &Plan, results: &mut BenchResults) {
    let variants = match compute::variants(&cfg.controller, cfg.plant.actuator.as_ref()) {
        Ok(v) => v,
        Err(e) => {
            results
                .warnings
                .push(format!("compute not measured: {e:#}"));
            return;
        }
    };
    let rate = plan.rates[0];
    // The plant process on the other core, stepping the real simulator at the first rate.
    let load = start_plant_load(cfg, plan, rate);
    if let Err(e) = &load {
        results.warnings.push(format!(
            "compute timed without the plant load on the other core: {e:#}"
        ));
    }
    let run = plan.compute_run(rate, plan.controller_core);
    for v in &variants {
        match compute::time_variant(v, &cfg.plant, &cfg.reference, &run) {
            Ok(step) => {
                let s = step.summary();
                say(format!(
                    "compute {:<44} p50 {:>8.2} µs  p99.9 {:>8.2} µs  max {:>8.1} µs  (n {})",
                    v.name, s.p50, s.p999, s.max, s.n
                ));
                results.compute.push(ComputeResult {
                    name: v.name.clone(),
                    quadrature: v.quadrature.clone(),
                    kernel: v.kernel.clone(),
                    inverse: v.inverse.clone(),
                    step,
                    configured: v.configured,
                    core: plan.controller_core,
                    plant_load: load.is_ok(),
                });
            }
            Err(e) => results
                .warnings
                .push(format!("compute `{}` not measured: {e:#}", v.name)),
        }
    }
    measure_stalls(plan, load.is_ok(), results);
    if let Ok(child) = load {
        // It would run for its whole --duration: stop it now.
        stop_child(child, Duration::ZERO);
    }
    measure_plant_steps(cfg, plan, results);
}

/// The machine's stalls on the controller's core, under the compute rows' conditions (pinned,
/// the same policy, the plant load still running on the other core): the floor under their
/// tails. Once per bench, for the bench's duration up to [`STALLS_MAX_S`].
fn measure_stalls(plan: &Plan, plant_load: bool, results: &mut BenchResults) {
    let probe = stalls::run_stall_probe(&StallConfig {
        duration_s: plan.duration_s.min(STALLS_MAX_S),
        core: plan.controller_core,
        fifo: plan.fifo,
    });
    let g = probe.gaps.summary();
    say(format!(
        "machine stalls over {:.2} s spun: > 1 µs {:.0}/s, > 10 µs {:.0}/s, > 100 µs {:.0}/s; gap p50 {:.1} µs p99 {:.1} µs max {:.0} µs",
        probe.spun_s(),
        probe.rate_above_per_s(1_000),
        probe.rate_above_per_s(10_000),
        probe.rate_above_per_s(100_000),
        g.p50,
        g.p99,
        g.max
    ));
    results.stalls = Some(MachineStalls { probe, plant_load });
}

/// The plant's own work per period at each rate, on the plant's core with nothing else
/// running: judged against what the command window leaves of the period.
fn measure_plant_steps(cfg: &RunConfig, plan: &Plan, results: &mut BenchResults) {
    for &rate in &plan.rates {
        let run = plan.compute_run(rate, plan.plant_core);
        match compute::time_plant_step(&cfg.plant, &run) {
            Ok(step) => {
                let s = step.summary();
                let budget_us = (1.0 - plan.command_window) * 1e6 / rate;
                say(format!(
                    "plant step at {rate} Hz ({}): p50 {:.2} µs  p99.9 {:.2} µs  max {:.1} µs, budget {budget_us:.1} µs",
                    compute::plant_step_name(&cfg.plant),
                    s.p50,
                    s.p999,
                    s.max
                ));
                results.plant_steps.push(PlantStepResult {
                    rate_hz: rate,
                    name: compute::plant_step_name(&cfg.plant),
                    step,
                    budget_us,
                    core: plan.plant_core,
                });
            }
            Err(e) => results
                .warnings
                .push(format!("plant step at {rate} Hz not measured: {e:#}")),
        }
    }
}

fn start_plant_load(cfg: &RunConfig, plan: &Plan, rate: f64) -> Result<Child> {
    let plant_json = plan.out.join("bench-plant.json");
    std::fs::write(&plant_json, serde_json::to_string_pretty(&cfg.plant)?)
        .with_context(|| format!("writing {}", plant_json.display()))?;
    let mut cmd = Command::new(&plan.exe);
    cmd.arg("bench-peer")
        .args(["--role", "plant-load", "--rate", &rate.to_string()])
        .arg("--plant")
        .arg(&plant_json);
    if let Some(c) = plan.plant_core {
        cmd.args(["--core", &c.to_string()]);
    }
    if plan.fifo {
        cmd.arg("--fifo");
    }
    if plan.mlockall {
        cmd.arg("--mlockall");
    }
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .context("starting `hysteron bench-peer --role plant-load`")?;
    // Let it build its plant and reach its first period before the first timed step.
    std::thread::sleep(Duration::from_millis(200));
    if let Some(status) = child.try_wait()? {
        return Err(anyhow!("the plant load exited at once ({status})"));
    }
    Ok(child)
}

// ---------------------------------------------------------------------------------------------
// baselines

fn measure_timers(plan: &Plan, results: &mut BenchResults) {
    for &rate in &plan.rates {
        let t = timer::run_timer_loop(&TimerConfig {
            rate_hz: rate,
            duration_s: plan.duration_s,
            core: plan.plant_core,
            fifo: plan.fifo,
        });
        let s = t.wake_latency.summary();
        say(format!(
            "timer {rate} Hz: wake p50 {:.1} µs p99.9 {:.1} µs max {:.0} µs, {} overruns of {}",
            s.p50, s.p999, s.max, t.overruns, t.cycles
        ));
        results.timers.push(t);
    }
}

fn measure_ipc(plan: &Plan, results: &mut BenchResults) {
    let b2b = plan.duration_s.min(BACK_TO_BACK_MAX_S);
    for mode in [WakeMode::Event, WakeMode::Poll] {
        match ping_pong(plan, mode, None, b2b) {
            Ok(p) => {
                say_ipc(&p);
                if mode == WakeMode::Event {
                    results.ipc_event = Some(p);
                } else {
                    results.ipc_poll = Some(p);
                }
            }
            Err(e) => results.warnings.push(format!(
                "ipc {} back-to-back not measured: {e:#}",
                mode.as_str()
            )),
        }
    }
    for &rate in &plan.rates {
        let mut modes = vec![WakeMode::Event, WakeMode::Poll];
        if matches!(plan.wake, WakeMode::Hybrid { .. }) {
            modes.push(plan.wake_at(rate));
        }
        for &mode in &modes {
            match ping_pong(plan, mode, Some(rate), plan.duration_s) {
                Ok(p) => {
                    say_ipc(&p);
                    results.ipc_at_rate.push(p);
                }
                Err(e) => results.warnings.push(format!(
                    "ipc {} at {rate} Hz not measured: {e:#}",
                    mode.as_str()
                )),
            }
        }
    }
}

fn say_ipc(p: &PingPongResult) {
    let o = p.one_way.summary();
    let r = p.round_trip.summary();
    let pacing = p
        .rate_hz
        .map(|r| format!("{r} Hz"))
        .unwrap_or_else(|| "back to back".into());
    say(format!(
        "ipc {} {pacing}: one-way p50 {:.2} µs p99.9 {:.1} µs; round trip p50 {:.2} µs p99.9 {:.1} µs max {:.0} µs (n {}, lost {})",
        p.mode.as_str(), o.p50, o.p999, r.p50, r.p999, r.max, r.n, p.lost
    ));
}

fn ping_pong(
    plan: &Plan,
    mode: WakeMode,
    rate: Option<f64>,
    duration_s: f64,
) -> Result<PingPongResult> {
    let tag = ipc::new_tag();
    let mut cmd = Command::new(&plan.exe);
    cmd.arg("bench-peer").args([
        "--role",
        "ping-pong",
        "--tag",
        &tag,
        "--mode",
        mode.as_str(),
    ]);
    if let WakeMode::Hybrid { lead_ns, spin_ns } = mode {
        cmd.args([
            "--lead-us",
            &(lead_ns as f64 / 1e3).to_string(),
            "--spin-us",
            &(spin_ns as f64 / 1e3).to_string(),
        ]);
    }
    if let Some(r) = rate {
        cmd.args(["--rate", &r.to_string()]);
    }
    if let Some(c) = plan.controller_core {
        cmd.args(["--core", &c.to_string()]);
    }
    if plan.fifo {
        cmd.arg("--fifo");
    }
    if plan.mlockall {
        cmd.arg("--mlockall");
    }
    cmd.stdin(Stdio::null()).stdout(Stdio::null());
    let cfg = PingPongConfig {
        rate_hz: rate,
        duration_s,
        core: plan.plant_core,
        fifo: plan.fifo,
    };
    let (result, child) = ipc::measure_with_peer(&tag, mode, &cfg, move || {
        cmd.spawn()
            .context("starting `hysteron bench-peer --role ping-pong`")
    });
    // The responder leaves on the stop sample; give it a moment, then make sure.
    if let Some(child) = child {
        stop_child(child, Duration::from_secs(3));
    }
    result
}

/// Waits up to `grace` for a child to exit, then SIGTERM, then SIGKILL.
fn stop_child(mut child: Child, grace: Duration) -> Option<std::process::ExitStatus> {
    let until = Instant::now() + grace;
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        if Instant::now() >= until {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // SAFETY: signalling our own child by its pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    child.wait().ok()
}

// ---------------------------------------------------------------------------------------------
// loop

/// The rate of the loop variant with the thermal inverse: the rate at which the thermal
/// kernel's cost matters (a 100 µs period), run only when the bench measures that rate.
pub const THERMAL_LOOP_RATE_HZ: f64 = 10_000.0;
/// The compute variant whose inverse filter the thermal loop runs.
pub const THERMAL_LOOP_VARIANT: &str = "l1 32x32 thermal newton";

fn measure_loops(args: &BenchArgs, cfg: &RunConfig, plan: &Plan, results: &mut BenchResults) {
    let mut runs: Vec<(f64, Option<LoopVariant>)> = plan.rates.iter().map(|&r| (r, None)).collect();
    if plan.rates.contains(&THERMAL_LOOP_RATE_HZ) {
        match thermal_loop_variant(cfg) {
            Ok(v) => runs.push((THERMAL_LOOP_RATE_HZ, Some(v))),
            Err(e) => results
                .warnings
                .push(format!("the thermal-inverse loop was not run: {e:#}")),
        }
    }
    for (rate, variant) in runs {
        let label = loop_label(rate, variant.as_ref().map(|v| v.name.as_str()));
        let outcome = match run_loop(args, plan, rate, variant.as_ref()) {
            Ok(l) => {
                let s = l.latency.summary();
                say(format!(
                    "loop {label} Hz: {} cycles, latency p50 {:.1} µs p99.9 {:.1} µs max {:.0} µs, {} misses",
                    l.cycles, s.p50, s.p999, s.max, l.misses
                ));
                say(format!("controller wake-up at {rate} Hz: {}", l.wake_mode));
                LoopOutcome::Ran(Box::new(l))
            }
            Err(e) => {
                say(format!("loop {label} Hz did not run: {e:#}"));
                LoopOutcome::Failed {
                    rate_hz: rate,
                    variant: variant.map(|v| v.name),
                    error: format!("{e:#}"),
                }
            }
        };
        results.loops.push(outcome);
    }
}

/// A loop run with the controller changed from the config: a name for the tables and the
/// `--set` overrides that make it.
struct LoopVariant {
    name: String,
    sets: Vec<String>,
}

/// The configured loop with the controller's inverse filter replaced by the 32×32 thermal
/// Newton inverse of the compute rows (same density, the thermal parameters of the model, the
/// actuator, or the bench's default), without the estimator: what a user who picks the
/// thermal kernel for fast scanning runs.
fn thermal_loop_variant(cfg: &RunConfig) -> Result<LoopVariant> {
    let variants = compute::variants(&cfg.controller, cfg.plant.actuator.as_ref())?;
    let v = variants
        .iter()
        .find(|v| v.name == THERMAL_LOOP_VARIANT)
        .ok_or_else(|| anyhow!("no compute variant `{THERMAL_LOOP_VARIANT}`"))?;
    let inverse = v
        .controller
        .inverse
        .as_ref()
        .ok_or_else(|| anyhow!("`{THERMAL_LOOP_VARIANT}` has no inverse filter"))?;
    let table = toml::Value::try_from(inverse).context("writing the thermal inverse as TOML")?;
    // The estimator would run the same 32×32 thermal model on every sample, on no core of its
    // own: the row is about the controller's inverse, so it runs without it.
    let mut sets = vec![
        format!("controller.kind=\"{}\"", v.controller.kind.name()),
        "estimator.enabled=false".into(),
    ];
    flatten_sets("controller.inverse", &table, &mut sets);
    Ok(LoopVariant {
        name: "thermal 32x32 newton inverse".into(),
        sets,
    })
}

/// `prefix.key=value` for every leaf of `value` (tables descended, arrays and scalars as TOML).
fn flatten_sets(prefix: &str, value: &toml::Value, out: &mut Vec<String>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten_sets(&format!("{prefix}.{k}"), v, out);
            }
        }
        leaf => out.push(format!("{prefix}={leaf}")),
    }
}

fn rate_tag(rate: f64) -> String {
    if rate.fract() == 0.0 {
        format!("{}", rate as u64)
    } else {
        format!("{rate}").replace('.', "_")
    }
}

fn run_loop(
    args: &BenchArgs,
    plan: &Plan,
    rate: f64,
    variant: Option<&LoopVariant>,
) -> Result<LoopResult> {
    let tag = match variant {
        Some(_) => format!("{}-thermal", rate_tag(rate)),
        None => rate_tag(rate),
    };
    let dir = plan.out.join(format!("loop-{tag}"));
    let log_path = plan.out.join(format!("loop-{tag}.log"));
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("creating {}", log_path.display()))?;
    let mut cmd = Command::new(&plan.exe);
    cmd.arg("up");
    if let Some(c) = &args.config {
        cmd.arg(c);
    }
    cmd.arg("--duration")
        .arg(plan.duration_s.to_string())
        .arg("--out")
        .arg(&dir);
    // The user's overrides first; the bench's own (rate, mode, a group name of its own so a
    // running group of the same name is never disturbed) after them, so they win.
    for s in args
        .sets
        .iter()
        .chain(variant.iter().flat_map(|v| v.sets.iter()))
    {
        cmd.arg("--set").arg(s);
    }
    let wake = plan.wake_at(rate);
    if let (WakeMode::Hybrid { lead_ns, spin_ns }, true) = (wake, wake != plan.wake) {
        // Configured numbers that do not fit the period, shrunk; `auto` ones fit themselves.
        for (key, time, ns) in [
            ("lead_us", plan.wake_times.0, lead_ns),
            ("spin_us", plan.wake_times.1, spin_ns),
        ] {
            if let WakeTime::Us(_) = time {
                cmd.args(["--set", &format!("group.wake.{key}={}", ns as f64 / 1e3)]);
            }
        }
    }
    cmd.args(["--set", &format!("group.rate_hz={rate}")])
        .args(["--set", "group.mode=\"realtime\""])
        .args([
            "--set",
            &format!("group.name=\"bench-{}-{tag}\"", std::process::id()),
        ]);
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::from(log.try_clone()?))
        .stderr(Stdio::from(log))
        .spawn()
        .context("starting `hysteron up`")?;
    let sampler = TreeSampler::start(child.id(), Duration::from_millis(50));
    let limit = Duration::from_secs_f64(plan.duration_s + 60.0);
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if started.elapsed() > limit {
            let _ = sampler.finish();
            stop_child(child, Duration::ZERO);
            return Err(anyhow!(
                "`hysteron up` did not finish within {:.0} s (log: {})",
                limit.as_secs_f64(),
                log_path.display()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let cpu = sampler.finish();
    if !status.success() {
        return Err(anyhow!(
            "`hysteron up` exited with {status}: {}",
            log_tail(&log_path)
        ));
    }
    let mut trace = bench::trace::read_trace(&dir.join("trace.csv"), rate)?;
    if let Some(v) = variant {
        // Distinct names, so its .hgrm files do not overwrite the plain loop's.
        for d in [&mut trace.latency, &mut trace.jitter, &mut trace.compute] {
            d.name = format!("{}, {}", d.name, v.name);
        }
    }
    let summary = bench::trace::read_summary(&dir.join("summary.json")).ok();
    let reported_wake = controller_wake(&dir);
    Ok(LoopResult {
        rate_hz: rate,
        variant: variant.map(|v| v.name.clone()),
        period_us: 1e6 / rate,
        cycles: trace.cycles,
        latency: trace.latency,
        jitter: trace.jitter,
        jitter_source: trace.jitter_source,
        compute: trace.compute,
        tail: trace.tail,
        missed_periods: trace.missed_periods,
        misses: trace.misses,
        cpu,
        run_dir: dir,
        samples_lost: summary.and_then(|s| s.samples_lost),
        wake_mode: match (plan.wake_kind, wake, reported_wake) {
            // What the controller says it used and saw, in place of the configured numbers.
            (WakeKind::Hybrid, _, Some(w)) => w.describe(),
            (WakeKind::Hybrid, WakeMode::Hybrid { lead_ns, spin_ns }, None) => format!(
                "hybrid (sleep to {} µs before the sample, spin up to {} µs, then block{})",
                lead_ns as f64 / 1e3,
                spin_ns as f64 / 1e3,
                if wake != plan.wake {
                    "; the configured window was shrunk to fit the period"
                } else {
                    ""
                }
            ),
            (WakeKind::Event, _, _) => "event (blocking iceoryx2 listener)".into(),
            (_, _, _) => "busy (spinning on the subscriber)".into(),
        },
    })
}

/// The wake-up report of the loop's (first) controller, if it wrote one.
fn controller_wake(dir: &Path) -> Option<auto::WakeReport> {
    match NodeReports::read(dir, Role::Controller, 1)? {
        NodeReports::Controller(r) => r.counters.wake,
        _ => None,
    }
}

/// Largest hybrid lead, as a fraction of the period: a lead configured for 1 kHz must not
/// start the spin a whole period early at 10 kHz.
const MAX_LEAD_OF_PERIOD: f64 = 0.3;

impl Plan {
    /// How a compute part is timed at `rate`, pinned on `core`.
    fn compute_run(&self, rate: f64, core: Option<usize>) -> ComputeRun {
        ComputeRun {
            period_s: 1.0 / rate,
            warmup: (self.compute_samples / 10).clamp(10, 2000),
            samples: self.compute_samples,
            max_seconds: self.duration_s,
            min_samples: self.compute_samples.min(1000),
            core,
            fifo: self.fifo,
        }
    }

    /// The wake-up mode at `rate`: the configured one, with a hybrid window that does not fit
    /// the period (the config check refuses a spin of a whole period) shrunk to end where the
    /// plant stops waiting for the command (its deadline plus `group.command_window`): a sample
    /// later than that is a miss however the controller wakes.
    fn wake_at(&self, rate: f64) -> WakeMode {
        match self.wake {
            WakeMode::Hybrid { lead_ns, spin_ns } => {
                let period_ns = 1e9 / rate;
                let lead = lead_ns.min((MAX_LEAD_OF_PERIOD * period_ns) as u64);
                let window = (self.command_window * period_ns) as u64;
                WakeMode::Hybrid {
                    lead_ns: lead,
                    spin_ns: spin_ns.min(lead + window),
                }
            }
            other => other,
        }
    }
}

fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let tail = lines[lines.len().saturating_sub(6)..].join(" | ");
    if tail.is_empty() {
        format!("no output (log: {})", path.display())
    } else {
        format!("{tail} (log: {})", path.display())
    }
}

// ---------------------------------------------------------------------------------------------
// verdict and summary

fn judge(plan: &Plan, results: &mut BenchResults) {
    // The compute figure is the controller the loop runs (the configured one); without it,
    // the worst variant (a verdict must not pass on a figure that was not measured).
    let compute = results
        .compute
        .iter()
        .find(|c| c.configured)
        .map(|c| (c.step.summary().p999, c.name.clone()))
        .or_else(|| {
            results
                .compute
                .iter()
                .map(|c| (c.step.summary().p999, c.name.clone()))
                .max_by(|a, b| a.0.total_cmp(&b.0))
        });
    let mut verdicts = Vec::new();
    let variants: Vec<(f64, Option<String>)> = results
        .loops
        .iter()
        .filter(|l| l.variant().is_some())
        .map(|l| (l.rate_hz(), l.variant().map(str::to_string)))
        .collect();
    let runs = plan.rates.iter().map(|&r| (r, None)).chain(variants);
    for (rate, variant) in runs {
        // A variant loop's controller is its compute variant (the thermal inverse).
        let compute = match &variant {
            Some(_) => results
                .compute
                .iter()
                .find(|c| c.name == THERMAL_LOOP_VARIANT)
                .map(|c| (c.step.summary().p999, c.name.clone())),
            None => compute.clone(),
        };
        let ipc = results.ipc_at(rate, plan.wake.as_str()).map(|p| {
            (
                p.round_trip.summary().p999,
                format!("{} round trip at {rate} Hz", p.mode.as_str()),
            )
        });
        let lp = results
            .loops
            .iter()
            .filter_map(|l| l.ran())
            .find(|l| l.rate_hz == rate && l.variant == variant);
        let plant_step = results
            .plant_steps
            .iter()
            .find(|p| p.rate_hz == rate)
            .map(|p| (p.step.summary().p999, p.budget_us, p.name.clone()));
        let timer_rate = results
            .timer_at(rate)
            .map(|t| t.overrun_rate())
            .unwrap_or(0.0);
        let (compute_p999, compute_name) =
            compute.unwrap_or((f64::INFINITY, "not measured".into()));
        let (ipc_p999, ipc_name) = ipc.unwrap_or((f64::INFINITY, "not measured".into()));
        verdicts.push(verdict::judge(&VerdictInputs {
            rate_hz: rate,
            variant,
            compute_p999_us: compute_p999,
            compute_name,
            ipc_p999_us: ipc_p999,
            ipc_name,
            plant_step,
            loop_cycles: lp.map(|l| l.cycles),
            loop_misses: lp.map(|l| l.misses),
            timer_overrun_rate: timer_rate,
        }));
    }
    results.verdicts = verdicts;
}

fn print_summary(results: &BenchResults, written: &report::Written) {
    let mut out = std::io::stdout().lock();
    for v in &results.verdicts {
        let _ = writeln!(
            out,
            "{} Hz: {}",
            loop_label(v.rate_hz, v.variant.as_deref()),
            v.reason
        );
    }
    for w in &results.warnings {
        let _ = writeln!(out, "warning: {w}");
    }
    let _ = writeln!(
        out,
        "report: {} ({} plots, {} .hgrm files), {}",
        written.markdown.display(),
        written.plots.len(),
        written.hgrm.len(),
        written.json.display()
    );
}

// ---------------------------------------------------------------------------------------------
// peer

pub fn run_peer(args: &BenchPeerArgs) -> Result<()> {
    if args.mlockall {
        hysteron_base::rt::try_mlockall();
    }
    match args.role {
        PeerRole::PingPong => {
            if args.tag.is_empty() {
                return Err(anyhow!("bench-peer --role ping-pong needs --tag"));
            }
            let mode = WakeMode::parse(
                &args.mode,
                (args.lead_us * 1e3) as u64,
                (args.spin_us * 1e3) as u64,
            )?;
            ipc::run_responder(
                &args.tag,
                mode,
                args.rate.map(|r| (1e9 / r).round() as u64),
                args.core,
                args.fifo,
                Duration::from_secs_f64(args.duration.clamp(1.0, 3600.0)),
            )?;
            Ok(())
        }
        PeerRole::PlantLoad => {
            let path = args
                .plant
                .as_ref()
                .ok_or_else(|| anyhow!("bench-peer --role plant-load needs --plant FILE"))?;
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let plant: plant::simulator::PlantConfig = serde_json::from_str(&text)
                .with_context(|| format!("parsing {}", path.display()))?;
            let rate = args.rate.unwrap_or(1000.0);
            compute::run_plant_load(&plant, rate, args.duration, args.core, args.fifo)?;
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant::hem::params::KernelKind;

    #[test]
    fn the_thermal_loop_is_the_configured_loop_with_the_thermal_32x32_inverse() {
        let base = config::load_path(None, &[]).unwrap().config;
        let v = thermal_loop_variant(&base).unwrap();
        let loaded = config::load_path(None, &v.sets).unwrap_or_else(|e| panic!("{e}"));
        let inv = loaded.config.controller.inverse.unwrap();
        assert_eq!(inv.model.kernel, KernelKind::Thermal);
        let q = &inv.model.quadrature;
        assert_eq!(q.coercive_intervals * q.points_per_interval, 32);
        assert_eq!(q.interaction_intervals * q.points_per_interval, 32);
        assert!(inv.model.thermal.is_some());
        // Only the inverse filter changed: the plant and the rest of the controller are the
        // config's own.
        assert_eq!(
            serde_json::to_value(&loaded.config.plant).unwrap(),
            serde_json::to_value(&base.plant).unwrap()
        );
        assert_eq!(loaded.config.controller.kind, base.controller.kind);
    }
}
