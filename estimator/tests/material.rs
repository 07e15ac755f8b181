//! P_R and η: from a loop on request ((6.1)–(6.3), `fit_material`), and jointly online with the
//! coefficients (estimate = "joint", the seed's future work).
mod common;
use common::*;
use estimator::{
    fit_material, EstimateKind, Estimator, EstimatorConfig, MaterialFitOptions, TenthsRms,
};
use plant::actuator::HysteresisActuator;
use plant::{ActuatorParams, KernelKind};

fn table_2_1_unit_mass(kernel: KernelKind) -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = kernel;
    if let plant::hem::DensityParams::LognormalNormal { scale, .. } = &mut p.density {
        *scale = None; // unit mass (assumption 2 of the method)
    }
    p.quadrature.coercive_intervals = 16;
    p.quadrature.interaction_intervals = 16;
    p.quadrature.points_per_interval = 4;
    // far enough to saturate every cell: E > E_c,max + |E_I|max ≈ 5.8e5 + 1.9e6 V/m
    p.field_max = 5.0e6;
    p.initial_state = plant::InitialState::Demagnetized;
    p
}

/// 0 → +E → −E → +E, `n` samples per leg.
fn major_loop(p: &ActuatorParams, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut a = HysteresisActuator::new(p).unwrap();
    let e_max = p.field_max;
    let mut field = Vec::new();
    for k in 0..=n {
        field.push(e_max * k as f64 / n as f64);
    }
    for _ in 0..2 {
        let last = *field.last().unwrap();
        for k in 1..=2 * n {
            field.push(last - last.signum() * 2.0 * e_max * k as f64 / (2 * n) as f64);
        }
    }
    let pol = field
        .iter()
        .map(|&e| a.hem_mut().forward(e, 1e-3).unwrap())
        .collect();
    (field, pol)
}

#[test]
fn remanence_and_slope_from_a_major_loop() {
    for kernel in [KernelKind::RelaxationFree, KernelKind::Boundary] {
        let p = table_2_1_unit_mass(kernel);
        let (e, pol) = major_loop(&p, 2000);
        let fit = fit_material(
            &e,
            &pol,
            &MaterialFitOptions {
                saturation_fraction: 0.6,
            },
        )
        .unwrap();
        let m = HysteresisActuator::new(&p).unwrap().hem().mass();
        println!(
            "{kernel:?}: P_R = {:.6} (true 0.045, quadrature mass {m:.6}), η = {:.6e} (true 4e8), \
             (6.1) P(0) = {:.6}, offset {:.2e}, residual {:.2e}",
            fit.remanence,
            fit.reciprocal_slope,
            fit.remanence_at_zero_field.unwrap(),
            fit.offset,
            fit.residual_rms
        );
        // the data identify P_R·M and η/M (assumption 2); M differs from 1 by the tails
        assert!((fit.remanence / (0.045 * m) - 1.0).abs() < 1e-6);
        assert!((fit.reciprocal_slope * m / 4.0e8 - 1.0).abs() < 1e-6);
        assert!((fit.remanence / 0.045 - 1.0).abs() < 1e-3);
        // (6.1) read literally misses the dipoles that switched back before E = 0: with
        // Table 2.1's wide interaction density (σ_I ≈ 4.5 Ē_c) that is most of them
        let p0 = fit.remanence_at_zero_field.unwrap();
        assert!(p0 > 0.0 && p0 < 0.5 * fit.remanence, "{p0}");
        assert!(fit.offset.abs() < 1e-9);
    }
}

