//! Convergence of the §3.1.2 steps against closed-form solutions, and the ch. 4 step response.
//!
//! Print the measured orders:
//! `cargo test -p plant --test dynamics_convergence -- --nocapture`

use nalgebra::DVector;
use plant::dynamics::rod::RodParams;
use plant::dynamics::second_order::{Preset, SecondOrder};
use plant::dynamics::{DiscretePlant, Integrator, LinearSystem};

/// m ẍ + c ẋ + k x = F sin(ωt), x(0) = x0, ẋ(0) = v0, underdamped: exact x(t).
fn forced_response(
    (m, c, k): (f64, f64, f64),
    (f, w): (f64, f64),
    (x0, v0): (f64, f64),
    t: f64,
) -> f64 {
    // Particular solution Im(X e^{iωt}), X = F / (k − mω² + i c ω).
    let (re, im) = (k - m * w * w, c * w);
    let den = re * re + im * im;
    let (xr, xi) = (f * re / den, -f * im / den);
    let xp = xr * (w * t).sin() + xi * (w * t).cos();
    let alpha = c / (2.0 * m);
    let wd = (k / m - alpha * alpha).sqrt();
    let c1 = x0 - xi;
    let c2 = (v0 - w * xr + alpha * c1) / wd;
    xp + (-alpha * t).exp() * (c1 * (wd * t).cos() + c2 * (wd * t).sin())
}

