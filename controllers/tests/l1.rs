//! L1 adaptive control (5.5)–(5.9) on the §5.5 scenarios, and against MRAC (Figure 5.17).

mod common;

use common::{figure, load, run, run_watch, settle_time};
use controllers::design::reference_system_response;
use controllers::l1::L1;
use controllers::ControllerKind;

/// θ of the plant against A_m: A − A_m = bθᵀ (§5.2).
fn true_theta(s: &common::Scenario) -> [f64; 2] {
    let a = s.plant.second_order.resolve().unwrap().a;
    let am = s.controller.l1.reference_matrix;
    let b2 = s.controller.l1.input_gain;
    [(a[1][0] - am[1][0]) / b2, (a[1][1] - am[1][1]) / b2]
}

/// The closed loop's lag at ω from the L1 reference system (5.15)–(5.16) with the true θ.
fn design_lag(s: &common::Scenario, omega: f64) -> f64 {
    let c = &s.controller.l1;
    let t = reference_system_response(
        &c.reference_matrix,
        &c.b(),
        &true_theta(s),
        c.filter.kind,
        c.filter.bandwidth,
        c.kg(),
        omega,
    );
    -t.arg() / omega
}

/// r = cos t (§5.5.1): tight tracking of the predictor, the lag of the closed loop, a bounded
/// control signal.
#[test]
fn l1_cos_tracks_with_the_closed_loop_lag() {
    let s = load("l1_cos");
    let mut law = L1::new(&s.controller, 1.0 / s.rate_hz, &s.reference).unwrap();
    let mut theta_in_set = true;
    let proj = s.controller.l1.theta_projection();
    let tr = run_watch(&s, &mut law, None, |l| {
        theta_in_set &= proj.contains(&l.theta())
    });
    let d = s.duration_s;
    let amp = 1.0;
    let rms = tr.rms_last_quarter() / amp;
    let lag = tr.lag_at(&tr.r, &tr.y, 1.0, 0.5 * d, d);
    let want = design_lag(&s, 1.0);
    let model_only = (3.0f64 / 4.0).atan();
    let u_max = tr.max_abs(&tr.u_d, 0.0, d);
    let u_late = tr.max_abs(&tr.u_d, 0.5 * d, d);
    let sigma_inv = tr.inversion_error_max(0.0, d);
    figure(
        "l1_cos",
        "x₁ lags r by about 0.62 s; u_d well bounded; |σ| ≤ 6.37e-2",
        &format!(
            "lag {lag:.4} s (closed loop computed {want:.4} s, reference model alone {model_only:.4} s); \
             last-quarter RMS(y − ŷ) {:.3} %; max |u_d| {u_max:.2} (last half {u_late:.2}); max |u − u_d| {sigma_inv:.2} \
             (u_sat ≈ 97); θ̂ = [{:.2}, {:.2}] (θ = [10, 10])",
            100.0 * rms,
            law.theta()[0],
            law.theta()[1]
        ),
        "lag: the sampled loop adds ~1.5 ms (one-sample filter output + ZOH) to the continuous design; \
         |σ| is in our output units (scale 2000, 2 % of u_sat)",
    );
    assert!(rms < 0.01, "RMS {rms}");
    assert!((lag - want).abs() < 0.005, "lag {lag} vs {want}");
    assert!((want - 0.62).abs() < 0.02);
    assert!(u_max < 50.0 && u_late < 1.5 * tr.max_abs(&tr.u_d, 0.25 * d, 0.5 * d));
    assert!(theta_in_set);
}

/// r(t + t₀) with t₀ the computed lag: y then follows r itself (Figure 5.7).
#[test]
fn l1_cos_with_delay_compensation_tracks_r() {
    let mut s = load("l1_cos");
    let t0 = design_lag(&s, 1.0);
    s.controller.l1.delay_compensation_s = t0;
    let tr = run(&s, None);
    let d = s.duration_s;
    let rms = tr.rms_diff(&tr.y, &tr.r, 0.75 * d, d);
    let lag = tr.lag_at(&tr.r, &tr.y, 1.0, 0.5 * d, d);
    figure(
        "l1_cos (t₀ compensation)",
        "with r(t + t₀), x₁ tracks r exactly",
        &format!("t₀ = {t0:.4} s: last-quarter RMS(y − r) {:.3} % of the amplitude, residual lag {:.1} ms", 100.0 * rms, 1e3 * lag.min((std::f64::consts::TAU) - lag)),
        "what remains is |T(j1)| ≠ 1 and the ~1.5 ms of sampling",
    );
    assert!(rms < 0.01, "{rms}");
}

