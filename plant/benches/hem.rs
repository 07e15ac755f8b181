//! Criterion benches of the HEM: forward and inverse per call, against grid size.
//!
//! `cargo bench -p plant --bench hem`. Every call advances the model along a control-rate
//! trajectory (1000 samples per period of a sine that spans 80 % of the loop, dt = 1 ms), so
//! the timings are those of the inverse filter in the loop, not of isolated cold solves.
//! The step method runs at the largest step (E_max/2^k) whose worst residual on the
//! trajectory stays within 10 % of the exact method's error floor on the same grid; the
//! calibration is printed to stderr before the timings.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use plant::hem::ThermalParams;
use plant::*;

const DT: f64 = 1e-3;
const N: usize = 1000;

fn params(kernel: KernelKind, cells: usize) -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = kernel;
    p.quadrature.points_per_interval = 2;
    p.quadrature.coercive_intervals = cells / 2;
    p.quadrature.interaction_intervals = cells / 2;
    if kernel == KernelKind::Thermal {
        p.thermal = Some(ThermalParams {
            temperature: None,
            volume: None,
            well_spread: Some(2e-5),
            relaxation_time: 1e-6,
            rate_beyond_coercive: Default::default(),
        });
    }
    p
}

/// Targets of one period, 80 % of the model's reach.
fn targets(h: &Hem) -> Vec<f64> {
    let (lo, hi) = h.saturation_bounds(DT).unwrap();
    let amp = 0.8 * hi.min(-lo);
    (0..N)
        .map(|k| amp * (2.0 * std::f64::consts::PI * k as f64 / N as f64).sin())
        .collect()
}

fn fields(h: &Hem) -> Vec<f64> {
    (0..N)
        .map(|k| 0.9 * h.field_max() * (2.0 * std::f64::consts::PI * k as f64 / N as f64).sin())
        .collect()
}

/// Worst |residual| over two periods (the first settles the loop).
fn worst_residual(p: &ActuatorParams, method: InverseMethod) -> f64 {
    let mut h = Hem::new(p).unwrap();
    let t = targets(&h);
    let mut worst: f64 = 0.0;
    for pass in 0..2 {
        for &x in &t {
            let inv = h.inverse(x, DT, method).unwrap();
            if pass == 1 {
                worst = worst.max(inv.residual.abs());
            }
        }
    }
    worst
}

/// Largest E_max/2^k with a worst residual ≤ `limit`.
fn calibrate_step(p: &ActuatorParams, limit: f64) -> Option<f64> {
    (4..22)
        .map(|k| p.field_max / f64::powi(2.0, k))
        .find(|&h| worst_residual(p, InverseMethod::Step { field_step: h }) <= limit)
}

fn bench_kernel(
    c: &mut Criterion,
    kernel: KernelKind,
    sizes: &[usize],
    natural: InverseMethod,
    with_step: bool,
) {
    let name = kernel.name();
    let mut group = c.benchmark_group(name);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(2));
    group.sample_size(40);
    for &n in sizes {
        let p = params(kernel, n);
        let h0 = Hem::new(&p).unwrap();
        let label = if kernel == KernelKind::Boundary {
            format!("{n}")
        } else {
            format!("{n}x{n}")
        };
        let floor = worst_residual(&p, natural);
        if !with_step {
            eprintln!(
                "{name} {label}: {} worst residual {floor:.3e}",
                natural.name()
            );
        }
        let limit = if kernel == KernelKind::Boundary {
            // the boundary kernel's floor is rounding; ask of step what the issue asks of exact
            1e-9 * h0.saturation_scale()
        } else {
            1.1 * floor.max(1e-12 * h0.saturation_scale())
        };
        let step = if with_step {
            calibrate_step(&p, limit)
        } else {
            None
        };
        if with_step {
            eprintln!(
            "{name} {label}: jump floor {:.3e}, {} worst residual {floor:.3e}, step h = {} (limit {limit:.3e})",
            h0.jump_floor(),
            natural.name(),
            step.map_or("none ≥ E_max/2^21".to_string(), |h| format!("{h:.1} V/m")),
        );
        }

        let f = fields(&h0);
        let mut h = h0.clone();
        let mut k = 0;
        group.bench_function(BenchmarkId::new("forward", &label), |b| {
            b.iter(|| {
                k = (k + 1) % N;
                black_box(h.forward(black_box(f[k]), DT).unwrap())
            })
        });

        let t = targets(&h0);
        let mut h = h0.clone();
        let mut k = 0;
        group.bench_function(BenchmarkId::new(natural.name(), &label), |b| {
            b.iter(|| {
                k = (k + 1) % N;
                black_box(h.inverse(black_box(t[k]), DT, natural).unwrap())
            })
        });

        if let Some(field_step) = step {
            let m = InverseMethod::Step { field_step };
            let mut h = h0.clone();
            let mut k = 0;
            group.bench_function(BenchmarkId::new("step", &label), |b| {
                b.iter(|| {
                    k = (k + 1) % N;
                    black_box(h.inverse(black_box(t[k]), DT, m).unwrap())
                })
            });
        }
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_kernel(
        c,
        KernelKind::RelaxationFree,
        &[8, 16, 32, 64],
        InverseMethod::Exact,
        true,
    );
    bench_kernel(
        c,
        KernelKind::Boundary,
        &[8, 16, 32, 64],
        InverseMethod::Exact,
        true,
    );
    // Newton's floor is its tolerance (1e-10·P_sat): a step matching it would need a step
    // far below a volt per metre, so the thermal kernel is timed without the step method.
    bench_kernel(
        c,
        KernelKind::Thermal,
        &[8, 16, 32, 64],
        InverseMethod::Newton,
        false,
    );
}

criterion_group!(hem, benches);
criterion_main!(hem);
