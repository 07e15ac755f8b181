//! Loop properties of the model: monotone branches, closed minor loops, odd symmetry,
//! quadrature convergence, the Table 2.1 figures, and the boundary property.
//! Run with `--nocapture` to see the measured figures.

mod hem_common;

use hem_common::*;
use plant::hem::density::lognormal_normal_normalization;
use plant::hem::params::table_2_1 as t21;
use plant::hem::quadrature::composite_gauss_legendre;
use plant::hem::special::erf;
use plant::*;

#[test]
fn monotone_paths_give_monotone_polarization_for_every_kernel() {
    let kernels = [
        table(KernelKind::RelaxationFree, 8, 2),
        table(KernelKind::Boundary, 8, 2),
        thermal(6, 2, 2e-5, 1e-6),
    ];
    for params in kernels {
        let mut h = Hem::new(&params).unwrap();
        let mut e = 0.0;
        // pieces of alternating direction and shrinking size, each swept monotonically
        for (k, amp) in [1.8e6, 1.2e6, 0.9e6, 1.5e6, 0.3e6, 0.05e6]
            .iter()
            .enumerate()
        {
            let to = if k % 2 == 0 { *amp } else { -*amp };
            let mut last = h.polarization();
            for f in sweep(e, to, 200) {
                let p = h.forward(f, DT).unwrap();
                // (thermal creep is covered by the one-step map test below)
                if params.kernel != KernelKind::Thermal {
                    assert!(
                        (p - last) * (to - e) >= 0.0,
                        "{:?}: P not monotone at {f}",
                        params.kernel
                    );
                }
                last = p;
            }
            e = to;
        }
    }
}

#[test]
fn thermal_one_step_map_is_increasing_in_the_field() {
    // Creep makes P(t) move at constant field, but the map E ↦ P of one step is increasing.
    let mut h = Hem::new(&thermal(6, 2, 2e-5, 1e-6)).unwrap();
    for f in sweep(0.0, 4e5, 50) {
        h.forward(f, DT).unwrap();
    }
    let mut last = f64::NEG_INFINITY;
    for f in sweep(-E_MAX, E_MAX, 2000) {
        let p = h.evaluate(f, DT).unwrap();
        assert!(p > last, "one-step map not increasing at {f}");
        last = p;
    }
}

#[test]
fn minor_loops_of_the_relaxation_free_kernels_close() {
    for kernel in [KernelKind::RelaxationFree, KernelKind::Boundary] {
        let mut h = Hem::new(&table(kernel, 16, 2)).unwrap();
        // E_max, reversal at −3e5, reversal at 2e5: the loop between them starts here.
        for (from, to) in [(0.0, E_MAX), (E_MAX, -3e5), (-3e5, 2e5)] {
            for f in sweep(from, to, 60) {
                h.forward(f, DT).unwrap();
            }
        }
        let start = h.polarization();
        let mut s0 = vec![0.0; h.state_len()];
        h.export_state(&mut s0);
        let mut s1 = vec![0.0; h.state_len()];
        // twice around 2e5 → −3e5 → 2e5, with an inner loop 0 → −1e5 → 0 on the way up
        for _ in 0..2 {
            for (from, to, n) in [
                (2e5, -3e5, 37),
                (-3e5, 0.0, 11),
                (0.0, -1e5, 5),
                (-1e5, 2e5, 41),
            ] {
                for f in sweep(from, to, n) {
                    h.forward(f, DT).unwrap();
                }
            }
            h.export_state(&mut s1);
            assert_eq!(
                h.polarization(),
                start,
                "{kernel:?}: minor loop did not close"
            );
            assert_eq!(
                s0, s1,
                "{kernel:?}: state after the loop differs (return-point memory)"
            );
        }
        // Returning past the loop's upper reversal continues the outer branch instead.
        h.forward(3e5, DT).unwrap();
        h.export_state(&mut s1);
        assert_ne!(s0, s1);
    }
}

