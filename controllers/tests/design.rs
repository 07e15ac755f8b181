//! The L1 design check: A_g for the first-order filter, ‖G‖_L1·L, refusal of a bad design.

mod common;

use controllers::design::{self, ag_gain_threshold, ag_hurwitz, g_l1_norm};
use controllers::{design_check, ControllerKind, FilterKind};

const AM_CH5: [[f64; 2]; 2] = [[0.0, 1.0], [-5.0, -3.0]];
const B: [f64; 2] = [0.0, 1.0];

/// For θ = [10, 10], det(sI − A_g) = s³ + (k − 7)s² + (3k − 5)s + 5k (eq. 5.32); Routh–Hurwitz
/// gives k > 7, and (k − 7)(3k − 5) > 5k ⇔ 3k² − 31k + 35 > 0 ⇔ k > (31 + √541)/6 ≈ 9.0432.
/// The seed's "k > 50" is sufficient, not the threshold.
#[test]
fn ag_threshold_for_theta_10_10() {
    let exact = (31.0 + 541f64.sqrt()) / 6.0;
    let k_star = ag_gain_threshold(&AM_CH5, &B, &[[10.0, 10.0]]).unwrap();
    println!("FIGURE design | A_g Hurwitz for k > 50 (θ = [10,10]) | threshold k* = {k_star:.6} (Routh: (31+√541)/6 = {exact:.6}) |");
    assert!((k_star - exact).abs() < 1e-9 * exact);
    for k in [exact * (1.0 + 1e-6), 10.0, 50.0, 100.0, 1e4] {
        assert!(ag_hurwitz(&AM_CH5, &B, &[10.0, 10.0], k), "k = {k}");
    }
    for k in [exact * (1.0 - 1e-6), 9.0, 7.0, 1.0] {
        assert!(!ag_hurwitz(&AM_CH5, &B, &[10.0, 10.0], k), "k = {k}");
    }
    // the characteristic polynomial itself
    let c = design::char_poly3(&design::ag_matrix(&AM_CH5, &B, &[10.0, 10.0], 100.0));
    assert!(
        (c[2] - 93.0).abs() < 1e-9 && (c[1] - 295.0).abs() < 1e-9 && (c[0] - 500.0).abs() < 1e-9
    );
    // cross-check Routh against the eigenvalues
    for k in [8.0, 9.0, 9.1, 20.0, 100.0] {
        let g = design::ag_matrix(&AM_CH5, &B, &[10.0, 10.0], k);
        let rows: Vec<Vec<f64>> = g.iter().map(|r| r.to_vec()).collect();
        let stable = controllers::lti::spectral_abscissa(&rows) < 0.0;
        assert_eq!(stable, ag_hurwitz(&AM_CH5, &B, &[10.0, 10.0], k), "k = {k}");
    }
}

/// Over the whole box Θ = [0, 20]² of §5.5.1 the worst corner is θ = [20, 20]:
/// (k − 17)(3k − 15) > 5k ⇔ 3k² − 71k + 255 > 0 ⇔ k > (71 + √1981)/6 ≈ 19.25.
#[test]
fn ag_threshold_over_the_box() {
    let cfg = common::load("l1_cos").controller;
    let report = design_check(&cfg).unwrap();
    let exact = (71.0 + 1981f64.sqrt()) / 6.0;
    let k_star = report.ag_gain_threshold.unwrap();
    println!("FIGURE design | (box [0,20]²) | A_g Hurwitz on the box for k > {k_star:.4} (corner [20,20]: {exact:.4}) |");
    assert!((k_star - exact).abs() < 1e-6 * exact);
    assert_eq!(report.ag_hurwitz, Some(true));
}

/// §5.5.1 with k = 100 also meets the general condition (5.10).
#[test]
fn l1_cos_design_numbers() {
    let cfg = common::load("l1_cos").controller;
    let r = design_check(&cfg).unwrap();
    println!("FIGURE l1_cos design | k = 100, Θ = [0,20]² | {r} |");
    assert_eq!(r.filter, FilterKind::FirstOrder);
    assert_eq!(r.l_bound, 40.0);
    assert!(r.pass && r.product < 1.0);
}

