//! Shared pieces of the estimator's integration tests: Galerkin models, a persistently
//! exciting field, and an in-process closed loop: the plant, controller and estimator periods
//! the runtime's node processes run (`hysteron_nodes::inprocess`), in lockstep order.
#![allow(dead_code)]

use controllers::{ControlLaw, ControllerConfig};
use estimator::{Estimator, EstimatorConfig, TenthsRms};
use hysteron_base::samples::{ActuatorCommand, SensorSample};
use hysteron_nodes::controller::ControllerPeriod;
use hysteron_nodes::estimator::EstimatorPeriod;
use hysteron_nodes::inprocess::{Lockstep, Wire};
use hysteron_nodes::plant::{CommandArbiter, PlantPeriod};
use hysteron_nodes::swap::plant::Switchboard;
use plant::actuator::HysteresisActuator;
use plant::hem::DensityParams;
use plant::signal::Signal;
use plant::simulator::{InputPath, PlantConfig, PlantSimulator};
use plant::ActuatorParams;
use rand::{Rng, SeedableRng};

/// A Galerkin model on Table 2.1's centre: `na` coercive widths (spread 0.5), `nb` interaction
/// widths, a `q`×2 quadrature.
pub fn galerkin(
    kernel: &str,
    coefficients: &[f64],
    na: usize,
    nb: usize,
    q: usize,
) -> ActuatorParams {
    toml::from_str(&format!(
        r#"
        kernel = "{kernel}"
        remanence = 0.045
        reciprocal_slope = 4.0e8
        [density]
        kind = "galerkin"
        coercive_mean = 1.05e5
        coercive_shape = 0.3018
        interaction_variance = 2.1924e11
        coercive_basis = {na}
        interaction_basis = {nb}
        coercive_spread = 0.5
        coefficients = {coefficients:?}
        [quadrature]
        coercive_intervals = {q}
        interaction_intervals = {q}
    "#
    ))
    .unwrap()
}

pub fn set_coefficients(p: &mut ActuatorParams, c: &[f64]) {
    if let DensityParams::Galerkin { coefficients, .. } = &mut p.density {
        *coefficients = Some(c.to_vec());
    }
}

/// A field that ramps between random turning points in [−E_max, E_max]: it keeps opening
/// minor loops of every size, which excites every coercive node (persistent excitation).
pub struct TurningPoints {
    rng: rand_chacha::ChaCha8Rng,
    from: f64,
    to: f64,
    k: usize,
    len: usize,
    e_max: f64,
}

impl TurningPoints {
    pub fn new(seed: u64, e_max: f64) -> Self {
        Self {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            from: 0.0,
            to: 0.0,
            k: 0,
            len: 0,
            e_max,
        }
    }

    pub fn next_field(&mut self) -> f64 {
        if self.k >= self.len {
            self.from = self.to;
            self.to = self.rng.random_range(-self.e_max..self.e_max);
            self.len = self.rng.random_range(20..200);
            self.k = 0;
        }
        self.k += 1;
        self.from + (self.to - self.from) * self.k as f64 / self.len as f64
    }
}

/// The tables of a run config that the libraries own.
pub struct Scenario {
    pub rate_hz: f64,
    pub duration_s: f64,
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub estimator: Option<EstimatorConfig>,
    pub reference: Signal,
}

