//! Shared helpers of the HEM integration tests.
#![allow(dead_code)]

use plant::hem::ThermalParams;
use plant::*;

pub const DT: f64 = 1e-3;
pub const E_MAX: f64 = 1.8e6;

/// Table 2.1 on `n` × `n` intervals with `points` Gauss points, starting negative.
pub fn table(kernel: KernelKind, n: usize, points: usize) -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = kernel;
    p.quadrature.coercive_intervals = n;
    p.quadrature.interaction_intervals = n;
    p.quadrature.points_per_interval = points;
    p.initial_state = InitialState::Negative;
    p
}

/// Table 2.1 with thermal activation: β = `spread` C/m², τ = `tau` s.
pub fn thermal(n: usize, points: usize, spread: f64, tau: f64) -> ActuatorParams {
    let mut p = table(KernelKind::Thermal, n, points);
    p.thermal = Some(ThermalParams {
        temperature: None,
        volume: None,
        well_spread: Some(spread),
        relaxation_time: tau,
        rate_beyond_coercive: Default::default(),
    });
    p
}

/// Fields of a triangular sweep from `from` to `to` in `steps` equal steps (excluding `from`).
pub fn sweep(from: f64, to: f64, steps: usize) -> impl Iterator<Item = f64> {
    (1..=steps).map(move |k| from + (to - from) * k as f64 / steps as f64)
}

/// (field, polarization) samples of one branch.
pub type Branch = Vec<(f64, f64)>;

/// Drives `h` along the major loop from −E_max; returns (ascending, descending) branches.
/// Each branch starts with a second step at its end field, so the two are mirror images
/// for the thermal kernel too.
pub fn major_loop(h: &mut Hem, steps: usize) -> (Branch, Branch) {
    if h.field() != -E_MAX {
        h.forward(-E_MAX, DT).unwrap();
    }
    let asc: Vec<_> = std::iter::once(-E_MAX)
        .chain(sweep(-E_MAX, E_MAX, steps))
        .map(|e| (e, h.forward(e, DT).unwrap()))
        .collect();
    let desc: Vec<_> = std::iter::once(E_MAX)
        .chain(sweep(E_MAX, -E_MAX, steps))
        .map(|e| (e, h.forward(e, DT).unwrap()))
        .collect();
    (asc, desc)
}

/// Field where a branch crosses P = 0 (linear interpolation).
pub fn zero_crossing(branch: &[(f64, f64)]) -> f64 {
    for w in branch.windows(2) {
        let ((e0, p0), (e1, p1)) = (w[0], w[1]);
        if (p0 <= 0.0 && p1 > 0.0) || (p0 >= 0.0 && p1 < 0.0) {
            return e0 + (e1 - e0) * (-p0) / (p1 - p0);
        }
    }
    f64::NAN
}

/// Polarization of a branch at field e (linear interpolation).
pub fn at(branch: &[(f64, f64)], e: f64) -> f64 {
    for w in branch.windows(2) {
        let ((e0, p0), (e1, p1)) = (w[0], w[1]);
        if (e0 - e) * (e1 - e) <= 0.0 {
            return if e1 == e0 {
                p0
            } else {
                p0 + (p1 - p0) * (e - e0) / (e1 - e0)
            };
        }
    }
    f64::NAN
}
