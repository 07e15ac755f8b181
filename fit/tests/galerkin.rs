//! Galerkin (2.14)–(2.17): from noise-free model-made data the coefficients (unit mass), P_R
//! and η are recovered to 1e-9 relative, on both relaxation-free kernels.

mod common;

use fit::{fit_galerkin, GalerkinOptions};
use plant::hem::DensityParams;
use plant::{ActuatorParams, KernelKind};

fn truth(kernel: KernelKind, coefficients: Vec<f64>) -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = kernel;
    p.density = DensityParams::Galerkin {
        coercive_mean: 1.05e5,
        coercive_shape: 0.3018,
        interaction_variance: 2.1924e11,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 3,
        interaction_basis: 2,
        coefficients: Some(coefficients),
    };
    p
}

fn recovers(kernel: KernelKind, theta: Vec<f64>) {
    let p = truth(kernel, theta.clone());
    let data = vec![
        common::make(&p, common::minor_loops(p.field_max, 5000), 0.0, 0),
        common::make(&p, common::decaying(p.field_max, 3000), 0.0, 0),
    ];
    let mut base = p.clone();
    if let DensityParams::Galerkin { coefficients, .. } = &mut base.density {
        *coefficients = None;
    }
    // Deliberately wrong P_R and η in the base: the fit must not use them.
    base.remanence = 0.1;
    base.reciprocal_slope = 1e9;
    let fit = fit_galerkin(
        &data,
        &GalerkinOptions {
            base,
            init_product: None,
            search_basis: false,
            progress: None,
        },
    )
    .unwrap();
    eprintln!(
        "{kernel:?}: {} NNLS solves, {:.2} s, {}, rms {:.2e} % of P_sat",
        fit.evaluations,
        fit.seconds,
        fit.termination,
        100.0 * fit.rms / fit.p_sat
    );
    eprintln!(
        "P_R {:e} (true {:e}), η {:e} (true {:e})",
        fit.params.remanence, p.remanence, fit.params.reciprocal_slope, p.reciprocal_slope
    );
    let top = theta.iter().fold(0.0f64, |m, v| m.max(*v));
    for (k, (got, want)) in fit.coefficients.iter().zip(&theta).enumerate() {
        eprintln!("Θ[{k}] true {want:.12} fit {got:.12}");
        assert!((got - want).abs() <= 1e-9 * top, "Θ[{k}]: {got} vs {want}");
    }
    assert!((fit.params.remanence / p.remanence - 1.0).abs() < 1e-9);
    assert!((fit.params.reciprocal_slope / p.reciprocal_slope - 1.0).abs() < 1e-9);
}

#[test]
fn boundary_kernel_coefficients_are_exact() {
    recovers(KernelKind::Boundary, vec![0.3, 0.05, 0.2, 0.0, 0.15, 0.3]);
}

#[test]
fn grid_kernel_coefficients_are_exact() {
    recovers(
        KernelKind::RelaxationFree,
        vec![0.1, 0.2, 0.25, 0.15, 0.2, 0.1],
    );
}

/// With a basis off centre (Ē_c 1.5·, σ_I 0.65· the truth's), searching its centre and widths
/// fits 0.5 %-noise lognormal × normal data to the noise; the fixed basis does not.
#[test]
fn the_basis_search_fits_to_the_noise() {
    let mut truth = ActuatorParams::table_2_1();
    truth.kernel = KernelKind::Boundary;
    let data = vec![common::make(
        &truth,
        common::minor_loops(truth.field_max, 5000),
        0.005,
        9,
    )];
    let mut base = truth.clone();
    base.density = DensityParams::Galerkin {
        coercive_mean: 1.5e5,
        coercive_shape: 0.3,
        interaction_variance: 9.0e10,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 3,
        interaction_basis: 3,
        coefficients: None,
    };
    let run = |search_basis| {
        fit_galerkin(
            &data,
            &GalerkinOptions {
                base: base.clone(),
                init_product: None,
                search_basis,
                progress: None,
            },
        )
        .unwrap()
    };
    let (fixed, searched) = (run(false), run(true));
    let pct = |f: &fit::GalerkinFit| 100.0 * f.rms / f.p_sat;
    eprintln!(
        "rms: fixed basis {:.3} %, searched {:.3} % ({:.2} s)",
        pct(&fixed),
        pct(&searched),
        searched.seconds
    );
    assert!(pct(&searched) < 0.52, "{}", pct(&searched));
    assert!(pct(&fixed) > 0.6, "{}", pct(&fixed));
}

/// 0.05 % noise on the true basis: P_R, η and every coefficient lie within the 95 % intervals
/// the fit reports (from the Jacobian at the optimum), which are not degenerate. (At 0.5 %
/// noise the six coefficients are too poorly separated: NNLS puts one at its bound 0 and the
/// linearized intervals, conditional on that active set, no longer cover the others.)
#[test]
fn noisy_data_are_recovered_within_the_reported_intervals() {
    let theta = vec![0.3, 0.05, 0.2, 0.1, 0.15, 0.2];
    let p = truth(KernelKind::Boundary, theta.clone());
    let data = vec![
        common::make(&p, common::minor_loops(p.field_max, 5000), 0.0005, 3),
        common::make(&p, common::decaying(p.field_max, 3000), 0.0005, 4),
    ];
    let mut base = p.clone();
    if let DensityParams::Galerkin { coefficients, .. } = &mut base.density {
        *coefficients = None;
    }
    let fit = fit_galerkin(
        &data,
        &GalerkinOptions {
            base,
            init_product: None,
            search_basis: false,
            progress: None,
        },
    )
    .unwrap();
    let truth_of = |name: &str| match name {
        "remanence" => p.remanence,
        "reciprocal_slope" => p.reciprocal_slope,
        coefficient => {
            let i: usize = coefficient
                .trim_start_matches("density.coefficients[")
                .trim_end_matches(']')
                .parse()
                .unwrap();
            theta[i]
        }
    };
    assert_eq!(fit.estimates.len(), 2 + theta.len(), "{:?}", fit.estimates);
    for e in &fit.estimates {
        let want = truth_of(&e.name);
        eprintln!(
            "{}: {:.6e} in [{:.6e}, {:.6e}], true {want:.6e}",
            e.name, e.value, e.ci_low, e.ci_high
        );
        assert!(e.ci_low < e.value && e.value < e.ci_high, "{e:?}");
        assert!(e.contains(want), "{}: {want} outside {e:?}", e.name);
        // Informative: the small coefficient (0.05) is the least separated, within a factor 10.
        assert!(e.ci_high / e.ci_low < 10.0, "{e:?}");
    }
}
