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

use criterion::{criterion_group, BenchmarkId, Criterion};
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

/// The thermal kernel as `hysteron bench` times it when the config has no `[thermal]` table
/// (bench::compute's defaults: β = 5 % of P_R, τ = 10 µs): a wide well spread, every cell's
/// wells live at every field, so each Newton iterate needs both g of every cell.
fn params_wide(cells: usize) -> ActuatorParams {
    let mut p = params(KernelKind::Thermal, cells);
    let th = p.thermal.as_mut().unwrap();
    th.well_spread = Some(0.05 * p.remanence);
    th.relaxation_time = 1e-5;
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
    bench_params(
        c,
        kernel.name(),
        |n| params(kernel, n),
        sizes,
        natural,
        with_step,
    )
}

fn bench_params(
    c: &mut Criterion,
    name: &str,
    make: impl Fn(usize) -> ActuatorParams,
    sizes: &[usize],
    natural: InverseMethod,
    with_step: bool,
) {
    let mut group = c.benchmark_group(name);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(2));
    group.sample_size(40);
    for &n in sizes {
        let p = make(n);
        let kernel = p.kernel;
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
            // the boundary kernel's floor is rounding; ask of step what is asked of exact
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
    bench_params(
        c,
        "thermal_wide",
        params_wide,
        &[8, 32],
        InverseMethod::Newton,
        false,
    );
}

/// Thread CPU time, ns: unlike wall time it does not count the time the thread waits for a
/// core, so the table below stays meaningful on a loaded 2-core machine.
fn cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we pass; the clock id is a valid constant.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Median over 9 trajectory periods of the CPU time per call.
fn cpu_per_call(mut call: impl FnMut(usize)) -> f64 {
    for k in 0..N {
        call(k);
    }
    let mut v: Vec<f64> = (0..9)
        .map(|_| {
            let t0 = cpu_ns();
            for k in 0..N {
                call(k);
            }
            (cpu_ns() - t0) as f64 / N as f64
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[4]
}

fn cpu_table() {
    eprintln!("\nCPU time per call (CLOCK_THREAD_CPUTIME_ID, median of 9 periods of {N} calls):");
    eprintln!(
        "{:<16} {:>6} {:>11} {:>11} {:>11} {:>8}",
        "kernel", "size", "forward", "inverse", "step", "step/inv"
    );
    for (kernel, natural, with_step) in [
        (KernelKind::RelaxationFree, InverseMethod::Exact, true),
        (KernelKind::Boundary, InverseMethod::Exact, true),
        (KernelKind::Thermal, InverseMethod::Newton, false),
    ] {
        for n in [8, 16, 32, 64] {
            let p = params(kernel, n);
            let h0 = Hem::new(&p).unwrap();
            let f = fields(&h0);
            let t = targets(&h0);
            let mut h = h0.clone();
            let fw = cpu_per_call(|k| {
                black_box(h.forward(f[k], DT).unwrap());
            });
            let mut h = h0.clone();
            let inv = cpu_per_call(|k| {
                black_box(h.inverse(t[k], DT, natural).unwrap());
            });
            let step = if with_step {
                let floor = worst_residual(&p, natural);
                let limit = if kernel == KernelKind::Boundary {
                    1e-9 * h0.saturation_scale()
                } else {
                    1.1 * floor
                };
                calibrate_step(&p, limit).map(|field_step| {
                    let mut h = h0.clone();
                    cpu_per_call(|k| {
                        black_box(
                            h.inverse(t[k], DT, InverseMethod::Step { field_step })
                                .unwrap(),
                        );
                    })
                })
            } else {
                None
            };
            let size = if kernel == KernelKind::Boundary {
                format!("{n}")
            } else {
                format!("{n}x{n}")
            };
            eprintln!(
                "{:<16} {:>6} {:>8.0} ns {:>8.0} ns {:>11} {:>8}",
                kernel.name(),
                size,
                fw,
                inv,
                step.map_or("-".into(), |s| format!("{s:.0} ns")),
                step.map_or("-".into(), |s| format!("{:.1}x", s / inv)),
            );
        }
    }
}

criterion_group!(hem, benches);

fn main() {
    hem();
    Criterion::default().configure_from_args().final_summary();
    // `cargo bench -p plant --bench hem -- <filter>` times a subset; the table only on full runs
    if !std::env::args().skip(1).any(|a| !a.starts_with('-')) {
        cpu_table();
    }
}
