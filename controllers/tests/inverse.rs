//! The inverse filter: exact inversion of its own model, the §6.1.2 clamp, parameter updates.

mod common;

use controllers::inverse::{InverseFilter, MAX_COEFFICIENT_SCALE};
use controllers::{build, ControllerKind, ParamUpdateError};
use plant::{HysteresisActuator, KernelKind};

fn cfg() -> controllers::InverseConfig {
    common::load("l1_cos").controller.inverse.unwrap()
}

/// Inverting advances the filter's model along the field it returns; a second copy of the model
/// driven forward with those fields gives back u_d (to rounding, the boundary kernel is exact).
#[test]
fn inversion_is_exact_on_its_own_model() {
    let c = cfg();
    let dt = 1e-3;
    let mut f = InverseFilter::new(&c, "controller.inverse", dt).unwrap();
    let mut twin = HysteresisActuator::new(&c.model).unwrap();
    for k in 0..3000 {
        let t = k as f64 * dt;
        let u_d = 30.0 * (2.0 * t).sin() + 10.0 * (7.0 * t).cos();
        let out = f.invert(u_d);
        assert!(!out.saturated);
        let u = twin.forward(out.field, dt).unwrap();
        assert!((u - u_d).abs() < 1e-8 * 97.0, "k={k}: {u} vs {u_d}");
        assert!((out.model_output - u).abs() < 1e-12 * 97.0);
    }
}

/// §6.1.2: beyond ±û_sat the field is ±E_max and the clamp is reported.
#[test]
fn saturation_clamp() {
    let mut f = InverseFilter::new(&cfg(), "controller.inverse", 1e-3).unwrap();
    let hi = f.invert(1e4);
    assert!(hi.saturated && hi.field == f.field_max());
    assert!(hi.model_output < 1e4 && hi.residual < 0.0);
    let lo = f.invert(-1e4);
    assert!(lo.saturated && lo.field == -f.field_max());
    // NaN holds the last field
    let held = f.invert(f64::NAN);
    assert_eq!(held.field, lo.field);
    assert!(held.residual.is_nan());
    assert_eq!(f.failures(), 1);
}

/// Galerkin coefficients from the estimator change the model the filter inverts.
#[test]
fn parameter_updates() {
    let mut c = cfg();
    c.model.density = plant::hem::DensityParams::Galerkin {
        coercive_mean: 1.05e5,
        coercive_shape: 0.3018,
        interaction_variance: 2.1924e11,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 3,
        interaction_basis: 3,
        coefficients: None,
    };
    assert_eq!(c.model.kernel, KernelKind::Boundary);
    let dt = 1e-3;
    let mut a = InverseFilter::new(&c, "controller.inverse", dt).unwrap();
    let mut b = InverseFilter::new(&c, "controller.inverse", dt).unwrap();
    let n = a.coefficient_len();
    assert_eq!(n, 9);
    let mut coeffs = vec![0.0; n];
    a.export_coefficients(&mut coeffs);
    coeffs[4] *= 3.0;
    b.apply_parameters(ControllerKind::L1, &coeffs).unwrap();
    let (fa, fb) = (a.invert(20.0).field, b.invert(20.0).field);
    assert!((fa - fb).abs() > 1.0, "{fa} vs {fb}");
    assert_eq!(
        b.apply_parameters(ControllerKind::L1, &coeffs[1..]),
        Err(ParamUpdateError::Length {
            expected: 9,
            got: 8
        })
    );
    coeffs[0] = -1.0;
    assert!(matches!(
        b.apply_parameters(ControllerKind::L1, &coeffs),
        Err(ParamUpdateError::Invalid { index: 0, .. })
    ));
    // positive and finite, but no density this filter was designed around: refused, and the
    // coefficients in use stay
    let mut initial = vec![0.0; n];
    a.export_coefficients(&mut initial);
    let sum0: f64 = initial.iter().sum();
    let absurd: Vec<f64> = initial.iter().map(|x| x * 1e12).collect();
    let mut before = vec![0.0; n];
    b.export_coefficients(&mut before);
    for bad in [absurd, vec![0.0; n]] {
        assert!(matches!(
            b.apply_parameters(ControllerKind::L1, &bad),
            Err(ParamUpdateError::Scale { .. })
        ));
        let mut now = vec![0.0; n];
        b.export_coefficients(&mut now);
        assert_eq!(now, before);
    }
    // up to MAX_COEFFICIENT_SCALE times the configured weight is taken
    let mut edge = vec![0.0; n];
    edge[0] = MAX_COEFFICIENT_SCALE * sum0;
    b.apply_parameters(ControllerKind::L1, &edge).unwrap();
    edge[0] *= 1.0 + 1e-9;
    assert!(b.apply_parameters(ControllerKind::L1, &edge).is_err());
    // a lognormal model has none to update
    let mut plain = InverseFilter::new(&cfg(), "controller.inverse", dt).unwrap();
    assert_eq!(
        plain.apply_parameters(ControllerKind::Mrac, &[1.0]),
        Err(ParamUpdateError::NoModel(ControllerKind::Mrac))
    );
    // through the trait
    let s = common::load("l1_cos");
    let mut law = build(&s.controller, dt, &s.reference).unwrap();
    assert!(law.apply_parameters(&[1.0; 9]).is_err());
}

