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
//! Confidence intervals: cov(θ) = s²(JᵀJ)⁻¹ at the optimum with s² = RSS/(m − 5), the 95 %
//! interval exp(θ ± 1.96 σ_θ) (asymmetric in q̃, as the log parameterization is).

use std::cell::Cell;
use std::time::Instant;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};
use plant::hem::DensityParams;
use plant::{ActuatorParams, KernelKind};

use crate::{data_p_sat, simulate, Estimate, FitError, InitialGuess, Trajectory};

/// The names of q̃, in order (the TOML keys relative to the actuator table).
pub const NAMES: [&str; 5] = [
    "remanence",
    "reciprocal_slope",
    "density.coercive_mean",
    "density.coercive_shape",
    "density.interaction_variance",
];

/// What a lognormal × normal fit needs besides the data.
pub struct LognormalOptions<'a> {
    /// Everything the fit does not identify (kernel, quadrature, initial state, E_max,
    /// thermal, output); its density is replaced.
    pub base: ActuatorParams,
    /// Start here instead of the data-driven guess (P_R, η, Ē_c, c, b; its scale is ignored).
    pub init: Option<[f64; 5]>,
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
    /// Correlation of the estimates (in θ = ln q̃), 5 × 5.
    pub correlation: DMatrix<f64>,
    /// The start the optimizer used.
    pub start: [f64; 5],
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

/// A lognormal × normal actuator table from q̃ (unit mass: no scale).
pub fn params_from(base: &ActuatorParams, q: &[f64; 5]) -> ActuatorParams {
    let mut p = base.clone();
    p.remanence = q[0];
    p.reciprocal_slope = q[1];
    p.density = DensityParams::LognormalNormal {
        coercive_mean: q[2],
        coercive_shape: q[3],
        interaction_variance: q[4],
        scale: None,
    };
    p
}

/// Data-driven starts: P_R·M and η/M from the saturation lines, Ē_c from the zero crossings,
/// and three splits of the switching width between the coercive spread c and the interaction
/// spread σ_I = √b (the loop shape alone does not tell them apart, and the cost has a local
/// minimum for each): the fit runs from each and keeps the best.
pub fn initial_guesses(data: &[Trajectory]) -> Result<Vec<[f64; 5]>, FitError> {
    let g = InitialGuess::from_data(data)?;
    Ok([(0.3, 0.5), (0.15, 0.8), (0.5, 0.25)]
        .iter()
        .map(|&(c, frac)| {
            let sigma: f64 = frac * g.transition_width;
            [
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
        let q = [
            theta[0].exp(),
            theta[1].exp(),
            theta[2].exp(),
            theta[3].exp(),
            theta[4].exp(),
        ];
        let p = params_from(self.base, &q);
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

/// Central-difference step in θ = ln q̃.
const STEP: f64 = 1e-5;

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
        let n = self.theta.len();
        let mut j = DMatrix::zeros(self.m, n);
        for c in 0..n {
            let mut hi = self.theta.clone();
            let mut lo = self.theta.clone();
            hi[c] += STEP;
            lo[c] -= STEP;
            let d = (self.residual_at(&hi) - self.residual_at(&lo)) / (2.0 * STEP);
            j.set_column(c, &d);
        }
        Some(j)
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
    let starts = match opts.init {
        Some(q) => vec![q],
        None => initial_guesses(data)?,
    };
    let p_sat = data_p_sat(data);
    let m: usize = data.iter().map(Trajectory::len).sum();
    let evaluations = Cell::new(0);
    let mut best: Option<(f64, [f64; 5], DVector<f64>, String)> = None;
    for start in starts {
        let theta0 = DVector::from_iterator(5, start.iter().map(|v| v.ln()));
        let mut problem = Problem {
            base: &opts.base,
            data,
            p_sat,
            m,
            theta: theta0.clone(),
            residuals: None,
            evaluations: Cell::new(evaluations.get()),
            progress: opts.progress,
        };
        problem.set_params(&theta0);
        // patience bounds residual evaluations to patience·(n + 1); each Jacobian costs 2n
        // more runs, about one per iteration.
        let patience = (opts.max_evaluations / (6 * 11)).max(2);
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
        theta: theta.clone(),
        residuals: None,
        evaluations: Cell::new(evaluations.get()),
        progress: opts.progress,
    };
    let q = [
        theta[0].exp(),
        theta[1].exp(),
        theta[2].exp(),
        theta[3].exp(),
        theta[4].exp(),
    ];
    let r = problem.residual_at(&theta);
    if r.iter().all(|&v| v == REFUSED) {
        return Err(FitError::NotConverged {
            reason: "the optimum is a parameter set the model refuses".into(),
        });
    }
    let jac = problem.jacobian().expect("finite differences");
    let (estimates, correlation) = covariance(&theta, &r, &jac);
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
        .map(|k| Estimate::new(NAMES[k], theta[k], cov[(k, k)].sqrt()))
        .collect();
    (est, corr)
}
