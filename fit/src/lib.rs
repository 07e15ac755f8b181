//! Offline identification of the homogenized energy model from measured loops (§2.2).
//!
//! - [`lognormal`]: q of (2.12) by bounded Levenberg–Marquardt (the `levenberg-marquardt`
//!   crate), log-parameterized, from a data-driven initial guess, with confidence intervals
//!   from the Jacobian at the optimum;
//! - [`galerkin`]: the coefficients of (2.14)–(2.17) by variable projection: for a fixed
//!   P_R·η the output is linear in the coefficients, solved exactly by [`nnls`], and the one
//!   nonlinear parameter is searched by Levenberg–Marquardt on the projected residual;
//! - [`general`]: the density values at the grid nodes (2.13), the same projection, with
//!   Tikhonov smoothing.
//!
//! **Identifiability.** The relaxation-free output is P = M·P_R·(relay part) + (M/η)·E with M
//! the density mass: only P_R·M and M/η are identified, never P_R, η and C apart. Every fit
//! here fixes the density to unit mass (the exact normalization of (2.11), or Σ Θ = 1 for the
//! unit-mass Galerkin basis (2.15)) and reports P_R and η for it. A density given with a
//! scale C maps to the identified pair as P_R·C/C₁, η·C₁/C with C₁ the unit-mass constant
//! ([`plant::hem::density::lognormal_normal_normalization`]); [`identified_pair`] does it.
//! This holds for the relaxation-free kernels. With the thermal kernel P_R and η also shape
//! the wells, so the mass is a parameter of its own; the fit still fixes unit mass, which is
//! exact only for a material whose density has unit mass (§2.1.2, constraint 4).
//!
//! No I/O: the command `hysteron fit` reads the CSV, writes the TOML and the report.

pub mod galerkin;
pub mod general;
pub mod lognormal;
pub mod nnls;

use plant::hem::density::lognormal_normal_normalization;
use plant::{ActuatorParams, Hem, HemError, ParamError};

pub use galerkin::{fit_galerkin, GalerkinFit, GalerkinOptions};
pub use general::{fit_general, GeneralFit, GeneralOptions};
pub use lognormal::{fit_lognormal_normal, LognormalFit, LognormalOptions};

/// Errors of a fit; each says what to change.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("invalid model parameters: {0}")]
    Params(#[from] ParamError),
    #[error("model evaluation failed: {0}")]
    Model(#[from] HemError),
    #[error("trajectory {index}: {what}; {fix}")]
    Data {
        index: usize,
        what: String,
        fix: &'static str,
    },
    #[error("the data have no saturation excursion: {what}; drive the sample to at least 70 % of its largest field in both directions, rising and falling, or give --init PARAMS.toml")]
    NoSaturation { what: String },
    #[error("the fit did not converge: {reason}; try --init PARAMS.toml with a closer guess")]
    NotConverged { reason: String },
    #[error("{0}")]
    Unsupported(String),
}

/// One measured record: the field applied at each sample and the polarization after it.
/// Each trajectory starts from the model's initial state with its own time axis.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// s, strictly increasing.
    pub time: Vec<f64>,
    /// E, V/m.
    pub field: Vec<f64>,
    /// P, C/m².
    pub polarization: Vec<f64>,
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.field.len()
    }

    pub fn is_empty(&self) -> bool {
        self.field.is_empty()
    }

    /// Sample period before sample k (the first one uses the second's).
    pub fn dt(&self, k: usize) -> f64 {
        if self.time.len() < 2 {
            return 1.0;
        }
        if k == 0 {
            self.time[1] - self.time[0]
        } else {
            self.time[k] - self.time[k - 1]
        }
    }

    /// Checks lengths, finiteness and a strictly increasing time axis.
    pub fn check(&self, index: usize) -> Result<(), FitError> {
        let n = self.field.len();
        if self.time.len() != n || self.polarization.len() != n {
            return Err(FitError::Data {
                index,
                what: "time, field and polarization differ in length".into(),
                fix: "give one value of each per sample",
            });
        }
        if n < 10 {
            return Err(FitError::Data {
                index,
                what: format!("{n} samples"),
                fix: "record at least 10 samples (a loop needs hundreds)",
            });
        }
        for k in 0..n {
            if !(self.time[k].is_finite()
                && self.field[k].is_finite()
                && self.polarization[k].is_finite())
            {
                return Err(FitError::Data {
                    index,
                    what: format!("sample {k} is not finite"),
                    fix: "remove or repair the sample",
                });
            }
            if k > 0 && self.time[k] <= self.time[k - 1] {
                return Err(FitError::Data {
                    index,
                    what: format!("time does not increase at sample {k}"),
                    fix: "sort the samples by time and drop duplicates",
                });
            }
        }
        Ok(())
    }
}

