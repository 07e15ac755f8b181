//! Galerkin densities (2.14)–(2.17) by variable projection.
//!
//! For a relaxation-free kernel the relay states depend on the field history alone, so the
//! output is P = Σ_ab Θ_ab (E·m_ab/η − P_R·h_ab(t)) (the regressor of (6.4), see
//! [`plant::Hem::galerkin_regressor`]) and with ρ = P_R·η and Θ' = Θ/η
//!
//!   P = Σ_ab Θ'_ab (E·m_ab − ρ·h_ab(t)) = A(ρ)·Θ',  A(ρ) = A_E − ρ·A_h,
//!
//! linear in Θ' ≥ 0 for a fixed ρ: solved exactly by [`crate::nnls`]. The one nonlinear
//! parameter ρ (the product P_R·η of (2.17), the only combination identified besides the
//! mass) is searched by Levenberg–Marquardt on ln ρ over the projected residual
//! r(ρ) = A(ρ)Θ'(ρ) − P, with the Kaufman Jacobian dr/dρ = −(I − QQᵀ)·A_h·Θ' (Q spanning the
//! positive columns). Unit mass (each basis function of (2.15) has unit mass) then fixes the
//! rest: Θ = Θ'/ΣΘ', η = 1/ΣΘ' (in the units of the reference η the regressors are built
//! with), P_R = ρ/η. The basis sizes and spreads are given; its centre and widths (Ē_c, c, b)
//! are given too unless `search_basis` asks for an outer search over them as well (the
//! states do not depend on them either, but A does, nonlinearly: central differences). With
//! the `positive` initial state the poling field 2Ē_c moves with that search.

use std::cell::RefCell;
use std::time::Instant;

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{storage::Owned, DMatrix, DVector, Dyn};
use plant::hem::DensityParams;
use plant::{ActuatorParams, Hem, KernelKind};

use crate::nnls::nnls;
use crate::{data_p_sat, simulate, Estimate, FitError, InitialGuess, Trajectory};

/// What a Galerkin fit needs besides the data.
pub struct GalerkinOptions<'a> {
    /// Kernel (relaxation_free or boundary), quadrature, initial state, E_max, output, and the
    /// Galerkin basis in `density` (its coefficients are ignored).
    pub base: ActuatorParams,
    /// Start ρ = P_R·η here (V/m) instead of the saturation lines' intercept/slope.
    pub init_product: Option<f64>,
    /// Also search the basis centre and widths (Ē_c, c, b of the base's density, by
    /// Levenberg–Marquardt on their logarithms and ln ρ over the projected residual, central
    /// differences), before the exact projection at the shape found.
    pub search_basis: bool,
    /// Called after every NNLS solve with the count so far.
    pub progress: Option<&'a dyn Fn(usize)>,
}

/// The result of a Galerkin fit.
#[derive(Clone, Debug)]
pub struct GalerkinFit {
    pub params: ActuatorParams,
    /// Θ with Σ Θ = 1, coercive index major.
    pub coefficients: Vec<f64>,
    /// ρ = P_R·η, V/m.
    pub product: f64,
    /// 95 % intervals of P_R, η and every positive coefficient, from the Jacobian at the
    /// optimum (see [`estimates`]); a coefficient at its bound 0 has none.
    pub estimates: Vec<Estimate>,
    pub evaluations: usize,
    pub termination: String,
    pub seconds: f64,
    pub rms: f64,
    pub max: f64,
    pub p_sat: f64,
    pub model: Vec<Vec<f64>>,
}

/// A_E and A_h of the module docs, rows stacked over the trajectories (then any penalty
/// rows), columns the linear unknowns at η = 1; b the data (then zeros), all over P_sat.
pub(crate) struct Regressors {
    pub ae: DMatrix<f64>,
    pub ah: DMatrix<f64>,
    pub b: DVector<f64>,
}

