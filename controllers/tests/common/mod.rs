//! Runs a `configs/*.toml` scenario in-process and deterministically: the plant and the
//! controller periods the runtime's node processes run (`hysteron_nodes::inprocess`), in
//! lockstep order (sample k → command k → the plant integrates period k with it). Loading the
//! scenario through the libraries' own serde structs also checks the file.
#![allow(dead_code, clippy::needless_range_loop)]

use std::ops::DerefMut;
use std::path::PathBuf;

use controllers::{build, ControlLaw, ControllerConfig};
use hysteron_nodes::controller::ControllerPeriod;
use hysteron_nodes::inprocess::Lockstep;
use hysteron_nodes::plant::{CommandArbiter, PlantPeriod};
use hysteron_nodes::swap::plant::Switchboard;
use plant::signal::Signal;
use plant::simulator::{PlantConfig, PlantSimulator};

/// The tables of a scenario the loop needs.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub rate_hz: f64,
    pub duration_s: f64,
    pub plant: PlantConfig,
    pub controller: ControllerConfig,
    pub reference: Signal,
}

pub fn config_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
        .join(format!("{name}.toml"))
}

fn table<T: serde::de::DeserializeOwned>(root: &toml::Table, key: &str, file: &str) -> T {
    let v = root
        .get(key)
        .unwrap_or_else(|| panic!("{file}: missing [{key}]"))
        .clone();
    v.try_into()
        .unwrap_or_else(|e| panic!("{file}: [{key}] does not parse: {e}"))
}

/// Loads and validates `configs/<name>.toml`.
pub fn load(name: &str) -> Scenario {
    let path = config_path(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let root: toml::Table = toml::from_str(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let group = root
        .get("group")
        .and_then(|g| g.as_table())
        .unwrap_or_else(|| panic!("{name}: missing [group]"));
    let num = |k: &str| -> f64 {
        let v = group
            .get(k)
            .unwrap_or_else(|| panic!("{name}: missing group.{k}"));
        v.as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .unwrap_or_else(|| panic!("{name}: group.{k} is not a number"))
    };
    let s = Scenario {
        name: name.to_string(),
        rate_hz: num("rate_hz"),
        duration_s: num("duration_s"),
        plant: table(&root, "plant", name),
        controller: table(&root, "controller", name),
        reference: table(&root, "reference", name),
    };
    s.plant
        .validate()
        .unwrap_or_else(|e| panic!("{name}: plant: {}", e.prefixed("plant")));
    s.controller
        .validate()
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    s.reference
        .validate("reference")
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    s
}

/// One row per period.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    pub dt: f64,
    pub t: Vec<f64>,
    pub r: Vec<f64>,
    pub ym: Vec<f64>,
    pub y: Vec<f64>,
    pub ydot: Vec<f64>,
    pub u_d: Vec<f64>,
    pub v: Vec<f64>,
    pub u: Vec<f64>,
    pub sigma: Vec<f64>,
}

impl Trace {
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Index of the first sample at or after time t.
    pub fn index_at(&self, t: f64) -> usize {
        self.t
            .iter()
            .position(|&x| x >= t - 1e-12)
            .unwrap_or(self.len())
    }

    /// RMS of a[i] − b[i] over [t0, t1).
    pub fn rms_diff(&self, a: &[f64], b: &[f64], t0: f64, t1: f64) -> f64 {
        let (i0, i1) = (self.index_at(t0), self.index_at(t1));
        let n = (i1 - i0).max(1) as f64;
        ((i0..i1).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>() / n).sqrt()
    }

    /// max |a[i] − b[i]| over [t0, t1).
    pub fn max_diff(&self, a: &[f64], b: &[f64], t0: f64, t1: f64) -> f64 {
        let (i0, i1) = (self.index_at(t0), self.index_at(t1));
        (i0..i1).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max)
    }

    /// max |a[i]| over [t0, t1).
    pub fn max_abs(&self, a: &[f64], t0: f64, t1: f64) -> f64 {
        let (i0, i1) = (self.index_at(t0), self.index_at(t1));
        (i0..i1).map(|i| a[i].abs()).fold(0.0, f64::max)
    }

    /// Tracking error y − ym over the last quarter, RMS.
    pub fn rms_last_quarter(&self) -> f64 {
        let t_end = self.t[self.len() - 1] + self.dt;
        self.rms_diff(&self.y, &self.ym, 0.75 * t_end, t_end)
    }

    /// u − u_d (inversion error where u is measured).
    pub fn inversion_error_max(&self, t0: f64, t1: f64) -> f64 {
        self.max_diff(&self.u, &self.u_d, t0, t1)
    }

    /// Amplitude and phase φ of the least-squares fit s(t) ≈ A cos(ωt − φ) + c over [t0, t1)
    /// (the normal equations of [cos ωt, sin ωt, 1], so a window that is not a whole number of
    /// periods is no bias).
    pub fn sinusoid_fit(&self, s: &[f64], omega: f64, t0: f64, t1: f64) -> (f64, f64) {
        self.multisine_fit(s, &[omega], t0, t1)[0]
    }

    /// Least-squares fit of s(t) ≈ Σ_k A_k cos(ω_k t − φ_k) + c over [t0, t1); (A_k, φ_k).
    pub fn multisine_fit(&self, s: &[f64], omegas: &[f64], t0: f64, t1: f64) -> Vec<(f64, f64)> {
        let (i0, i1) = (self.index_at(t0), self.index_at(t1));
        let n = 2 * omegas.len() + 1;
        let mut m = vec![vec![0.0f64; n + 1]; n];
        let mut basis = vec![0.0; n];
        for i in i0..i1 {
            for (k, w) in omegas.iter().enumerate() {
                basis[2 * k] = (w * self.t[i]).cos();
                basis[2 * k + 1] = (w * self.t[i]).sin();
            }
            basis[n - 1] = 1.0;
            for a in 0..n {
                m[a][n] += basis[a] * s[i];
                for b in 0..n {
                    m[a][b] += basis[a] * basis[b];
                }
            }
        }
        // Gaussian elimination with partial pivoting
        for c in 0..n {
            let p = (c..n)
                .max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))
                .unwrap();
            m.swap(c, p);
            for r in 0..n {
                if r != c {
                    let f = m[r][c] / m[c][c];
                    for k in c..=n {
                        m[r][k] -= f * m[c][k];
                    }
                }
            }
        }
        let x: Vec<f64> = (0..n).map(|r| m[r][n] / m[r][r]).collect();
        // a cos + b sin = A cos(ωt − φ) with A = √(a² + b²), φ = atan2(b, a)
        (0..omegas.len())
            .map(|k| {
                let (a, b) = (x[2 * k], x[2 * k + 1]);
                ((a * a + b * b).sqrt(), b.atan2(a))
            })
            .collect()
    }

    /// The delay d (s, in [0, 2π/ω)) by which `lagging` follows `leading` at frequency ω over
    /// [t0, t1): the difference of their fitted phases over ω.
    pub fn lag_at(&self, leading: &[f64], lagging: &[f64], omega: f64, t0: f64, t1: f64) -> f64 {
        let d = self.sinusoid_fit(lagging, omega, t0, t1).1
            - self.sinusoid_fit(leading, omega, t0, t1).1;
        wrap_lag(d, omega)
    }
}

