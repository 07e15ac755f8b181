//! Adaptive backstepping (7.9)–(7.11) on the ch. 7 plant, x_d = 5 sin 2t + cos 3.2t.

mod common;

use common::{figure, load, run_watch};
use controllers::backstepping::Backstepping;
use controllers::config::AlgebraicLoop;

#[test]
fn backstepping_tracks_with_bounded_signals() {
    let s = load("backstepping");
    let dt = 1.0 / s.rate_hz;
    let mut law = Backstepping::new(&s.controller, dt, &s.reference).unwrap();
    let phi0 = law.phi_hat();
    let mut est_max: f64 = 0.0;
    let tr = run_watch(&s, &mut law, None, |l| {
        let a = l.a_hat();
        est_max = est_max.max(a[0].abs()).max(a[1].abs());
    });
    let d = s.duration_s;
    let amp = 6.0;
    let rms = tr.rms_last_quarter() / amp;
    let e_early = tr.max_diff(&tr.y, &tr.ym, 0.0, 3.0);
    let e_late = tr.max_diff(&tr.y, &tr.ym, 0.75 * d, d);
    let e_max = 1.8e6;
    let v_late = tr.max_abs(&tr.v, 5.0, d);
    figure(
        "backstepping",
        "tracks x_d = 5 sin 2t + cos 3.2t with reasonable precision; error oscillating to zero slowly",
        &format!(
            "last-quarter RMS(y − x_d) {:.3} % of 6; max |e| {e_early:.3} in 0–3 s, {e_late:.4} in the last quarter; \
             max |v| after 5 s {:.2e} V/m (E_max 1.8e6); â = [{:.2}, {:.2}] (a = [−5.4, −1.2]), φ̂ {:.4e} (start {phi0:.4e})",
            100.0 * rms,
            v_late,
            law.a_hat()[0],
            law.a_hat()[1],
            law.phi_hat()
        ),
        "u_N solved at the current input (erratum 11, `algebraic_loop = \"solve\"`)",
    );
    assert!(rms < 0.02, "RMS {rms}");
    assert!(e_late < e_early);
    assert!(v_late < e_max, "the field saturates after the transient");
    assert!(tr
        .y
        .iter()
        .chain(&tr.v)
        .chain(&tr.u_d)
        .all(|x| x.is_finite()));
    assert!(est_max.is_finite() && est_max < 1e3);
}

/// The explicit reading of erratum 11 (P̂_B at the previous input) is an iteration with slope
/// −(η·dP/dE − 1) ≫ 1 on the steep part of the loop: it chatters at the sample rate.
#[test]
fn previous_input_reading_chatters() {
    let mut s = load("backstepping");
    s.controller.backstepping.algebraic_loop = AlgebraicLoop::PreviousInput;
    let tr = common::run(&s, Some(10.0));
    let (i0, i1) = (tr.index_at(5.0), tr.index_at(10.0));
    let at_limit = (i0..i1).filter(|&i| tr.v[i].abs() >= 1.8e6).count() as f64 / (i1 - i0) as f64;
    let sign_flips = (i0 + 1..i1)
        .filter(|&i| tr.v[i] * tr.v[i - 1] < 0.0)
        .count() as f64
        / (i1 - i0) as f64;
    figure(
        "backstepping (previous input)",
        "(erratum 11: either reading)",
        &format!(
            "{:.0} % of samples at ±E_max, sign flips in {:.0} % of samples (5–10 s)",
            100.0 * at_limit,
            100.0 * sign_flips
        ),
        "why the default solves the loop",
    );
    assert!(at_limit > 0.5 && sign_flips > 0.5);
}
