//! Compute timing: the distribution of one inversion-plus-control step of the real controller
//! (`controllers::build`, L1 with the HEM inverse filter), for each quadrature size, kernel and
//! inverse method, pinned on the controller's core.
//!
//! Each sample is one `ControlLaw::step` on an observation from a real plant simulator run in
//! closed loop with the same controller (the plant step itself is not timed), so the inverse sees
//! the targets and reversals of the configured reference, not a synthetic sweep. Steps run back
//! to back; every 20 ms of work the thread sleeps 2 ms so that a SCHED_FIFO measurement never
//! reaches the kernel's real-time throttle (sched_rt_runtime_us = 95 %) and shows its 50 ms
//! stall as a "step time".
//!
//! ```
//! use bench::compute::{time_variant, variants, ComputeRun};
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/l1_cos.toml");
//! let table: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
//! let controller: controllers::ControllerConfig = table["controller"].clone().try_into().unwrap();
//! let plant: plant::simulator::PlantConfig = table["plant"].clone().try_into().unwrap();
//! let reference: plant::signal::Signal = table["reference"].clone().try_into().unwrap();
//! let run = ComputeRun { warmup: 10, samples: 50, ..ComputeRun::quick(1000.0) };
//! let all = variants(&controller, plant.actuator.as_ref()).unwrap();
//! let d = time_variant(&all[0], &plant, &reference, &run).unwrap();
//! println!("{} p99.9 {:.2} µs", all[0].name, d.summary().p999);
//! assert_eq!(d.len(), 50);
//! ```

use anyhow::{anyhow, bail, Result};
use controllers::config::InverseMethodName;
use controllers::{ControllerConfig, ControllerKind, InverseConfig, Observation};
use plant::hem::params::{KernelKind, ThermalParams};
use plant::signal::Signal;
use plant::simulator::{PlantConfig, PlantSimulator};
use plant::ActuatorParams;

use crate::hist::Distribution;
use crate::rt;
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::rt::sched_other;

/// Quadrature points per axis of the two model sizes the bench times (8×8 and 32×32).
pub const QUADRATURE_POINTS: [usize; 2] = [8, 32];

/// In-well spread β of the thermal variant when neither the controller's model nor the plant's
/// actuator has a `[thermal]` table, as a fraction of P_R: β = √(kT/(Vη)) ≈ 3e-3 C/m² for PZT
/// at 300 K with V ≈ 1e-24 m³ and Table 2.1's η, about 5 % of its P_R.
pub const DEFAULT_WELL_SPREAD_OF_REMANENCE: f64 = 0.05;
/// Relaxation time τ of that default, s: well below a 100 µs period, so that each step relaxes
/// most of the way (the regime in which the thermal kernel is costliest to invert).
pub const DEFAULT_RELAXATION_TIME_S: f64 = 1e-5;
/// Field step of the seed's step inverse when the configuration does not give one, as a
/// fraction of E_max (1800 V/m for Table 2.1's E_max).
pub const DEFAULT_FIELD_STEP_OF_FIELD_MAX: f64 = 1e-3;

/// One controller configuration to time.
#[derive(Clone, Debug)]
pub struct ComputeVariant {
    pub name: String,
    /// `<coercive points>x<interaction points>`.
    pub quadrature: String,
    pub kernel: String,
    pub inverse: String,
    pub controller: ControllerConfig,
    /// The controller exactly as configured.
    pub configured: bool,
}

fn method_name(m: InverseMethodName) -> &'static str {
    match m {
        InverseMethodName::Exact => "exact",
        InverseMethodName::Step => "step",
        InverseMethodName::Newton => "newton",
    }
}

