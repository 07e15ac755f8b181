//! Thermal (2.18): β and τ from loops at two rates (1 Hz and 10 Hz at 1 kHz sampling) with
//! 0.5 % noise, the lognormal × normal density known, started a factor 2 off: recovered
//! within their 95 % intervals. (Fitting the density too, the coercive shape c and β trade
//! off — both widen the switching — and the joint fit of all seven did not converge within
//! 5000 model runs; τ came within 0.7 %.)

mod common;

use fit::{fit_lognormal_normal, identified_pair, LognormalOptions};
use plant::hem::{DensityParams, ThermalParams};
use plant::{ActuatorParams, KernelKind};

#[test]
fn beta_and_tau_from_two_rates_with_the_density_known() {
    let mut truth = ActuatorParams::table_2_1();
    truth.kernel = KernelKind::Thermal;
    // Unit mass: with the thermal kernel P_R, η and the mass enter the wells separately, so a
    // scaled density is not the unit-mass model with P_R·M, M/η (see the crate docs).
    if let DensityParams::LognormalNormal { scale, .. } = &mut truth.density {
        *scale = None;
    }
    truth.thermal = Some(ThermalParams {
        temperature: None,
        volume: None,
        well_spread: Some(2.25e-3),
        relaxation_time: 1.0e-2,
        rate_beyond_coercive: Default::default(),
    });
    let e = truth.field_max;
    let data = vec![
        common::make(&truth, common::minor_loops(e, 3000), 0.005, 11),
        common::make(&truth, common::minor_loops(e, 300), 0.005, 12),
    ];
    let mut base = truth.clone();
    base.thermal = Some(ThermalParams {
        temperature: None,
        volume: None,
        well_spread: Some(4.5e-3),
        relaxation_time: 2.0e-2,
        rate_beyond_coercive: Default::default(),
    });
    let (pr, eta) = identified_pair(&truth);
    let DensityParams::LognormalNormal {
        coercive_mean,
        coercive_shape,
        interaction_variance,
        ..
    } = truth.density
    else {
        unreachable!()
    };
    let mut opts = LognormalOptions::new(base);
    // The density as known, e.g. from a slow loop.
    opts.init = Some(vec![
        pr,
        eta,
        coercive_mean,
        coercive_shape,
        interaction_variance,
    ]);
    opts.fixed = fit::lognormal::NAMES[..5].to_vec();
    let fit = fit_lognormal_normal(&data, &opts).unwrap();
    let want = [2.25e-3, 1.0e-2];
    assert_eq!(fit.estimates.len(), 2);
    eprintln!(
        "{} model runs, {:.1} s, {}, rms {:.4} % of P_sat",
        fit.evaluations,
        fit.seconds,
        fit.termination,
        100.0 * fit.rms / fit.p_sat
    );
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
}