/// Config errors name the key.
#[test]
fn config_errors_name_the_key() {
    let mut s = common::load("l1_cos").controller;
    s.inverse.as_mut().unwrap().method = controllers::config::InverseMethodName::Newton;
    assert_eq!(s.validate().unwrap_err().key, "controller.inverse.method");
    let mut s = common::load("l1_cos").controller;
    s.inverse.as_mut().unwrap().model.reciprocal_slope = -1.0;
    assert_eq!(
        s.validate().unwrap_err().key,
        "controller.inverse.model.reciprocal_slope"
    );
    let mut s = common::load("l1_cos").controller;
    s.l1.reference_matrix = [[0.0, 1.0], [5.0, 7.0]];
    let e = s.validate().unwrap_err();
    assert_eq!(e.key, "controller.l1.reference_matrix");
    assert!(e.fix.contains("Hurwitz"));
    let mut s = common::load("mrac_sine").controller;
    s.mrac.norm_bound = 0.0;
    assert_eq!(s.validate().unwrap_err().key, "controller.mrac.norm_bound");
    let mut s = common::load("mrac_sine").controller;
    s.inverse = None;
    assert_eq!(s.validate().unwrap_err().key, "controller.inverse");
    let bad: Result<controllers::ControllerConfig, _> =
        toml::from_str("kind = \"mrac\"\nbogus = 1");
    assert!(bad.unwrap_err().to_string().contains("bogus"));
    let bad: Result<controllers::ControllerConfig, _> = toml::from_str("kind = \"fuzzy\"");
    assert!(bad.is_err());
}

/// PI (ch. 6.3) through the inverse filter: a step on the ch. 4 plant settles to within 1 %.
#[test]
fn pi_tracks_a_step() {
    let mut s = common::load("mrac_step");
    s.controller.kind = ControllerKind::Pi;
    s.controller.pi.proportional_gain = 0.5;
    s.controller.pi.integral_gain = 4.0;
    s.reference = plant::signal::Signal::Step {
        amplitude: 0.5,
        time: 0.0,
        offset: 0.0,
    };
    let tr = common::run(&s, Some(15.0));
    let e_end = tr.max_diff(&tr.y, &tr.r, 13.0, 15.0);
    common::figure(
        "pi (ch. 4 plant, step 0.5)",
        "(ch. 6.3: k_P = 0.4, k_I = 1e4 on the stack; pi_estimator.toml is the estimator's)",
        &format!(
            "k_P = 0.5, k_I = 4: max |e| over 13–15 s = {e_end:.2e}, max |u − u_d| {:.2}",
            tr.inversion_error_max(0.0, 15.0)
        ),
        "k_P = 5, k_I = 20 limit-cycles with the inversion error (hysteresis + integrator)",
    );
    assert!(e_end < 0.01 * 0.5, "{e_end}");
}
