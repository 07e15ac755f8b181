//! Lognormal × normal densities (2.11)–(2.12) by bounded Levenberg–Marquardt.
//!
//! The seed's q = [P_R, η, Ē_c, c, b, C] (2.12) is not identifiable (see the crate docs): the
//! fit uses q̃ = [P_R, η, Ē_c, c, b] with unit mass (C the exact normalization of (2.11)) and
//! optimizes θ = ln q̃, which keeps every parameter > 0 (the bound) and makes the steps
//! relative. Residuals are (model − data)/P_sat with P_sat the data's largest |P|; the
//! Jacobian is a central difference in θ (step 1e-5, relative 1e-5 in q̃), which also covers
//! the thermal kernel. The relaxation-free grid kernel is refused: its output is piecewise
//! constant in Ē_c, c and b (the relays sit at quadrature nodes), so no derivative exists —
//! the boundary kernel is the same relay model integrated in closed form over E_I.
//!
//! With the thermal kernel q̃ also holds β and τ of (2.18) (seven parameters), which loops at
//! two or more rates separate from the density spread.
//!
//! Confidence intervals: cov(θ) = s²(JᵀJ)⁻¹ at the optimum with s² = RSS/(m − n), the 95 %
//! interval exp(θ ± 1.96 σ_θ) (asymmetric in q̃, as the log parameterization is).

use std::cell::Cell;
use std::time::Instant;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};
use plant::hem::DensityParams;
use plant::{ActuatorParams, KernelKind};

use crate::{data_p_sat, simulate, Estimate, FitError, InitialGuess, Trajectory};

/// The names of q̃, in order (the TOML keys relative to the actuator table); with the thermal
/// kernel q̃ also holds β and τ of (2.18) (NOTES erratum 14).
pub const NAMES: [&str; 7] = [
    "remanence",
    "reciprocal_slope",
    "density.coercive_mean",
    "density.coercive_shape",
    "density.interaction_variance",
    "thermal.well_spread",
    "thermal.relaxation_time",
];

/// What a lognormal × normal fit needs besides the data.
pub struct LognormalOptions<'a> {
    /// Everything the fit does not identify (kernel, quadrature, initial state, E_max,
    /// thermal, output); its density is replaced.
    pub base: ActuatorParams,
    /// Start here instead of the data-driven guess (P_R, η, Ē_c, c, b, and β, τ with the
    /// thermal kernel).
    pub init: Option<Vec<f64>>,
    /// Keys of [`NAMES`] held at their start values (e.g. a density known from a slow loop,
    /// when only β and τ are wanted); their estimates are not reported.
    pub fixed: Vec<&'static str>,
    /// Stop after about this many model runs over the data.
    pub max_evaluations: usize,
    /// Called after every model run over the data with the count so far.
    pub progress: Option<&'a dyn Fn(usize)>,
}

impl LognormalOptions<'_> {
    pub fn new(base: ActuatorParams) -> Self {
        LognormalOptions {
            base,
            init: None,
            fixed: Vec::new(),
            max_evaluations: 600,
            progress: None,
        }
    }
}

/// The result: parameters (a complete actuator table), estimates with CIs, fit statistics.
#[derive(Clone, Debug)]
pub struct LognormalFit {
    pub params: ActuatorParams,
    pub estimates: Vec<Estimate>,
    /// Correlation of the estimates (in θ = ln q̃), n × n.
    pub correlation: DMatrix<f64>,
    /// The start the optimizer used.
    pub start: Vec<f64>,
    /// Model runs over the data (residual and Jacobian columns).
    pub evaluations: usize,
    pub termination: String,
    pub seconds: f64,
    /// RMS and max of (model − data), C/m², and the data's P_sat.
    pub rms: f64,
    pub max: f64,
    pub p_sat: f64,
    /// The model's output on each trajectory.
    pub model: Vec<Vec<f64>>,
}

/// A lognormal × normal actuator table from q̃ (unit mass: no scale); q̃[5..7] = (β, τ).
pub fn params_from(base: &ActuatorParams, q: &[f64]) -> ActuatorParams {
    let mut p = base.clone();
    p.remanence = q[0];
    p.reciprocal_slope = q[1];
    p.density = DensityParams::LognormalNormal {
        coercive_mean: q[2],
        coercive_shape: q[3],
        interaction_variance: q[4],
        scale: None,
    };
    if q.len() == 7 {
        let mut t = p.thermal.clone().unwrap_or(plant::hem::ThermalParams {
            temperature: None,
            volume: None,
            well_spread: None,
            relaxation_time: q[6],
            rate_beyond_coercive: Default::default(),
        });
        t.temperature = None;
        t.volume = None;
        t.well_spread = Some(q[5]);
        t.relaxation_time = q[6];
        p.thermal = Some(t);
    }
    p
}

