//! Criterion benches of one `step` of each control law, inverse filter included, on the
//! scenario configs (`cargo bench -p controllers`). The plant is simulated once ahead to give
//! a realistic stream of observations; only the controller's step is timed.

use std::path::PathBuf;

use controllers::{build, ControllerConfig, ControllerKind, Observation, OpenLoopInput};
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use plant::signal::Signal;
use plant::simulator::{PlantConfig, PlantSimulator};

struct Loaded {
    rate_hz: f64,
    plant: PlantConfig,
    controller: ControllerConfig,
    reference: Signal,
}

fn load(name: &str) -> Loaded {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
        .join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&path).expect("config");
    let root: toml::Table = toml::from_str(&text).expect("toml");
    let get = |k: &str| root.get(k).expect(k).clone();
    let group = root["group"].as_table().expect("group");
    let rate = group["rate_hz"]
        .as_float()
        .or_else(|| group["rate_hz"].as_integer().map(|i| i as f64))
        .expect("rate");
    Loaded {
        rate_hz: rate,
        plant: get("plant").try_into().expect("plant"),
        controller: get("controller").try_into().expect("controller"),
        reference: get("reference").try_into().expect("reference"),
    }
}

/// Observations from a closed-loop run of the scenario (the controller in the loop), so the
/// benched step sees the states it sees in operation.
fn observations(s: &Loaded, n: usize) -> Vec<Observation> {
    let dt = 1.0 / s.rate_hz;
    let mut law = build(&s.controller, dt, &s.reference).expect("build");
    let mut sim = PlantSimulator::new(&s.plant, dt).expect("plant");
    let mut m = sim.measurement();
    let mut out = Vec::with_capacity(n);
    for seq in 0..n {
        let obs = Observation {
            seq: seq as u64,
            t: m.t,
            r: s.reference.value(m.t),
            y: m.y,
            ydot: m.ydot,
            u_measured: m.u_measured,
        };
        out.push(obs);
        let c = law.step(&obs);
        m = sim.step(Some(c.v));
    }
    out
}

fn bench_law(c: &mut Criterion, name: &str, edit: impl Fn(&mut ControllerConfig)) {
    let mut s = load(name);
    edit(&mut s.controller);
    let obs = observations(&s, 2000);
    let dt = 1.0 / s.rate_hz;
    let label = format!("step/{}/{}", s.controller.kind, name);
    c.bench_function(&label, |b| {
        // warm a controller up to mid-run, then time single steps along the recorded stream
        b.iter_batched_ref(
            || {
                let mut law = build(&s.controller, dt, &s.reference).expect("build");
                for o in &obs[..1000] {
                    law.step(o);
                }
                (law, 1000usize)
            },
            |(law, i)| {
                let cmd = law.step(&obs[*i]);
                *i = if *i + 1 < obs.len() { *i + 1 } else { 1000 };
                cmd
            },
            BatchSize::LargeInput,
        )
    });
}

fn benches(c: &mut Criterion) {
    bench_law(c, "mrac_sine", |_| ());
    bench_law(c, "l1_cos", |_| ());
    bench_law(c, "l1_third_order", |_| ());
    bench_law(c, "backstepping", |_| ());
    // PI with gains that settle on the ch. 4 plant (tests/inverse.rs), through the inverse
    bench_law(c, "mrac_sine", |k| {
        k.kind = ControllerKind::Pi;
        k.pi.proportional_gain = 0.5;
        k.pi.integral_gain = 4.0;
    });
    // open loop through the inverse filter (u_d = r)
    bench_law(c, "mrac_sine", |k| {
        k.kind = ControllerKind::OpenLoop;
        k.open_loop.input = OpenLoopInput::Inverse;
    });
}

criterion_group!(step, benches);
criterion_main!(step);
