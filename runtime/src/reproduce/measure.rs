//! The quantities a claim can name. Scenario quantities read the rows of an in-process
//! lockstep run ([`super::run`]); model-level ones call the libraries directly.

use super::claims::Claim;
use super::run::{Run, Runner};
use crate::error::CliError;
use plant::hem::density::lognormal_normal_normalization;
use plant::hem::params::table_2_1 as t21;
use plant::{ActuatorParams, Hem, InitialState, KernelKind};

/// The names [`measure`] knows, for the error of a row that names another.
pub const QUANTITIES: &[&str] = &[
    "max_error_rel",
    "rms_error_rel",
    "settle_time",
    "settle_time_ratio",
    "lag",
    "lag_spread",
    "rms_error_r_rel",
    "max_abs",
    "max_abs_ratio",
    "prediction_error_ratio",
    "theta_norm_max",
    "theta_error_rel",
    "table21_normalization",
    "major_loop_remanence",
    "major_loop_coercive",
    "grid_convergence_rate",
    "lumped_mass",
    "ag_threshold",
    "design_product",
    "g_l1_norm",
];

fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(v.abs()))
}

fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

/// The last time |a − b| exceeds `level` (0 if never).
fn settle(run: &Run, a: &[f64], b: &[f64], level: f64) -> f64 {
    (0..run.t.len())
        .rev()
        .find(|&i| (a[i] - b[i]).abs() > level)
        .map_or(0.0, |i| run.t[i] + run.dt)
}

/// Least-squares phases φ_k of s(t) ≈ Σ_k A_k cos(ω_k t − φ_k) + c over the samples `w` (the
/// normal equations of [cos ω_k t, sin ω_k t, 1], so a window of no whole number of periods is
/// no bias).
fn phases(run: &Run, s: &[f64], omegas: &[f64], w: std::ops::Range<usize>) -> Vec<f64> {
    let n = 2 * omegas.len() + 1;
    let mut m = vec![vec![0.0f64; n + 1]; n];
    let mut basis = vec![1.0; n];
    for i in w {
        for (k, om) in omegas.iter().enumerate() {
            basis[2 * k] = (om * run.t[i]).cos();
            basis[2 * k + 1] = (om * run.t[i]).sin();
        }
        for r in 0..n {
            m[r][n] += basis[r] * s[i];
            for c in 0..n {
                m[r][c] += basis[r] * basis[c];
            }
        }
    }
    // Gauss–Jordan with partial pivoting
    for c in 0..n {
        let p = (c..n)
            .max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs()))
            .unwrap_or(c);
        m.swap(c, p);
        let pivot = m[c].clone();
        for (r, row) in m.iter_mut().enumerate() {
            if r != c && pivot[c] != 0.0 {
                let f = row[c] / pivot[c];
                for (x, p) in row.iter_mut().zip(&pivot).skip(c) {
                    *x -= f * p;
                }
            }
        }
    }
    (0..omegas.len())
        .map(|k| (m[2 * k + 1][n] / m[2 * k + 1][2 * k + 1]).atan2(m[2 * k][n] / m[2 * k][2 * k]))
        .collect()
}

/// The delays (s, in (−π/ω, π/ω]: negative leads) by which `lagging` follows `leading` at
/// each ω.
fn lags(
    run: &Run,
    leading: &[f64],
    lagging: &[f64],
    omegas: &[f64],
    w: std::ops::Range<usize>,
) -> Vec<f64> {
    use std::f64::consts::{PI, TAU};
    let a = phases(run, leading, omegas, w.clone());
    let b = phases(run, lagging, omegas, w);
    omegas
        .iter()
        .zip(a.iter().zip(b))
        .map(|(om, (a, b))| {
            let d = (b - a).rem_euclid(TAU);
            if d > PI {
                (d - TAU) / om
            } else {
                d / om
            }
        })
        .collect()
}

fn need<T: Copy>(v: Option<T>, c: &Claim, what: &str) -> Result<T, CliError> {
    v.ok_or_else(|| CliError::invalid(format!("claim {}: {} needs `{what}`", c.id, c.quantity)))
}

fn signal(run: &Run, name: &str, c: &Claim) -> Result<Vec<f64>, CliError> {
    run.signal(name)
        .ok_or_else(|| CliError::invalid(format!("claim {}: no signal {name}", c.id)))
}

/// The scenario run of a claim, and its `versus` run.
fn runs(runner: &mut Runner, c: &Claim) -> Result<(Run, Option<Run>), CliError> {
    let config = need(c.config.as_deref(), c, "config")?;
    let a = runner.run(config, &c.sets)?.clone();
    let b = match &c.versus {
        Some(sets) => Some(runner.run(config, sets)?.clone()),
        None => None,
    };
    Ok((a, b))
}