/// Data-driven starts: P_R·M and η/M from the saturation lines, Ē_c from the zero crossings,
/// and three splits of the switching width between the coercive spread c and the interaction
/// spread σ_I = √b (the loop shape alone does not tell them apart, and the cost has a local
/// minimum for each): the fit runs from each and keeps the best.
pub fn initial_guesses(data: &[Trajectory]) -> Result<Vec<Vec<f64>>, FitError> {
    let g = InitialGuess::from_data(data)?;
    Ok([(0.3, 0.5), (0.15, 0.8), (0.5, 0.25)]
        .iter()
        .map(|&(c, frac)| {
            let sigma: f64 = frac * g.transition_width;
            vec![
                g.remanence,
                g.reciprocal_slope,
                g.coercive_field,
                c,
                sigma * sigma,
            ]
        })
        .collect())
}

struct Problem<'a> {
    base: &'a ActuatorParams,
    data: &'a [Trajectory],
    p_sat: f64,
    m: usize,
    /// Every parameter of q̃; the free ones are replaced by exp(θ).
    full: Vec<f64>,
    free: &'a [usize],
    theta: DVector<f64>,
    residuals: Option<DVector<f64>>,
    evaluations: Cell<usize>,
    progress: Option<&'a dyn Fn(usize)>,
}

/// Residual of a parameter set the model refuses (e.g. a thermal well that vanishes): large
/// and constant, so the optimizer rejects the step and shortens it.
const REFUSED: f64 = 1e3;

impl Problem<'_> {
    fn residual_at(&self, theta: &DVector<f64>) -> DVector<f64> {
        let p = params_from(self.base, &self.q(theta));
        let mut r = DVector::from_element(self.m, REFUSED);
        let mut k = 0;
        for t in self.data {
            match simulate(&p, t) {
                Ok(model) => {
                    for (a, b) in model.iter().zip(&t.polarization) {
                        r[k] = (a - b) / self.p_sat;
                        k += 1;
                    }
                }
                Err(_) => return DVector::from_element(self.m, REFUSED),
            }
        }
        let n = self.evaluations.get() + 1;
        self.evaluations.set(n);
        if let Some(f) = self.progress {
            f(n);
        }
        r
    }
}

impl Problem<'_> {
    fn q(&self, theta: &DVector<f64>) -> Vec<f64> {
        let mut q = self.full.clone();
        for (k, &i) in self.free.iter().enumerate() {
            q[i] = theta[k].exp();
        }
        q
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.theta = x.clone();
        self.residuals = Some(self.residual_at(x));
    }

    fn params(&self) -> DVector<f64> {
        self.theta.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        self.residuals.clone()
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        Some(crate::central_difference_jacobian(
            &self.theta,
            self.m,
            |x| self.residual_at(x),
        ))
    }
}

