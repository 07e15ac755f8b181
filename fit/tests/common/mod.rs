//! Data made by the model itself: field trajectories, the model's P on them, seeded noise.
#![allow(dead_code)]

use fit::{simulate, Trajectory};
use plant::ActuatorParams;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// `n` samples at 1 kHz of five major loops with a sixfold harmonic at 25 %, which draws
/// minor loops on every branch; scaled so |E| reaches `e_max`.
pub fn minor_loops(e_max: f64, n: usize) -> Vec<f64> {
    let w = 2.0 * std::f64::consts::PI * 5.0 / n as f64;
    let raw: Vec<f64> = (0..n)
        .map(|k| {
            let x = w * k as f64;
            x.sin() + 0.25 * (6.0 * x).sin()
        })
        .collect();
    let top = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    raw.iter().map(|v| e_max * v / top).collect()
}

/// A different trajectory for validation: a major loop, then loops decaying to 30 %.
pub fn decaying(e_max: f64, n: usize) -> Vec<f64> {
    let w = 2.0 * std::f64::consts::PI * 4.0 / n as f64;
    (0..n)
        .map(|k| {
            let x = w * k as f64;
            let env = 0.3 + 0.7 * (-(k as f64) / (0.4 * n as f64)).exp();
            e_max * env * (x + 0.3).sin()
        })
        .collect()
}

/// The model's trajectory on `field` (1 kHz), with normal noise of `noise`·P_sat added.
pub fn make(p: &ActuatorParams, field: Vec<f64>, noise: f64, seed: u64) -> Trajectory {
    let n = field.len();
    let mut t = Trajectory {
        time: (0..n).map(|k| k as f64 * 1e-3).collect(),
        field,
        polarization: vec![0.0; n],
    };
    t.polarization = simulate(p, &t).unwrap();
    if noise > 0.0 {
        let p_sat = t.polarization.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let d = Normal::new(0.0, noise * p_sat).unwrap();
        for v in &mut t.polarization {
            *v += d.sample(&mut rng);
        }
    }
    t
}
