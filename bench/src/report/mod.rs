//! The reports of a bench run: `bench.json` (stable keys, never renamed), `bench.md`
//! (tables), PNG plots (a latency histogram with a log count axis and a percentile plot, per
//! rate and for the compute step), and one `.hgrm` file per distribution.
//!
//! ```
//! use bench::report::{BenchResults, write_all};
//! let dir = std::env::temp_dir().join(format!("bench-doc-{}", std::process::id()));
//! let results = BenchResults::empty("hysteron bench --doc");
//! let written = write_all(&results, &dir).unwrap();
//! assert!(written.json.exists() && written.markdown.exists());
//! # std::fs::remove_dir_all(&dir).ok();
//! ```

pub mod json;
pub mod markdown;
pub mod plot;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::cpu::RoleCpu;
use crate::hgrm;
use crate::hist::Distribution;
use crate::ipc::PingPongResult;
use crate::machine::MachineInfo;
use crate::stalls::StallResult;
use crate::timer::TimerResult;
use crate::verdict::{self, ComputeGoal, Verdict};

/// One compute variant's step-time distribution.
#[derive(Clone, Debug)]
pub struct ComputeResult {
    /// e.g. `l1 32x32 relaxation_free exact`.
    pub name: String,
    /// `8x8`, `32x32`: coercive × interaction quadrature points.
    pub quadrature: String,
    pub kernel: String,
    pub inverse: String,
    pub step: Distribution,
    /// True for the controller exactly as configured (the one the loop runs, used by the verdict).
    pub configured: bool,
    /// Core the timing thread was pinned on, and whether the plant load ran on the other core.
    pub core: Option<usize>,
    pub plant_load: bool,
}

/// The stall probe's run (`crate::stalls`), under the compute rows' conditions.
#[derive(Clone, Debug)]
pub struct MachineStalls {
    pub probe: StallResult,
    /// Whether the plant load ran on the other core while it spun (as for the compute rows).
    pub plant_load: bool,
}

/// The plant's own work in one period at one rate (actuator and every integration substep),
/// against what the period leaves it after the command window.
#[derive(Clone, Debug)]
pub struct PlantStepResult {
    pub rate_hz: f64,
    /// e.g. `lumped_rod trapezoid ×10, hem boundary 64xcdf`.
    pub name: String,
    pub step: Distribution,
    /// (1 − `group.command_window`) × period, µs: the plant integrates after the command
    /// arrives, which may be as late as the end of the window.
    pub budget_us: f64,
    pub core: Option<usize>,
}

/// One loop run through the real processes (`hysteron up`).
#[derive(Clone, Debug)]
pub struct LoopResult {
    pub rate_hz: f64,
    /// A loop run with something changed from the config (e.g. the thermal inverse), named;
    /// `None` for the config as given.
    pub variant: Option<String>,
    pub period_us: f64,
    pub cycles: u64,
    pub latency: Distribution,
    pub jitter: Distribution,
    /// How the jitter was obtained (which trace column), for the reader.
    pub jitter_source: String,
    /// The controller's compute inside the loop, as the controller node stamps it.
    pub compute: Distribution,
    /// Where the time of the slowest 0.1 % of periods, and of the missed ones, went.
    pub tail: Option<crate::trace::TailAttribution>,
    pub missed_periods: Option<crate::trace::TailAttribution>,
    pub misses: u64,
    pub cpu: Vec<RoleCpu>,
    pub run_dir: PathBuf,
    /// Samples published, recorded, lost (from summary.json when present).
    pub samples_lost: Option<u64>,
    /// Wake-up mode of the controller (event, poll, hybrid) as the run reports it.
    pub wake_mode: String,
}

/// A loop that could not run: the verdict fails, the reason is reported.
#[derive(Clone, Debug)]
pub enum LoopOutcome {
    Ran(Box<LoopResult>),
    Failed {
        rate_hz: f64,
        variant: Option<String>,
        error: String,
    },
}

impl LoopOutcome {
    pub fn rate_hz(&self) -> f64 {
        match self {
            LoopOutcome::Ran(r) => r.rate_hz,
            LoopOutcome::Failed { rate_hz, .. } => *rate_hz,
        }
    }
    pub fn variant(&self) -> Option<&str> {
        match self {
            LoopOutcome::Ran(r) => r.variant.as_deref(),
            LoopOutcome::Failed { variant, .. } => variant.as_deref(),
        }
    }
    /// The rate, and the variant when there is one: `10000` or `10000 (thermal …)`.
    pub fn label(&self) -> String {
        loop_label(self.rate_hz(), self.variant())
    }
    pub fn ran(&self) -> Option<&LoopResult> {
        match self {
            LoopOutcome::Ran(r) => Some(r),
            LoopOutcome::Failed { .. } => None,
        }
    }
}

/// `10000` or `10000 (variant)`: how tables name a loop row.
pub fn loop_label(rate_hz: f64, variant: Option<&str>) -> String {
    match variant {
        Some(v) => format!("{rate_hz} ({v})"),
        None => format!("{rate_hz}"),
    }
}

