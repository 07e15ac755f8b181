//! Compute timing against the real controller of a seed scenario (configs/l1_cos.toml): the
//! variants are built, each is timed for the requested number of steps, and nothing about the
//! figures themselves is asserted (timing is not a test result).

use bench::compute::{time_variant, variants, ComputeRun};

fn scenario() -> (
    controllers::ControllerConfig,
    plant::simulator::PlantConfig,
    plant::signal::Signal,
) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/l1_cos.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let table: toml::Table = toml::from_str(&text).unwrap();
    (
        table["controller"].clone().try_into().unwrap(),
        table["plant"].clone().try_into().unwrap(),
        table["reference"].clone().try_into().unwrap(),
    )
}

#[test]
fn every_variant_builds_and_is_timed() {
    let (controller, plant, reference) = scenario();
    let vs = variants(&controller, plant.actuator.as_ref()).unwrap();
    assert_eq!(vs.len(), 2 * 3 * 2 + 1);
    assert_eq!(vs.iter().filter(|v| v.configured).count(), 1);
    for q in ["8x8", "32x32"] {
        for inverse in ["exact", "step"] {
            assert!(vs.iter().any(|v| v.quadrature == q
                && v.kernel == "relaxation_free"
                && v.inverse == inverse));
        }
        assert!(vs
            .iter()
            .any(|v| v.quadrature == q && v.kernel == "thermal" && v.inverse == "newton"));
    }
    let run = ComputeRun {
        warmup: 20,
        samples: 100,
        ..ComputeRun::quick(1000.0)
    };
    for v in &vs {
        let d = time_variant(v, &plant, &reference, &run)
            .unwrap_or_else(|e| panic!("{}: {e:#}", v.name));
        assert_eq!(d.len(), 100, "{}", v.name);
        assert!(d.max_us() > 0.0);
    }
}

#[test]
fn a_config_without_any_hem_model_is_refused_by_name() {
    let (mut controller, mut plant, _) = scenario();
    controller.inverse = None;
    plant.actuator = None;
    let err = variants(&controller, plant.actuator.as_ref()).unwrap_err();
    assert!(format!("{err}").contains("controller.inverse"));
}

#[test]
fn the_plant_load_runs_its_periods() {
    let (_, plant, _) = scenario();
    let cycles = bench::compute::run_plant_load(&plant, 1000.0, 0.05, None, false).unwrap();
    assert_eq!(cycles, 50);
}

#[test]
fn the_plant_step_of_the_lumped_rod_is_timed_and_named() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/lumped_rod.toml");
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let plant: plant::simulator::PlantConfig = table["plant"].clone().try_into().unwrap();
    let run = ComputeRun {
        warmup: 20,
        samples: 100,
        ..ComputeRun::quick(20_000.0)
    };
    let d = bench::compute::time_plant_step(&plant, &run).unwrap();
    assert_eq!(d.len(), 100);
    assert_eq!(
        bench::compute::plant_step_name(&plant),
        "lumped_rod trapezoid ×10, hem boundary 64xcdf"
    );
}