/// A phase difference as a delay in [0, 2π/ω).
pub fn wrap_lag(mut d: f64, omega: f64) -> f64 {
    while d < 0.0 {
        d += std::f64::consts::TAU;
    }
    while d >= std::f64::consts::TAU {
        d -= std::f64::consts::TAU;
    }
    d / omega
}

/// Runs the scenario for `duration` (default the file's) with the law built from `controller`.
pub fn run_with(s: &Scenario, controller: &ControllerConfig, duration: Option<f64>) -> Trace {
    let dt = 1.0 / s.rate_hz;
    let mut law = build(controller, dt, &s.reference).unwrap_or_else(|e| panic!("{}: {e}", s.name));
    run_law(s, law.as_mut(), duration)
}

/// Runs the scenario as configured.
pub fn run(s: &Scenario, duration: Option<f64>) -> Trace {
    run_with(s, &s.controller, duration)
}

/// The scenario's plant and a controller around `law`, for `duration` (default the file's).
fn group<L>(s: &Scenario, law: L, duration: Option<f64>) -> Lockstep<L>
where
    L: DerefMut,
    L::Target: ControlLaw,
{
    let dt = 1.0 / s.rate_hz;
    let sim = PlantSimulator::new(&s.plant, dt).unwrap_or_else(|e| panic!("{}: {e}", s.name));
    let n = (duration.unwrap_or(s.duration_s) * s.rate_hz).round() as u64;
    let arbiter = CommandArbiter::new(Switchboard::new(true, &[]), true);
    let plant = PlantPeriod::from_parts(
        sim,
        s.reference.clone(),
        n,
        (1e9 / s.rate_hz) as u64,
        arbiter,
    );
    Lockstep::new(plant, ControllerPeriod::new(law, 1), None)
}

/// Runs a given law in the scenario's plant.
pub fn run_law(s: &Scenario, law: &mut dyn ControlLaw, duration: Option<f64>) -> Trace {
    run_group(s, group(s, law, duration), |_| {})
}

/// Runs a concrete law and calls `each(law)` after every step (to watch its estimates).
pub fn run_watch<L: ControlLaw>(
    s: &Scenario,
    law: &mut L,
    duration: Option<f64>,
    mut each: impl FnMut(&L),
) -> Trace {
    run_group(s, group(s, law, duration), |l| each(l))
}

fn run_group<L>(s: &Scenario, mut g: Lockstep<L>, mut each: impl FnMut(&L::Target)) -> Trace
where
    L: DerefMut,
    L::Target: ControlLaw,
{
    let mut tr = Trace {
        dt: 1.0 / s.rate_hz,
        ..Default::default()
    };
    while !g.done() {
        let x = g.period().expect("an in-process period");
        each(g.controller.law());
        let (s, cmd) = (x.sample, x.command.expect("every sample is answered"));
        tr.t.push(s.t);
        tr.r.push(s.r);
        tr.ym.push(cmd.ym);
        tr.y.push(s.y);
        tr.ydot.push(s.ydot);
        tr.u_d.push(cmd.u_d);
        tr.v.push(cmd.v);
        tr.sigma.push(cmd.sigma);
        // u is the actuator output produced by this period's field
        tr.u.push(x.row.u);
    }
    tr
}

/// Prints one row of the closing table: scenario | seed's statement | our figure | why.
pub fn figure(scenario: &str, seed: &str, ours: &str, why: &str) {
    println!("FIGURE {scenario} | {seed} | {ours} | {why}");
}

/// The last time |a − b| exceeded `level` (0 if never): after it the error stays below.
pub fn settle_time(tr: &Trace, a: &[f64], b: &[f64], level: f64) -> f64 {
    let mut last = None;
    for i in 0..tr.len() {
        if (a[i] - b[i]).abs() > level {
            last = Some(i);
        }
    }
    last.map_or(0.0, |i| tr.t[i] + tr.dt)
}
