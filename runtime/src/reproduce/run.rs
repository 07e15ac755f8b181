//! One scenario of `configs/` run in process and in lockstep: the same period state machines
//! the node processes run (`hysteron_nodes::inprocess`), so its rows equal those of
//! `hysteron up CONFIG --set group.mode=lockstep`'s `trace.csv`, bit for bit, and two runs are
//! identical. Runs are cached by (config, overrides): a claim and a figure on the same
//! scenario share one run.

use crate::config::{self, Input};
use crate::error::CliError;
use anyhow::Context;
use controllers::mrac::Mrac;
use controllers::{ControlLaw, ControllerKind};
use hysteron_nodes::controller::ControllerPeriod;
use hysteron_nodes::estimator::EstimatorPeriod;
use hysteron_nodes::inprocess::Lockstep;
use hysteron_nodes::plant::PlantPeriod;
use std::collections::BTreeMap;
use std::ops::DerefMut;
use std::path::{Path, PathBuf};

/// The columns of one run, one entry per period.
#[derive(Debug, Default, Clone)]
pub struct Run {
    /// Period of the run (s).
    pub dt: f64,
    /// Time of sample k.
    pub t: Vec<f64>,
    /// Reference r.
    pub r: Vec<f64>,
    /// The controller's desired output y_m (reference model, predictor or x_d).
    pub ym: Vec<f64>,
    /// Position y.
    pub y: Vec<f64>,
    /// Desired actuator output u_d.
    pub u_d: Vec<f64>,
    /// Actuator output u.
    pub u: Vec<f64>,
    /// Field v.
    pub v: Vec<f64>,
    /// The estimator's prediction error after sample k (NaN where none runs).
    pub pred: Vec<f64>,
    /// MRAC's estimates Θ̂ = [a_r, a_x, a_ẋ, d] after step k, one column each (empty for
    /// another law).
    pub theta: Vec<Vec<f64>>,
    /// The estimator's coefficients after sample k, one column each (empty where none runs).
    pub coef: Vec<Vec<f64>>,
}

impl Run {
    /// Column `name`: y, ym, r, u_d, u, v, pred, a difference e = y − ym, y-r, inv = u − u_d,
    /// MRAC's estimate thetaI or the estimator's coefficient coefI (I from 0).
    pub fn signal(&self, name: &str) -> Option<Vec<f64>> {
        let diff = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x - y).collect();
        let column =
            |cols: &[Vec<f64>], i: &str| i.parse::<usize>().ok().and_then(|i| cols.get(i).cloned());
        if let Some(i) = name.strip_prefix("theta") {
            return column(&self.theta, i);
        }
        if let Some(i) = name.strip_prefix("coef") {
            return column(&self.coef, i);
        }
        Some(match name {
            "y" => self.y.clone(),
            "ym" => self.ym.clone(),
            "r" => self.r.clone(),
            "u_d" => self.u_d.clone(),
            "u" => self.u.clone(),
            "v" => self.v.clone(),
            "pred" => self.pred.clone(),
            "e" => diff(&self.y, &self.ym),
            "y-r" => diff(&self.y, &self.r),
            "inv" => diff(&self.u, &self.u_d),
            _ => return None,
        })
    }

    /// Index of the first sample at or after time `t`.
    pub fn index_at(&self, t: f64) -> usize {
        self.t.partition_point(|&x| x < t - 1e-12)
    }

    /// Run end (s).
    pub fn end(&self) -> f64 {
        self.t.last().map_or(0.0, |t| t + self.dt)
    }

    /// The sample range of a window [t0, t1) in seconds; negative bounds count from the end.
    pub fn window(&self, w: Option<[f64; 2]>) -> std::ops::Range<usize> {
        let end = self.end();
        let [a, b] = w.unwrap_or([0.75 * end, end]);
        let at = |x: f64| if x < 0.0 { end + x } else { x };
        self.index_at(at(a))..self.index_at(at(b)).max(self.index_at(at(a)))
    }
}

/// Where the scenarios live and what every run gets on top of its own overrides.
pub struct Runner {
    configs: PathBuf,
    extra: Vec<String>,
    cache: BTreeMap<(String, Vec<String>), Run>,
}

impl Runner {
    /// Scenarios from `configs`; `extra` are the command line's `--set [CONFIG:]KEY=VALUE`.
    pub fn new(configs: PathBuf, extra: Vec<String>) -> Self {
        Runner {
            configs,
            extra,
            cache: BTreeMap::new(),
        }
    }