/// The seed's own coarse inverse — the 4×4 interval grid kernel with 2-point Gauss — in place
/// of our boundary kernel: L1 still tracks, but the inversion error is the grid's jump floor.
#[test]
fn l1_cos_with_the_seed_grid_inverse() {
    let mut s = load("l1_cos");
    let model = &mut s.controller.inverse.as_mut().unwrap().model;
    model.kernel = plant::KernelKind::RelaxationFree;
    model.quadrature.interaction_intervals = 4;
    let floor = plant::HysteresisActuator::new(model)
        .unwrap()
        .hem()
        .jump_floor()
        * 2000.0;
    let tr = run(&s, None);
    let d = s.duration_s;
    let rms = tr.rms_last_quarter();
    let inv = tr.inversion_error_max(0.0, d);
    figure(
        "l1_cos (grid inverse)",
        "inversion error with 4 intervals × 2-point Gauss below about 6.4e-2",
        &format!(
            "grid 4×4×2: max |u − u_d| {inv:.2} (jump floor 2·P_R·max w·scale = {floor:.2}), last-quarter RMS(y − ŷ) {:.3} %",
            100.0 * rms
        ),
        "on a coarse grid P(E) jumps; the seed's number is not reproducible in our units (u = 2000·P)",
    );
    assert!(rms < 0.01);
    assert!(inv > 0.5 * floor);
}

/// r = 2 cos t + 10 cos(πt/5) (Figure 5.8).
#[test]
fn l1_multisine() {
    let s = load("l1_multisine");
    let tr = run(&s, None);
    let d = s.duration_s;
    let amp = tr.max_abs(&tr.ym, 0.0, d);
    let rms = tr.rms_last_quarter() / amp;
    let w = [1.0, std::f64::consts::PI / 5.0];
    let fy = tr.multisine_fit(&tr.y, &w, 10.0, d);
    let fr = tr.multisine_fit(&tr.r, &w, 10.0, d);
    let lags: Vec<f64> = (0..2)
        .map(|k| common::wrap_lag(fy[k].1 - fr[k].1, w[k]))
        .collect();
    let want = [design_lag(&s, w[0]), design_lag(&s, w[1])];
    figure(
        "l1_multisine",
        "the time delay is independent of the frequency of r",
        &format!(
            "last-quarter RMS(y − ŷ) {:.3} % of {amp:.2}; max |u_d| {:.1}; lag {:.4} s at 1 rad/s, {:.4} s at π/5 rad/s (computed {:.4}, {:.4})",
            100.0 * rms,
            tr.max_abs(&tr.u_d, 0.0, d),
            lags[0], lags[1], want[0], want[1],
        ),
        "nearly, not exactly: the phase of a second-order model is close to linear in ω below ω₀ = √5",
    );
    assert!(rms < 0.01);
    for k in 0..2 {
        assert!(
            (lags[k] - want[k]).abs() < 0.01,
            "lag {k}: {} vs {}",
            lags[k],
            want[k]
        );
    }
    assert!(tr.max_abs(&tr.u_d, 0.0, d) < 0.9 * 4000.0 * 0.05);
}

/// The nanopositioning trajectories (Figure 5.9): triangle raster and a smoothed step.
#[test]
fn l1_raster() {
    let s = load("l1_raster");
    let tr = run(&s, None);
    let d = s.duration_s;
    let amp = tr.max_abs(&tr.ym, 0.0, d);
    let rms = tr.rms_last_quarter() / amp;
    let step_err = tr.max_diff(&tr.y, &tr.ym, 14.0, 18.0) / amp;
    figure(
        "l1_raster",
        "maintains tracking accuracy once prediction tracking commences",
        &format!(
            "last-quarter RMS(y − ŷ) {:.3} % of {amp:.2}; max |y − ŷ| around the step {:.3} %",
            100.0 * rms,
            100.0 * step_err
        ),
        "",
    );
    assert!(rms < 0.01 && step_err < 0.02);
}

