//! The HEM input path of the plant simulator: u = [H(v)](t) into the second-order plants and
//! the force (3.6) into the rods.

use plant::dynamics::rod::RodParams;
use plant::simulator::{PlantConfig, PlantSimulator};
use plant::{ActuatorParams, HysteresisActuator, KernelKind, OutputMap};

const TABLE_2_1: &str = r#"
    kernel = "boundary"
    remanence = 0.045
    reciprocal_slope = 4.0e8
    [density]
    kind = "lognormal_normal"
    coercive_mean = 1.05e5
    coercive_shape = 0.3018
    interaction_variance = 2.1924e11
    scale = 6.8287e-12
"#;

fn actuator_table(extra: &str) -> String {
    // Re-root the actuator keys under [actuator] of a [plant] table.
    let body = TABLE_2_1.replace("[density]", "[actuator.density]");
    format!("{extra}\n[actuator]\n{body}")
}

fn ch4_hem_config() -> PlantConfig {
    let text = actuator_table("model = \"second_order\"\ninput = \"hem\"\nsubsteps = 5")
        + "\n[actuator.output]\nkind = \"polarization\"\nscale = 2000.0\n";
    let cfg: PlantConfig = toml::from_str(&text).unwrap();
    cfg.validate().unwrap();
    cfg
}

#[test]
fn u_is_the_actuator_output_period_by_period() {
    let cfg = ch4_hem_config();
    let period = 1e-3;
    let mut sim = PlantSimulator::new(&cfg, period).unwrap();
    let mut reference = HysteresisActuator::new(cfg.actuator.as_ref().unwrap()).unwrap();
    assert_eq!(sim.command_max(), reference.field_max());
    for k in 0..3000 {
        let v = 1.5e6 * (k as f64 * 2e-3).sin();
        let m = sim.step(Some(v));
        // A relaxation-free kernel is evaluated once per period (the field is held).
        let u = reference.forward(v, period).unwrap();
        assert_eq!(m.u.to_bits(), u.to_bits(), "period {k}");
        assert_eq!(m.polarization, reference.hem().polarization());
        assert_eq!(m.field_applied, v);
    }
    assert_eq!(sim.counters().clamped, 0);
    assert_eq!(sim.counters().actuator_errors, 0);
}

#[test]
fn fields_beyond_e_max_are_clamped_to_e_max() {
    let mut sim = PlantSimulator::new(&ch4_hem_config(), 1e-3).unwrap();
    let e_max = 1.8e6;
    assert_eq!(sim.step(Some(5e6)).field_applied, e_max);
    assert_eq!(sim.step(Some(-2e6)).field_applied, -e_max);
    assert_eq!(sim.counters().clamped, 2);
}

#[test]
fn the_loop_shows_in_the_displacement() {
    // A slow full field cycle 0 → +E → −E → 0: at v = 0 the plant rests at u/k with u the
    // remanent output, different on the two branches (hysteresis), and the settled y equals
    // u/k of the ch. 4 plant.
    let mut sim = PlantSimulator::new(&ch4_hem_config(), 1e-3).unwrap();
    let e = 1.5e6;
    let ramp = |sim: &mut PlantSimulator, from: f64, to: f64| {
        for i in 1..=2000 {
            sim.step(Some(from + (to - from) * i as f64 / 2000.0));
        }
    };
    let settle = |sim: &mut PlantSimulator, v: f64| {
        for _ in 0..40_000 {
            sim.step(Some(v));
        }
        sim.measurement()
    };
    ramp(&mut sim, 0.0, e);
    ramp(&mut sim, e, 0.0);
    let after_positive = settle(&mut sim, 0.0);
    ramp(&mut sim, 0.0, -e);
    ramp(&mut sim, -e, 0.0);
    let after_negative = settle(&mut sim, 0.0);
    for m in [after_positive, after_negative] {
        assert!((m.y - m.u / 8.1).abs() < 1e-6 * (1.0 + m.u.abs()), "{m:?}");
    }
    assert!(after_positive.u > 0.0 && after_negative.u < 0.0);
    assert!(
        after_positive.y - after_negative.y > 1.0,
        "no remanence gap"
    );
}

fn rod_force_config(model: &str, output: &str) -> PlantConfig {
    let text = actuator_table(&format!(
        "model = \"{model}\"\ninput = \"hem\"\nsubsteps = 10"
    ))
    .replace("remanence = 0.045", "remanence = 0.3")
        + "\n[actuator.output]\n"
        + output;
    toml::from_str(&text).unwrap()
}