/// The quantity a claim names.
pub fn measure(runner: &mut Runner, c: &Claim) -> Result<f64, CliError> {
    Ok(match c.quantity.as_str() {
        // max |y − y_m| over the window, relative to max |y_m| over the run
        "max_error_rel" => {
            let (r, _) = runs(runner, c)?;
            let w = r.window(c.window);
            let e = r.signal("e").unwrap_or_default();
            max_abs(&e[w]) / max_abs(&r.ym)
        }
        // RMS(y − y_m) over the window, relative to max |y_m|
        "rms_error_rel" => {
            let (r, _) = runs(runner, c)?;
            let w = r.window(c.window);
            let e = r.signal("e").unwrap_or_default();
            rms(&e[w]) / max_abs(&r.ym)
        }
        // the last time |y − y_m| exceeds level·max |y_m|
        "settle_time" => {
            let (r, _) = runs(runner, c)?;
            let level = need(c.level, c, "level")? * max_abs(&r.ym);
            settle(&r, &r.y, &r.ym, level)
        }
        // settling time of this run over that of the versus run, both against the versus
        // run's y_m (one reference model for both)
        "settle_time_ratio" => {
            let (a, b) = runs(runner, c)?;
            let b = need(b.as_ref(), c, "versus")?;
            let level = need(c.level, c, "level")? * max_abs(&b.ym);
            settle(&a, &a.y, &b.ym, level) / settle(b, &b.y, &b.ym, level)
        }
        // the delay of y behind r at ω over the window (default the second half)
        "lag" => {
            let (r, _) = runs(runner, c)?;
            let w = r.window(c.window.or(Some([0.5 * r.end(), r.end()])));
            lags(&r, &r.r, &r.y, &[need(c.omega, c, "omega")?], w)[0]
        }
        // the largest minus the smallest delay of y behind r over the frequencies of r (one
        // joint fit), over the window (default the second half)
        "lag_spread" => {
            let (r, _) = runs(runner, c)?;
            let w = r.window(c.window.or(Some([0.5 * r.end(), r.end()])));
            let omegas = need(c.omegas.as_deref(), c, "omegas")?;
            let l = lags(&r, &r.r, &r.y, omegas, w);
            let hi = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lo = l.iter().copied().fold(f64::INFINITY, f64::min);
            hi - lo
        }
        // RMS(y − r) over the window, relative to max |r|
        "rms_error_r_rel" => {
            let (r, _) = runs(runner, c)?;
            let w = r.window(c.window);
            let e = r.signal("y-r").unwrap_or_default();
            rms(&e[w]) / max_abs(&r.r)
        }
        // max |signal| over the window (default the whole run)
        "max_abs" => {
            let (r, _) = runs(runner, c)?;
            let s = signal(&r, need(c.signal.as_deref(), c, "signal")?, c)?;
            max_abs(&s[r.window(c.window.or(Some([0.0, r.end()])))])
        }
        // max |signal| of this run over that of the versus run (whole runs)
        "max_abs_ratio" => {
            let (a, b) = runs(runner, c)?;
            let b = need(b.as_ref(), c, "versus")?;
            let name = need(c.signal.as_deref(), c, "signal")?;
            max_abs(&signal(&a, name, c)?) / max_abs(&signal(b, name, c)?)
        }
        // RMS of the estimator's prediction error, last tenth over first tenth
        "prediction_error_ratio" => {
            let (r, _) = runs(runner, c)?;
            let n = r.pred.len();
            let tenth = (n / 10).max(1);
            let first: Vec<f64> = r.pred[..tenth]
                .iter()
                .copied()
                .filter(|x| x.is_finite())
                .collect();
            rms(&r.pred[n - tenth..]) / rms(&first)
        }
        // max over the run of ‖Θ̂‖₂ (MRAC's estimates)
        "theta_norm_max" => {
            let (r, _) = runs(runner, c)?;
            if r.theta.is_empty() {
                crate::invalid!("claim {}: theta_norm_max needs an MRAC scenario", c.id);
            }
            (0..r.t.len())
                .map(|i| {
                    r.theta
                        .iter()
                        .map(|col| col[i] * col[i])
                        .sum::<f64>()
                        .sqrt()
                })
                .fold(0.0, f64::max)
        }
        // ‖Θ̂ − Θ*‖ / ‖Θ*‖ at the end of the run, over the components `truth` gives (MRAC's
        // estimates, else the estimator's coefficients)
        "theta_error_rel" => {
            let (r, _) = runs(runner, c)?;
            let truth = need(c.truth.as_deref(), c, "truth")?;
            let cols = if r.theta.is_empty() {
                &r.coef
            } else {
                &r.theta
            };
            if cols.len() < truth.len() {
                crate::invalid!(
                    "claim {}: the scenario has no {} estimates",
                    c.id,
                    truth.len()
                );
            }
            let (mut num, mut den) = (0.0, 0.0);
            for (col, t) in cols.iter().zip(truth) {
                let last = col.last().copied().unwrap_or(f64::NAN);
                num += (last - t) * (last - t);
                den += t * t;
            }
            (num / den).sqrt()
        }
        "table21_normalization" => table21_normalization(),
        "major_loop_remanence" => major_loop_figures(KernelKind::Boundary, 64)?.1,
        "major_loop_coercive" => major_loop_figures(KernelKind::Boundary, 64)?.2,
        "grid_convergence_rate" => grid_convergence_rate()?,
        // m of (3.14) from the scenario's Table 3.1 rod
        "lumped_mass" => {
            let cfg = runner.load(need(c.config.as_deref(), c, "config")?, &c.sets)?;
            cfg.plant.rod.lumped().m
        }
        // the smallest k above which A_g is Hurwitz for θ (first-order filter, (5.10))
        "ag_threshold" => {
            let cfg = runner.load(need(c.config.as_deref(), c, "config")?, &c.sets)?;
            let l1 = &cfg.controller.l1;
            let theta = need(c.theta, c, "theta")?;
            controllers::design::ag_gain_threshold(&l1.reference_matrix, &l1.b(), &[theta])
                .unwrap_or(f64::INFINITY)
        }
        // ‖G‖_L1 · L of the scenario's L1 design (condition (5.10): below 1)
        "design_product" | "g_l1_norm" => {
            let cfg = runner.load(need(c.config.as_deref(), c, "config")?, &c.sets)?;
            let r = controllers::design_check(&cfg.controller).ok_or_else(|| {
                CliError::invalid(format!(
                    "claim {}: the scenario's controller is not L1",
                    c.id
                ))
            })?;
            if c.quantity == "g_l1_norm" {
                r.g_l1_norm
            } else {
                r.product
            }
        }
        other => crate::invalid!(
            "claim {}: unknown quantity {other} (known: {})",
            c.id,
            QUANTITIES.join(", ")
        ),
    })
}