fn describe(cfg: &ControllerConfig) -> (String, String, String) {
    match &cfg.inverse {
        Some(inv) => {
            let q = &inv.model.quadrature;
            let coercive = q.coercive_intervals * q.points_per_interval;
            (
                if inv.model.kernel == KernelKind::Boundary {
                    // The interaction integral is the closed-form normal CDF: no grid on that axis.
                    format!("{coercive}xcdf")
                } else {
                    format!(
                        "{coercive}x{}",
                        q.interaction_intervals * q.points_per_interval
                    )
                },
                inv.model.kernel.name().to_string(),
                method_name(inv.method).to_string(),
            )
        }
        None => ("-".into(), "-".into(), "none".into()),
    }
}

/// The timed variants (8×8 and 32×32; relaxation-free and thermal; exact — Newton for the
/// thermal kernel, which has no exact inverse — and the seed's step inverse), the same for the
/// semi-analytic boundary kernel (8 and 32 coercive nodes), each an L1 law built from `base`
/// with only the inverse filter's model and method changed, then the controller exactly as
/// configured.
///
/// The inverse filter's model comes from `base.inverse`, or else from the plant's actuator.
pub fn variants(
    base: &ControllerConfig,
    plant_actuator: Option<&ActuatorParams>,
) -> Result<Vec<ComputeVariant>> {
    let model = match (&base.inverse, plant_actuator) {
        (Some(inv), _) => inv.model.clone(),
        (None, Some(a)) => a.clone(),
        (None, None) => bail!(
            "controller.inverse: the configuration has no HEM model to time (neither \
             [controller.inverse.model] nor [plant.actuator]); add one"
        ),
    };
    let thermal = model
        .thermal
        .clone()
        .or_else(|| plant_actuator.and_then(|a| a.thermal.clone()))
        .unwrap_or(ThermalParams {
            temperature: None,
            volume: None,
            well_spread: Some(DEFAULT_WELL_SPREAD_OF_REMANENCE * model.remanence),
            relaxation_time: DEFAULT_RELAXATION_TIME_S,
            rate_beyond_coercive: Default::default(),
        });
    let field_step = base
        .inverse
        .as_ref()
        .and_then(|i| i.field_step)
        .unwrap_or(DEFAULT_FIELD_STEP_OF_FIELD_MAX * model.field_max);
    let mut out = Vec::new();
    for points in QUADRATURE_POINTS {
        for kernel in [
            KernelKind::RelaxationFree,
            KernelKind::Boundary,
            KernelKind::Thermal,
        ] {
            for step in [false, true] {
                let mut m = model.clone();
                m.kernel = kernel;
                m.thermal = (kernel == KernelKind::Thermal).then(|| thermal.clone());
                let ppi = if points % m.quadrature.points_per_interval == 0 {
                    m.quadrature.points_per_interval
                } else {
                    2
                };
                m.quadrature.points_per_interval = ppi;
                m.quadrature.coercive_intervals = points / ppi;
                m.quadrature.interaction_intervals = points / ppi;
                let method = match (step, kernel) {
                    (true, _) => InverseMethodName::Step,
                    (false, KernelKind::Thermal) => InverseMethodName::Newton,
                    (false, _) => InverseMethodName::Exact,
                };
                let mut c = base.clone();
                c.kind = ControllerKind::L1;
                c.inverse = Some(InverseConfig {
                    method,
                    field_step: step.then_some(field_step),
                    model: m,
                });
                let (quadrature, kernel_name, inverse) = describe(&c);
                out.push(ComputeVariant {
                    name: format!("l1 {quadrature} {kernel_name} {inverse}"),
                    quadrature,
                    kernel: kernel_name,
                    inverse,
                    controller: c,
                    configured: false,
                });
            }
        }
    }
    let (quadrature, kernel, inverse) = describe(base);
    out.push(ComputeVariant {
        name: format!(
            "configured {} {quadrature} {kernel} {inverse}",
            base.kind.name()
        ),
        quadrature,
        kernel,
        inverse,
        controller: base.clone(),
        configured: true,
    });
    Ok(out)
}

