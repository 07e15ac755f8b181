//! General density (2.13) with and without Tikhonov smoothing, on 0.5 %-noise data of a
//! unimodal (lognormal × normal) material on the same grid: both fit to the noise, the
//! unsmoothed NNLS solution collapses the coercive density onto one node (the data leave most
//! of the grid unresolved and NNLS picks a vertex), the smoothed one is spread and unimodal
//! like the truth's.

mod common;

use fit::{fit_general, GeneralOptions};
use plant::hem::quadrature::symmetric_composite;
use plant::{ActuatorParams, KernelKind};

fn grid() -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = KernelKind::RelaxationFree;
    p.quadrature.coercive_intervals = 8;
    p.quadrature.interaction_intervals = 4;
    p.quadrature.coercive_max = Some(6.0e5);
    p.quadrature.interaction_max = Some(1.9e6);
    p.poling_field = Some(2.1e5);
    p
}

/// ν_c(E_ci) ∝ Σ_j ν_ij w_Ij.
fn coercive_marginal(p: &ActuatorParams, w: &[f64]) -> Vec<f64> {
    let q = &p.quadrature;
    let (_, wi) = symmetric_composite(1.9e6, q.interaction_intervals, q.points_per_interval);
    let ni = wi.len();
    w.chunks(ni)
        .map(|row| row.iter().zip(&wi).map(|(a, b)| a * b).sum())
        .collect()
}

/// Rises, then falls: no rise after a fall by more than 1 % of the peak.
fn unimodal(m: &[f64]) -> bool {
    let top = m.iter().fold(0.0f64, |a, b| a.max(*b));
    let mut fallen = false;
    for k in 1..m.len() {
        let d = m[k] - m[k - 1];
        if d < -0.01 * top {
            fallen = true;
        } else if fallen && d > 0.01 * top {
            return false;
        }
    }
    true
}

#[test]
fn smoothed_density_is_spread_and_unimodal_unsmoothed_collapses() {
    let truth = grid();
    let data = vec![
        common::make(&truth, common::minor_loops(truth.field_max, 5000), 0.005, 4),
        common::make(&truth, common::decaying(truth.field_max, 3000), 0.005, 5),
    ];
    let raw = fit_general(
        &data,
        &GeneralOptions {
            base: truth.clone(),
            smoothing: 0.0,
            order: 2,
            decay: 0.0,
            progress: None,
        },
    )
    .unwrap();
    let smooth = fit_general(
        &data,
        &GeneralOptions {
            base: truth.clone(),
            smoothing: 1e-6,
            order: 1,
            decay: 0.0,
            progress: None,
        },
    )
    .unwrap();
    let mr = coercive_marginal(&truth, &raw.weights);
    let ms = coercive_marginal(&truth, &smooth.weights);
    let show = |m: &[f64]| {
        let top = m.iter().fold(0.0f64, |a, b| a.max(*b));
        m.iter()
            .map(|v| format!("{:.2}", v / top))
            .collect::<Vec<_>>()
            .join(" ")
    };
    eprintln!(
        "raw: rms {:.3} % ({:.2} s) marginal / peak: {}",
        100.0 * raw.rms / raw.p_sat,
        raw.seconds,
        show(&mr)
    );
    eprintln!(
        "smooth: rms {:.3} % ({:.2} s) marginal / peak: {}",
        100.0 * smooth.rms / smooth.p_sat,
        smooth.seconds,
        show(&ms)
    );
    eprintln!(
        "unimodal: raw {}, smoothed {}",
        unimodal(&mr),
        unimodal(&ms)
    );
    // Measured: raw 0.00 0.00 0.01 1.00 0.01 0.00 … (a spike), smoothed 0.00 0.38 0.91 1.00
    // 0.77 0.51 0.38 0.30 … 0.24 (the truth: 0.00 0.43 1.00 0.90 0.60 0.29 0.16 0.07 …):
    // unimodal, but with a flat tail the data do not resolve. Both fit to the noise.
    let share = |m: &[f64]| m.iter().fold(0.0f64, |a, b| a.max(*b)) / m.iter().sum::<f64>();
    assert!(share(&mr) > 0.9, "the unsmoothed fit is spread: {mr:?}");
    assert!(share(&ms) < 0.3, "the smoothed fit is not spread: {ms:?}");
    assert!(unimodal(&ms), "{ms:?}");
    assert!(100.0 * smooth.rms / smooth.p_sat < 0.6);
}