#[test]
fn major_loop_is_odd_symmetric() {
    for p in [
        table(KernelKind::RelaxationFree, 8, 3),
        table(KernelKind::Boundary, 16, 2),
        thermal(6, 2, 2e-5, 1e-6),
    ] {
        let mut h = Hem::new(&p).unwrap();
        // settle on the periodic major loop (the thermal kernel creeps towards it)
        for _ in 0..3 {
            major_loop(&mut h, 360);
        }
        let (asc, desc) = major_loop(&mut h, 360);
        let tol = if p.kernel == KernelKind::Thermal {
            1e-9
        } else {
            1e-12
        };
        for (a, d) in asc.iter().zip(desc.iter()) {
            assert_eq!(a.0, -d.0);
            assert!(
                (a.1 + d.1).abs() <= tol * h.saturation_scale(),
                "{:?}: P↑({}) = {} but P↓({}) = {}",
                p.kernel,
                a.0,
                a.1,
                d.0,
                d.1
            );
        }
    }
}

fn loop_samples(p: &ActuatorParams, steps: usize) -> Vec<f64> {
    let mut h = Hem::new(p).unwrap();
    let (a, d) = major_loop(&mut h, steps);
    a.iter().chain(&d).map(|x| x.1).collect()
}

/// Refining the quadrature converges. Reference: the boundary kernel on 256 × 4 coercive
/// nodes (interaction axis exact). The grid's interaction range is widened to 8σ_I so its
/// truncation does not mask the quadrature error.
#[test]
fn quadrature_refinement_converges_with_the_measured_rates() {
    let steps = 720;
    let reference = loop_samples(&table(KernelKind::Boundary, 256, 4), steps);
    let mut report = Vec::new();
    for kernel in [KernelKind::RelaxationFree, KernelKind::Boundary] {
        let mut errs = Vec::new();
        for n in [4usize, 8, 16, 32] {
            let mut p = table(kernel, n, 2);
            p.quadrature.interaction_max = Some(8.0 * t21::INTERACTION_VARIANCE.sqrt());
            let l = loop_samples(&p, steps);
            let d: Vec<f64> = l
                .iter()
                .zip(&reference)
                .map(|(a, b)| (a - b).abs())
                .collect();
            let linf = d.iter().cloned().fold(0.0, f64::max);
            let l1 = d.iter().sum::<f64>() / d.len() as f64;
            errs.push((n, linf, l1));
        }
        for w in errs.windows(2) {
            let (n, a, b) = w[1];
            let rate_inf = (w[0].1 / a).log2();
            let rate_1 = (w[0].2 / b).log2();
            report.push(format!(
                "{kernel:?} {n:>3} intervals × 2 pts: L∞ {a:.3e} (rate {rate_inf:.2}), mean {b:.3e} (rate {rate_1:.2})"
            ));
        }
        let (_, last_inf, last_1) = *errs.last().unwrap();
        let (_, prev_inf, prev_1) = errs[errs.len() - 2];
        match kernel {
            // Jumps of 2P_R·w_ij with w_ij ∝ 1/n²: second order in both norms.
            KernelKind::RelaxationFree => {
                assert!(
                    (prev_1 / last_1).log2() > 1.5,
                    "grid mean-error rate too low"
                );
                assert!((prev_inf / last_inf).log2() > 1.5, "grid L∞ rate too low");
            }
            // Gauss on a smooth coercive integrand: much faster than algebraic second order.
            _ => {
                assert!((prev_inf / last_inf).log2() > 4.0, "boundary rate too low");
                assert!(last_inf < 1e-6);
            }
        }
    }
    for r in report {
        println!("{r}");
    }
}