/// Runs the model over the trajectory's field from its initial state and returns P per sample.
pub fn simulate(p: &ActuatorParams, t: &Trajectory) -> Result<Vec<f64>, FitError> {
    let mut hem = Hem::new(p)?;
    let mut out = Vec::with_capacity(t.len());
    for k in 0..t.len() {
        out.push(hem.forward(t.field[k], t.dt(k))?);
    }
    Ok(out)
}

/// Error statistics of a prediction against data, in C/m² and in % of `p_sat`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorStats {
    pub rms: f64,
    pub max: f64,
    pub p_sat: f64,
}

impl ErrorStats {
    pub fn rms_percent(&self) -> f64 {
        100.0 * self.rms / self.p_sat
    }
    pub fn max_percent(&self) -> f64 {
        100.0 * self.max / self.p_sat
    }
}

/// The largest |P| of the data: the scale errors are quoted in (% P_sat).
pub fn data_p_sat(data: &[Trajectory]) -> f64 {
    data.iter()
        .flat_map(|t| t.polarization.iter())
        .fold(0.0f64, |m, p| m.max(p.abs()))
}

/// (RMS, max) of model − data over every sample, C/m².
pub fn residual_stats(data: &[Trajectory], model: &[Vec<f64>]) -> (f64, f64) {
    let (mut ss, mut n, mut max) = (0.0, 0usize, 0.0f64);
    for (t, m) in data.iter().zip(model) {
        for (a, b) in m.iter().zip(&t.polarization) {
            ss += (a - b) * (a - b);
            max = max.max((a - b).abs());
            n += 1;
        }
    }
    ((ss / n.max(1) as f64).sqrt(), max)
}

/// Prediction error of `p` on `data` (each trajectory from the initial state).
pub fn prediction_error(p: &ActuatorParams, data: &[Trajectory]) -> Result<ErrorStats, FitError> {
    let (mut ss, mut n, mut max) = (0.0, 0usize, 0.0f64);
    for t in data {
        let m = simulate(p, t)?;
        for (a, b) in m.iter().zip(&t.polarization) {
            let r = a - b;
            ss += r * r;
            max = max.max(r.abs());
            n += 1;
        }
    }
    Ok(ErrorStats {
        rms: (ss / n.max(1) as f64).sqrt(),
        max,
        p_sat: data_p_sat(data),
    })
}

/// (P_R·C/C₁, η·C₁/C): the remanence and slope a unit-mass fit identifies for a lognormal ×
/// normal model given with scale C (see the crate docs). Other densities: as given.
pub fn identified_pair(p: &ActuatorParams) -> (f64, f64) {
    if let plant::hem::DensityParams::LognormalNormal {
        coercive_mean,
        coercive_shape,
        interaction_variance,
        scale: Some(c),
    } = &p.density
    {
        let c1 =
            lognormal_normal_normalization(*coercive_mean, *coercive_shape, *interaction_variance);
        (p.remanence * c / c1, p.reciprocal_slope * c1 / c)
    } else {
        (p.remanence, p.reciprocal_slope)
    }
}

/// Central-difference step in the log parameters the fits search.
pub(crate) const DIFFERENCE_STEP: f64 = 1e-5;

/// The Jacobian of `residual` (`m` values) at `x` by central differences of
/// [`DIFFERENCE_STEP`] in each parameter: the fits' kernels have no analytic derivative in
/// their shape parameters.
pub(crate) fn central_difference_jacobian(
    x: &nalgebra::DVector<f64>,
    m: usize,
    residual: impl Fn(&nalgebra::DVector<f64>) -> nalgebra::DVector<f64>,
) -> nalgebra::DMatrix<f64> {
    let mut j = nalgebra::DMatrix::zeros(m, x.len());
    for c in 0..x.len() {
        let (mut hi, mut lo) = (x.clone(), x.clone());
        hi[c] += DIFFERENCE_STEP;
        lo[c] -= DIFFERENCE_STEP;
        j.set_column(
            c,
            &((residual(&hi) - residual(&lo)) / (2.0 * DIFFERENCE_STEP)),
        );
    }
    j
}

/// One identified parameter with its standard error and 95 % confidence interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// The TOML key (relative to the actuator table).
    pub name: String,
    pub value: f64,
    /// Standard error of ln(value) (the fit is log-parameterized).
    pub log_std: f64,
    /// exp(ln value ∓ 1.96·log_std).
    pub ci_low: f64,
    pub ci_high: f64,
}

impl Estimate {
    /// 95 % two-sided normal quantile.
    pub const Z95: f64 = 1.959_963_984_540_054;