impl Regressors {
    /// From a builder of A at a remanence r (η = 1): the state does not depend on r, so two
    /// runs at r1 and 2r1 separate the affine parts, A_h = (A1 − A2)/r1, A_E = 2A1 − A2.
    pub(crate) fn affine(
        data: &[Trajectory],
        r1: f64,
        p_sat: f64,
        build: impl Fn(f64) -> Result<DMatrix<f64>, FitError>,
    ) -> Result<Regressors, FitError> {
        let a1 = build(r1)? / p_sat;
        let a2 = build(2.0 * r1)? / p_sat;
        let ah = (&a1 - &a2) / r1;
        let ae = &a1 * 2.0 - a2;
        let m: usize = data.iter().map(Trajectory::len).sum();
        let b = DVector::from_iterator(
            m,
            data.iter()
                .flat_map(|t| t.polarization.iter().map(|p| p / p_sat)),
        );
        Ok(Regressors { ae, ah, b })
    }

    /// Appends rows `pen`·θ ≈ 0 (a penalty that does not depend on ρ).
    pub(crate) fn penalize(&mut self, pen: &DMatrix<f64>) {
        let (m, n) = self.ae.shape();
        let k = pen.nrows();
        let mut ae = DMatrix::zeros(m + k, n);
        ae.rows_mut(0, m).copy_from(&self.ae);
        ae.rows_mut(m, k).copy_from(pen);
        let mut ah = DMatrix::zeros(m + k, n);
        ah.rows_mut(0, m).copy_from(&self.ah);
        let mut b = DVector::zeros(m + k);
        b.rows_mut(0, m).copy_from(&self.b);
        self.ae = ae;
        self.ah = ah;
        self.b = b;
    }
}

/// The Galerkin regressor rows of (6.4) along the data at η = 1, P_R = r.
fn galerkin_matrix(
    base: &ActuatorParams,
    data: &[Trajectory],
    r: f64,
) -> Result<DMatrix<f64>, FitError> {
    let m: usize = data.iter().map(Trajectory::len).sum();
    let mut p = base.clone();
    p.reciprocal_slope = 1.0;
    p.remanence = r;
    let mut hem = Hem::new(&p)?;
    let n = hem.galerkin_len();
    let mut a = DMatrix::zeros(m, n);
    let mut row = vec![0.0; n];
    let mut k = 0;
    for t in data {
        hem.reset(p.initial_state);
        for s in 0..t.len() {
            hem.forward(t.field[s], t.dt(s))?;
            hem.galerkin_regressor(&mut row);
            for (c, v) in row.iter().enumerate() {
                a[(k, c)] = *v;
            }
            k += 1;
        }
    }
    Ok(a)
}

/// The outcome of [`project`]: ρ, the linear unknowns at η = 1, NNLS solves, termination.
pub(crate) struct Projected {
    pub rho: f64,
    pub theta: DVector<f64>,
    pub evaluations: usize,
    pub termination: String,
}

/// Variable projection: a coarse scan of ρ around `rho0`, then Levenberg–Marquardt on ln ρ
/// with NNLS inside.
pub(crate) fn project(
    reg: &Regressors,
    rho0: f64,
    progress: Option<&dyn Fn(usize)>,
) -> Result<Projected, FitError> {
    let mut problem = Problem {
        reg,
        progress,
        log_rho: rho0.ln(),
        cache: RefCell::new(None),
        evaluations: std::cell::Cell::new(0),
    };
    // A coarse scan for the start: the projected cost can have shallow local minima where
    // the active set changes.
    let mut best = (f64::INFINITY, rho0.ln());
    for f in [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 4.0] {
        let l = (rho0 * f).ln();
        let (_, r) = problem.solve(l);
        if r.norm_squared() < best.0 {
            best = (r.norm_squared(), l);
        }
    }
    problem.set_params(&nalgebra::Vector1::new(best.1));
    let (problem, report) = LevenbergMarquardt::new()
        .with_ftol(1e-15)
        .with_xtol(1e-15)
        .with_gtol(1e-15)
        .with_patience(200)
        .minimize(problem);
    if report.termination.was_usage_issue() && report.objective_function > 1e-20 {
        return Err(FitError::NotConverged {
            reason: format!("{:?}", report.termination),
        });
    }
    let (theta, _) = problem.solve(problem.log_rho);
    Ok(Projected {
        rho: problem.log_rho.exp(),
        theta,
        evaluations: problem.evaluations.get(),
        termination: format!("{:?}", report.termination),
    })
}