/// C/(c1·c2) − 1: the printed C of Table 2.1 against the exact normalization of (2.11) with b
/// read as the variance of ν_I (NOTES erratum 12).
pub fn table21_normalization() -> f64 {
    let exact = lognormal_normal_normalization(
        t21::COERCIVE_MEAN,
        t21::COERCIVE_SHAPE,
        t21::INTERACTION_VARIANCE,
    );
    t21::SCALE / exact - 1.0
}

/// Table 2.1's actuator with `kernel` on `n` coercive and interaction intervals × 2 points,
/// started in the negative state (the end of a descending sweep).
pub fn table21(kernel: KernelKind, n: usize) -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = kernel;
    p.quadrature.coercive_intervals = n;
    p.quadrature.interaction_intervals = n;
    p.quadrature.points_per_interval = 2;
    p.initial_state = InitialState::Negative;
    p
}

/// The major loop −E_max → E_max → −E_max in `2·steps` field steps: (E, P) pairs.
pub fn major_loop(p: &ActuatorParams, steps: usize) -> Result<Vec<(f64, f64)>, CliError> {
    let e_max = t21::FIELD_MAX;
    let mut h = Hem::new(p).map_err(|e| CliError::Failed(e.into()))?;
    let mut out = Vec::with_capacity(2 * steps + 1);
    let dt = 1e-3;
    let mut at = |e: f64, out: &mut Vec<(f64, f64)>| -> Result<(), CliError> {
        let p = h.forward(e, dt).map_err(|e| CliError::Failed(e.into()))?;
        out.push((e, p));
        Ok(())
    };
    at(-e_max, &mut out)?;
    for i in 1..=steps {
        at(-e_max + 2.0 * e_max * i as f64 / steps as f64, &mut out)?;
    }
    for i in 1..=steps {
        at(e_max - 2.0 * e_max * i as f64 / steps as f64, &mut out)?;
    }
    Ok(out)
}

/// (P_sat, P_rem, E_c) of the major loop: P at E_max, P at E = 0 on the descending branch, the
/// field where the ascending branch crosses P = 0.
pub fn major_loop_figures(kernel: KernelKind, n: usize) -> Result<(f64, f64, f64), CliError> {
    let steps = 3600;
    let l = major_loop(&table21(kernel, n), steps)?;
    let (asc, desc) = l.split_at(steps + 1);
    let psat = asc[steps].1;
    let rem = desc[steps / 2 - 1].1;
    let ec = asc
        .windows(2)
        .find(|w| w[0].1 <= 0.0 && w[1].1 > 0.0)
        .map_or(f64::NAN, |w| {
            w[0].0 + (w[1].0 - w[0].0) * (-w[0].1) / (w[1].1 - w[0].1)
        });
    Ok((psat, rem, ec))
}

/// The L∞ convergence rate of the relaxation-free grid kernel's major loop from 16 to 32
/// intervals per axis × 2 points, against the boundary kernel on 256 × 4 (whose interaction
/// integral is exact).
pub fn grid_convergence_rate() -> Result<f64, CliError> {
    let steps = 720;
    let mut reference = table21(KernelKind::Boundary, 256);
    reference.quadrature.points_per_interval = 4;
    let reference = major_loop(&reference, steps)?;
    let err = |n: usize| -> Result<f64, CliError> {
        let mut p = table21(KernelKind::RelaxationFree, n);
        // widen the interaction range so its truncation does not mask the quadrature error
        p.quadrature.interaction_max = Some(8.0 * t21::INTERACTION_VARIANCE.sqrt());
        let l = major_loop(&p, steps)?;
        Ok(l.iter()
            .zip(&reference)
            .fold(0.0, |m, (a, b)| m.max((a.1 - b.1).abs())))
    };
    Ok((err(16)? / err(32)?).log2())
}