/// How many steps to time, where, at what period.
#[derive(Clone, Debug)]
pub struct ComputeRun {
    /// The control period the law is built for (its discretization), s.
    pub period_s: f64,
    /// Steps run before timing starts (caches, branch predictors, the first reversals).
    pub warmup: usize,
    pub samples: usize,
    /// Wall-clock cap: a slow variant (the step inverse on the thermal kernel) stops early,
    /// with at least `min_samples` timed.
    pub max_seconds: f64,
    pub min_samples: usize,
    pub core: Option<usize>,
    pub fifo: bool,
}

impl ComputeRun {
    pub fn quick(rate_hz: f64) -> ComputeRun {
        ComputeRun {
            period_s: 1.0 / rate_hz,
            warmup: 200,
            samples: 2_000,
            max_seconds: 2.0,
            min_samples: 200,
            core: None,
            fifo: false,
        }
    }
}

/// Busy time after which the measuring thread rests, and for how long (see the module docs);
/// the stall probe (`crate::stalls`) rests by the same rule, so it spins under the same
/// conditions as the steps it puts a floor under.
pub(crate) const WORK_SLICE_NS: u64 = 20_000_000;
pub(crate) const REST_NS: u64 = 2_000_000;

/// Times `samples` steps of the variant's controller in closed loop with the plant, on a fresh
/// thread pinned as `run` says.
pub fn time_variant(
    v: &ComputeVariant,
    plant: &PlantConfig,
    reference: &Signal,
    run: &ComputeRun,
) -> Result<Distribution> {
    let mut law = controllers::build(&v.controller, run.period_s, reference)
        .map_err(|e| anyhow!("building `{}`: {e}", v.name))?;
    let mut sim = PlantSimulator::new(plant, run.period_s)
        .map_err(|e| anyhow!("building the plant for `{}`: {e}", v.name))?;
    let reference = reference.clone();
    let mut m = sim.measurement();
    time_on_thread(run, &format!("compute {}", v.name), move |k| {
        let obs = Observation {
            seq: k as u64,
            t: m.t,
            r: reference.value(m.t),
            y: m.y,
            ydot: m.ydot,
            u_measured: m.u_measured,
        };
        let t0 = now_ns();
        let cmd = law.step(&obs);
        let t1 = now_ns();
        m = sim.step(Some(std::hint::black_box(cmd).v));
        t1 - t0
    })
}

/// Runs `timed` `run.warmup + run.samples` times on a fresh thread pinned as `run` says and
/// records, after the warm-up, the ns each call returns (the part of its work it timed),
/// resting every [`WORK_SLICE_NS`] of work (see the module docs) and stopping early past
/// `run.max_seconds` once `run.min_samples` are in.
fn time_on_thread<F>(run: &ComputeRun, name: &str, mut timed: F) -> Result<Distribution>
where
    F: FnMut(usize) -> u64 + Send + 'static,
{
    let run = run.clone();
    let name = name.to_string();
    let thread_name = name.clone();
    std::thread::Builder::new()
        .name("bench-compute".into())
        .spawn(move || {
            let rt_outcome = rt::setup_thread(run.core, run.fifo);
            let mut dist = Distribution::new(&name);
            let mut slice_start = now_ns();
            let give_up = slice_start + (run.max_seconds * 1e9) as u64;
            for k in 0..(run.warmup + run.samples) {
                let ns = timed(k);
                if k >= run.warmup {
                    dist.record_ns(ns);
                }
                let now = now_ns();
                if k >= run.warmup + run.min_samples && now > give_up {
                    break;
                }
                if now - slice_start > WORK_SLICE_NS {
                    sleep_until(now + REST_NS);
                    slice_start = now_ns();
                }
            }
            if rt_outcome.sched_fifo {
                sched_other();
            }
            dist
        })
        .map_err(|e| anyhow!("spawning the timing thread: {e}"))?
        .join()
        .map_err(|_| anyhow!("the timing thread for `{thread_name}` panicked"))
}

