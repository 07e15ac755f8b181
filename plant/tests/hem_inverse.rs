//! Inverses of (2.19): exact (grid, boundary), step (§2.3), Newton (thermal), the §6.1.2 clamp.

mod hem_common;

use hem_common::*;
use plant::hem::state::next_below;
use plant::*;
use proptest::prelude::*;

/// A deterministic zig-zag of targets inside the loop with reversals of every size.
fn targets(psat: f64, n: usize) -> Vec<f64> {
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    (0..n)
        .map(|k| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let base = 0.8 * psat * (k as f64 * 0.05).sin();
            (base + 0.2 * psat * (2.0 * u - 1.0)).clamp(-0.97 * psat, 0.97 * psat)
        })
        .collect()
}

/// Checks one exact inversion of a relaxation-free kernel: either the residual is at
/// rounding, or the target sits inside a jump that opens exactly at the returned field.
fn check_exact(before: &Hem, target: f64, inv: &Inversion, tol: f64) {
    if inv.saturated {
        let (lo, hi) = before.saturation_bounds(DT).unwrap();
        assert!(
            target > hi || target < lo,
            "saturated although {lo} ≤ {target} ≤ {hi}"
        );
        assert_eq!(inv.field.abs(), before.field_max());
        return;
    }
    if inv.residual.abs() <= tol {
        return;
    }
    let up = target > before.polarization();
    let e = inv.field;
    let below = before
        .evaluate(if up { next_below(e) } else { -next_below(-e) }, DT)
        .unwrap();
    let at = before.evaluate(e, DT).unwrap();
    assert_eq!(at, inv.polarization, "reported P is not forward(field)");
    let (lo, hi) = if up { (below, at) } else { (at, below) };
    assert!(
        lo - tol <= target && target <= hi + tol,
        "residual {} outside a jump: P jumps {lo}..{hi} at {e}, target {target}",
        inv.residual
    );
    assert!(inv.residual.abs() <= before.jump_floor() * (1.0 + 1e-12) + tol);
}

#[test]
fn exact_inverse_hits_the_target_off_the_jumps_grid_kernel() {
    for n in [4, 8, 16] {
        let mut h = Hem::new(&table(KernelKind::RelaxationFree, n, 2)).unwrap();
        let tol = 1e-9 * h.saturation_scale();
        let mut on_jump = 0;
        for t in targets(0.048, 400) {
            let before = h.clone();
            let inv = h.inverse(t, DT, InverseMethod::Exact).unwrap();
            check_exact(&before, t, &inv, tol);
            if inv.residual.abs() > tol {
                on_jump += 1;
            }
            assert_eq!(inv.polarization, h.polarization());
            assert_eq!(inv.field, h.field());
        }
        // Coarse grids jump often; the finest one rarely.
        assert!(on_jump < 400, "n = {n}");
    }
}

#[test]
fn exact_inverse_is_exact_to_rounding_boundary_kernel() {
    for n in [4, 16, 64] {
        let mut h = Hem::new(&table(KernelKind::Boundary, n, 2)).unwrap();
        let tol = 1e-9 * h.saturation_scale();
        let mut worst: f64 = 0.0;
        for t in targets(0.048, 500) {
            let inv = h.inverse(t, DT, InverseMethod::Exact).unwrap();
            assert!(!inv.saturated);
            worst = worst.max(inv.residual.abs());
        }
        assert!(worst <= tol, "n = {n}: worst residual {worst:e}");
        assert!(
            worst <= 1e-13 * h.saturation_scale(),
            "n = {n}: {worst:e} is not rounding"
        );
    }
}

