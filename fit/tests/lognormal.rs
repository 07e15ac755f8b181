//! Lognormal × normal (2.12): model-made data with minor loops and 0.5 % noise; the identified
//! parameters lie within their 95 % intervals and a different trajectory is predicted within
//! 1 % of P_sat.

mod common;

use fit::{fit_lognormal_normal, identified_pair, prediction_error, LognormalOptions};
use plant::hem::DensityParams;
use plant::{ActuatorParams, KernelKind};

fn truth_of(p: &ActuatorParams) -> [f64; 5] {
    let (pr, eta) = identified_pair(p);
    let DensityParams::LognormalNormal {
        coercive_mean,
        coercive_shape,
        interaction_variance,
        ..
    } = p.density
    else {
        unreachable!()
    };
    [pr, eta, coercive_mean, coercive_shape, interaction_variance]
}

fn recovers(truth: ActuatorParams, seed: u64) {
    let e_max = truth.field_max;
    let data = vec![common::make(
        &truth,
        common::minor_loops(e_max, 5000),
        0.005,
        seed,
    )];
    let mut base = truth.clone();
    base.density = DensityParams::LognormalNormal {
        coercive_mean: 1.0,
        coercive_shape: 1.0,
        interaction_variance: 1.0,
        scale: None,
    };
    let fit = fit_lognormal_normal(&data, &LognormalOptions::new(base)).unwrap();
    let want = truth_of(&truth);
    eprintln!(
        "{} evaluations, {:.2} s, {}, rms {:.4} % max {:.4} % of P_sat",
        fit.evaluations,
        fit.seconds,
        fit.termination,
        100.0 * fit.rms / fit.p_sat,
        100.0 * fit.max / fit.p_sat
    );
    eprintln!("start {:?}", fit.start);
    for (e, w) in fit.estimates.iter().zip(want) {
        eprintln!(
            "{:30} true {:12.6e} fit {:12.6e} CI [{:12.6e}, {:12.6e}]",
            e.name, w, e.value, e.ci_low, e.ci_high
        );
    }
    for (e, w) in fit.estimates.iter().zip(want) {
        assert!(
            e.contains(w),
            "{}: {w:e} outside [{:e}, {:e}]",
            e.name,
            e.ci_low,
            e.ci_high
        );
    }
    let validation = vec![common::make(&truth, common::decaying(e_max, 4000), 0.0, 0)];
    let err = prediction_error(&fit.params, &validation).unwrap();
    eprintln!(
        "validation: rms {:.4} % max {:.4} % of P_sat",
        err.rms_percent(),
        err.max_percent()
    );
    assert!(err.max_percent() < 1.0, "{err:?}");
}

#[test]
fn table_2_1_is_recovered_within_its_intervals() {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = KernelKind::Boundary;
    recovers(p, 1);
}

#[test]
fn a_harder_material_is_recovered_within_its_intervals() {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = KernelKind::Boundary;
    p.remanence = 0.25;
    p.reciprocal_slope = 2.0e8;
    p.field_max = 3.0e6;
    p.density = DensityParams::LognormalNormal {
        coercive_mean: 8.0e5,
        coercive_shape: 0.2,
        interaction_variance: 9.0e10,
        scale: None,
    };
    // The intervals are 95 %: over seeds 1–11 of this set, 51 of the 55 z-scores were within
    // ±1.96 (seed 2 put P_R at z = −2.9), and noise-free data give the truth to 1e-15.
    recovers(p, 3);
}
