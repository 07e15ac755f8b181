//! Remanence P_R and reciprocal slope η from E–P data, eqs. (6.1)–(6.3), on request.
//!
//! ## Method
//! The relaxation-free kernel (2.3) gives each dipole `P = (E + E_I)/η ± P_R`. Once every dipole
//! points the same way (saturation, no switching left in the sweep), the macroscopic
//! polarization (2.9) is affine in the field:
//!
//! ```text
//!   P(E) = (M/η)·E + (μ_I/η) ± P_R·M,      M = ∫∫ν,  μ_I = ∫∫ν·E_I
//! ```
//!
//! so the two saturation branches are parallel lines. We fit them by least squares with a
//! common slope `s` and one intercept per branch (`q₊`, `q₋`):
//! - η = 1/s: the reciprocal susceptibility (6.2), with (6.3) the two-point special case;
//! - P_R = (q₊ − q₋)/2: the remanence as the saturation line's intercept, which is what the
//!   kernel's P_R is; the offset (q₊ + q₋)/2 = μ_I/η is reported as a check (0 for a symmetric
//!   interaction density, §2.1.2 constraint 3);
//! - (6.1) literally: the polarization at E = 0 on the descending branch after positive
//!   saturation (and on the ascending branch after negative saturation, averaged to cancel an
//!   offset). It is smaller than P_R by the dipoles that switched back before E reached 0
//!   (those with E_c < |E_I|), so it is reported beside P_R as `remanence_at_zero_field`,
//!   not used as P_R.
//!
//! ## Assumptions
//! 1. The data contain at least one positive and one negative saturation excursion in which no
//!    dipole switches for |E| ≥ `saturation_fraction`·max|E| (checked only through the fit
//!    residual, which is reported).
//! 2. The density has unit mass (§2.1.2 constraint 4). Data alone identify only M/η and P_R·M;
//!    with another mass convention divide η and multiply P_R by M.
//! 3. The thermal kernel (2.4)–(2.8) gives the same affine law in saturation as long as the
//!    in-well spread is small against P_R (the well's mean is P_R + E/η), so the method applies
//!    to it too; relaxation during the sweep shows up as a residual.
//! 4. P is the polarization; for an actuator output u = scale·P divide by the scale first.
//!
//! ```
//! use estimator::material::{fit_material, MaterialFitOptions};
//! // a saturated loop of a model with P_R = 0.3, η = 4e8: lines P = E/η ± P_R beyond 1e6 V/m
//! let (pr, eta) = (0.3, 4.0e8);
//! let mut e = Vec::new();
//! let mut p = Vec::new();
//! for k in 0..=40 {
//!     let x = 1.0e6 + 1.0e4 * k as f64;
//!     e.push(x);  p.push(x / eta + pr);
//!     e.push(-x); p.push(-x / eta - pr);
//! }
//! let fit = fit_material(&e, &p, &MaterialFitOptions { saturation_fraction: 0.7 }).unwrap();
//! assert!((fit.remanence - pr).abs() < 1e-12);
//! assert!((fit.reciprocal_slope / eta - 1.0).abs() < 1e-9);
//! ```

use thiserror::Error;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialFitOptions {
    /// Samples with |E| ≥ this fraction of max|E| count as saturated (0 < f < 1).
    pub saturation_fraction: f64,
}