/// The cost of the two clock reads around each step (median of many), which every compute
/// sample includes: reported beside the figures, not subtracted.
pub fn clock_overhead_ns() -> u64 {
    let mut d = Distribution::new("clock");
    for _ in 0..10_000 {
        let a = now_ns();
        let b = now_ns();
        d.record_ns(b - a);
    }
    (d.quantile_us(0.5) * 1000.0).round() as u64
}

/// Steps the real plant simulator at `rate_hz` on absolute deadlines until `duration_s` has
/// passed: the plant process's load on its own core while the compute step is timed on the
/// other. The field follows a slow sine within ±E_max/2 so the true actuator keeps switching.
pub fn run_plant_load(
    plant: &PlantConfig,
    rate_hz: f64,
    duration_s: f64,
    core: Option<usize>,
    fifo: bool,
) -> Result<u64> {
    let period_s = 1.0 / rate_hz;
    let mut sim =
        PlantSimulator::new(plant, period_s).map_err(|e| anyhow!("building the plant: {e}"))?;
    let field_amplitude = plant
        .actuator
        .as_ref()
        .map(|a| 0.5 * a.field_max)
        .unwrap_or(1.0);
    let rt_outcome = rt::setup_thread(core, fifo);
    let period_ns = (1e9 * period_s).round() as u64;
    let cycles = (duration_s * rate_hz).round() as u64;
    let start = now_ns() + period_ns;
    for k in 0..cycles {
        sleep_until(start + k * period_ns);
        let t = k as f64 * period_s;
        std::hint::black_box(sim.step(Some(
            field_amplitude * (2.0 * std::f64::consts::PI * t).sin(),
        )));
    }
    if rt_outcome.sched_fifo {
        sched_other();
    }
    Ok(cycles)
}

/// The name of the plant's per-period work: model, integrator, substeps and the actuator's
/// kernel and quadrature, e.g. `lumped_rod trapezoid ×10, hem boundary 64xcdf`.
pub fn plant_step_name(plant: &PlantConfig) -> String {
    let word = |v: serde_json::Result<serde_json::Value>| {
        v.ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_else(|| "?".into())
    };
    let mut name = format!(
        "{} {} ×{}",
        word(serde_json::to_value(plant.model)),
        word(serde_json::to_value(plant.integrator)),
        plant.substeps
    );
    match (&plant.actuator, plant.input) {
        (Some(a), plant::simulator::InputPath::Hem) => {
            let q = &a.quadrature;
            let coercive = q.coercive_intervals * q.points_per_interval;
            let quadrature = if a.kernel == KernelKind::Boundary {
                format!("{coercive}xcdf")
            } else {
                format!(
                    "{coercive}x{}",
                    q.interaction_intervals * q.points_per_interval
                )
            };
            name += &format!(", hem {} {quadrature}", a.kernel.name());
        }
        (_, input) => name += &format!(", {}", word(serde_json::to_value(input))),
    }
    name
}

/// Times `run.samples` periods of the plant simulator (`PlantSimulator::step`: the actuator and
/// every substep of the integration) at `1/run.period_s`, on a fresh thread pinned as `run`
/// says, the field following the same slow sine as [`run_plant_load`] so the actuator keeps
/// switching. This is the plant process's own compute in each period; its budget is what the
/// period leaves after the command window.
pub fn time_plant_step(plant: &PlantConfig, run: &ComputeRun) -> Result<Distribution> {
    let mut sim =
        PlantSimulator::new(plant, run.period_s).map_err(|e| anyhow!("building the plant: {e}"))?;
    let field_amplitude = plant
        .actuator
        .as_ref()
        .map(|a| 0.5 * a.field_max)
        .unwrap_or(1.0);
    let period_s = run.period_s;
    time_on_thread(
        run,
        &format!("plant {}", plant_step_name(plant)),
        move |k| {
            let t = k as f64 * period_s;
            let field = field_amplitude * (2.0 * std::f64::consts::PI * t).sin();
            let t0 = now_ns();
            std::hint::black_box(sim.step(Some(std::hint::black_box(field))));
            now_ns() - t0
        },
    )
}