impl Scenario {
    pub fn load(name: &str) -> Scenario {
        let path = format!("{}/../configs/{name}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let root: toml::Table = toml::from_str(&text).unwrap();
        let group = root["group"].as_table().unwrap();
        let num = |v: &toml::Value| {
            v.as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .unwrap()
        };
        let s = Scenario {
            rate_hz: num(&group["rate_hz"]),
            duration_s: num(&group["duration_s"]),
            plant: root["plant"].clone().try_into().unwrap(),
            controller: root["controller"].clone().try_into().unwrap(),
            estimator: root.get("estimator").map(|e| e.clone().try_into().unwrap()),
            reference: root["reference"].clone().try_into().unwrap(),
        };
        s.plant.validate().unwrap();
        s.controller.validate().unwrap();
        if let Some(e) = &s.estimator {
            e.validate().unwrap();
        }
        s
    }

    pub fn cycles(&self) -> u64 {
        (self.rate_hz * self.duration_s).round() as u64
    }

    pub fn period(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// A slow change of the true actuator's Galerkin coefficients, Θ(t) = (1 − s)Θ_a + sΘ_b with
/// s(t) = (1 − cos(π t/T))/2 rising from 0 to 1 over T (a temperature drift, Figure 6.2).
#[derive(Clone)]
pub struct Drift {
    pub from: Vec<f64>,
    pub to: Vec<f64>,
    pub time: f64,
}

impl Drift {
    pub fn at(&self, t: f64, out: &mut [f64]) {
        let s = 0.5 * (1.0 - (std::f64::consts::PI * (t / self.time).clamp(0.0, 1.0)).cos());
        for ((o, a), b) in out.iter_mut().zip(&self.from).zip(&self.to) {
            *o = (1.0 - s) * a + s * b;
        }
    }
}

pub struct LoopOptions {
    /// Run the estimator (false: the inverse filter keeps its configured coefficients).
    pub estimator: bool,
    /// The estimator dies after this sample: no more updates, the controller keeps the last.
    pub kill_estimator_at: Option<u64>,
    /// Drive a drifting true actuator ourselves (the plant simulator has no drift knob): the
    /// plant's `[plant.actuator]` becomes this crate's truth and the simulator gets its force.
    pub drift: Option<Drift>,
}

pub struct LoopOutcome {
    /// u − u_d of each period (the command's u_d against the output it produced).
    pub inversion: TenthsRms,
    /// û − u of the estimator, per sample it processed.
    pub prediction: TenthsRms,
    /// y − y_m.
    pub tracking: TenthsRms,
    pub max_abs_tracking: f64,
    pub commands: u64,
    pub versions_applied: u64,
    pub final_coefficients: Vec<f64>,
    /// (t, Θ̂ applied by the controller, Θ of the truth) every 100 samples.
    pub history: Vec<(f64, Vec<f64>, Vec<f64>)>,
    pub estimator_updates: u64,
}

/// Between the nodes when the test drives a drifting true actuator itself: the controller and
/// the estimator see the truth's field and output, and the simulator (input path `Force`) gets
/// the truth's force for the commanded field.
struct Truth {
    actuator: HysteresisActuator,
    theta: Vec<f64>,
    drift: Drift,
    dt: f64,
    /// The field applied over the last period and the output it produced.
    field_applied: f64,
    u: f64,
}

impl Wire for Truth {
    fn sample(&mut self, s: &mut SensorSample) {
        s.u_measured = self.u;
        s.field_applied = self.field_applied;
    }

    fn command(&mut self, s: &SensorSample, c: &mut ActuatorCommand) {
        // the truth's coefficients over the coming period
        self.drift.at(s.t + self.dt, &mut self.theta);
        self.actuator
            .hem_mut()
            .set_galerkin_coefficients(&self.theta)
            .unwrap();
        let e_max = self.actuator.field_max();
        self.field_applied = c.v.clamp(-e_max, e_max);
        self.u = self.actuator.forward(self.field_applied, self.dt).unwrap();
        c.v = self.u;
    }
}

/// The loop of the runtime in one thread, in its lockstep order: sample k → controller →
/// command; the estimator reads sample k (field applied over period k−1 and the output it
/// produced) and a published version becomes effective at sample k + apply_delay, through the
/// controller's queue of pending updates.
pub fn run_loop(s: &Scenario, opts: &LoopOptions) -> LoopOutcome {
    let dt = s.period();
    let n = s.cycles();
    let mut plant_cfg = s.plant.clone();
    let mut truth: Option<Truth> = None;
    if let Some(d) = &opts.drift {
        let mut p = plant_cfg
            .actuator
            .take()
            .expect("drift needs [plant.actuator]");
        set_coefficients(&mut p, &d.from);
        let actuator = HysteresisActuator::new(&p).unwrap();
        truth = Some(Truth {
            u: actuator.output(),
            actuator,
            theta: d.from.clone(),
            drift: d.clone(),
            dt,
            field_applied: 0.0,
        });
        plant_cfg.input = InputPath::Force;
        // This loop drives the drift itself (through its own truth actuator), so the
        // scenario's [plant.drift] must not move a second one.
        plant_cfg.drift = None;
    }
    let arbiter = CommandArbiter::new(Switchboard::new(true, &[]), true);
    let plant = PlantPeriod::from_parts(
        PlantSimulator::new(&plant_cfg, dt).unwrap(),
        s.reference.clone(),
        n,
        (dt * 1e9) as u64,
        arbiter,
    );
    let law: Box<dyn ControlLaw> = controllers::build(&s.controller, dt, &s.reference).unwrap();
    let fallback = s.controller.inverse.as_ref().map(|i| &i.model);
    let est = match (&s.estimator, opts.estimator) {
        (Some(cfg), true) => Some(EstimatorPeriod::from_parts(
            Estimator::new(cfg, fallback).unwrap(),
            cfg.warmup_samples,
            dt,
            true,
            1,
        )),
        _ => None,
    };
    let mut g = Lockstep::new(plant, ControllerPeriod::new(law, 1), est);
    let ncoef = fallback.map_or(0, |m| m.galerkin_len());
    let mut applied = match fallback.map(|m| &m.density) {
        Some(DensityParams::Galerkin {
            coefficients: Some(c),
            ..
        }) => c.clone(),
        _ => vec![0.0; ncoef],
    };
    // the versions published, to know which coefficients the controller applied
    let mut published: Vec<(u64, Vec<f64>)> = vec![];
    let mut killed: Option<EstimatorPeriod> = None;
    let mut out = LoopOutcome {
        inversion: TenthsRms::new(n),
        prediction: TenthsRms::new(n.saturating_sub(1)),
        tracking: TenthsRms::new(n),
        max_abs_tracking: 0.0,
        commands: 0,
        versions_applied: 0,
        final_coefficients: vec![],
        history: vec![],
        estimator_updates: 0,
    };
    for seq in 0..n {
        let version = g.controller.parameter_version();
        let x = match &mut truth {
            Some(t) => g.period_via(t),
            None => g.period(),
        }
        .unwrap();
        if g.controller.parameter_version() != version {
            let v = g.controller.parameter_version();
            applied.clone_from(&published.iter().find(|(p, _)| *p == v).unwrap().1);
        }
        let cmd = x.command.expect("every sample is answered");
        out.commands += 1;
        let e = x.sample.y - cmd.ym;
        out.tracking.push(e);
        out.max_abs_tracking = out.max_abs_tracking.max(e.abs());
        if let (Some(est), true) = (&g.estimator, seq > 0) {
            out.prediction.push(est.estimator().last_prediction_error());
        }
        if let Some(u) = x.update.filter(|u| u.len > 0) {
            published.push((u.version, u.coefficients().unwrap().to_vec()));
        }
        if opts.kill_estimator_at == Some(seq) {
            killed = g.estimator.take();
        }
        let u_now = truth.as_ref().map_or(x.row.u, |t| t.u);
        out.inversion.push(u_now - cmd.u_d);
        if seq % 100 == 0 {
            let th = truth.as_ref().map_or_else(
                || match &s.plant.actuator.as_ref().map(|a| &a.density) {
                    Some(DensityParams::Galerkin {
                        coefficients: Some(c),
                        ..
                    }) => c.clone(),
                    _ => vec![],
                },
                |t| t.theta.clone(),
            );
            out.history
                .push((g.plant.simulator().time(), applied.clone(), th));
        }
    }
    out.versions_applied = g.controller.pending().applied;
    out.final_coefficients = applied;
    out.estimator_updates = g
        .estimator
        .as_ref()
        .or(killed.as_ref())
        .map_or(0, |e| e.estimator().counters().updates);
    out
}
