//! Theorem 6.1 on the real HEM: the true actuator is a Galerkin model with coefficients Θ*,
//! the estimator's model the same basis and grid started from a wrong Θ̂(0).
//! - γ ∈ (0, 2): ε = |Θ̂ − Θ*|² never increases (6.10), Σ e²/φᵀφ = (ε(0) − ε(∞))/(γ(2 − γ))
//!   (6.12) while the projection is idle, and the prediction error goes to zero;
//! - γ = 0 and γ = 2: nothing is learnt (0) or every step is a reflection (2): ε stays put and
//!   the error does not decay (stall);
//! - γ > 2 or γ < 0: the excited components grow: divergence.
mod common;
use common::*;
use estimator::gradient::{linear_prediction, normalized_gradient_step, parameter_error_sq};
use estimator::{Estimator, EstimatorConfig, TenthsRms};
use plant::actuator::HysteresisActuator;

const TRUTH: [f64; 3] = [0.6, 0.1, 0.3];
const GUESS: [f64; 3] = [0.2, 0.5, 0.3];
const DT: f64 = 1e-3;

struct Run {
    first: f64,
    last: f64,
    eps0: f64,
    eps_end: f64,
    max_eps_increase: f64,
    normalized_error_sum: f64,
    projected: u64,
}

/// The full estimator (its config path, step cap off so the step is exactly (6.8)).
fn run_estimator(kernel: &str, gain: f64, n: u64) -> Run {
    let mut truth = HysteresisActuator::new(&galerkin(kernel, &TRUTH, 3, 1, 8)).unwrap();
    let cfg = EstimatorConfig {
        gain,
        max_step: 1e9,
        model: Some(galerkin(kernel, &GUESS, 3, 1, 8)),
        ..Default::default()
    };
    let mut est = Estimator::new(&cfg, None).unwrap();
    let mut input = TurningPoints::new(7, 1.8e6);
    let mut rms = TenthsRms::new(n);
    let eps0 = parameter_error_sq(est.coefficients(), &TRUTH);
    let (mut eps, mut max_inc, mut sum) = (eps0, 0.0f64, 0.0);
    for _ in 0..n {
        let v = input.next_field();
        let u = truth.forward(v, DT).unwrap();
        est.update(v, u, DT);
        let e = est.last_prediction_error();
        rms.push(e);
        let norm: f64 = est.regressor().iter().map(|p| p * p).sum();
        if norm > 0.0 {
            sum += e * e / norm;
        }
        let next = parameter_error_sq(est.coefficients(), &TRUTH);
        max_inc = max_inc.max(next - eps);
        eps = next;
    }
    Run {
        first: rms.first_tenth_rms().unwrap(),
        last: rms.last_tenth_rms().unwrap(),
        eps0,
        eps_end: eps,
        max_eps_increase: max_inc,
        normalized_error_sum: sum,
        projected: est.counters().projected,
    }
}

#[test]
fn prediction_error_vanishes_for_every_gain_in_the_open_interval() {
    for kernel in ["relaxation_free", "boundary"] {
        for gain in [0.3, 1.0, 1.9] {
            let n = if kernel == "boundary" {
                120_000
            } else {
                40_000
            };
            let r = run_estimator(kernel, gain, n);
            println!(
                "{kernel} γ = {gain}: prediction error RMS first tenth {:.3e}, last tenth {:.3e} \
                 (ratio {:.1e}); ε {:.3e} → {:.3e}",
                r.first,
                r.last,
                r.last / r.first,
                r.eps0,
                r.eps_end
            );
            // (6.10): ε(n + 1) ≤ ε(n) at every sample (to rounding)
            assert!(
                r.max_eps_increase <= 1e-12 * r.eps0,
                "{kernel} γ {gain}: ε rose by {:e}",
                r.max_eps_increase
            );
            assert!(r.eps_end < r.eps0);
            // (6.12) with equality while the projection never acted
            if r.projected == 0 {
                let bound = (r.eps0 - r.eps_end) / (gain * (2.0 - gain));
                assert!(
                    (r.normalized_error_sum - bound).abs() <= 1e-6 * bound,
                    "{kernel} γ {gain}: Σe²/φᵀφ = {:e}, (ε0 − ε)/(γ(2−γ)) = {bound:e}",
                    r.normalized_error_sum
                );
            }
            // the error goes to zero: the grid kernel converges fast on this input, the
            // boundary kernel (smooth switching, worse conditioned) needs a longer run
            let required = if kernel == "relaxation_free" {
                1e-3
            } else {
                1e-2
            };
            assert!(
                r.last < required * r.first,
                "{kernel} γ {gain}: {:e} vs {:e}",
                r.last,
                r.first
            );
        }
    }
}