    /// The overrides a run of `config` gets: lockstep first, then the row's, then the
    /// command line's (unscoped ones, and those scoped to this config).
    pub fn overrides(&self, config: &str, sets: &[String]) -> Vec<String> {
        let mut all = vec!["group.mode=lockstep".to_string()];
        all.extend(sets.iter().cloned());
        for s in &self.extra {
            match s.split_once(':') {
                Some((scope, kv)) if !scope.contains('=') => {
                    if scope == config {
                        all.push(kv.to_string());
                    }
                }
                _ => all.push(s.clone()),
            }
        }
        all
    }

    /// The path of `configs/<config>.toml`.
    pub fn path(&self, config: &str) -> PathBuf {
        self.configs.join(format!("{config}.toml"))
    }

    /// Loads `configs/<config>.toml` with `sets` (an invalid one is exit 2).
    pub fn load(&self, config: &str, sets: &[String]) -> Result<config::RunConfig, CliError> {
        let path = self.path(config);
        if !path.is_file() {
            crate::invalid!(
                "no scenario {} (looked in {})",
                config,
                self.configs.display()
            );
        }
        Ok(config::load(&Input::File(path), &self.overrides(config, sets))?.config)
    }

    /// The run of `config` with `sets`, run once.
    pub fn run(&mut self, config: &str, sets: &[String]) -> Result<&Run, CliError> {
        let key = (config.to_string(), sets.to_vec());
        if !self.cache.contains_key(&key) {
            let cfg = self.load(config, sets)?;
            let run = lockstep(&cfg).with_context(|| format!("running {config} in process"))?;
            self.cache.insert(key.clone(), run);
        }
        Ok(&self.cache[&key])
    }
}

/// Every period of `cfg`, in process. An MRAC law is built as itself (as `controllers::build`
/// builds it) so its estimates can be read after each step.
fn lockstep(cfg: &config::RunConfig) -> anyhow::Result<Run> {
    if cfg.controller.kind == ControllerKind::Mrac {
        cfg.controller.validate()?;
        let law = Box::new(Mrac::new(&cfg.controller, cfg.group.period_s())?);
        let estimator = match cfg.estimator_enabled() {
            true => Some(EstimatorPeriod::new(cfg, 1)?),
            false => None,
        };
        let mut g = Lockstep::new(
            PlantPeriod::new(cfg)?,
            ControllerPeriod::new(law, 1),
            estimator,
        );
        return drive(&mut g, cfg, |law: &Mrac| Some(law.estimates()));
    }
    drive(
        &mut Lockstep::from_config(cfg)?,
        cfg,
        |_: &(dyn ControlLaw + 'static)| None,
    )
}

/// Runs every period of `g`; `estimates` reads the law's Θ̂ after each step.
fn drive<L>(
    g: &mut Lockstep<L>,
    cfg: &config::RunConfig,
    estimates: impl Fn(&L::Target) -> Option<[f64; 4]>,
) -> anyhow::Result<Run>
where
    L: DerefMut,
    L::Target: ControlLaw,
{
    let n = cfg.group.cycles() as usize;
    let mut run = Run {
        dt: cfg.group.period_s(),
        ..Default::default()
    };
    for col in [
        &mut run.t,
        &mut run.r,
        &mut run.ym,
        &mut run.y,
        &mut run.u_d,
        &mut run.u,
        &mut run.v,
        &mut run.pred,
    ] {
        col.reserve(n);
    }
    while !g.done() {
        let x = g.period()?;
        let row = x.row;
        run.t.push(row.t);
        run.r.push(row.r);
        run.ym.push(row.ym);
        run.y.push(row.y);
        run.u_d.push(row.u_d);
        run.u.push(row.u);
        run.v.push(row.v);
        run.pred.push(match &g.estimator {
            Some(e) if row.seq > 0 => e.estimator().last_prediction_error(),
            _ => f64::NAN,
        });
        if let Some(th) = estimates(g.controller.law()) {
            push_columns(&mut run.theta, &th);
        }
        if let Some(e) = &g.estimator {
            push_columns(&mut run.coef, e.estimator().coefficients());
        }
    }
    Ok(run)
}

fn push_columns(cols: &mut Vec<Vec<f64>>, values: &[f64]) {
    cols.resize_with(cols.len().max(values.len()), Vec::new);
    for (c, v) in cols.iter_mut().zip(values) {
        c.push(*v);
    }
}

/// `configs/` of the workspace: `./configs` when it holds the scenarios (a run from the
/// workspace root), else the one beside the sources this binary was built from.
pub fn default_configs() -> PathBuf {
    let here = Path::new("configs");
    if here.join("mrac_sine.toml").is_file() {
        return here.to_path_buf();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}
