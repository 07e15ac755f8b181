//! `PlantSimulator::step` never allocates: every buffer is made in `new`.
//!
//! A counting global allocator records allocations made on the test thread while the flag is
//! set; each plant model and input path is stepped through every command branch (valid,
//! clamped, NaN, missing, safe-state ramp, recovery).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use plant::simulator::{PlantConfig, PlantSimulator};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const ACTUATOR: &str = r#"
[actuator]
kernel = "KERNEL"
remanence = 0.3
reciprocal_slope = 4.0e8
output = OUTPUT
[actuator.density]
kind = "lognormal_normal"
coercive_mean = 1.05e5
coercive_shape = 0.3018
interaction_variance = 2.1924e11
THERMAL
"#;

const LOADS: &str = r#"
[noise]
std = 1e-9
velocity_std = 1e-6
seed = 3
[disturbance]
kind = "sum"
signals = [
  { kind = "noise", std = 1.0, bandwidth_hz = 200.0, seed = 9 },
  { kind = "multisine", terms = [{ amplitude = 0.4, angular_frequency = 30.0 }, { amplitude = 0.1, frequency_hz = 3.0, shape = "cosine" }] },
  { kind = "smoothed_step", amplitude = 2.0, time = 0.01, rise_time = 0.01 },
  { kind = "triangle", amplitude = 1.0, frequency_hz = 50.0 },
]
"#;

fn config(head: &str, kernel: &str, output: &str) -> PlantConfig {
    let thermal = if kernel == "thermal" {
        "[actuator.thermal]\ntemperature = 300.0\nvolume = 1e-19\nrelaxation_time = 1e-4"
    } else {
        ""
    };
    let actuator = ACTUATOR
        .replace("KERNEL", kernel)
        .replace("OUTPUT", output)
        .replace("THERMAL", thermal);
    let text = format!("safe_ramp_s = 0.002\nsilent_periods = 3\n{head}\n{LOADS}\n{actuator}");
    let cfg: PlantConfig = toml::from_str(&text).unwrap();
    cfg.validate().unwrap();
    cfg
}

fn allocations_while_stepping(sim: &mut PlantSimulator, e: f64) -> usize {
    let commands: Vec<Option<f64>> = (0..400)
        .map(|k| match k % 40 {
            0..=19 => Some(e * (k as f64 * 0.05).sin()),
            20 => Some(10.0 * e),
            21 => Some(f64::NAN),
            22 => Some(f64::NEG_INFINITY),
            _ => None,
        })
        .collect();
    // Warm up outside the counted region.
    sim.step(Some(0.5 * e));
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    for &c in &commands {
        std::hint::black_box(sim.step(c));
        std::hint::black_box(sim.measurement());
        std::hint::black_box(sim.counters());
    }
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed)
}

#[test]
fn step_does_not_allocate() {
    // The counter must see an allocation when there is one.
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    std::hint::black_box(Vec::<u8>::with_capacity(16));
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed), 1);

    let force = "{ kind = \"force\", area = 5.07e-4, h1 = 1.0e6, h2 = 1.0e3 }";
    let polar = "{ kind = \"polarization\", scale = 2000.0 }";
    let cases = [
        ("ch5 linear gain", "input = \"linear_gain\"\ncommand_max = 5.0\n[second_order]\npreset = \"ch5\"", "boundary", polar, 1.0, 1e-3),
        ("ch4 HEM grid", "input = \"hem\"\n[second_order]\npreset = \"ch4\"", "relaxation_free", polar, 1.5e6, 1e-3),
        ("ch7 HEM thermal", "input = \"hem\"\nsubsteps = 4\n[second_order]\npreset = \"ch7\"", "thermal", polar, 1.5e6, 1e-3),
        ("lumped rod HEM", "model = \"lumped_rod\"\ninput = \"hem\"", "boundary", force, 1.5e6, 1e-4),
        ("FE rod HEM", "model = \"fem_rod\"\nintegrator = \"implicit_euler\"\ninput = \"hem\"\n[fem]\nelements = 12", "boundary", force, 1.5e6, 1e-4),
        ("FE rod force", "model = \"fem_rod\"\ninput = \"force\"\ncommand_max = 500.0", "boundary", force, 100.0, 1e-4),
    ];
    for (name, head, kernel, output, e, period) in cases {
        let cfg = config(head, kernel, output);
        let mut sim = PlantSimulator::new(&cfg, period).unwrap();
        let n = allocations_while_stepping(&mut sim, e);
        let c = sim.counters();
        assert!(c.clamped > 0 && c.rejected_nan > 0 && c.missing > 0 && c.safe_state_entries > 0);
        assert_eq!(n, 0, "{name}: {n} allocations in 400 steps");
    }
}
