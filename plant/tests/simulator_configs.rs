//! The `[plant]` tables of the shipped run configs parse, validate, build and run, and each
//! selects the plant it says.

use std::path::Path;

use plant::dynamics::fem::LoadDistribution;
use plant::simulator::{InputPath, PlantConfig, PlantModel, PlantSimulator};

fn plant_table(name: &str) -> (PlantConfig, f64) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap();
    let root: toml::Table = toml::from_str(&text).unwrap();
    let plant = root["plant"].clone();
    let rate = root["group"]["rate_hz"]
        .as_float()
        .or_else(|| root["group"]["rate_hz"].as_integer().map(|i| i as f64))
        .unwrap();
    let cfg: PlantConfig = plant.try_into().unwrap();
    cfg.validate()
        .unwrap_or_else(|e| panic!("{name}: plant.{e}"));
    (cfg, 1.0 / rate)
}

fn run(cfg: &PlantConfig, period: f64, field: f64, periods: usize) -> PlantSimulator {
    let mut sim = PlantSimulator::new(cfg, period).unwrap();
    for _ in 0..periods {
        let m = sim.step(Some(field));
        assert!(m.y.is_finite() && m.u.is_finite());
    }
    sim
}

#[test]
fn lumped_rod_config() {
    let (cfg, period) = plant_table("lumped_rod.toml");
    assert_eq!(cfg.model, PlantModel::LumpedRod);
    assert_eq!(cfg.input, InputPath::Hem);
    assert_eq!(
        cfg.rod,
        plant::dynamics::rod::RodParams::default(),
        "Table 3.1 as written"
    );
    let sim = run(&cfg, period, 1.2e6, 100);
    let m = sim.measurement();
    // Settled at F_p / k within the sensor noise.
    assert!((m.y - m.u / cfg.rod.lumped().k).abs() < 1e-9, "{m:?}");
}

#[test]
fn fem_rod_config() {
    let (cfg, period) = plant_table("fem_rod.toml");
    assert_eq!(cfg.model, PlantModel::FemRod);
    assert_eq!(cfg.fem.elements, 16);
    assert_eq!(cfg.fem.load, LoadDistribution::Distributed);
    let sim = run(&cfg, period, 1.2e6, 100);
    assert_eq!(sim.state().len(), 32);
    assert!(sim.measurement().u > 10.0);
}

#[test]
fn open_loop_config() {
    let (cfg, period) = plant_table("open_loop.toml");
    assert_eq!(cfg.model, PlantModel::SecondOrder);
    assert_eq!(
        cfg.second_order.resolve().unwrap(),
        plant::dynamics::second_order::SecondOrder::preset(
            plant::dynamics::second_order::Preset::Ch4
        )
    );
    run(&cfg, period, 5e5, 100);
}

#[test]
fn default_config_plant_table() {
    let (cfg, period) = plant_table("default.toml");
    run(&cfg, period, 1e5, 100);
}

#[test]
fn small_tables_use_the_defaults() {
    let cfg: PlantConfig = toml::from_str("input = \"linear_gain\"").unwrap();
    cfg.validate().unwrap();
    assert_eq!(cfg.substeps, 10);
    assert_eq!(cfg.silent_periods, 10);
    let cfg: PlantConfig =
        toml::from_str("model = \"fem_rod\"\ninput = \"force\"\n[fem]\nelements = 4").unwrap();
    cfg.validate().unwrap();
    assert_eq!(PlantSimulator::new(&cfg, 1e-4).unwrap().state().len(), 8);
    // Unknown keys are errors at every level.
    for bad in [
        "modle = \"fem_rod\"",
        "[rod]\nyoung = 1.0",
        "[fem]\nnodes = 3",
        "[second_order]\npreset = \"ch4\"\nmass = 1.0",
        "[noise]\nsigma = 1.0",
        "[disturbance]\nkind = \"sine\"\namplitude = 1.0\nangular_frequency = 2.0\nfreq = 1.0",
        "model = \"beam\"",
        "integrator = \"rk4\"",
        "safe_state = \"off\"",
    ] {
        assert!(
            toml::from_str::<PlantConfig>(bad).is_err(),
            "accepted: {bad}"
        );
    }
}

#[test]
fn validation_names_the_key_relative_to_plant() {
    let cases = [
        ("input = \"linear_gain\"\nsubsteps = 0", "substeps"),
        ("input = \"linear_gain\"\ngain = 0.0", "gain"),
        (
            "input = \"linear_gain\"\nsilent_periods = 0",
            "silent_periods",
        ),
        ("input = \"linear_gain\"\nsafe_ramp_s = -1.0", "safe_ramp_s"),
        ("input = \"linear_gain\"\ncommand_max = 0.0", "command_max"),
        (
            "input = \"force\"\nmodel = \"lumped_rod\"\n[rod]\nlength = -0.1",
            "rod.length",
        ),
        (
            "input = \"force\"\nmodel = \"fem_rod\"\n[fem]\nelements = 0",
            "fem.elements",
        ),
        (
            "input = \"force\"\n[second_order]\nm = 1.0\nc = 1.0",
            "second_order.k",
        ),
        (
            "input = \"force\"\n[second_order]\npreset = \"ch4\"\nm = 1.0",
            "second_order",
        ),
        (
            "input = \"force\"\n[second_order]\na = [[0.0, 1.0], [1.0, 1.0]]\nb = [0.0, 0.0]",
            "second_order.b",
        ),
        ("input = \"force\"\n[noise]\nstd = -1.0", "noise.std"),
        (
            "input = \"force\"\n[disturbance]\nkind = \"sine\"\namplitude = 1.0",
            "disturbance.angular_frequency",
        ),
        ("input = \"hem\"", "actuator"),
    ];
    for (text, key) in cases {
        let cfg: PlantConfig = toml::from_str(text).unwrap();
        let e = cfg.validate().unwrap_err();
        assert_eq!(e.key, key, "{text}");
        assert!(!e.fix.is_empty());
    }
    // A singular step matrix names substeps: the ch. 5 plant's unstable eigenvalue
    // λ = (7 + √69)/2 makes I − ΔtA singular at Δt = 1/λ under implicit Euler.
    let lambda = (7.0 + 69f64.sqrt()) / 2.0;
    let cfg: PlantConfig = toml::from_str(
        "input = \"force\"\nintegrator = \"implicit_euler\"\nsubsteps = 1\n[second_order]\npreset = \"ch5\"",
    )
    .unwrap();
    let e = PlantSimulator::new(&cfg, 1.0 / lambda).err().unwrap();
    assert_eq!(e.key, "substeps");
}
