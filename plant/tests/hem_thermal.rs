//! The thermally activated kernel: the kT/V → 0 limit (§2.1.1), the analytic derivative of the
//! one-step map, rate dependence and creep.

mod hem_common;

use hem_common::*;
use plant::hem::RateBeyondCoercive;
use plant::*;

fn loop_of(p: &ActuatorParams, steps: usize) -> Vec<f64> {
    let mut h = Hem::new(p).unwrap();
    let (a, d) = major_loop(&mut h, steps);
    a.iter().chain(&d).map(|x| x.1).collect()
}

fn mean_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64
}

/// As β = √(kT/(Vη)) → 0 the thermal loop tends to the relaxation-free one on the same grid.
#[test]
fn thermal_kernel_tends_to_the_relay_as_kt_over_v_vanishes() {
    let grid = loop_of(&table(KernelKind::RelaxationFree, 6, 2), 720);
    for (rate, tau) in [
        (RateBeyondCoercive::Capped, 1e-9),
        (RateBeyondCoercive::Extended, 1e-3),
    ] {
        let mut errs = Vec::new();
        for beta in [1e-5, 1e-6, 1e-7, 1e-8] {
            let mut p = thermal(6, 2, beta, tau);
            p.thermal.as_mut().unwrap().rate_beyond_coercive = rate;
            errs.push(mean_abs_diff(&loop_of(&p, 720), &grid));
        }
        println!(
            "{rate:?}, dt/τ = {}: mean |P_thermal − P_relay| for β = 1e-5..1e-8: {errs:?}",
            DT / tau
        );
        assert!(errs.windows(2).all(|w| w[1] < w[0]), "{errs:?}");
        // Capped, dt ≫ τ: the switching field shifts by ≈ η·β·√(2 ln(dt/τ)), linear in β.
        // Extended at dt = τ: a vanished well empties in one step once g ≈ z = ΔE/(ηβ) ≳ 1,
        // also a shift ∝ β, but partly emptied cells linger one sample longer.
        let (ratio, floor) = match rate {
            RateBeyondCoercive::Capped => (3e-3, 1e-6),
            RateBeyondCoercive::Extended => (5e-2, 5e-6),
        };
        assert!(errs[3] < ratio * errs[0], "{errs:?}");
        assert!(errs[3] < floor, "{errs:?}");
    }
}

/// With the capped rate the relay limit also needs dt ≫ τ: at dt = τ a vanished well empties
/// only partly in one step, so the loop stays wide of the relay even for tiny β.
#[test]
fn capped_rate_limits_switching_speed_to_the_attempt_rate() {
    let grid = loop_of(&table(KernelKind::RelaxationFree, 6, 2), 720);
    let slow = mean_abs_diff(&loop_of(&thermal(6, 2, 1e-8, DT), 720), &grid);
    let fast = mean_abs_diff(&loop_of(&thermal(6, 2, 1e-8, 1e-9), 720), &grid);
    assert!(slow > 100.0 * fast, "{slow} vs {fast}");
}

#[test]
fn analytic_derivative_of_the_one_step_map_matches_finite_differences() {
    for rate in [RateBeyondCoercive::Capped, RateBeyondCoercive::Extended] {
        let mut p = thermal(6, 2, 2e-5, 1e-5);
        p.thermal.as_mut().unwrap().rate_beyond_coercive = rate;
        let mut h = Hem::new(&p).unwrap();
        for f in sweep(0.0, 2.5e5, 30) {
            h.forward(f, DT).unwrap();
        }
        let mut checked = 0;
        for k in 0..400 {
            let e = -1.6e6 + 8e3 * k as f64;
            let (pv, d) = h.evaluate_with_derivative(e, DT).unwrap();
            assert_eq!(pv, h.evaluate(e, DT).unwrap());
            let de = 1.0; // V/m; P is smooth on this scale except at the rate cap's kink
            let fd =
                (h.evaluate(e + de, DT).unwrap() - h.evaluate(e - de, DT).unwrap()) / (2.0 * de);
            let rel = (fd - d).abs() / d;
            if rel > 1e-5 {
                // only the kink where a capped rate reaches 1/τ may disagree
                assert_eq!(
                    rate,
                    RateBeyondCoercive::Capped,
                    "E = {e}: analytic {d}, finite difference {fd}"
                );
            } else {
                checked += 1;
            }
            assert!(d > 0.0);
        }
        assert!(checked > 350, "{checked}");
    }
}

#[test]
fn faster_sweeps_widen_the_loop_and_constant_fields_creep() {
    let p = thermal(6, 2, 2e-5, 1e-6);
    let coercive = |dt: f64| {
        let mut h = Hem::new(&p).unwrap();
        h.forward(-E_MAX, dt).unwrap();
        let mut prev = (-E_MAX, h.polarization());
        for _ in 0..2 {
            for f in sweep(-E_MAX, E_MAX, 720).chain(sweep(E_MAX, -E_MAX, 720)) {
                h.forward(f, dt).unwrap();
            }
        }
        for f in sweep(-E_MAX, E_MAX, 720) {
            let pol = h.forward(f, dt).unwrap();
            if prev.1 < 0.0 && pol >= 0.0 {
                return prev.0 + (f - prev.0) * (-prev.1) / (pol - prev.1);
            }
            prev = (f, pol);
        }
        f64::NAN
    };
    let slow = coercive(1e-1);
    let fast = coercive(1e-5);
    println!("coercive field of the thermal loop: {slow:.4e} V/m (1440 steps of 0.1 s), {fast:.4e} V/m (of 10 µs)");
    assert!(fast > slow * 1.02, "{fast} vs {slow}");

    // creep: after a step to just below the switching region, P keeps rising at constant E
    let mut h = Hem::new(&p).unwrap();
    h.forward(-E_MAX, DT).unwrap();
    let mut last = h.forward(1.2e5, DT).unwrap();
    let first = last;
    for _ in 0..200 {
        let pol = h.forward(1.2e5, DT).unwrap();
        assert!(pol >= last, "creep must be monotone toward equilibrium");
        last = pol;
    }
    assert!(last > first + 1e-5, "{first} → {last}");
}

#[test]
fn temperature_and_volume_set_the_well_spread() {
    let mut p = thermal(4, 2, 1.0, 1e-6);
    let t = p.thermal.as_mut().unwrap();
    t.well_spread = None;
    t.temperature = Some(300.0);
    t.volume = Some(1e-19);
    let beta = t.well_spread(4e8);
    assert!((beta - (1.380649e-23 * 300.0 / (1e-19 * 4e8_f64)).sqrt()).abs() < 1e-18);
    // hotter material switches at lower fields (thermal activation)
    let ec_at = |temp: f64| {
        let mut q = p.clone();
        q.thermal.as_mut().unwrap().temperature = Some(temp);
        let mut h = Hem::new(&q).unwrap();
        let (a, _) = major_loop(&mut h, 720);
        zero_crossing(&a)
    };
    let (cold, hot) = (ec_at(200.0), ec_at(400.0));
    assert!(hot < cold, "{hot} vs {cold}");
}
