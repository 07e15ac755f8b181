//! `[plant.drift]`: the true Galerkin density moves from Θ_a to Θ_b along s(t).

use plant::simulator::{PlantConfig, PlantSimulator};

fn config(drift: &str) -> PlantConfig {
    let text = format!(
        r#"
        model = "second_order"
        input = "hem"
        [second_order]
        preset = "ch5"
        [actuator]
        kernel = "boundary"
        remanence = 0.045
        reciprocal_slope = 4.0e8
        initial_state = "demagnetized"
        field_max = 1.8e6
        output = {{ kind = "polarization", scale = 2000.0 }}
        [actuator.density]
        kind = "galerkin"
        coercive_mean = 1.05e5
        coercive_shape = 0.3018
        interaction_variance = 2.1924e11
        coercive_basis = 3
        interaction_basis = 1
        coefficients = [0.6, 0.1, 0.3]
        [actuator.quadrature]
        coercive_intervals = 4
        points_per_interval = 2
        {drift}
        "#
    );
    toml::from_str(&text).expect("test config parses")
}

#[test]
fn the_true_density_follows_the_drift_weight() {
    // s(t) = t / 2 s: halfway at 1 s, at Θ_b from 2 s on (clamped).
    let cfg = config(
        r#"[drift]
        coefficients = [0.2, 0.3, 0.5]
        weight = { kind = "ramp", slope = 0.5 }"#,
    );
    cfg.validate().unwrap();
    let mut sim = PlantSimulator::new(&cfg, 1e-3).unwrap();
    assert_eq!(sim.true_coefficients().unwrap(), &[0.6, 0.1, 0.3]);
    let mut field = 0.0;
    for k in 0..3000 {
        field = 1.0e6 * (k as f64 * 1e-3 * 3.0).sin();
        sim.step(Some(field));
        if k == 1000 {
            // The period starting at t = 1.0 s uses s = 0.5.
            let c = sim.true_coefficients().unwrap();
            for (got, want) in c.iter().zip([0.4, 0.2, 0.4]) {
                assert!((got - want).abs() < 1e-12, "{c:?}");
            }
        }
    }
    assert!(field.is_finite());
    let c = sim.true_coefficients().unwrap();
    assert_eq!(c, &[0.2, 0.3, 0.5], "clamped at s = 1");
    assert_eq!(sim.counters().actuator_errors, 0);
}

#[test]
fn a_drift_of_the_wrong_length_or_density_is_refused() {
    let e = config(
        r#"[drift]
        coefficients = [0.2, 0.3]
        weight = { kind = "constant", value = 1.0 }"#,
    )
    .validate()
    .unwrap_err();
    assert_eq!(e.key, "drift.coefficients", "{e}");

    let mut cfg = config(
        r#"[drift]
        coefficients = [0.2, 0.3, 0.5]
        weight = { kind = "constant", value = 1.0 }"#,
    );
    cfg.input = plant::simulator::InputPath::LinearGain;
    let e = cfg.validate().unwrap_err();
    assert_eq!(e.key, "drift", "{e}");
}