#[test]
fn inverse_of_forward_recovers_the_field_where_p_increases_strictly() {
    for kernel in [KernelKind::Boundary, KernelKind::RelaxationFree] {
        let mut h = Hem::new(&table(kernel, 16, 2)).unwrap();
        let slope = h.reversible_slope();
        let mut e = 0.0;
        for k in 0..300 {
            // a walk with reversals
            e = (e + 2.0e5 * ((k as f64 * 0.37).sin() + 0.3 * (k as f64 * 1.7).cos()))
                .clamp(-1.7e6, 1.7e6);
            let mut fwd = h.clone();
            let p = fwd.forward(e, DT).unwrap();
            let inv = h.inverse(p, DT, InverseMethod::Exact).unwrap();
            // P is strictly increasing in E (slope ≥ mass/η > 0) except across a jump, where
            // the switching field is itself a solution.
            let de = (inv.field - e).abs();
            assert!(
                de <= 1e-9 * h.saturation_scale() / slope + 1e-9 * E_MAX,
                "{kernel:?}: E = {e}, recovered {} (ΔE = {de})",
                inv.field
            );
            assert!(inv.residual.abs() <= 1e-9 * h.saturation_scale());
            h = fwd;
        }
    }
}

#[test]
fn step_inverse_is_the_seed_baseline() {
    let p = table(KernelKind::Boundary, 16, 2);
    let mut worst = Vec::new();
    for h_step in [4.0e4, 1.0e4, 2.5e3] {
        let mut h = Hem::new(&p).unwrap();
        let mut w: f64 = 0.0;
        for t in targets(0.048, 200) {
            let inv = h
                .inverse(t, DT, InverseMethod::Step { field_step: h_step })
                .unwrap();
            assert!(!inv.saturated);
            w = w.max(inv.residual.abs());
        }
        worst.push(w);
    }
    // Linear interpolation on a smooth P(E): the error falls with the step, roughly as h².
    assert!(worst[0] > worst[1] && worst[1] > worst[2], "{worst:?}");
    assert!(worst[0] / worst[2] > 16.0, "{worst:?}");
    assert!(worst[2] < 1e-4 * 0.05);
}

#[test]
fn saturation_clamp_returns_the_field_limit_and_the_residual() {
    for kernel in [KernelKind::RelaxationFree, KernelKind::Boundary] {
        let mut h = Hem::new(&table(kernel, 8, 2)).unwrap();
        let (lo, hi) = h.saturation_bounds(DT).unwrap();
        let before = h.clone();
        let inv = h.inverse(hi + 0.01, DT, InverseMethod::Exact).unwrap();
        assert!(inv.saturated);
        assert_eq!(inv.field, E_MAX);
        assert_eq!(inv.polarization, before.evaluate(E_MAX, DT).unwrap());
        assert!((inv.residual - (hi - (hi + 0.01))).abs() < 1e-15);
        let inv = h
            .inverse(lo - 0.01, DT, InverseMethod::Step { field_step: 1e5 })
            .unwrap();
        assert!(inv.saturated);
        assert_eq!(inv.field, -E_MAX);
        // Within the bounds the clamp does not act.
        let inv = h.inverse(0.5 * hi, DT, InverseMethod::Exact).unwrap();
        assert!(!inv.saturated && inv.field.abs() < E_MAX);
    }
    let mut t = Hem::new(&thermal(4, 2, 1e-5, 1e-6)).unwrap();
    let inv = t.inverse(1.0, DT, InverseMethod::Newton).unwrap();
    assert!(inv.saturated && inv.field == E_MAX && inv.residual < 0.0);
}

#[test]
fn actuator_clamp_follows_section_6_1_2() {
    let mut p = table(KernelKind::Boundary, 8, 2);
    p.output = OutputMap::Polarization { scale: 2000.0 };
    let mut a = HysteresisActuator::new(&p).unwrap();
    let (lo, hi) = a.saturation_bounds(DT).unwrap();
    assert!(hi > 90.0 && lo < -90.0, "û_sat = {lo}, {hi}");
    let inv = a.inverse(hi * 1.1, DT, InverseMethod::Exact).unwrap();
    assert!(inv.saturated && inv.field == a.field_max());
    assert!((inv.output - hi).abs() < 1e-9 && (inv.residual + 0.1 * hi).abs() < 1e-9);
    let inv = a.inverse(-30.0, DT, InverseMethod::Exact).unwrap();
    assert!(!inv.saturated && inv.residual.abs() < 1e-9);
}

