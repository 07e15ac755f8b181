//! The `[estimator]` table against a model: errors name the key, and the knobs do what they say.
mod common;
use common::*;
use estimator::{Estimator, EstimatorConfig};
use plant::actuator::HysteresisActuator;
use plant::ActuatorParams;

#[test]
fn errors_against_the_model_name_their_keys() {
    let cfg = EstimatorConfig::default();
    assert_eq!(Estimator::new(&cfg, None).err().unwrap().key, "model");

    let not_galerkin = ActuatorParams::table_2_1();
    let e = Estimator::new(&cfg, Some(&not_galerkin)).err().unwrap();
    assert_eq!(e.key, "density.kind", "{e}");
    let own = EstimatorConfig {
        model: Some(not_galerkin),
        ..Default::default()
    };
    assert_eq!(
        own.validate_at("estimator").unwrap_err().key,
        "estimator.model.density.kind"
    );

    let model = galerkin("boundary", &[0.2, 0.5, 0.3], 3, 1, 4);
    let wrong_len = EstimatorConfig {
        initial_coefficients: Some(vec![0.5; 4]),
        ..Default::default()
    };
    assert_eq!(
        Estimator::new(&wrong_len, Some(&model)).err().unwrap().key,
        "initial_coefficients"
    );
    let outside: EstimatorConfig =
        toml::from_str("initial_coefficients = [0.2, 7.0, 0.3]\n[bounds]\nupper = 5.0").unwrap();
    assert_eq!(
        Estimator::new(&outside, Some(&model)).err().unwrap().key,
        "initial_coefficients[1]"
    );
    let bad_bounds: EstimatorConfig = toml::from_str("[bounds]\nlower = [0.0, 0.0]").unwrap();
    assert_eq!(
        Estimator::new(&bad_bounds, Some(&model)).err().unwrap().key,
        "bounds.lower"
    );
    let mut bad_model = model.clone();
    bad_model.reciprocal_slope = -1.0;
    let own = EstimatorConfig {
        model: Some(bad_model),
        ..Default::default()
    };
    assert_eq!(own.validate().unwrap_err().key, "model.reciprocal_slope");
}

#[test]
fn scenario_tables_validate_against_their_models() {
    for name in ["l1_estimator.toml", "pi_estimator.toml", "drift.toml"] {
        let s = Scenario::load(name);
        let e = s.estimator.as_ref().expect("an [estimator] table");
        let m = &s.controller.inverse.as_ref().unwrap().model;
        e.validate_with_model(m, "").unwrap();
        let est = Estimator::new(e, Some(m)).unwrap();
        // the inverse filter can take what the estimator publishes
        assert_eq!(est.galerkin_len(), m.galerkin_len());
        assert!(est.enabled());
    }
}

fn drive(cfg: &EstimatorConfig, n: usize) -> Estimator {
    let mut truth =
        HysteresisActuator::new(&galerkin("boundary", &[0.6, 0.1, 0.3], 3, 1, 4)).unwrap();
    let mut est =
        Estimator::new(cfg, Some(&galerkin("boundary", &[0.2, 0.5, 0.3], 3, 1, 4))).unwrap();
    let mut input = TurningPoints::new(9, 1.8e6);
    for _ in 0..n {
        let v = input.next_field();
        let u = truth.forward(v, 1e-3).unwrap();
        est.update(v, u, 1e-3);
    }
    est
}

#[test]
fn every_n_publish_every_and_enabled() {
    let est = drive(
        &toml::from_str("every_n = 3\npublish_every = 10").unwrap(),
        3000,
    );
    let c = est.counters();
    assert_eq!(c.samples, 3000);
    assert_eq!(c.updates + c.dead_zone + c.no_excitation, 1000);
    assert_eq!(c.publications, c.updates / 10);
    assert_eq!(est.version(), c.publications);

    let off = drive(&toml::from_str("enabled = false").unwrap(), 100);
    assert_eq!(off.counters().samples, 0);
    assert_eq!(off.published(), &[0.2, 0.5, 0.3]);

    // a missing output advances the model but does not update; a NaN field is refused
    let mut est = drive(&EstimatorConfig::default(), 10);
    let before = est.counters();
    assert!(est.update(1.0e5, f64::NAN, 1e-3).is_none());
    assert!(est.update(f64::NAN, 1.0, 1e-3).is_none());
    let after = est.counters();
    assert_eq!(after.missing_output, before.missing_output + 1);
    assert_eq!(after.rejected_field, before.rejected_field + 1);
    assert_eq!(after.updates, before.updates);

    // reset: back to Θ̂(0) and the initial model state
    est.reset();
    assert_eq!(est.coefficients(), &[0.2, 0.5, 0.3]);
    assert_eq!(est.counters().samples, 0);
}

#[test]
fn the_model_state_can_be_resynchronized() {
    // the estimator's model state equals that of any model on the same grid that saw the
    // same fields, whatever its coefficients: the controller's inverse filter, for instance
    let mut other =
        HysteresisActuator::new(&galerkin("boundary", &[1.0, 1.0, 1.0], 3, 1, 4)).unwrap();
    let mut est = drive(&EstimatorConfig::default(), 0);
    let mut input = TurningPoints::new(2, 1.8e6);
    for _ in 0..500 {
        other.forward(input.next_field(), 1e-3).unwrap();
    }
    let mut state = vec![0.0; est.model_state_len()];
    other.export_state(&mut state);
    est.import_model_state(&state).unwrap();
    let mut mine = vec![0.0; est.model_state_len()];
    est.export_model_state(&mut mine);
    assert_eq!(mine, state);
}

#[test]
fn warm_up_and_resumed_versions() {
    let est = drive(&toml::from_str("warmup_samples = 500").unwrap(), 1000);
    let c = est.counters();
    assert_eq!(c.samples, 1000);
    assert!(c.updates <= 500 && c.updates > 0);
    let mut est = drive(&EstimatorConfig::default(), 0);
    est.resume_versions_from(553);
    assert_eq!(est.version(), 553);
    let mut truth =
        HysteresisActuator::new(&galerkin("boundary", &[0.6, 0.1, 0.3], 3, 1, 4)).unwrap();
    let u = truth.forward(2.0e5, 1e-3).unwrap();
    assert!(est.update(2.0e5, u, 1e-3).is_some());
    assert_eq!(est.version(), 554);
}