/// Least-squares slope of log(error) against log(dt).
fn fitted_order(dts: &[f64], errs: &[f64]) -> f64 {
    let xs: Vec<f64> = dts.iter().map(|d| d.ln()).collect();
    let ys: Vec<f64> = errs.iter().map(|e| e.ln()).collect();
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

fn ch4_forced_errors(integrator: Integrator, dts: &[f64]) -> Vec<f64> {
    let (m, c, k) = (1.5, 1.8, 8.1);
    let (f, w) = (0.4, 3.0);
    let (x0, v0) = (0.5, -0.2);
    let t_end = 3.0;
    let sys = SecondOrder::preset(Preset::Ch4).system();
    dts.iter()
        .map(|&dt| {
            let steps = (t_end / dt).round() as usize;
            let mut p = DiscretePlant::new(&sys, integrator, dt).unwrap();
            p.set_state(&[x0, v0]).unwrap();
            for i in 0..steps {
                let (t0, t1) = (i as f64 * dt, (i + 1) as f64 * dt);
                // The load enters through b, like u (§4.4): ẋ = Ax + b(u + f_d).
                p.step(0.0, f * (w * t0).sin(), f * (w * t1).sin());
            }
            (p.position() - forced_response((m, c, k), (f, w), (x0, v0), t_end)).abs()
        })
        .collect()
}

fn report(name: &str, dts: &[f64], errs: &[f64]) -> f64 {
    println!("{name}:");
    for (i, (dt, e)) in dts.iter().zip(errs).enumerate() {
        if i == 0 {
            println!("  dt = {dt:.6e}  error = {e:.3e}");
        } else {
            let slope = (errs[i - 1] / e).ln() / (dts[i - 1] / dt).ln();
            println!("  dt = {dt:.6e}  error = {e:.3e}  local order = {slope:.4}");
        }
    }
    let p = fitted_order(dts, errs);
    println!("  fitted order = {p:.4}");
    p
}

const DTS: [f64; 6] = [0.04, 0.02, 0.01, 0.005, 0.0025, 0.00125];

#[test]
fn trapezoid_is_second_order_on_the_forced_ch4_plant() {
    let errs = ch4_forced_errors(Integrator::Trapezoid, &DTS);
    let p = report(
        "trapezoid, ch. 4 plant, f_d = 0.4 sin 3t, x(3 s)",
        &DTS,
        &errs,
    );
    assert!((p - 2.0).abs() < 0.1, "trapezoid order {p}");
}

#[test]
fn implicit_euler_is_first_order_on_the_forced_ch4_plant() {
    let errs = ch4_forced_errors(Integrator::ImplicitEuler, &DTS);
    let p = report(
        "implicit Euler, ch. 4 plant, f_d = 0.4 sin 3t, x(3 s)",
        &DTS,
        &errs,
    );
    assert!((p - 1.0).abs() < 0.1, "implicit Euler order {p}");
}

/// Free response of a system against the matrix exponential x(T) = e^{AT} x0.
fn free_errors(
    sys: &LinearSystem,
    x0: &[f64],
    t_end: f64,
    integrator: Integrator,
    dts: &[f64],
) -> Vec<f64> {
    let exact = (&sys.a * t_end).exp() * DVector::from_column_slice(x0);
    dts.iter()
        .map(|&dt| {
            let steps = (t_end / dt).round() as usize;
            let mut p = DiscretePlant::new(sys, integrator, dt).unwrap();
            p.set_state(x0).unwrap();
            for _ in 0..steps {
                p.step(0.0, 0.0, 0.0);
            }
            (p.position() - exact[sys.position]).abs() / exact[sys.position].abs().max(1e-300)
        })
        .collect()
}

#[test]
fn both_rules_reach_their_order_on_the_lumped_rod() {
    // Table 3.1 lumped rod: ω_n ≈ 2.7e4 rad/s, so Δt must resolve ~37 µs.
    let sys = RodParams::default().lumped().system();
    let t_end = 2e-4;
    let dts: Vec<f64> = (0..5).map(|i| 2e-6 / 2f64.powi(i)).collect();
    let x0 = [1e-6, 0.0];
    let et = free_errors(&sys, &x0, t_end, Integrator::Trapezoid, &dts);
    let ei = free_errors(&sys, &x0, t_end, Integrator::ImplicitEuler, &dts);
    let pt = report(
        "trapezoid, lumped rod, free response, w_L(0.2 ms)",
        &dts,
        &et,
    );
    let pi = report(
        "implicit Euler, lumped rod, free response, w_L(0.2 ms)",
        &dts,
        &ei,
    );
    assert!((pt - 2.0).abs() < 0.1, "trapezoid order {pt}");
    assert!((pi - 1.0).abs() < 0.1, "implicit Euler order {pi}");
}

#[test]
fn unstable_ch5_plant_converges_too() {
    // Stiffness is not needed for order: the unstable A = [[0,1],[5,7]] grows like e^{7.65 t}.
    let sys = SecondOrder::preset(Preset::Ch5).system();
    let dts: Vec<f64> = (0..5).map(|i| 1e-3 / 2f64.powi(i)).collect();
    let x0 = [1.0, 0.0];
    let et = free_errors(&sys, &x0, 0.5, Integrator::Trapezoid, &dts);
    let ei = free_errors(&sys, &x0, 0.5, Integrator::ImplicitEuler, &dts);
    let pt = report("trapezoid, ch. 5 plant, free response, x(0.5 s)", &dts, &et);
    let pi = report(
        "implicit Euler, ch. 5 plant, free response, x(0.5 s)",
        &dts,
        &ei,
    );
    assert!((pt - 2.0).abs() < 0.1);
    assert!((pi - 1.0).abs() < 0.1);
}

#[test]
fn ch4_step_response_matches_the_analytic_solution() {
    // 1.5ẍ + 1.8ẋ + 8.1x = U, x(0) = ẋ(0) = 0:
    // x(t) = U/k [1 − e^{−αt}(cos ω_d t + (α/ω_d) sin ω_d t)], α = c/2m, ω_d = √(k/m − α²).
    let (m, c, k, u): (f64, f64, f64, f64) = (1.5, 1.8, 8.1, 4.0);
    let alpha = c / (2.0 * m);
    let wd = (k / m - alpha * alpha).sqrt();
    let exact = |t: f64| {
        u / k * (1.0 - (-alpha * t).exp() * ((wd * t).cos() + alpha / wd * (wd * t).sin()))
    };
    let sys = SecondOrder::preset(Preset::Ch4).system();
    for (integrator, dt, tol) in [
        (Integrator::Trapezoid, 1e-3, 1e-6),
        (Integrator::ImplicitEuler, 1e-4, 2e-4),
    ] {
        let mut p = DiscretePlant::new(&sys, integrator, dt).unwrap();
        let mut worst: f64 = 0.0;
        let steps = (15.0 / dt) as usize;
        for i in 1..=steps {
            p.step(u, 0.0, 0.0);
            worst = worst.max((p.position() - exact(i as f64 * dt)).abs());
        }
        println!("{integrator:?}, dt = {dt}: max |x - x_exact| over 15 s = {worst:.3e}");
        assert!(worst < tol, "{integrator:?}: {worst}");
        // Settles to U/k and overshoots as an underdamped plant (ζ = 0.258) must.
        assert!((p.position() - u / k).abs() < 1e-2 * u / k);
    }
}