/// (6.8) with the real regressors but no projection and any γ (the config refuses γ ∉ (0, 2)).
fn run_raw(gain: f64, n: u64) -> (TenthsRms, f64, f64, f64) {
    let mut truth = HysteresisActuator::new(&galerkin("relaxation_free", &TRUTH, 3, 1, 8)).unwrap();
    let mut model = HysteresisActuator::new(&galerkin("relaxation_free", &GUESS, 3, 1, 8)).unwrap();
    let mut theta = GUESS;
    let mut phi = [0.0; 3];
    let mut input = TurningPoints::new(11, 1.8e6);
    let mut rms = TenthsRms::new(n);
    let eps0 = parameter_error_sq(&theta, &TRUTH);
    let mut eps_min = eps0;
    for _ in 0..n {
        let v = input.next_field();
        let u = truth.forward(v, DT).unwrap();
        model.forward(v, DT).unwrap();
        model.hem().galerkin_regressor(&mut phi);
        // P is linear in Θ, so the prediction is Θ̂ᵀφ whatever the sign of Θ̂
        let e = linear_prediction(&theta, &phi) - u;
        rms.push(e);
        normalized_gradient_step(&mut theta, &phi, e, gain, 0.0);
        let eps = parameter_error_sq(&theta, &TRUTH);
        if !eps.is_finite() {
            return (rms, eps0, f64::INFINITY, eps_min);
        }
        eps_min = eps_min.min(eps);
    }
    (rms, eps0, parameter_error_sq(&theta, &TRUTH), eps_min)
}

#[test]
fn the_update_stalls_at_the_ends_of_the_interval_and_diverges_outside() {
    // the same regression inside the interval converges (control)
    let (rms, eps0, eps_end, _) = run_raw(1.0, 20_000);
    println!(
        "γ = 1: ε {eps0:.3e} → {eps_end:.3e}; error RMS first {:.3e} last {:.3e}",
        rms.first_tenth_rms().unwrap(),
        rms.last_tenth_rms().unwrap()
    );
    assert!(eps_end < 1e-4 * eps0);
    assert!(rms.last_tenth_rms().unwrap() < 1e-2 * rms.first_tenth_rms().unwrap());
    // γ = 0: no learning at all
    let (rms, eps0, eps_end, _) = run_raw(0.0, 20_000);
    assert_eq!(eps_end, eps0);
    assert!(rms.last_tenth_rms().unwrap() > 0.1 * rms.first_tenth_rms().unwrap());
    // γ = 2: each step reflects Θ̃ in the hyperplane φ⊥, |Θ̃| is kept: a stall
    let (rms, eps0, eps_end, eps_min) = run_raw(2.0, 20_000);
    println!(
        "γ = 2: ε {eps0:.3e} → {eps_end:.3e} (min {eps_min:.3e}); error RMS first {:.3e} last {:.3e}",
        rms.first_tenth_rms().unwrap(),
        rms.last_tenth_rms().unwrap()
    );
    assert!((eps_end - eps0).abs() < 1e-9 * eps0 && (eps_min - eps0).abs() < 1e-9 * eps0);
    assert!(rms.last_tenth_rms().unwrap() > 0.1 * rms.first_tenth_rms().unwrap());
    // beyond: |1 − γ| > 1 along each φ, ε grows without bound
    for gain in [2.3, -0.3] {
        let (rms, eps0, eps_end, _) = run_raw(gain, 5_000);
        println!("γ = {gain}: ε {eps0:.3e} → {eps_end:.3e}");
        assert!(eps_end > 1e6 * eps0, "γ {gain}: ε {eps0:e} → {eps_end:e}");
        // the error never settles: either the run blew up before the last tenth or it grew
        let first = rms.first_tenth_rms().unwrap();
        assert!(rms.last_tenth_rms().is_none_or(|last| last >= first));
    }
}