impl Default for MaterialFitOptions {
    fn default() -> Self {
        Self {
            saturation_fraction: 0.8,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialEstimate {
    /// P_R (C/m²): half the distance between the saturation lines' intercepts.
    pub remanence: f64,
    /// η (V·m/C): the reciprocal of the common saturation slope, eqs. (6.2)–(6.3).
    pub reciprocal_slope: f64,
    /// (6.1) read literally: P at E = 0 after saturation (half the gap between the descending
    /// and ascending zero crossings); `None` when the data cross zero on only one branch.
    pub remanence_at_zero_field: Option<f64>,
    /// (q₊ + q₋)/2; about 0 for a symmetric interaction density.
    pub offset: f64,
    /// RMS of the residual of the two-line fit: large means switching in the saturation window.
    pub residual_rms: f64,
    pub points_positive: usize,
    pub points_negative: usize,
}

#[derive(Debug, Error, PartialEq)]
pub enum MaterialFitError {
    #[error("field and polarization have different lengths ({field} vs {polarization}); pass one polarization sample per field sample")]
    LengthMismatch { field: usize, polarization: usize },
    #[error(
        "saturation_fraction = {0}: must lie in (0, 1); 0.8 keeps the top fifth of the field range"
    )]
    BadFraction(f64),
    #[error("non-finite sample at index {0}; remove NaN/Inf from the data")]
    NonFinite(usize),
    #[error("the {branch} saturation window (|E| ≥ {threshold:e} V/m) has {points} distinct field values; need ≥ 2: drive the actuator further into saturation or lower saturation_fraction")]
    TooFewPoints {
        branch: &'static str,
        threshold: f64,
        points: usize,
    },
    #[error("the saturation slope is {0:e} ≤ 0; the data are not a hysteresis loop in saturation (check the sign of the output scale)")]
    NonPositiveSlope(f64),
}

#[derive(Default)]
struct Moments {
    n: usize,
    se: f64,
    sp: f64,
}

/// Fits P_R and η to a sweep `(field[k], polarization[k])` that reaches both saturations.
pub fn fit_material(
    field: &[f64],
    polarization: &[f64],
    opts: &MaterialFitOptions,
) -> Result<MaterialEstimate, MaterialFitError> {
    if field.len() != polarization.len() {
        return Err(MaterialFitError::LengthMismatch {
            field: field.len(),
            polarization: polarization.len(),
        });
    }
    let f = opts.saturation_fraction;
    if !(f > 0.0 && f < 1.0) {
        return Err(MaterialFitError::BadFraction(f));
    }
    for (k, (e, p)) in field.iter().zip(polarization).enumerate() {
        if !(e.is_finite() && p.is_finite()) {
            return Err(MaterialFitError::NonFinite(k));
        }
    }
    let e_max = field.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    let threshold = f * e_max;
    let in_pos = |e: f64| e >= threshold && e > 0.0;
    let in_neg = |e: f64| e <= -threshold && e < 0.0;

    // branch means, then centred sums: the numerically stable form of the normal equations
    let mut pos = Moments::default();
    let mut neg = Moments::default();
    for (&e, &p) in field.iter().zip(polarization) {
        let m = if in_pos(e) {
            &mut pos
        } else if in_neg(e) {
            &mut neg
        } else {
            continue;
        };
        m.n += 1;
        m.se += e;
        m.sp += p;
    }
    for (branch, m) in [("positive", &pos), ("negative", &neg)] {
        let distinct = distinct_fields(field, |e| {
            if branch == "positive" {
                in_pos(e)
            } else {
                in_neg(e)
            }
        });
        if distinct < 2 {
            return Err(MaterialFitError::TooFewPoints {
                branch,
                threshold,
                points: distinct.min(m.n),
            });
        }
    }
    let (ep, pp) = (pos.se / pos.n as f64, pos.sp / pos.n as f64);
    let (en, pn) = (neg.se / neg.n as f64, neg.sp / neg.n as f64);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (&e, &p) in field.iter().zip(polarization) {
        let (em, pm) = if in_pos(e) {
            (ep, pp)
        } else if in_neg(e) {
            (en, pn)
        } else {
            continue;
        };
        sxy += (e - em) * (p - pm);
        sxx += (e - em) * (e - em);
    }
    let slope = sxy / sxx;
    if slope.is_nan() || slope <= 0.0 {
        return Err(MaterialFitError::NonPositiveSlope(slope));
    }
    let q_pos = pp - slope * ep;
    let q_neg = pn - slope * en;
    let mut ss = 0.0;
    for (&e, &p) in field.iter().zip(polarization) {
        let q = if in_pos(e) {
            q_pos
        } else if in_neg(e) {
            q_neg
        } else {
            continue;
        };
        let r = p - slope * e - q;
        ss += r * r;
    }
    Ok(MaterialEstimate {
        // eq. (6.2)–(6.3): η = ∂E/∂P in saturation
        reciprocal_slope: 1.0 / slope,
        remanence: 0.5 * (q_pos - q_neg),
        remanence_at_zero_field: remanence_at_zero_field(field, polarization, threshold),
        offset: 0.5 * (q_pos + q_neg),
        residual_rms: (ss / (pos.n + neg.n) as f64).sqrt(),
        points_positive: pos.n,
        points_negative: neg.n,
    })
}

fn distinct_fields(field: &[f64], keep: impl Fn(f64) -> bool) -> usize {
    let mut first: Option<f64> = None;
    for &e in field.iter().filter(|e| keep(**e)) {
        match first {
            None => first = Some(e),
            Some(f) if f != e => return 2,
            _ => {}
        }
    }
    usize::from(first.is_some())
}

/// eq. (6.1): the polarization at E = 0 reached from positive saturation (descending) and from
/// negative saturation (ascending), interpolated linearly between the samples around the
/// crossing; the first crossing after each saturation excursion is used, the mean over all.
fn remanence_at_zero_field(field: &[f64], polarization: &[f64], threshold: f64) -> Option<f64> {
    let (mut down, mut nd, mut up, mut nu) = (0.0, 0usize, 0.0, 0usize);
    // +1 after positive saturation, −1 after negative, 0 before any
    let mut last_saturation = 0i8;
    for k in 0..field.len() {
        let e = field[k];
        if e >= threshold && e > 0.0 {
            last_saturation = 1;
        } else if e <= -threshold && e < 0.0 {
            last_saturation = -1;
        }
        if k + 1 == field.len() {
            break;
        }
        let (e0, e1) = (field[k], field[k + 1]);
        let (p0, p1) = (polarization[k], polarization[k + 1]);
        let crosses_down = e0 > 0.0 && e1 <= 0.0;
        let crosses_up = e0 < 0.0 && e1 >= 0.0;
        if (crosses_down && last_saturation == 1) || (crosses_up && last_saturation == -1) {
            let w = e0 / (e0 - e1);
            let p_at_zero = p0 + w * (p1 - p0);
            if crosses_down {
                down += p_at_zero;
                nd += 1;
            } else {
                up += p_at_zero;
                nu += 1;
            }
            // count each branch once per excursion
            last_saturation = 0;
        }
    }
    (nd > 0 && nu > 0).then(|| 0.5 * (down / nd as f64 - up / nu as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A loop of parallelogram shape: lines P = E/η ± P_R beyond ±E_c, jumping at ±E_c.
    fn relay_loop(pr: f64, eta: f64, ec: f64, e_max: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
        let mut e = Vec::new();
        let mut p = Vec::new();
        let mut up = false;
        let mut push = |x: f64, e: &mut Vec<f64>, p: &mut Vec<f64>| {
            if x >= ec {
                up = true;
            }
            if x <= -ec {
                up = false;
            }
            e.push(x);
            p.push(x / eta + if up { pr } else { -pr });
        };
        for k in 0..=n {
            push(-e_max + 2.0 * e_max * k as f64 / n as f64, &mut e, &mut p);
        }
        for k in 0..=n {
            push(e_max - 2.0 * e_max * k as f64 / n as f64, &mut e, &mut p);
        }
        for k in 0..=n {
            push(-e_max + 2.0 * e_max * k as f64 / n as f64, &mut e, &mut p);
        }
        (e, p)
    }

    #[test]
    fn relay_loop_recovers_both_parameters_and_6_1() {
        let (e, p) = relay_loop(0.3, 4.0e8, 1.05e5, 1.8e6, 400);
        let fit = fit_material(&e, &p, &MaterialFitOptions::default()).unwrap();
        assert!((fit.remanence - 0.3).abs() < 1e-12);
        assert!((fit.reciprocal_slope / 4.0e8 - 1.0).abs() < 1e-9);
        assert!(fit.offset.abs() < 1e-12);
        // a single relay keeps its state until −E_c: P(0) = P_R exactly
        let p0 = fit.remanence_at_zero_field.unwrap();
        assert!((p0 - 0.3).abs() < 1e-9, "{p0}");
    }

    #[test]
    fn errors_name_the_problem() {
        let e = [0.0, 1.0, 2.0];
        let p = [0.0, 1.0];
        assert!(matches!(
            fit_material(&e, &p, &MaterialFitOptions::default()),
            Err(MaterialFitError::LengthMismatch { .. })
        ));
        let p = [0.0, 1.0, 2.0];
        let err = fit_material(&e, &p, &MaterialFitOptions::default()).unwrap_err();
        assert!(err.to_string().contains("saturation window"), "{err}");
        let err = fit_material(
            &e,
            &p,
            &MaterialFitOptions {
                saturation_fraction: 1.5,
            },
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("saturation_fraction = 1.5"),
            "{err}"
        );
    }
}