/// Independent 1-D evaluation of the loop figures of the lognormal × normal density, from the
/// boundary picture written out by hand: after +E_max and back to E, node E_c has boundary
/// max(E_c − E_max, −E_c − E) (for E_c < E_max), and the interaction integral is an erf.
fn branch_down_1d(e: f64, nodes: &[(f64, f64)], mass_c: f64) -> f64 {
    let sigma = t21::INTERACTION_VARIANCE.sqrt();
    let mass = mass_c * t21::SCALE
        / lognormal_normal_normalization(
            t21::COERCIVE_MEAN,
            t21::COERCIVE_SHAPE,
            t21::INTERACTION_VARIANCE,
        );
    let mut relay = 0.0;
    for &(ec, w) in nodes {
        let beta = (ec - E_MAX).max(-ec - e);
        relay += w * erf(beta / (sigma * std::f64::consts::SQRT_2));
    }
    mass * e / t21::RECIPROCAL_SLOPE - t21::REMANENCE * relay * mass / mass_c
}

#[test]
fn table_2_1_loop_figures() {
    // Normalization: (2.11) with b a variance gives c1·c2 within 1.4 % of the printed C.
    let exact = lognormal_normal_normalization(
        t21::COERCIVE_MEAN,
        t21::COERCIVE_SHAPE,
        t21::INTERACTION_VARIANCE,
    );
    let ratio = t21::SCALE / exact;
    println!(
        "c1·c2 exact = {exact:.5e}, printed C = {:.5e}, C/(c1·c2) = {ratio:.5}",
        t21::SCALE
    );
    assert!((ratio - 1.0).abs() < 0.014, "{ratio}");
    // Read as a standard deviation, b would give a normalization 4 orders of magnitude off.
    let as_std = lognormal_normal_normalization(
        t21::COERCIVE_MEAN,
        t21::COERCIVE_SHAPE,
        t21::INTERACTION_VARIANCE.powi(2),
    );
    assert!(t21::SCALE / as_std > 1e4);

    // The unit-mass lognormal density on [0, 40Ē_c], for the independent 1-D figures.
    let (ec, wc) = composite_gauss_legendre(0.0, 40.0 * t21::COERCIVE_MEAN, 4000, 4);
    let c1 = 1.0
        / (2.0
            * t21::COERCIVE_SHAPE
            * t21::COERCIVE_MEAN
            * std::f64::consts::PI.sqrt()
            * t21::COERCIVE_SHAPE.powi(2).exp());
    let nodes: Vec<(f64, f64)> = ec
        .iter()
        .zip(&wc)
        .map(|(&e, &w)| {
            let l = (e / t21::COERCIVE_MEAN).ln() / (2.0 * t21::COERCIVE_SHAPE);
            (e, c1 * (-l * l).exp() * w)
        })
        .collect();
    let remanence_1d = branch_down_1d(0.0, &nodes, 1.0);
    let psat_1d = branch_down_1d(E_MAX, &nodes, 1.0);
    // ascending branch is the mirror of the descending one: P↑(E) = −P↓(−E)
    let (mut lo, mut hi) = (-E_MAX, 0.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if branch_down_1d(mid, &nodes, 1.0) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let coercive_1d = -0.5 * (lo + hi);

    let mut rows = Vec::new();
    for (kernel, n, pts) in [
        (KernelKind::RelaxationFree, 4, 2),
        (KernelKind::RelaxationFree, 16, 2),
        (KernelKind::RelaxationFree, 64, 2),
        (KernelKind::Boundary, 4, 2),
        (KernelKind::Boundary, 64, 2),
    ] {
        let mut p = table(kernel, n, pts);
        // The default truncation (4 log-σ) drops 3e-5 of the coercive mass; use 40Ē_c here
        // so the 1-D reference and the model integrate the same density.
        p.quadrature.coercive_max = Some(40.0 * t21::COERCIVE_MEAN);
        p.quadrature.coercive_intervals = 10 * n;
        let mut h = Hem::new(&p).unwrap();
        let (asc, desc) = major_loop(&mut h, 7200);
        let psat = asc.last().unwrap().1;
        let rem = at(&desc, 0.0);
        let ec = zero_crossing(&asc);
        rows.push(format!(
            "{kernel:?} {}×{} cells: mass {:.5}, P_sat {psat:.5} C/m², P_rem {rem:.5} C/m², E_c {ec:.4e} V/m, jump floor {:.2e}",
            10 * n * pts,
            n * pts,
            h.mass(),
            h.jump_floor()
        ));
        if kernel == KernelKind::Boundary && n == 64 {
            assert!((psat - psat_1d).abs() < 1e-9, "{psat} vs {psat_1d}");
            assert!((rem - remanence_1d).abs() < 1e-9, "{rem} vs {remanence_1d}");
            assert!((ec - coercive_1d).abs() < 1.0, "{ec} vs {coercive_1d}");
        }
    }
    println!("Table 2.1 major loop at E_max = 1.8e6 V/m (scale C as printed):");
    println!("  1-D reference: P_sat {psat_1d:.5}, P_rem {remanence_1d:.5}, E_c {coercive_1d:.4e}");
    for r in rows {
        println!("  {r}");
    }
    // What the figures say physically: P_sat ≈ mass·(P_R + E_max/η) less the unswitched
    // tail; the remanence is a small fraction of P_R because σ_I = 4.7e5 V/m ≫ Ē_c.
    let mass = ratio;
    assert!(psat_1d < mass * (t21::REMANENCE + E_MAX / t21::RECIPROCAL_SLOPE));
    assert!(psat_1d > 0.98 * mass * (t21::REMANENCE + E_MAX / t21::RECIPROCAL_SLOPE));
    assert!(remanence_1d > 0.1 * t21::REMANENCE && remanence_1d < 0.5 * t21::REMANENCE);
    assert!(coercive_1d > t21::COERCIVE_MEAN && coercive_1d < 2.0 * t21::COERCIVE_MEAN);
}

/// The boundary property: on a fine grid the relays of each coercive row are up above one
/// interaction value and down below it, exactly where the boundary kernel puts its boundary,
/// and the grid kernel's P tends to the boundary kernel's along an arbitrary history.
#[test]
fn boundary_property_holds_on_a_fine_grid() {
    let mut worst_by_n = Vec::new();
    for n in [24, 48] {
        let half_width = 8.0 * t21::INTERACTION_VARIANCE.sqrt();
        let mut grid_p = table(KernelKind::RelaxationFree, n, 2);
        grid_p.quadrature.interaction_max = Some(half_width);
        let mut g = Hem::new(&grid_p).unwrap();
        let mut b = Hem::new(&table(KernelKind::Boundary, n, 2)).unwrap();
        let (nc, ni) = (2 * n, 2 * n);
        let mut s = vec![0.0; g.state_len()];
        let mut sb = vec![0.0; b.state_len()];
        let ei = plant::hem::quadrature::symmetric_composite(half_width, n, 2).0;
        let mut worst: f64 = 0.0;
        let mut e = 0.0;
        for k in 0..300 {
            e = (e + 3.1e5 * (k as f64 * 0.71).sin() + 1e5 * (k as f64 * 2.3).cos())
                .clamp(-E_MAX, E_MAX);
            let pg = g.forward(e, DT).unwrap();
            let pb = b.forward(e, DT).unwrap();
            worst = worst.max((pg - pb).abs());
            g.export_state(&mut s);
            b.export_state(&mut sb);
            for i in 0..nc {
                let row = &s[i * ni..(i + 1) * ni];
                for j in 0..ni {
                    let expect = if ei[j] > sb[i] {
                        1.0
                    } else if ei[j] < sb[i] {
                        0.0
                    } else {
                        row[j] // a node exactly on the boundary may be either
                    };
                    assert_eq!(
                        row[j], expect,
                        "n {n}: row {i} cell {j} at step {k}: β = {}",
                        sb[i]
                    );
                }
            }
        }
        println!(
            "max |P_grid − P_boundary| on {nc}×{ni} cells along 300 reversals: {worst:.3e} (jump floor {:.3e})",
            g.jump_floor()
        );
        worst_by_n.push(worst);
    }
    // Each row's step in E_I is integrated by Gauss with an error of about one cell weight.
    assert!(worst_by_n[1] < worst_by_n[0] / 1.6, "{worst_by_n:?}");
}
