//! Command validation and the safe state of the plant simulator.

use plant::signal::Signal;
use plant::simulator::{InputPath, PlantConfig, PlantSimulator, SafeState};

fn linear_plant(command_max: f64, silent: u32, safe: SafeState, ramp_s: f64) -> PlantSimulator {
    let cfg = PlantConfig {
        input: InputPath::LinearGain,
        command_max: Some(command_max),
        silent_periods: silent,
        safe_state: safe,
        safe_ramp_s: ramp_s,
        ..PlantConfig::default()
    };
    PlantSimulator::new(&cfg, 1e-3).unwrap()
}

#[test]
fn nan_and_inf_are_rejected_and_counted_and_the_last_field_is_held() {
    let mut sim = linear_plant(10.0, 100, SafeState::Zero, 0.01);
    sim.step(Some(2.5));
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -f64::NAN] {
        let m = sim.step(Some(bad));
        assert_eq!(
            m.field_applied, 2.5,
            "a rejected command must not reach the actuator"
        );
        assert!(m.y.is_finite() && m.u.is_finite());
    }
    let c = sim.counters();
    assert_eq!(c.rejected_nan, 4);
    assert_eq!(c.valid_commands, 1);
    assert_eq!(c.clamped, 0);
    assert_eq!(c.periods, 5);
    assert!(!sim.in_safe_state());
}

#[test]
fn out_of_range_commands_are_clamped_and_counted() {
    let mut sim = linear_plant(3.0, 10, SafeState::Zero, 0.01);
    assert_eq!(sim.command_max(), 3.0);
    assert_eq!(sim.step(Some(7.0)).field_applied, 3.0);
    assert_eq!(sim.step(Some(-1e300)).field_applied, -3.0);
    assert_eq!(sim.step(Some(3.0)).field_applied, 3.0); // on the bound: not clamped
    assert_eq!(sim.step(Some(-2.0)).field_applied, -2.0);
    let c = sim.counters();
    assert_eq!(c.clamped, 2);
    assert_eq!(c.valid_commands, 4);
    assert_eq!(c.rejected_nan, 0);
}

#[test]
fn safe_state_is_entered_at_the_nth_silent_period_and_ramps_to_zero() {
    let n = 5;
    // Ramp over 10 periods.
    let mut sim = linear_plant(100.0, n, SafeState::Zero, 10e-3);
    sim.step(Some(4.0));
    // Periods 1..n−1 without a valid command: hold, not yet safe. Mix None and NaN: both
    // are silent periods.
    for i in 1..n {
        let cmd = if i % 2 == 0 { None } else { Some(f64::NAN) };
        let m = sim.step(cmd);
        assert!(!m.safe_state, "safe already at silent period {i}");
        assert_eq!(m.field_applied, 4.0);
    }
    // The n-th silent period enters the safe state and starts the ramp.
    let m = sim.step(None);
    assert!(m.safe_state);
    assert_eq!(sim.counters().safe_state_entries, 1);
    assert!((m.field_applied - 3.6).abs() < 1e-12, "{}", m.field_applied);
    let mut last = m.field_applied;
    for _ in 0..9 {
        let f = sim.step(None).field_applied;
        assert!(f < last && f >= 0.0);
        last = f;
    }
    assert!(last.abs() < 1e-12, "ramp did not reach zero: {last}");
    assert_eq!(sim.step(None).field_applied, 0.0);
    assert_eq!(
        sim.counters().safe_state_entries,
        1,
        "one entry per silent stretch"
    );
    // A valid command leaves the safe state; a second stretch counts a second entry.
    let m = sim.step(Some(-1.0));
    assert!(!m.safe_state);
    assert_eq!(m.field_applied, -1.0);
    for _ in 0..n {
        sim.step(None);
    }
    assert!(sim.in_safe_state());
    let c = sim.counters();
    assert_eq!(c.safe_state_entries, 2);
    assert_eq!(c.missing + c.rejected_nan + c.valid_commands, c.periods);
}

#[test]
fn hold_safe_state_keeps_the_field_and_zero_ramp_time_drops_it() {
    let mut hold = linear_plant(100.0, 3, SafeState::Hold, 0.01);
    hold.step(Some(2.0));
    for _ in 0..50 {
        hold.step(None);
    }
    assert!(hold.in_safe_state());
    assert_eq!(hold.measurement().field_applied, 2.0);

    let mut drop = linear_plant(100.0, 3, SafeState::Zero, 0.0);
    drop.step(Some(2.0));
    drop.step(None);
    drop.step(None);
    assert_eq!(drop.measurement().field_applied, 2.0);
    let m = drop.step(None);
    assert!(m.safe_state);
    assert_eq!(m.field_applied, 0.0);
}