struct Problem<'a> {
    reg: &'a Regressors,
    progress: Option<&'a dyn Fn(usize)>,
    log_rho: f64,
    /// (Θ', residual) at log_rho.
    cache: RefCell<Option<(DVector<f64>, DVector<f64>)>>,
    evaluations: std::cell::Cell<usize>,
}

impl Problem<'_> {
    fn matrix(&self, rho: f64) -> DMatrix<f64> {
        &self.reg.ae - &self.reg.ah * rho
    }

    fn solve(&self, log_rho: f64) -> (DVector<f64>, DVector<f64>) {
        self.evaluations.set(self.evaluations.get() + 1);
        if let Some(f) = self.progress {
            f(self.evaluations.get());
        }
        let a = self.matrix(log_rho.exp());
        let sol = nnls(&a, &self.reg.b, None);
        let r = &a * &sol.x - &self.reg.b;
        (sol.x, r)
    }
}

impl LeastSquaresProblem<f64, Dyn, nalgebra::U1> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, nalgebra::U1>;
    type ParameterStorage = Owned<f64, nalgebra::U1>;

    fn set_params(&mut self, x: &nalgebra::Vector1<f64>) {
        self.log_rho = x[0];
        *self.cache.borrow_mut() = Some(self.solve(x[0]));
    }

    fn params(&self) -> nalgebra::Vector1<f64> {
        nalgebra::Vector1::new(self.log_rho)
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        self.cache.borrow().as_ref().map(|(_, r)| r.clone())
    }

    fn jacobian(
        &self,
    ) -> Option<nalgebra::Matrix<f64, Dyn, nalgebra::U1, Owned<f64, Dyn, nalgebra::U1>>> {
        let cache = self.cache.borrow();
        let (theta, _) = cache.as_ref()?;
        let rho = self.log_rho.exp();
        // dr/dρ = −P⊥ A_h Θ' (Kaufman), times dρ/d ln ρ = ρ.
        let v = &self.reg.ah * theta;
        let idx: Vec<usize> = (0..theta.len()).filter(|&k| theta[k] > 0.0).collect();
        let proj = if idx.is_empty() {
            v.clone()
        } else {
            let a = self.matrix(rho);
            let sub = DMatrix::from_fn(a.nrows(), idx.len(), |r, c| a[(r, idx[c])]);
            let q = sub.qr().q();
            &v - &q * q.tr_mul(&v)
        };
        Some(
            nalgebra::Matrix::<f64, Dyn, nalgebra::U1, _>::from_iterator(
                proj.len(),
                proj.iter().map(|x| -x * rho),
            ),
        )
    }
}

/// (Ē_c, c, b) of a Galerkin density.
fn shape_of(p: &ActuatorParams) -> [f64; 3] {
    match &p.density {
        DensityParams::Galerkin {
            coercive_mean,
            coercive_shape,
            interaction_variance,
            ..
        } => [*coercive_mean, *coercive_shape, *interaction_variance],
        _ => [f64::NAN; 3],
    }
}

fn set_shape(p: &mut ActuatorParams, q: &[f64; 3]) {
    if let DensityParams::Galerkin {
        coercive_mean,
        coercive_shape,
        interaction_variance,
        ..
    } = &mut p.density
    {
        *coercive_mean = q[0];
        *coercive_shape = q[1];
        *interaction_variance = q[2];
    }
}

/// The outer problem of `search_basis`: φ = [ln ρ, ln Ē_c, ln c, ln b].
struct ShapeProblem<'a> {
    base: &'a ActuatorParams,
    data: &'a [Trajectory],
    rho_ref: f64,
    p_sat: f64,
    m: usize,
    phi: DVector<f64>,
    residuals: Option<DVector<f64>>,
    solves: std::cell::Cell<usize>,
    progress: Option<&'a dyn Fn(usize)>,
}

