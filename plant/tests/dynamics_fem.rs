//! The finite-element rod (3.12) against the lumped rod (3.14) and the continuous rod.
//!
//! Print the figures: `cargo test -p plant --test dynamics_fem -- --nocapture`

use std::f64::consts::TAU;

use plant::dynamics::fem::{continuum_first_resonance, FemRod, LoadDistribution};
use plant::dynamics::rod::RodParams;
use plant::dynamics::{DiscretePlant, Integrator};

#[test]
fn lumped_model_of_table_3_1() {
    let rod = RodParams::default();
    let l = rod.lumped();
    let wn = l.natural_frequency();
    println!(
        "lumped rod (Table 3.1, (3.14)): m = {:.6} kg, c = {:.6} N·s/m, k = {:.6e} N/m, \
         ω_n = {:.2} rad/s ({:.2} Hz), ζ = {:.5}",
        l.m,
        l.c,
        l.k,
        wn,
        wn / TAU,
        l.damping_ratio()
    );
    // (3.14) by hand: ρAL + m_L, c_D A/L + c_L, Y^P A/L + k_L.
    assert!((l.m - (7.5e3 * 5.07e-4 * 0.1 + 0.04)).abs() < 1e-12);
    assert!((l.c - (3.7e6 * 5.07e-4 / 0.1 + 304.0)).abs() < 1e-8);
    assert!((l.k - (60e9 * 5.07e-4 / 0.1 + 3.04e6)).abs() < 1e-4);
    // The eigenvalues of (3.16) are −ζω_n ± iω_n√(1−ζ²).
    let eig = l.system().eigenvalues();
    let zeta = l.damping_ratio();
    let im = eig.iter().map(|e| e.1.abs()).fold(0.0, f64::max);
    assert!((im - wn * (1.0 - zeta * zeta).sqrt()).abs() < 1e-6 * wn);
}

#[test]
fn static_tip_stiffness_equals_the_lumped_k_for_every_n() {
    let rod = RodParams::default();
    let k = rod.lumped().k;
    let mut previous_gap = f64::INFINITY;
    for n in [1, 2, 4, 8, 16, 32, 64, 128] {
        let fe = FemRod::new(&rod, n, LoadDistribution::Distributed).unwrap();
        let ks = fe.static_tip_stiffness();
        let gap = (ks - k).abs() / k;
        println!("N = {n:3}: static tip stiffness = {ks:.9e} N/m, |k_FE − k|/k = {gap:.2e}");
        // Linear elements are nodally exact for the static rod: agreement to rounding.
        assert!(gap < 1e-11, "N = {n}: {gap}");
        assert!(gap <= previous_gap.max(1e-11));
        previous_gap = gap;
    }
}

#[test]
fn distributed_load_gives_half_the_tip_deflection_of_a_tip_force() {
    // A uniform line load q = F/L (resultant F) on the clamped rod with a tip spring: the exact
    // static tip deflection is F / (2 (Y^P A/L + k_L)); linear elements get it exactly.
    let rod = RodParams::default();
    let k = rod.lumped().k;
    for n in [1, 3, 16, 64] {
        let fe = FemRod::new(&rod, n, LoadDistribution::Distributed).unwrap();
        // The clamped node 0 takes its half-hat share h/(2L) of the line load.
        assert!((fe.load.sum() - (1.0 - 0.5 / n as f64)).abs() < 1e-14);
        let w = fe.stiffness.clone().lu().solve(&fe.load).unwrap();
        let tip = w[n - 1];
        assert!((tip * 2.0 * k - 1.0).abs() < 1e-10, "N = {n}: {tip}");
        let tip_fe = FemRod::new(&rod, n, LoadDistribution::Tip).unwrap();
        assert_eq!(tip_fe.load, tip_fe.input);
    }
}

#[test]
fn first_resonance_converges_to_the_continuous_rod() {
    let rod = RodParams::default();
    let exact = continuum_first_resonance(&rod);
    println!(
        "continuous rod (undamped, tip mass and spring): ω_1 = {exact:.3} rad/s ({:.3} Hz)",
        exact / TAU
    );
    let ns = [1usize, 2, 4, 8, 16, 32, 64, 128];
    let mut freqs = Vec::new();
    for &n in &ns {
        let w = FemRod::new(&rod, n, LoadDistribution::Distributed)
            .unwrap()
            .first_resonance();
        freqs.push(w);
        println!(
            "N = {n:3}: ω_1 = {w:.4} rad/s ({:.4} Hz), (ω_1 − ω_exact)/ω_exact = {:.3e}",
            w / TAU,
            (w - exact) / exact
        );
    }
    // N = 1 is a single mass-spring with the consistent mass ρAh/3 + m_L (not (3.14)'s ρAL + m_L).
    let k = rod.lumped().k;
    let m1 = rod.density * rod.area * rod.length / 3.0 + rod.load_mass;
    assert!((freqs[0] - (k / m1).sqrt()).abs() < 1e-9 * freqs[0]);
    // Consistent mass gives upper bounds (Rayleigh–Ritz): monotone from above, at O(h²).
    for i in 1..ns.len() {
        assert!(freqs[i] < freqs[i - 1], "not decreasing at N = {}", ns[i]);
        assert!(
            freqs[i] > exact * (1.0 - 1e-12),
            "below the exact value at N = {}",
            ns[i]
        );
    }
    for i in 2..ns.len() {
        let ratio = (freqs[i - 2] - exact) / (freqs[i - 1] - exact);
        let order = ratio.log2();
        println!(
            "  N = {:3} → {:3}: observed order in h = {order:.3}",
            ns[i - 2],
            ns[i - 1]
        );
        if ns[i - 1] >= 4 {
            assert!(
                (order - 2.0).abs() < 0.1,
                "order {order} at N = {}",
                ns[i - 1]
            );
        }
    }
    assert!((freqs[6] - exact) / exact < 1e-4);
}

