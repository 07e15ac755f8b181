//! General densities (2.13): the joint density values ν_ij = ν(E_ci, E_Ij) at the quadrature
//! nodes, with Tikhonov smoothing.
//!
//! With the relaxation-free grid kernel the relay states depend on the field history alone,
//! so for a fixed ρ = P_R·η the output is linear in ν/η ≥ 0, exactly as for the Galerkin
//! expansion ([`crate::galerkin`]): the same variable projection, NNLS inside, applies. The
//! interaction density is kept symmetric about 0 (constraint 3 of §2.1.2) by tying the
//! mirrored nodes ν_i,j = ν_i,N_I−1−j. The seed notes that general densities fit better but
//! turn multi-modal and non-physical; the smoothing adds λ·‖Lν‖² with L the second
//! differences of ν along both axes of the grid (non-negativity stays exact). λ is given
//! relative: λ_rel·‖A‖²_F/‖L‖²_F, so it does not depend on the units.
//!
//! The `positive` initial state poles at the density-weighted mean coercive field, which
//! would make the states depend on ν: the fit fixes `poling_field` (2Ē_c of the data's zero
//! crossings unless the base gives one).

use std::time::Instant;

use nalgebra::DMatrix;
use plant::hem::DensityParams;
use plant::{ActuatorParams, Hem, KernelKind};

use crate::galerkin::{project, Projected, Regressors};
use crate::{data_p_sat, simulate, FitError, InitialGuess, Trajectory};

/// What a general-density fit needs besides the data.
pub struct GeneralOptions<'a> {
    /// The grid: kernel relaxation_free, quadrature (with coercive_max and interaction_max),
    /// initial state, E_max, output. Its density is replaced.
    pub base: ActuatorParams,
    /// λ_rel of the module docs; 0 for none.
    pub smoothing: f64,
    /// Order of the differences in L: 1 (gradient) or 2 (curvature).
    pub order: usize,
    /// Weight of the identity rows in L relative to the differences (0: differences only).
    pub decay: f64,
    /// Called with the count of model runs (two per unknown) and then NNLS solves so far.
    pub progress: Option<&'a dyn Fn(usize)>,
}

#[derive(Clone, Debug)]
pub struct GeneralFit {
    pub params: ActuatorParams,
    /// ν_ij (unit mass on the quadrature), coercive node major, N_c × N_I.
    pub weights: Vec<f64>,
    pub nc: usize,
    pub ni: usize,
    pub product: f64,
    pub evaluations: usize,
    pub termination: String,
    pub seconds: f64,
    pub rms: f64,
    pub max: f64,
    pub p_sat: f64,
    pub model: Vec<Vec<f64>>,
}

/// Output of the model at η = 1, P_R = r for the density ν = the indicator of the given
/// cells (a mirrored pair); the columns of A.
fn column(
    base: &ActuatorParams,
    data: &[Trajectory],
    r: f64,
    cells: &[usize],
    ncells: usize,
) -> Result<Vec<f64>, FitError> {
    let mut p = base.clone();
    p.reciprocal_slope = 1.0;
    p.remanence = r;
    let mut w = vec![0.0; ncells];
    for &c in cells {
        w[c] = 1.0;
    }
    p.density = DensityParams::General {
        weights: Some(w),
        coercive_values: None,
        interaction_values: None,
    };
    let mut out = Vec::new();
    for t in data {
        let mut hem = Hem::new(&p)?;
        for s in 0..t.len() {
            out.push(hem.forward(t.field[s], t.dt(s))?);
        }
    }
    Ok(out)
}

/// The unknowns: one per coercive node and mirrored pair of interaction nodes.
fn unknowns(nc: usize, ni: usize) -> Vec<Vec<usize>> {
    let mut u = Vec::new();
    for i in 0..nc {
        for j in 0..ni.div_ceil(2) {
            let (a, b) = (i * ni + j, i * ni + (ni - 1 - j));
            u.push(if a == b { vec![a] } else { vec![a, b] });
        }
    }
    u
}