    pub fn new(name: &str, log_value: f64, log_std: f64) -> Estimate {
        Estimate {
            name: name.to_string(),
            value: log_value.exp(),
            log_std,
            ci_low: (log_value - Self::Z95 * log_std).exp(),
            ci_high: (log_value + Self::Z95 * log_std).exp(),
        }
    }

    pub fn contains(&self, v: f64) -> bool {
        self.ci_low <= v && v <= self.ci_high
    }
}

/// Data-driven start: saturation lines and coercive crossings of the data (see
/// [`InitialGuess::from_data`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialGuess {
    /// Intercept of the saturation lines: P_R·M.
    pub remanence: f64,
    /// Inverse slope of the saturation lines: η/M.
    pub reciprocal_slope: f64,
    /// Mean |E| at which P crosses 0 on the major branches.
    pub coercive_field: f64,
    /// Field width of the switching on the rising branch (P from −P_R/2 to +P_R/2).
    pub transition_width: f64,
}

impl InitialGuess {
    /// Fits P = ±a + s·E to the samples beyond 70 % of the largest |E| on the rising branch
    /// (E > 0, dE ≥ 0) and the falling one (E < 0, dE ≤ 0): a = P_R·M, s = M/η (as in the
    /// estimator's material identification). The coercive field is the mean |E| of the zero
    /// crossings of P, the width the field span of −a/2 < P < a/2 on rising branches.
    pub fn from_data(data: &[Trajectory]) -> Result<InitialGuess, FitError> {
        let e_top = data
            .iter()
            .flat_map(|t| t.field.iter())
            .fold(0.0f64, |m, e| m.max(e.abs()));
        // Least squares for (a, s) over P·sign = a + s·E·sign, both branches together.
        let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut up, mut down) = (0usize, 0usize);
        for t in data {
            for k in 1..t.len() {
                let (e, de) = (t.field[k], t.field[k] - t.field[k - 1]);
                let sign = if e > 0.7 * e_top && de >= 0.0 {
                    up += 1;
                    1.0
                } else if e < -0.7 * e_top && de <= 0.0 {
                    down += 1;
                    -1.0
                } else {
                    continue;
                };
                let (x, y) = (e * sign, t.polarization[k] * sign);
                n += 1.0;
                sx += x;
                sy += y;
                sxx += x * x;
                sxy += x * y;
            }
        }
        if up < 5 || down < 5 {
            return Err(FitError::NoSaturation {
                what: format!(
                    "{up} samples rising beyond +70 % and {down} falling beyond −70 % of |E| = {e_top:e} V/m"
                ),
            });
        }
        let den = n * sxx - sx * sx;
        let s = if den > 0.0 {
            (n * sxy - sx * sy) / den
        } else {
            0.0
        };
        let a = (sy - s * sx) / n;
        if !(s > 0.0 && a > 0.0) {
            return Err(FitError::NoSaturation {
                what: format!(
                    "the saturation lines have intercept {a:e} C/m² and slope {s:e} C/(V·m); both must be > 0"
                ),
            });
        }
        let mut crossings = Vec::new();
        let mut widths = Vec::new();
        for t in data {
            let mut lo: Option<f64> = None;
            for k in 1..t.len() {
                let (e0, e1, p0, p1) = (
                    t.field[k - 1],
                    t.field[k],
                    t.polarization[k - 1],
                    t.polarization[k],
                );
                let cross = |level: f64| {
                    if (p0 - level) * (p1 - level) <= 0.0 && p1 != p0 {
                        Some(e0 + (e1 - e0) * (level - p0) / (p1 - p0))
                    } else {
                        None
                    }
                };
                if let Some(e) = cross(0.0) {
                    if (e1 - e0) * (p1 - p0) > 0.0 {
                        crossings.push(e.abs());
                    }
                }
                if e1 > e0 {
                    if let Some(e) = cross(-0.5 * a) {
                        lo = Some(e);
                    }
                    if let (Some(l), Some(e)) = (lo, cross(0.5 * a)) {
                        if e > l {
                            widths.push(e - l);
                        }
                        lo = None;
                    }
                } else {
                    lo = None;
                }
            }
        }
        if crossings.is_empty() {
            return Err(FitError::NoSaturation {
                what: "P never changes sign along the data".into(),
            });
        }
        let ec = crossings.iter().sum::<f64>() / crossings.len() as f64;
        let width = if widths.is_empty() {
            ec
        } else {
            widths.iter().sum::<f64>() / widths.len() as f64
        };
        Ok(InitialGuess {
            remanence: a,
            reciprocal_slope: 1.0 / s,
            coercive_field: ec,
            transition_width: width,
        })
    }
}