impl ShapeProblem<'_> {
    fn residual_at(&self, phi: &DVector<f64>) -> DVector<f64> {
        let mut p = self.base.clone();
        set_shape(&mut p, &[phi[1].exp(), phi[2].exp(), phi[3].exp()]);
        let refused = DVector::from_element(self.m, 1e3);
        let Ok(reg) = Regressors::affine(self.data, self.rho_ref, self.p_sat, |r| {
            galerkin_matrix(&p, self.data, r)
        }) else {
            return refused;
        };
        let a = &reg.ae - &reg.ah * phi[0].exp();
        let x = nnls(&a, &reg.b, None).x;
        self.solves.set(self.solves.get() + 1);
        if let Some(f) = self.progress {
            f(self.solves.get());
        }
        &a * x - &reg.b
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for ShapeProblem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.phi = x.clone();
        self.residuals = Some(self.residual_at(x));
    }

    fn params(&self) -> DVector<f64> {
        self.phi.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        self.residuals.clone()
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        Some(crate::central_difference_jacobian(&self.phi, self.m, |x| {
            self.residual_at(x)
        }))
    }
}

/// Searches (Ē_c, c, b) with ρ; returns the shape and the NNLS solves used.
fn search_shape(
    base: &ActuatorParams,
    data: &[Trajectory],
    rho0: f64,
    p_sat: f64,
    progress: Option<&dyn Fn(usize)>,
) -> Result<([f64; 3], usize), FitError> {
    let s = shape_of(base);
    let phi0 = DVector::from_vec(vec![rho0.ln(), s[0].ln(), s[1].ln(), s[2].ln()]);
    let mut problem = ShapeProblem {
        base,
        data,
        rho_ref: rho0,
        p_sat,
        m: data.iter().map(Trajectory::len).sum(),
        phi: phi0.clone(),
        residuals: None,
        solves: std::cell::Cell::new(0),
        progress,
    };
    problem.set_params(&phi0);
    let (problem, report) = LevenbergMarquardt::new()
        .with_ftol(1e-10)
        .with_xtol(1e-10)
        .with_patience(20)
        .minimize(problem);
    if report.termination.was_usage_issue() {
        return Err(FitError::NotConverged {
            reason: format!("basis search: {:?}", report.termination),
        });
    }
    let phi = &problem.phi;
    Ok((
        [phi[1].exp(), phi[2].exp(), phi[3].exp()],
        problem.solves.get(),
    ))
}

/// Standard errors at the optimum, by the Gauss–Newton covariance s²(JᵀJ)⁻¹ of the unknowns
/// x = (Θ'_F, ρ) over the free set F (the positive coefficients: those at the bound 0 are held
/// there, as the active set holds them), with J = [A(ρ)_F, −A_h·Θ'] and s² the residual
/// variance on n − |F| − 1 degrees of freedom, carried to the reported P_R = ρ·m, η = 1/m and
/// Θ_i = Θ'_i/m (m = ΣΘ') by their gradients (the delta method), and written as log-normal
/// intervals (every reported value is positive). With `search_basis` the intervals are
/// conditional on the basis found.
fn estimates(reg: &Regressors, rho: f64, theta_p: &DVector<f64>) -> Vec<Estimate> {
    let free: Vec<usize> = (0..theta_p.len()).filter(|&i| theta_p[i] > 0.0).collect();
    let (n, k) = (reg.b.len(), free.len() + 1);
    if n <= k {
        return Vec::new();
    }
    let a = &reg.ae - &reg.ah * rho;
    let residual = &a * theta_p - &reg.b;
    let s2 = residual.norm_squared() / (n - k) as f64;
    let mut j = DMatrix::zeros(n, k);
    for (c, &i) in free.iter().enumerate() {
        j.set_column(c, &a.column(i));
    }
    j.set_column(k - 1, &(-(&reg.ah * theta_p)));
    let Some(inv) = (j.transpose() * &j).try_inverse() else {
        return Vec::new();
    };
    let cov = inv * s2;
    let m: f64 = theta_p.sum();
    let std = |g: &DVector<f64>| (g.transpose() * &cov * g)[(0, 0)].max(0.0).sqrt();
    let mut out = Vec::new();
    let mut push = |name: String, value: f64, g: DVector<f64>| {
        out.push(Estimate::new(&name, value.ln(), std(&g) / value));
    };
    // P_R = ρ·m: ∂/∂Θ'_j = ρ, ∂/∂ρ = m.
    let mut g = DVector::from_element(k, rho);
    g[k - 1] = m;
    push("remanence".into(), rho * m, g);
    // η = 1/m: ∂/∂Θ'_j = −1/m².
    let mut g = DVector::from_element(k, -1.0 / (m * m));
    g[k - 1] = 0.0;
    push("reciprocal_slope".into(), 1.0 / m, g);
    // Θ_i = Θ'_i/m: ∂/∂Θ'_j = δ_ij/m − Θ'_i/m².
    for (c, &i) in free.iter().enumerate() {
        let mut g = DVector::from_element(k, -theta_p[i] / (m * m));
        g[c] += 1.0 / m;
        g[k - 1] = 0.0;
        push(format!("density.coefficients[{i}]"), theta_p[i] / m, g);
    }
    out
}