/// Fits ν (and ρ) to the data; see the module docs.
pub fn fit_general(data: &[Trajectory], opts: &GeneralOptions) -> Result<GeneralFit, FitError> {
    let started = Instant::now();
    for (i, t) in data.iter().enumerate() {
        t.check(i)?;
    }
    if opts.base.kernel != KernelKind::RelaxationFree {
        return Err(FitError::Unsupported(
            "a general density needs kernel = \"relaxation_free\" (the boundary kernel integrates \
             a normal interaction density in closed form; the thermal kernel is not linear in ν)"
                .into(),
        ));
    }
    let q = &opts.base.quadrature;
    if q.coercive_max.is_none() || q.interaction_max.is_none() {
        return Err(FitError::Unsupported(
            "a general density needs quadrature.coercive_max and quadrature.interaction_max (V/m)"
                .into(),
        ));
    }
    let g = InitialGuess::from_data(data)?;
    let mut base = opts.base.clone();
    if base.poling_field.is_none() {
        base.poling_field = Some(2.0 * g.coercive_field);
    }
    let nc = q.coercive_intervals * q.points_per_interval;
    let ni = q.interaction_intervals * q.points_per_interval;
    let ncells = nc * ni;
    let groups = unknowns(nc, ni);
    let nh = ni.div_ceil(2);
    let p_sat = data_p_sat(data);
    let rho0 = g.remanence * g.reciprocal_slope;
    let m: usize = data.iter().map(Trajectory::len).sum();
    let runs = std::cell::Cell::new(0usize);
    let mut reg = Regressors::affine(data, rho0, p_sat, |r| {
        let mut a = DMatrix::zeros(m, groups.len());
        for (c, cells) in groups.iter().enumerate() {
            let col = column(&base, data, r, cells, ncells)?;
            runs.set(runs.get() + 1);
            if let Some(f) = opts.progress {
                f(runs.get());
            }
            a.set_column(c, &nalgebra::DVector::from_vec(col));
        }
        Ok(a)
    })?;
    if opts.smoothing > 0.0 {
        // Second differences along the coercive axis (per interaction node) and along the
        // interaction axis (per coercive node, over the full mirrored row).
        let idx = |i: usize, j: usize| i * nh + j.min(ni - 1 - j);
        let stencil: &[f64] = if opts.order == 1 {
            &[-1.0, 1.0]
        } else {
            &[1.0, -2.0, 1.0]
        };
        let w = stencil.len();
        let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
        for j in 0..nh {
            for i in 0..(nc + 1).saturating_sub(w) {
                rows.push((0..w).map(|k| (idx(i + k, j), stencil[k])).collect());
            }
        }
        for i in 0..nc {
            for j in 0..(ni + 1).saturating_sub(w) {
                rows.push((0..w).map(|k| (idx(i, j + k), stencil[k])).collect());
            }
        }
        // Zeroth order as well: a constant (order 1) or linear (order 2) density is free under
        // the differences alone, and the data leave much of the grid unresolved (relays whose
        // switching fields no turning point of the data separates), so without it the
        // unresolved mass spreads as a non-decaying tail.
        for c in 0..groups.len() {
            rows.push(vec![(c, opts.decay)]);
        }
        let mut l: DMatrix<f64> = DMatrix::zeros(rows.len(), groups.len());
        for (r, row) in rows.iter().enumerate() {
            for &(c, v) in row {
                l[(r, c)] += v;
            }
        }
        let scale = (opts.smoothing * reg.ae.norm_squared() / l.norm_squared().max(1e-300)).sqrt();
        reg.penalize(&(l * scale));
    }
    let Projected {
        rho,
        theta,
        evaluations,
        termination,
    } = {
        let offset = runs.get();
        let shifted = |n: usize| {
            if let Some(f) = opts.progress {
                f(offset + n);
            }
        };
        project(&reg, rho0, Some(&shifted))?
    };
    // Unit mass on the quadrature: M' = Σ ν'_ij w_ci w_Ij, η = 1/M'.
    let mut unit = base.clone();
    unit.reciprocal_slope = 1.0;
    unit.remanence = 1.0;
    let mut nu = vec![0.0; ncells];
    for (c, cells) in groups.iter().enumerate() {
        for &k in cells {
            nu[k] = theta[c];
        }
    }
    unit.density = DensityParams::General {
        weights: Some(nu.clone()),
        coercive_values: None,
        interaction_values: None,
    };
    let mass = Hem::new(&unit)
        .map_err(|_| FitError::NotConverged {
            reason: "every density value is zero".into(),
        })?
        .mass();
    let weights: Vec<f64> = nu.iter().map(|v| v / mass).collect();
    let mut params = base;
    params.reciprocal_slope = 1.0 / mass;
    params.remanence = rho * mass;
    params.density = DensityParams::General {
        weights: Some(weights.clone()),
        coercive_values: None,
        interaction_values: None,
    };
    let model: Vec<Vec<f64>> = data
        .iter()
        .map(|t| simulate(&params, t))
        .collect::<Result<_, _>>()?;
    let (rms, max) = crate::residual_stats(data, &model);
    Ok(GeneralFit {
        params,
        weights,
        nc,
        ni,
        product: rho,
        evaluations,
        termination,
        seconds: started.elapsed().as_secs_f64(),
        rms,
        max,
        p_sat,
        model,
    })
}