#[test]
fn joint_online_estimate_recovers_remanence_slope_and_coefficients() {
    let truth_c = [0.6, 0.1, 0.3];
    let mut truth_p = galerkin("relaxation_free", &truth_c, 3, 1, 8);
    truth_p.remanence = 0.05;
    truth_p.reciprocal_slope = 3.5e8;
    let n = 40_000u64;
    let run = |kind: EstimateKind| {
        let mut truth = HysteresisActuator::new(&truth_p).unwrap();
        let cfg = EstimatorConfig {
            gain: 1.0,
            estimate: kind,
            model: Some(galerkin("relaxation_free", &[0.2, 0.5, 0.3], 3, 1, 8)),
            ..Default::default()
        };
        let mut est = Estimator::new(&cfg, None).unwrap();
        let mut input = TurningPoints::new(7, 1.8e6);
        let mut rms = TenthsRms::new(n);
        for _ in 0..n {
            let v = input.next_field();
            let u = truth.forward(v, 1e-3).unwrap();
            est.update(v, u, 1e-3);
            rms.push(est.last_prediction_error());
        }
        (est, rms)
    };
    let (joint, jr) = run(EstimateKind::Joint);
    let (coef, cr) = run(EstimateKind::Coefficients);
    let mut c = [0.0; 3];
    let j = joint.joint_estimate(Some(&mut c)).unwrap();
    println!(
        "joint: P_R = {:.6} (true 0.05), η = {:.6e} (true 3.5e8), Θ = {c:?} (true {truth_c:?}); \
         prediction error RMS first {:.3e} last {:.3e}; coefficients only (P_R, η fixed at \
         0.045, 4e8): last {:.3e}",
        j.remanence,
        j.reciprocal_slope,
        jr.first_tenth_rms().unwrap(),
        jr.last_tenth_rms().unwrap(),
        cr.last_tenth_rms().unwrap()
    );
    assert!((j.remanence / 0.05 - 1.0).abs() < 1e-3);
    assert!((j.reciprocal_slope / 3.5e8 - 1.0).abs() < 1e-3);
    for (a, b) in c.iter().zip(&truth_c) {
        assert!((a - b).abs() < 1e-3, "{c:?}");
    }
    assert!(jr.last_tenth_rms().unwrap() < 1e-3 * jr.first_tenth_rms().unwrap());
    // with P_R and η wrong, the coefficients alone cannot explain the data
    assert!(cr.last_tenth_rms().unwrap() > 100.0 * jr.last_tenth_rms().unwrap());
    assert!(coef.joint_estimate(None).is_none());
    // what the inverse filter gets in joint mode: (P_R/P_R0)·Θ for its P_R0 = 0.045
    for (p, t) in joint.published().iter().zip(&truth_c) {
        assert!(
            (p - t * 0.05 / 0.045).abs() < 2e-3,
            "{:?}",
            joint.published()
        );
    }
}

#[test]
fn joint_estimation_refuses_what_it_cannot_model() {
    let mut thermal = galerkin("relaxation_free", &[0.2, 0.5, 0.3], 3, 1, 4);
    thermal.kernel = KernelKind::Thermal;
    thermal.thermal = Some(toml::from_str("relaxation_time = 1e-4\nwell_spread = 1e-3").unwrap());
    let cfg = EstimatorConfig {
        estimate: EstimateKind::Joint,
        model: Some(thermal),
        ..Default::default()
    };
    let err = cfg.validate_at("estimator").unwrap_err();
    assert_eq!(err.key, "estimator.model.kernel", "{err}");

    let mut force = galerkin("boundary", &[0.2, 0.5, 0.3], 3, 1, 4);
    force.output = toml::from_str("kind = \"force\"\narea = 5.07e-4\nh1 = 1e6\nh2 = 1e3").unwrap();
    let cfg = EstimatorConfig {
        estimate: EstimateKind::Joint,
        model: Some(force.clone()),
        ..Default::default()
    };
    assert_eq!(cfg.validate().unwrap_err().key, "model.output.kind");
    // coefficients alone are fine with the force map (a linearized step, documented)
    let cfg = EstimatorConfig {
        model: Some(force),
        ..Default::default()
    };
    let est = Estimator::new(&cfg, None).unwrap();
    assert!(!est.linear_in_parameters());
}