/// Fits Θ and ρ to the data; see the module docs.
pub fn fit_galerkin(data: &[Trajectory], opts: &GalerkinOptions) -> Result<GalerkinFit, FitError> {
    let started = Instant::now();
    for (i, t) in data.iter().enumerate() {
        t.check(i)?;
    }
    if !matches!(opts.base.density, DensityParams::Galerkin { .. }) {
        return Err(FitError::Unsupported(
            "a Galerkin fit needs density.kind = \"galerkin\" in the base parameters (the basis)"
                .into(),
        ));
    }
    if opts.base.kernel == KernelKind::Thermal {
        return Err(FitError::Unsupported(
            "the Galerkin fit needs a relaxation-free kernel (relaxation_free or boundary): with \
             the thermal kernel the dipole fractions depend on P_R and η, so the output is not \
             linear in Θ"
                .into(),
        ));
    }
    let p_sat = data_p_sat(data);
    let rho0 = match opts.init_product {
        Some(r) => r,
        None => {
            let g = InitialGuess::from_data(data)?;
            g.remanence * g.reciprocal_slope
        }
    };
    let mut base = opts.base.clone();
    let mut evaluations = 0;
    if opts.search_basis {
        let (shape, n) = search_shape(&base, data, rho0, p_sat, opts.progress)?;
        evaluations += n;
        set_shape(&mut base, &shape);
    }
    let reg = Regressors::affine(data, rho0, p_sat, |r| galerkin_matrix(&base, data, r))?;
    let Projected {
        rho,
        theta: theta_p,
        evaluations: solves,
        termination,
    } = project(&reg, rho0, opts.progress)?;
    let evaluations = evaluations + solves;
    let mass: f64 = theta_p.sum();
    if mass <= 0.0 {
        return Err(FitError::NotConverged {
            reason: "every coefficient is zero".into(),
        });
    }
    let estimates = estimates(&reg, rho, &theta_p);
    let coefficients: Vec<f64> = theta_p.iter().map(|v| v / mass).collect();
    let eta = 1.0 / mass;
    let mut params = base;
    params.reciprocal_slope = eta;
    params.remanence = rho / eta;
    if let DensityParams::Galerkin {
        coefficients: c, ..
    } = &mut params.density
    {
        *c = Some(coefficients.clone());
    }
    let model: Vec<Vec<f64>> = data
        .iter()
        .map(|t| simulate(&params, t))
        .collect::<Result<_, _>>()?;
    let (rms, max) = crate::residual_stats(data, &model);
    Ok(GalerkinFit {
        params,
        coefficients,
        product: rho,
        estimates,
        evaluations,
        termination,
        seconds: started.elapsed().as_secs_f64(),
        rms,
        max,
        p_sat,
        model,
    })
}