/// Fits q̃ to the data (every trajectory from `base.initial_state`).
pub fn fit_lognormal_normal(
    data: &[Trajectory],
    opts: &LognormalOptions,
) -> Result<LognormalFit, FitError> {
    let started = Instant::now();
    for (i, t) in data.iter().enumerate() {
        t.check(i)?;
    }
    if opts.base.kernel == KernelKind::RelaxationFree {
        return Err(FitError::Unsupported(
            "the relaxation_free grid kernel is piecewise constant in Ē_c, c and b, so it cannot \
             be fitted by derivatives; fit with kernel = \"boundary\" (the same relays, E_I \
             integrated exactly) and use the result with either kernel"
                .into(),
        ));
    }
    let thermal = opts.base.kernel == KernelKind::Thermal;
    let mut starts = match &opts.init {
        Some(q) => vec![q.clone()],
        None => initial_guesses(data)?,
    };
    if thermal {
        // β and τ start from the base's [thermal] table: loops at one rate do not tell them
        // apart from the density's spread, so there is no data-driven guess; two rates do.
        let Some(t) = &opts.base.thermal else {
            return Err(FitError::Unsupported(
                "the thermal fit starts β and τ from the base's [thermal] table: give \
                 thermal.relaxation_time and thermal.well_spread (e.g. --set)"
                    .into(),
            ));
        };
        let beta = t.well_spread(opts.base.reciprocal_slope);
        for q in &mut starts {
            q.truncate(5);
            q.extend([beta, t.relaxation_time]);
        }
    }
    let n = if thermal { 7 } else { 5 };
    if starts
        .iter()
        .any(|q| q.len() != n || q.iter().any(|v| !(v.is_finite() && *v > 0.0)))
    {
        return Err(FitError::Unsupported(format!(
            "the start needs {n} finite values > 0 ({})",
            NAMES[..n].join(", ")
        )));
    }
    let p_sat = data_p_sat(data);
    let m: usize = data.iter().map(Trajectory::len).sum();
    let evaluations = Cell::new(0);
    let free: Vec<usize> = (0..n)
        .filter(|&i| !opts.fixed.contains(&NAMES[i]))
        .collect();
    if free.is_empty() {
        return Err(FitError::Unsupported("every parameter is fixed".into()));
    }
    let nf = free.len();
    let mut best: Option<(f64, Vec<f64>, DVector<f64>, String)> = None;
    for start in starts {
        let theta0 = DVector::from_iterator(nf, free.iter().map(|&i| start[i].ln()));
        let mut problem = Problem {
            base: &opts.base,
            data,
            p_sat,
            m,
            full: start.clone(),
            free: &free,
            theta: theta0.clone(),
            residuals: None,
            evaluations: Cell::new(evaluations.get()),
            progress: opts.progress,
        };
        problem.set_params(&theta0);
        // patience bounds residual evaluations to patience·(n + 1); each Jacobian costs 2n
        // more runs, about one per iteration.
        let patience = (opts.max_evaluations / ((nf + 1) * (2 * nf + 1))).max(2);
        let (problem, report) = LevenbergMarquardt::new()
            .with_ftol(1e-12)
            .with_xtol(1e-10)
            .with_gtol(1e-12)
            .with_patience(patience)
            .minimize(problem);
        evaluations.set(problem.evaluations.get());
        let f = report.objective_function;
        if report.termination.was_usage_issue() || !f.is_finite() {
            continue;
        }
        if best.as_ref().is_none_or(|b| f < b.0) {
            best = Some((
                f,
                start,
                problem.theta.clone(),
                format!("{:?}", report.termination),
            ));
        }
    }
    let Some((_, start, theta, termination)) = best else {
        return Err(FitError::NotConverged {
            reason: "no start converged".into(),
        });
    };
    let problem = Problem {
        base: &opts.base,
        data,
        p_sat,
        m,
        full: start.clone(),
        free: &free,
        theta: theta.clone(),
        residuals: None,
        evaluations: Cell::new(evaluations.get()),
        progress: opts.progress,
    };
    let q = problem.q(&theta);
    let r = problem.residual_at(&theta);
    if r.iter().all(|&v| v == REFUSED) {
        return Err(FitError::NotConverged {
            reason: "the optimum is a parameter set the model refuses".into(),
        });
    }
    let jac = problem.jacobian().expect("finite differences");
    let names: Vec<&str> = free.iter().map(|&i| NAMES[i]).collect();
    let (estimates, correlation) = covariance(&names, &theta, &r, &jac);
    let params = params_from(&opts.base, &q);
    let model: Vec<Vec<f64>> = data
        .iter()
        .map(|t| simulate(&params, t))
        .collect::<Result<_, _>>()?;
    let rms = p_sat * (r.norm_squared() / m as f64).sqrt();
    let max = p_sat * r.amax();
    Ok(LognormalFit {
        params,
        estimates,
        correlation,
        start,
        evaluations: problem.evaluations.get(),
        termination,
        seconds: started.elapsed().as_secs_f64(),
        rms,
        max,
        p_sat,
        model,
    })
}

/// Estimates with 95 % CIs and their correlation from J at the optimum: cov = s²(JᵀJ)⁻¹.
fn covariance(
    names: &[&str],
    theta: &DVector<f64>,
    r: &DVector<f64>,
    jac: &DMatrix<f64>,
) -> (Vec<Estimate>, DMatrix<f64>) {
    let (m, n) = jac.shape();
    let s2 = r.norm_squared() / (m.saturating_sub(n).max(1)) as f64;
    let jtj = jac.transpose() * jac;
    let cov = jtj
        .clone()
        .cholesky()
        .map(|c| c.inverse())
        .or_else(|| jtj.pseudo_inverse(1e-300).ok())
        .unwrap_or_else(|| DMatrix::from_element(n, n, f64::INFINITY))
        * s2;
    let mut corr = DMatrix::zeros(n, n);
    for a in 0..n {
        for b in 0..n {
            corr[(a, b)] = cov[(a, b)] / (cov[(a, a)] * cov[(b, b)]).sqrt();
        }
    }
    let est = (0..n)
        .map(|k| Estimate::new(names[k], theta[k], cov[(k, k)].sqrt()))
        .collect();
    (est, corr)
}