#[test]
fn rods_need_the_force_map_of_their_own_coefficients() {
    let ok = rod_force_config(
        "lumped_rod",
        "kind = \"force\"\narea = 5.07e-4\nh1 = 1.0e6\nh2 = 1.0e3\np_tau = 0.206",
    );
    ok.validate().unwrap();
    let lin = rod_force_config(
        "fem_rod",
        "kind = \"linearized_force\"\narea = 5.07e-4\nh1 = 1.0e6",
    );
    lin.validate().unwrap();
    let polar = rod_force_config("lumped_rod", "kind = \"polarization\"\nscale = 2000.0");
    assert_eq!(polar.validate().unwrap_err().key, "actuator.output.kind");
    let area = rod_force_config(
        "fem_rod",
        "kind = \"force\"\narea = 5.0e-4\nh1 = 1.0e6\nh2 = 1.0e3",
    );
    let e = area.validate().unwrap_err();
    assert_eq!(e.key, "actuator.output.area");
    assert!(e.fix.contains("rod.area"), "{e}");
    let h2 = rod_force_config(
        "lumped_rod",
        "kind = \"force\"\narea = 5.07e-4\nh1 = 1.0e6\nh2 = 2.0e3",
    );
    assert_eq!(h2.validate().unwrap_err().key, "actuator.output.h2");
    // The missing-actuator error names the table.
    let none: PlantConfig = toml::from_str("model = \"lumped_rod\"").unwrap();
    assert_eq!(none.validate().unwrap_err().key, "actuator");
}

#[test]
fn lumped_and_fem_rods_settle_at_f_p_over_k() {
    let rod = RodParams::default();
    let k = rod.lumped().k;
    for model in ["lumped_rod", "fem_rod"] {
        let cfg = rod_force_config(
            model,
            "kind = \"force\"\narea = 5.07e-4\nh1 = 1.0e6\nh2 = 1.0e3\np_tau = 0.206",
        );
        let mut sim = PlantSimulator::new(&cfg, 1e-4).unwrap();
        for _ in 0..200 {
            sim.step(Some(1.2e6));
        }
        let m = sim.measurement();
        // The actuator's (3.6) and the rod's (3.6) are the same force.
        let f = rod.electrostrictive_force(m.polarization);
        assert!(
            (m.u - f).abs() < 1e-9 * f.abs(),
            "{model}: u {} vs F_p {f}",
            m.u
        );
        assert!((m.y * k / m.u - 1.0).abs() < 1e-3, "{model}: y = {}", m.y);
        assert!(m.u > 10.0, "{model}: a 1.2 MV/m field must push: {}", m.u);
    }
}

#[test]
fn default_config_is_the_table_2_1_actuator() {
    let cfg = PlantConfig::default();
    cfg.validate().unwrap();
    let p = cfg.actuator.as_ref().unwrap();
    assert_eq!(*p, ActuatorParams::table_2_1());
    assert_eq!(p.kernel, KernelKind::RelaxationFree);
    assert!(matches!(p.output, OutputMap::Polarization { .. }));
}

#[test]
fn thermal_kernel_is_advanced_every_substep() {
    // The thermal kernel relaxes while the field is held, so the plant steps it with the
    // integration step Δt, not once per period.
    let text = actuator_table("model = \"second_order\"\ninput = \"hem\"\nsubsteps = 4")
        .replace("kernel = \"boundary\"", "kernel = \"thermal\"")
        + "\n[actuator.output]\nkind = \"polarization\"\nscale = 2000.0\n\
           [actuator.thermal]\ntemperature = 300.0\nvolume = 1e-19\nrelaxation_time = 1e-3\n";
    let cfg: PlantConfig = toml::from_str(&text).unwrap();
    cfg.validate().unwrap();
    let period = 1e-3;
    let mut sim = PlantSimulator::new(&cfg, period).unwrap();
    let mut reference = HysteresisActuator::new(cfg.actuator.as_ref().unwrap()).unwrap();
    let mut coarse = HysteresisActuator::new(cfg.actuator.as_ref().unwrap()).unwrap();
    let mut differs = false;
    for k in 0..400 {
        let v = 1.2e6 * (k as f64 * 0.02).sin();
        let m = sim.step(Some(v));
        let mut u = 0.0;
        for _ in 0..4 {
            u = reference.forward(v, period / 4.0).unwrap();
        }
        let u_coarse = coarse.forward(v, period).unwrap();
        assert_eq!(m.u.to_bits(), u.to_bits(), "period {k}");
        differs |= u_coarse != u;
    }
    assert!(
        differs,
        "the thermal kernel should depend on the step it is advanced with"
    );
}
