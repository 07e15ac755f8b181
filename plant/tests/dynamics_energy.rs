//! Unforced damped motion loses energy monotonically under both rules.
//!
//! For M ẅ + C ẇ + K w = 0 with C ⪰ 0 the trapezoid (implicit midpoint) step changes the energy
//! by exactly −Δt·v̄ᵀCv̄ (v̄ the step's mean velocity), and implicit Euler by that much and more,
//! so E_k must never rise, and the trapezoid must conserve it when C = 0.

use nalgebra::DVector;
use plant::dynamics::fem::{FemRod, LoadDistribution};
use plant::dynamics::rod::RodParams;
use plant::dynamics::second_order::{Preset, SecondOrder};
use plant::dynamics::{DiscretePlant, Integrator, LinearSystem};

fn energies(
    sys: &LinearSystem,
    x0: &[f64],
    integrator: Integrator,
    dt: f64,
    steps: usize,
) -> Vec<f64> {
    let mut p = DiscretePlant::new(sys, integrator, dt).unwrap();
    p.set_state(x0).unwrap();
    let mut e = vec![sys.energy(p.state()).unwrap()];
    for _ in 0..steps {
        p.step(0.0, 0.0, 0.0);
        e.push(sys.energy(p.state()).unwrap());
    }
    e
}

fn assert_monotone(name: &str, e: &[f64]) {
    for (i, w) in e.windows(2).enumerate() {
        assert!(
            w[1] <= w[0] * (1.0 + 1e-12),
            "{name}: energy rose at step {i}: {} -> {}",
            w[0],
            w[1]
        );
    }
    let last = *e.last().unwrap();
    assert!(
        last < 0.5 * e[0],
        "{name}: damping removed too little energy: {} -> {last}",
        e[0]
    );
}

#[test]
fn second_order_plants_lose_energy_monotonically() {
    for preset in [Preset::Ch4, Preset::Ch7] {
        let sys = SecondOrder::preset(preset).system();
        for integrator in [Integrator::Trapezoid, Integrator::ImplicitEuler] {
            for dt in [1e-3, 0.05, 0.5] {
                let e = energies(&sys, &[1.0, 2.0], integrator, dt, (20.0 / dt) as usize);
                assert_monotone(&format!("{preset:?} {integrator:?} dt={dt}"), &e);
            }
        }
    }
}

#[test]
fn rods_lose_energy_monotonically() {
    let rod = RodParams::default();
    let lumped = rod.lumped().system();
    let fe = FemRod::new(&rod, 16, LoadDistribution::Distributed)
        .unwrap()
        .system();
    // Initial tip displacement 1 µm; the FE rod starts in the static shape of a tip load, with
    // a velocity kick on every node so the high modes are excited too.
    let n = 16;
    let mut x_fe = vec![0.0; 2 * n];
    for i in 0..n {
        x_fe[i] = 1e-6 * (i + 1) as f64 / n as f64;
        x_fe[n + i] = if i % 2 == 0 { 1e-3 } else { -1e-3 };
    }
    for integrator in [Integrator::Trapezoid, Integrator::ImplicitEuler] {
        for dt in [1e-7, 1e-6, 1e-5] {
            let e = energies(&lumped, &[1e-6, 0.0], integrator, dt, (1e-3 / dt) as usize);
            assert_monotone(&format!("lumped {integrator:?} dt={dt}"), &e);
            let e = energies(&fe, &x_fe, integrator, dt, (1e-3 / dt) as usize);
            assert_monotone(&format!("fem {integrator:?} dt={dt}"), &e);
        }
    }
}

#[test]
fn undamped_trapezoid_conserves_energy_and_implicit_euler_does_not() {
    // The monotone test above must be able to fail: without damping the trapezoid keeps E to
    // rounding while implicit Euler still dissipates (its numerical damping).
    let sys = SecondOrder::from_mck(1.5, 0.0, 8.1).system();
    let e = energies(&sys, &[1.0, 0.0], Integrator::Trapezoid, 0.01, 5000);
    let drift = e.iter().map(|v| (v / e[0] - 1.0).abs()).fold(0.0, f64::max);
    assert!(drift < 1e-12, "trapezoid energy drift {drift}");
    let e = energies(&sys, &[1.0, 0.0], Integrator::ImplicitEuler, 0.01, 5000);
    assert!(*e.last().unwrap() < 0.9 * e[0]);
    let x = DVector::from_column_slice(&[1.0, 0.0]);
    assert_eq!(sys.energy(&x), Some(0.5 * 8.1));
}