/// §5.5.2: the seed states ‖G‖_L1 = 0.0191 with L = 50 (product 0.957) for an unstated k.
#[test]
fn l1_third_order_design_numbers() {
    let cfg = common::load("l1_third_order").controller;
    assert_eq!(cfg.kind, ControllerKind::L1);
    assert_eq!(cfg.l1.filter.kind, FilterKind::ThirdOrder);
    let r = design_check(&cfg).unwrap();
    println!("FIGURE l1_third_order design | ||G||_L1 = 0.0191, L = 50, product 0.957 | {r} |");
    assert_eq!(r.l_bound, 50.0);
    assert!(r.pass && r.product < 1.0);
    assert!(r.ag_hurwitz.is_none());
    // the k at which ‖G‖_L1 = 0.0191 (the seed's number), by bisection on the monotone norm
    let am = cfg.l1.reference_matrix;
    let b = cfg.l1.b();
    let norm = |k: f64| {
        g_l1_norm(&am, &b, FilterKind::ThirdOrder, k, 1e-6)
            .unwrap()
            .0
    };
    let (mut lo, mut hi) = (50.0, 200.0);
    assert!(norm(lo) > 0.0191 && norm(hi) < 0.0191);
    while hi - lo > 0.01 {
        let mid = 0.5 * (lo + hi);
        if norm(mid) > 0.0191 {
            lo = mid
        } else {
            hi = mid
        }
    }
    println!(
        "FIGURE l1_third_order design | (k not given) | ||G||_L1 = 0.0191 at k = {:.2} |",
        0.5 * (lo + hi)
    );
    // and ‖G‖·L < 1 needs k above about the same value
    assert!(norm(0.5 * (lo + hi)) * 50.0 < 1.0);
}

/// A design that violates ‖G‖_L1·L < 1 is refused by validate (and so by build), naming the
/// bandwidth and printing both numbers.
#[test]
fn violating_design_is_refused() {
    let mut cfg = common::load("l1_third_order").controller;
    cfg.l1.filter.bandwidth = 20.0;
    let err = cfg.validate().unwrap_err();
    assert_eq!(err.key, "controller.l1.filter.bandwidth");
    assert!(
        err.fix.contains("||G||_L1 = ") && err.fix.contains("L = 50"),
        "{err}"
    );
    let rep = design_check(&cfg).unwrap();
    assert!(!rep.pass && rep.product > 1.0);
    let reference = plant::signal::Signal::Constant { value: 0.0 };
    assert!(controllers::build(&cfg, 1e-3, &reference).is_err());

    // first-order: a k below the A_g threshold on the box fails too
    let mut cfg = common::load("l1_cos").controller;
    cfg.l1.filter.bandwidth = 15.0;
    let rep = design_check(&cfg).unwrap();
    assert_eq!(rep.ag_hurwitz, Some(false));
    assert!(!rep.pass);
    assert!(cfg.validate().is_err());
}

/// The L1 norm integral against a closed form: G₁ = s/((s + 1)(s + k)) with A_m = diag(−1, −2),
/// b = [1, 0]: g₁ changes sign once at t* = ln k/(k − 1), ‖g₁‖ = 2(e^{−t*} − e^{−kt*})/(k − 1);
/// g₂ = 0.
#[test]
fn l1_norm_matches_closed_form() {
    for k in [3.0f64, 10.0, 100.0] {
        let am = [[-1.0, 0.0], [0.0, -2.0]];
        let (v, acc) = g_l1_norm(&am, &[1.0, 0.0], FilterKind::FirstOrder, k, 1e-7).unwrap();
        let ts = k.ln() / (k - 1.0);
        let want = 2.0 * ((-ts).exp() - (-k * ts).exp()) / (k - 1.0);
        assert!(
            (v - want).abs() <= 1e-6 * want,
            "k={k}: {v} vs {want} (acc {acc})"
        );
        assert!(acc < 1e-6 * want);
    }
}

/// The closed loop's lag at 1 rad/s for §5.5.1 (the seed reports about 0.62 s).
#[test]
fn closed_loop_lag_at_one_rad_per_second() {
    let t = design::reference_system_response(
        &AM_CH5,
        &B,
        &[10.0, 10.0],
        FilterKind::FirstOrder,
        100.0,
        5.0,
        1.0,
    );
    let lag = -t.arg();
    // reference model alone: 5/(5 − 1 + 3j): phase −atan(3/4)
    let model_lag = (3.0f64 / 4.0).atan();
    println!("FIGURE l1_cos lag (design) | about 0.62 s | closed loop {lag:.4} s, reference model alone {model_lag:.4} s |");
    assert!((lag - model_lag).abs() < 0.02);
}