/// Everything a bench run measured.
#[derive(Clone, Debug)]
pub struct BenchResults {
    pub command: String,
    pub config: String,
    pub duration_s: f64,
    pub machine: MachineInfo,
    pub compute: Vec<ComputeResult>,
    /// The machine's stalls on the controller's core, measured once per bench.
    pub stalls: Option<MachineStalls>,
    /// The plant's per-period work, one row per rate.
    pub plant_steps: Vec<PlantStepResult>,
    pub loops: Vec<LoopOutcome>,
    pub timers: Vec<TimerResult>,
    /// Back-to-back ping-pong (what upstream measures).
    pub ipc_event: Option<PingPongResult>,
    pub ipc_poll: Option<PingPongResult>,
    /// Ping-pong paced at each loop rate, both modes.
    pub ipc_at_rate: Vec<PingPongResult>,
    pub verdicts: Vec<Verdict>,
    /// Problems that did not stop the run (a part that failed), shown in the reports.
    pub warnings: Vec<String>,
    /// `group.command_window` of the loop: the plant waits this fraction of a period for the
    /// command, so a timer wake-up later than it is a period the loop could not have met.
    pub command_window: f64,
}

impl BenchResults {
    pub fn empty(command: &str) -> BenchResults {
        BenchResults {
            command: command.to_string(),
            config: String::new(),
            duration_s: 0.0,
            machine: MachineInfo::probe(false, false),
            compute: Vec::new(),
            stalls: None,
            plant_steps: Vec::new(),
            loops: Vec::new(),
            timers: Vec::new(),
            ipc_event: None,
            ipc_poll: None,
            ipc_at_rate: Vec::new(),
            verdicts: Vec::new(),
            warnings: Vec::new(),
            command_window: 0.5,
        }
    }

    /// Timer wake-ups at `rate_hz` later than the loop's command window: (threshold µs, count).
    pub fn timer_late_beyond_window(&self, rate_hz: f64) -> Option<(f64, u64)> {
        let t = self.timer_at(rate_hz)?;
        let threshold_ns = (self.command_window * t.period_ns as f64) as u64;
        Some((
            threshold_ns as f64 / 1000.0,
            t.wake_latency.count_above_ns(threshold_ns),
        ))
    }

    /// The p99.9 floor the machine's stalls put under a compute row, µs: a step of the row's
    /// p50 on this core (`StallResult::p999_floor_ns`); `None` without a stall probe.
    pub fn compute_floor_us(&self, c: &ComputeResult) -> Option<f64> {
        let stalls = self.stalls.as_ref()?;
        stalls
            .probe
            .p999_floor_ns(c.step.summary().p50 * 1e3)
            .map(|ns| ns / 1e3)
    }

    /// A compute row against its p99.9 goal, if it has one, with the machine's floor.
    pub fn compute_goal(&self, c: &ComputeResult) -> Option<ComputeGoal> {
        let target = verdict::compute_target_us(&c.quadrature, &c.kernel, &c.inverse)?;
        Some(ComputeGoal::judge(
            target,
            c.step.summary().p999,
            self.compute_floor_us(c),
        ))
    }

    pub fn timer_at(&self, rate_hz: f64) -> Option<&TimerResult> {
        self.timers.iter().find(|t| t.rate_hz == rate_hz)
    }

    /// The ping-pong paced at `rate_hz` in the mode named `mode` (`event`, `poll`, `hybrid`).
    pub fn ipc_at(&self, rate_hz: f64, mode: &str) -> Option<&PingPongResult> {
        self.ipc_at_rate
            .iter()
            .find(|p| p.rate_hz == Some(rate_hz) && p.mode.as_str() == mode)
    }

    /// Every distribution of the run, for the `.hgrm` files.
    pub fn distributions(&self) -> Vec<&Distribution> {
        let mut d: Vec<&Distribution> = Vec::new();
        for c in &self.compute {
            d.push(&c.step);
        }
        if let Some(s) = &self.stalls {
            d.push(&s.probe.gaps);
        }
        for p in &self.plant_steps {
            d.push(&p.step);
        }
        for l in self.loops.iter().filter_map(|l| l.ran()) {
            d.push(&l.latency);
            d.push(&l.jitter);
            if !l.compute.is_empty() {
                d.push(&l.compute);
            }
        }
        for t in &self.timers {
            d.push(&t.wake_latency);
        }
        for p in self
            .ipc_event
            .iter()
            .chain(self.ipc_poll.iter())
            .chain(self.ipc_at_rate.iter())
        {
            d.push(&p.one_way);
            d.push(&p.round_trip);
        }
        d
    }
}

/// What `write_all` wrote.
#[derive(Clone, Debug)]
pub struct Written {
    pub json: PathBuf,
    pub markdown: PathBuf,
    pub plots: Vec<PathBuf>,
    pub hgrm: Vec<PathBuf>,
}

pub fn write_all(results: &BenchResults, dir: &Path) -> Result<Written> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut hgrm_files = Vec::new();
    for d in results.distributions() {
        let path = dir.join(format!("{}.hgrm", hgrm::file_stem(&d.name)));
        std::fs::write(&path, hgrm::percentile_distribution(d, 1000.0))
            .with_context(|| format!("writing {}", path.display()))?;
        hgrm_files.push(path);
    }
    let plots = plot::write_plots(results, dir)?;
    let json_path = dir.join("bench.json");
    let value = json::to_json(results);
    std::fs::write(&json_path, serde_json::to_string_pretty(&value)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    let md_path = dir.join("bench.md");
    std::fs::write(
        &md_path,
        markdown::to_markdown(results, &plots, &hgrm_files, dir),
    )
    .with_context(|| format!("writing {}", md_path.display()))?;
    Ok(Written {
        json: json_path,
        markdown: md_path,
        plots,
        hgrm: hgrm_files,
    })
}