#[test]
fn linear_gain_path_follows_the_ch4_plant_and_its_disturbance() {
    // With u = 2v and the load f_d = 0.4 sin 30t added at the input (§4.4), the simulator must
    // equal a hand-stepped DiscretePlant with the same Δt.
    use plant::dynamics::second_order::{Preset, SecondOrder};
    use plant::dynamics::{DiscretePlant, Integrator};
    let disturbance: Signal =
        toml::from_str("kind = \"sine\"\namplitude = 0.4\nangular_frequency = 30.0").unwrap();
    let cfg = PlantConfig {
        input: InputPath::LinearGain,
        gain: 2.0,
        substeps: 4,
        disturbance: disturbance.clone(),
        ..PlantConfig::default()
    };
    let period = 1e-3;
    let mut sim = PlantSimulator::new(&cfg, period).unwrap();
    let sys = SecondOrder::preset(Preset::Ch4).system();
    let dt = period / 4.0;
    let mut p = DiscretePlant::new(&sys, Integrator::Trapezoid, dt).unwrap();
    for k in 0..2000 {
        let v = (k as f64 * 0.01).sin();
        let m = sim.step(Some(v));
        for j in 0..4 {
            let t0 = k as f64 * period + j as f64 * dt;
            let t1 = k as f64 * period + (j + 1) as f64 * dt;
            p.step(2.0 * v, disturbance.value(t0), disturbance.value(t1));
        }
        assert!((m.y - p.position()).abs() <= 1e-12 * (1.0 + p.position().abs()));
        assert_eq!(m.u, 2.0 * v);
        assert!((m.t - (k + 1) as f64 * period).abs() < 1e-15);
    }
}

#[test]
fn sensor_noise_is_seeded_and_runs_are_bit_identical() {
    let mk = |seed: u64| {
        let cfg: PlantConfig = toml::from_str(&format!(
            r#"
            input = "force"
            model = "lumped_rod"
            substeps = 8
            [noise]
            std = 1e-9
            velocity_std = 1e-6
            seed = {seed}
            [disturbance]
            kind = "noise"
            std = 5.0
            bandwidth_hz = 500.0
            seed = 11
            "#
        ))
        .unwrap();
        PlantSimulator::new(&cfg, 1e-4).unwrap()
    };
    let run = |mut s: PlantSimulator| -> Vec<u64> {
        (0..3000)
            .flat_map(|k| {
                let m = s.step(Some(100.0 * (k as f64 * 1e-3).sin()));
                [m.y.to_bits(), m.ydot.to_bits()]
            })
            .collect()
    };
    let a = run(mk(1));
    let b = run(mk(1));
    let c = run(mk(2));
    assert_eq!(a, b, "same seeds must give bit-identical runs");
    assert_ne!(a, c, "the noise seed must matter");
    // The noise has the configured spread around the clean signal.
    let mut noisy = mk(1);
    let cfg_clean: PlantConfig = toml::from_str(
        "input = \"force\"\nmodel = \"lumped_rod\"\nsubsteps = 8\n[disturbance]\nkind = \"noise\"\nstd = 5.0\nbandwidth_hz = 500.0\nseed = 11",
    )
    .unwrap();
    let mut clean = PlantSimulator::new(&cfg_clean, 1e-4).unwrap();
    let mut s2 = 0.0;
    let n = 20_000;
    for _ in 0..n {
        let d = noisy.step(Some(0.0)).y - clean.step(Some(0.0)).y;
        s2 += d * d;
    }
    let std = (s2 / n as f64).sqrt();
    assert!((std / 1e-9 - 1.0).abs() < 0.05, "sensor noise std {std}");
}

#[test]
fn u_is_hidden_when_not_measurable() {
    let cfg = PlantConfig {
        input: InputPath::LinearGain,
        u_measurable: false,
        ..PlantConfig::default()
    };
    let mut sim = PlantSimulator::new(&cfg, 1e-3).unwrap();
    let m = sim.step(Some(1.0));
    assert_eq!(m.u, 1.0);
    assert!(m.u_measured.is_nan());
}
