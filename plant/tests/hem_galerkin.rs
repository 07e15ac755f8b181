//! Galerkin densities (2.14)–(2.16) with the joint coefficients Θ of (6.4): P is linear in Θ,
//! the regressor is dP/dΘ, coefficient updates keep the state.

mod hem_common;

use hem_common::*;
use plant::hem::DensityParams;
use plant::*;

fn galerkin(kernel: KernelKind, n: usize, coefficients: Option<Vec<f64>>) -> ActuatorParams {
    let mut p = table(kernel, n, 2);
    p.density = DensityParams::Galerkin {
        coercive_mean: 1.05e5,
        coercive_shape: 0.3018,
        interaction_variance: 2.1924e11,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 3,
        interaction_basis: 3,
        coefficients,
    };
    p
}

fn theta() -> Vec<f64> {
    vec![0.05, 0.2, 0.0, 0.1, 0.3, 0.1, 0.0, 0.15, 0.1]
}

#[test]
fn polarization_is_the_regressor_times_the_coefficients() {
    for kernel in [
        KernelKind::RelaxationFree,
        KernelKind::Boundary,
        KernelKind::Thermal,
    ] {
        let mut p = galerkin(kernel, 8, Some(theta()));
        if kernel == KernelKind::Thermal {
            p.thermal = thermal(8, 2, 2e-5, 1e-6).thermal;
        }
        let mut h = Hem::new(&p).unwrap();
        assert_eq!(h.galerkin_len(), 9);
        let mut r = vec![0.0; 9];
        for k in 0..120 {
            let e = 1.6e6 * (k as f64 * 0.09).sin();
            let pol = h.forward(e, DT).unwrap();
            h.galerkin_regressor(&mut r);
            let dot: f64 = r.iter().zip(theta()).map(|(a, b)| a * b).sum();
            assert!(
                (dot - pol).abs() < 1e-13,
                "{kernel:?} step {k}: Θ·Φ = {dot}, P = {pol}"
            );
        }
        // Changing Θ keeps the state and moves P to Θ'·Φ.
        let mut s0 = vec![0.0; h.state_len()];
        h.export_state(&mut s0);
        let t2: Vec<f64> = theta().iter().rev().cloned().collect();
        h.galerkin_regressor(&mut r);
        h.set_galerkin_coefficients(&t2).unwrap();
        let dot: f64 = r.iter().zip(&t2).map(|(a, b)| a * b).sum();
        assert!((h.polarization() - dot).abs() < 1e-13);
        let mut s1 = vec![0.0; h.state_len()];
        h.export_state(&mut s1);
        assert_eq!(s0, s1);
        assert_eq!(h.galerkin_coefficients().unwrap(), &t2[..]);
    }
}

#[test]
fn coefficient_updates_are_checked() {
    let mut h = Hem::new(&galerkin(KernelKind::Boundary, 4, None)).unwrap();
    // default: all equal, unit total mass
    let c = h.galerkin_coefficients().unwrap().to_vec();
    assert!(c.iter().all(|&v| v == c[0]) && (c.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    let before = h.polarization();
    assert!(matches!(
        h.set_galerkin_coefficients(&[0.1; 8]),
        Err(HemError::CoefficientCount { .. })
    ));
    let mut bad = vec![0.1; 9];
    bad[4] = -0.01;
    assert!(matches!(
        h.set_galerkin_coefficients(&bad),
        Err(HemError::InvalidCoefficient { index: 4, .. })
    ));
    bad[4] = f64::NAN;
    assert!(h.set_galerkin_coefficients(&bad).is_err());
    assert_eq!(h.polarization(), before);
    let mut plain = Hem::new(&table(KernelKind::Boundary, 4, 2)).unwrap();
    assert_eq!(plain.galerkin_len(), 0);
    assert!(matches!(
        plain.set_galerkin_coefficients(&[1.0]),
        Err(HemError::NotGalerkin)
    ));
    // config-side validation names the coefficient
    let mut p = galerkin(KernelKind::Boundary, 4, Some(vec![0.1; 9]));
    if let DensityParams::Galerkin { coefficients, .. } = &mut p.density {
        coefficients.as_mut().unwrap()[2] = -1.0;
    }
    assert_eq!(p.validate().unwrap_err().key, "density.coefficients[2]");
}

/// The grid kernel's Galerkin P and regressor converge to the boundary kernel's.
#[test]
fn galerkin_grid_and_boundary_kernels_agree_at_fine_resolution() {
    let mut worst_by_n = Vec::new();
    for n in [12, 24, 48] {
        let mut g = galerkin(KernelKind::RelaxationFree, n, Some(theta()));
        g.quadrature.interaction_max = Some(8.0 * 2.1924e11f64.sqrt() * 1.5);
        let mut grid = Hem::new(&g).unwrap();
        let mut bnd = Hem::new(&galerkin(KernelKind::Boundary, n, Some(theta()))).unwrap();
        let (mut r1, mut r2) = (vec![0.0; 9], vec![0.0; 9]);
        let mut worst: f64 = 0.0;
        let mut worst_r: f64 = 0.0;
        for k in 0..150 {
            let e = 1.7e6 * (k as f64 * 0.21).sin() * (k as f64 * 0.03).cos();
            worst = worst.max((grid.forward(e, DT).unwrap() - bnd.forward(e, DT).unwrap()).abs());
            grid.galerkin_regressor(&mut r1);
            bnd.galerkin_regressor(&mut r2);
            worst_r = r1
                .iter()
                .zip(&r2)
                .fold(worst_r, |m, (a, b)| m.max((a - b).abs()));
        }
        worst_by_n.push((worst, worst_r));
    }
    println!(
        "Galerkin grid vs boundary, max |ΔP|, max |ΔΦ| for 12/24/48 intervals: {worst_by_n:?}"
    );
    for w in worst_by_n.windows(2) {
        assert!(
            w[1].0 < w[0].0 / 1.6 && w[1].1 < w[0].1 / 1.6,
            "{worst_by_n:?}"
        );
    }
}

#[test]
fn exact_inverse_works_with_galerkin_densities() {
    for kernel in [KernelKind::RelaxationFree, KernelKind::Boundary] {
        let mut h = Hem::new(&galerkin(kernel, 8, Some(theta()))).unwrap();
        let tol = 1e-9 * h.saturation_scale();
        for k in 0..200 {
            let t = 0.03 * (k as f64 * 0.13).sin();
            let inv = h.inverse(t, DT, InverseMethod::Exact).unwrap();
            if kernel == KernelKind::Boundary {
                assert!(inv.residual.abs() < tol);
            } else {
                assert!(inv.residual.abs() <= h.jump_floor() + tol);
            }
            if k == 100 {
                // an estimator update mid-run: the inverse keeps working from the same state
                let t2: Vec<f64> = theta().iter().map(|v| v * 1.1 + 0.01).collect();
                h.set_galerkin_coefficients(&t2).unwrap();
            }
        }
    }
}