#[test]
fn the_model_output_is_linear_in_the_coefficients() {
    // the premise of (6.5)–(6.7): P = Θᵀφ with φ from galerkin_regressor, for both kernels,
    // and the regressor does not depend on Θ (the states do not)
    for kernel in ["relaxation_free", "boundary"] {
        let mut a = HysteresisActuator::new(&galerkin(kernel, &[1.0 / 6.0; 6], 3, 2, 4)).unwrap();
        let mut b = HysteresisActuator::new(&galerkin(kernel, &[1.0; 6], 3, 2, 4)).unwrap();
        let c = [0.6, 0.0, 0.1, 0.05, 0.2, 0.05];
        a.hem_mut().set_galerkin_coefficients(&c).unwrap();
        let (mut pa, mut pb) = ([0.0; 6], [0.0; 6]);
        let mut input = TurningPoints::new(3, 1.8e6);
        for _ in 0..3000 {
            let v = input.next_field();
            let p = a.hem_mut().forward(v, DT).unwrap();
            b.hem_mut().forward(v, DT).unwrap();
            a.hem().galerkin_regressor(&mut pa);
            b.hem().galerkin_regressor(&mut pb);
            assert!((linear_prediction(&c, &pa) - p).abs() <= 1e-14);
            assert_eq!(pa, pb);
        }
    }
}

#[test]
fn the_thermal_kernel_is_linear_in_the_coefficients_too() {
    // dipole fractions relax over time but never depend on Θ, so (6.8) applies unchanged; the
    // estimator steps its model with the plant's substeps. The thermal loop is smooth and its
    // three regressors nearly collinear, so the error falls slowly; what Theorem 6.1 promises
    // is checked: P = Θᵀφ exactly, ε never rises, the error falls.
    let thermal = |c: &[f64]| {
        let mut p = galerkin("relaxation_free", c, 3, 1, 8);
        p.kernel = plant::KernelKind::Thermal;
        p.thermal = Some(toml::from_str("relaxation_time = 1e-3\nwell_spread = 5e-4").unwrap());
        p
    };
    let substeps = 4;
    let h = DT / substeps as f64;
    let mut truth = HysteresisActuator::new(&thermal(&TRUTH)).unwrap();
    let mut other = HysteresisActuator::new(&thermal(&[1.0, 1.0, 1.0])).unwrap();
    let cfg = EstimatorConfig {
        gain: 1.0,
        substeps,
        max_step: 1e9,
        model: Some(thermal(&GUESS)),
        ..Default::default()
    };
    let mut est = Estimator::new(&cfg, None).unwrap();
    let mut input = TurningPoints::new(7, 1.8e6);
    let n = 10_000;
    let mut rms = TenthsRms::new(n);
    let (mut pa, mut pb) = ([0.0; 3], [0.0; 3]);
    let mut eps = parameter_error_sq(est.coefficients(), &TRUTH);
    let eps0 = eps;
    for _ in 0..n {
        let v = input.next_field();
        let mut u = 0.0;
        for _ in 0..substeps {
            u = truth.forward(v, h).unwrap();
            other.forward(v, h).unwrap();
        }
        truth.hem().galerkin_regressor(&mut pa);
        other.hem().galerkin_regressor(&mut pb);
        assert!((linear_prediction(&TRUTH, &pa) - u).abs() <= 1e-15);
        assert_eq!(pa, pb);
        est.update(v, u, DT);
        rms.push(est.last_prediction_error());
        let next = parameter_error_sq(est.coefficients(), &TRUTH);
        assert!(next <= eps + 1e-12 * eps0);
        eps = next;
    }
    let (first, last) = (
        rms.first_tenth_rms().unwrap(),
        rms.last_tenth_rms().unwrap(),
    );
    println!("thermal γ = 1: prediction error RMS first tenth {first:.3e}, last tenth {last:.3e}; ε {eps0:.3e} → {eps:.3e}");
    assert!(last < 0.5 * first);
    assert!(eps < eps0);
}