#[test]
fn fem_step_settles_at_the_lumped_static_deflection() {
    // A tip force F_p = 100 N (3.12) ends at F_p / k, as the lumped rod does.
    let rod = RodParams::default();
    let k = rod.lumped().k;
    let fe = FemRod::new(&rod, 16, LoadDistribution::Tip).unwrap();
    let sys = fe.system();
    let mut p = DiscretePlant::new(&sys, Integrator::Trapezoid, 2e-6).unwrap();
    let mut q = DiscretePlant::new(&rod.lumped().system(), Integrator::Trapezoid, 2e-6).unwrap();
    for _ in 0..5000 {
        p.step(100.0, 0.0, 0.0);
        q.step(100.0, 0.0, 0.0);
    }
    assert!(
        (p.position() * k / 100.0 - 1.0).abs() < 1e-4,
        "{}",
        p.position()
    );
    assert!(
        (q.position() * k / 100.0 - 1.0).abs() < 1e-4,
        "{}",
        q.position()
    );
}

#[test]
fn electrostrictive_force_and_its_tangent() {
    let rod = RodParams::default();
    let pt = rod.poled_polarization;
    // (3.6) vanishes at the poled state and is quadratic around it.
    assert_eq!(rod.electrostrictive_force(pt), 0.0);
    let dp = 0.05;
    let expect = 5.07e-4 * (1.0e6 * dp + 1.0e3 * dp * dp);
    assert!((rod.electrostrictive_force(pt + dp) - expect).abs() < 1e-12 * expect);
    // §3.1.2: the tangent at P̄ matches (3.6) to first order and its slope is dF_p/dP.
    for bias in [pt, 0.25, 0.1] {
        let h = 1e-6;
        let fd = (rod.electrostrictive_force(bias + h) - rod.electrostrictive_force(bias - h))
            / (2.0 * h);
        assert!((rod.force_slope(bias) - fd).abs() < 1e-6 * fd.abs());
        assert_eq!(
            rod.linearized_force(bias, bias),
            rod.electrostrictive_force(bias)
        );
        let gap = rod.linearized_force(bias + dp, bias) - rod.electrostrictive_force(bias + dp);
        // The remainder is exactly −A h2 dP².
        assert!((gap + rod.area * rod.electrostrictive_coefficient * dp * dp).abs() < 1e-9);
    }
    // At P̄ = P^τ the linearized force is A·h1·(P − P^τ).
    assert!((rod.linearized_force(pt + dp, pt) - 5.07e-4 * 1.0e6 * dp).abs() < 1e-12);
}

#[test]
fn kelvin_voigt_damping_overdamps_every_fe_mode() {
    // Modal KV damping is ζ_n = c_D ω_n / (2 Y^P): every mode with ω_n > 2Y^P/c_D = 32 432 rad/s
    // is overdamped, and the FE rod's first mode (40 404 rad/s) already is. The slow roots
    // −ω_n/(2ζ_n) all crowd at −Y^P/c_D; the "first resonance" is therefore the undamped
    // natural frequency. (The lumped rod, with its larger m = ρAL + m_L, keeps ζ = 0.839.)
    let rod = RodParams::default();
    let corner = rod.youngs_modulus / rod.kelvin_voigt_damping;
    for n in [4, 16, 64] {
        let sys = FemRod::new(&rod, n, LoadDistribution::Distributed)
            .unwrap()
            .system();
        let eig = sys.eigenvalues();
        let slowest = eig.iter().map(|e| e.0).fold(f64::NEG_INFINITY, f64::max);
        println!(
            "N = {n:2}: slowest eigenvalue {slowest:.1} 1/s (−Y^P/c_D = {:.1})",
            -corner
        );
        assert!((slowest + corner).abs() < 0.01 * corner);
        for (re, im) in &eig {
            assert!(
                *re < 0.0 && im.abs() < 1e-3 * re.abs(),
                "N = {n}: ({re}, {im})"
            );
        }
    }
    // Without damping, A's eigenvalues are ±iω_k with ω_k the generalized eigenvalues of (K, M).
    let undamped = RodParams {
        kelvin_voigt_damping: 0.0,
        load_damping: 0.0,
        ..RodParams::default()
    };
    let fe = FemRod::new(&undamped, 8, LoadDistribution::Distributed).unwrap();
    let mut im: Vec<f64> = fe
        .system()
        .eigenvalues()
        .iter()
        .filter(|e| e.1 > 0.0)
        .map(|e| e.1)
        .collect();
    im.sort_by(|a, b| a.total_cmp(b));
    let w = fe.natural_frequencies();
    assert_eq!(im.len(), w.len());
    for (a, b) in im.iter().zip(&w) {
        // The nonsymmetric eigensolver on A is good to ~1e-6 here; the symmetric one is exact.
        assert!((a - b).abs() < 1e-5 * b, "{a} vs {b}");
    }
}