#[test]
fn force_output_inverts_through_the_quadratic() {
    let mut p = table(KernelKind::Boundary, 8, 2);
    p.initial_state = InitialState::Positive;
    p.output = OutputMap::Force {
        area: 1e-4,
        h1: 1e8,
        h2: 1e8,
        p_tau: None,
    };
    let mut a = HysteresisActuator::new(&p).unwrap();
    // P^τ defaults to the poled remanence, where the force is zero.
    assert!(a.output().abs() < 1e-12, "F at P^τ: {}", a.output());
    for u in [100.0, -50.0, 250.0, 0.0, -300.0] {
        let inv = a.inverse(u, DT, InverseMethod::Exact).unwrap();
        assert!(!inv.saturated, "{u}");
        assert!(
            inv.residual.abs() < 1e-9 * u.abs().max(1.0),
            "{u}: {}",
            inv.residual
        );
    }
    // A non-monotone force map is rejected, naming h2.
    p.output = OutputMap::Force {
        area: 1e-4,
        h1: 1e8,
        h2: 1e11,
        p_tau: Some(0.0),
    };
    let e = HysteresisActuator::new(&p).unwrap_err();
    assert_eq!(e.key, "output.h2");
}

#[test]
fn methods_that_do_not_fit_the_kernel_are_refused() {
    let mut h = Hem::new(&table(KernelKind::Boundary, 4, 2)).unwrap();
    let before = h.polarization();
    assert!(matches!(
        h.inverse(0.01, DT, InverseMethod::Newton),
        Err(HemError::UnsupportedMethod { .. })
    ));
    assert!(matches!(
        h.inverse(0.01, DT, InverseMethod::Step { field_step: 0.0 }),
        Err(HemError::InvalidFieldStep { .. })
    ));
    assert_eq!(h.polarization(), before);
    let mut t = Hem::new(&thermal(4, 2, 1e-5, 1e-6)).unwrap();
    assert!(matches!(
        t.inverse(0.01, DT, InverseMethod::Exact),
        Err(HemError::UnsupportedMethod { .. })
    ));
}

#[test]
fn newton_meets_its_stated_tolerance_on_the_thermal_kernel() {
    let p = thermal(8, 2, 2e-5, 1e-6);
    let tol = p.newton_tolerance;
    let mut h = Hem::new(&p).unwrap();
    let (lo, hi) = h.saturation_bounds(DT).unwrap();
    for t in targets(0.9 * hi.min(-lo), 300) {
        let inv = h.inverse(t, DT, InverseMethod::Newton).unwrap();
        if !inv.saturated {
            assert!(
                inv.residual.abs() <= tol * h.saturation_scale(),
                "{t}: {}",
                inv.residual
            );
        }
        assert_eq!(inv.polarization, h.polarization());
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Random trajectories with reversals: monotone P along each monotone piece, and the exact
    /// inverse of every point reached, for both relaxation-free kernels.
    #[test]
    fn random_trajectories_with_reversals(
        steps in prop::collection::vec(-6.0e5f64..6.0e5, 1..40),
        grid in prop::bool::ANY,
        n in 2usize..10,
    ) {
        let kernel = if grid { KernelKind::RelaxationFree } else { KernelKind::Boundary };
        let mut h = Hem::new(&table(kernel, n, 2)).unwrap();
        let tol = 1e-9 * h.saturation_scale();
        let mut e = 0.0;
        for s in steps {
            let next = (e + s).clamp(-E_MAX, E_MAX);
            let p0 = h.polarization();
            // monotone path from e to next, in 8 sub-steps
            let mut last = p0;
            for k in 1..=8 {
                let f = e + (next - e) * k as f64 / 8.0;
                let p = h.forward(f, DT).unwrap();
                prop_assert!((p - last) * (next - e) >= -1e-18, "P not monotone");
                last = p;
            }
            // the exact inverse, from here, of a target between the last two polarizations
            let target = 0.5 * (p0 + last);
            e = next;
            let before = h.clone();
            let mut trial = h.clone();
            let inv = trial.inverse(target, DT, InverseMethod::Exact).unwrap();
            check_exact(&before, target, &inv, tol);
        }
    }
}