/// Figure 5.17: L1 on the ch. 4 plant reaches a small error much sooner than modified MRAC on
/// the same plant, reference and reference model.
#[test]
fn l1_is_faster_than_mrac() {
    let s = load("l1_vs_mrac");
    assert_eq!(s.controller.kind, ControllerKind::L1);
    let l1 = run(&s, None);
    let mut mrac_cfg = s.controller.clone();
    mrac_cfg.kind = ControllerKind::Mrac;
    let mrac = common::run_with(&s, &mrac_cfg, None);
    // both are measured against MRAC's reference model x_m (4.18): k_g = 1.5 with b = [0, 1/1.5]
    // makes it L1's ideal system too
    let xm = &mrac.ym;
    let amp = mrac.max_abs(xm, 0.0, 1e9);
    let level = 0.05 * amp;
    let t_l1 = settle_time(&l1, &l1.y, xm, level);
    let t_mrac = settle_time(&mrac, &mrac.y, xm, level);
    let u_l1 = l1.max_abs(&l1.u_d, 0.0, 1e9);
    let u_mrac = mrac.max_abs(&mrac.u_d, 0.0, 1e9);
    figure(
        "l1_vs_mrac",
        "L1 tracks much faster than MRAC with a bounded, modest control signal",
        &format!(
            "|y − x_m| < 5 % of {amp:.3} from {t_l1:.2} s (L1) vs {t_mrac:.2} s (MRAC); max |u_d| {u_l1:.1} (L1) vs {u_mrac:.1} (MRAC); \
             L1 last-quarter RMS(y − x_m) {:.2} %",
            100.0 * l1.rms_diff(&l1.y, xm, 15.0, 20.0) / amp
        ),
        "",
    );
    assert!(t_l1 < 0.5 * t_mrac, "L1 {t_l1} s, MRAC {t_mrac} s");
    assert!(u_l1 < 50.0);
}

/// §5.5.2: the third-order filter with t₀ compensation. r(t + t₀) removes the phase lag; what
/// is left is the closed loop's gain |T(jω)| (0.48 at 2 rad/s for this A_m), so y ≈ |T|·r(t).
#[test]
fn l1_third_order_tracks() {
    let s = load("l1_third_order");
    let tr = run(&s, None);
    let d = s.duration_s;
    let w = 2.0;
    let t0 = s.controller.l1.delay_compensation_s;
    let want = design_lag(&s, w);
    let c = &s.controller.l1;
    let gain = reference_system_response(
        &c.reference_matrix,
        &c.b(),
        &true_theta(&s),
        c.filter.kind,
        c.filter.bandwidth,
        c.kg(),
        w,
    )
    .norm();
    let scaled: Vec<f64> = tr.r.iter().map(|r| gain * r).collect();
    let rms_pred = tr.rms_last_quarter() / gain;
    let rms_r = tr.rms_diff(&tr.y, &scaled, 0.75 * d, d) / gain;
    let lag = tr.lag_at(&tr.r, &tr.y, w, 0.5 * d, d);
    figure(
        "l1_third_order",
        "lag about 2e-3 s; with r(t + t₀) the 1–2 µm tolerance is met",
        &format!(
            "closed-loop lag at {w} rad/s {want:.4} s, |T| = {gain:.3}; with t₀ = {t0:.4} s the residual lag is {:.1} ms and RMS(y − |T|·r) {:.2} %, RMS(y − ŷ) {:.2} % of |T|·amplitude",
            1e3 * lag.min(std::f64::consts::PI - lag),
            100.0 * rms_r,
            100.0 * rms_pred
        ),
        "A_m = [[0,1],[−10,−10]] itself lags ≈ 0.64 s at 2 rad/s (≈ 1 s at low ω); 2 ms needs a reference model ~300× faster (and a faster loop)",
    );
    assert!(
        (t0 - want).abs() < 0.01 * want,
        "configured t₀ {t0} vs computed {want}"
    );
    assert!(rms_pred < 0.02 && rms_r < 0.03, "{rms_pred} {rms_r}");
}
