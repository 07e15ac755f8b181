//! Modified MRAC (4.4)–(4.12) on the §4.4 scenarios.

mod common;

use common::{figure, load, run, run_watch, settle_time};
use controllers::mrac::Mrac;

fn norm(t: &[f64; 4]) -> f64 {
    t.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// r = 4 sin 3t from zero estimates: a large error in the first 5 s, then tracking.
#[test]
fn mrac_sine_adapts_and_tracks() {
    let s = load("mrac_sine");
    let mut law = Mrac::new(&s.controller, 1.0 / s.rate_hz).unwrap();
    let mut max_norm: f64 = 0.0;
    let mut finite = true;
    let tr = run_watch(&s, &mut law, None, |l| {
        let th = l.estimates();
        finite &= th.iter().all(|v| v.is_finite());
        max_norm = max_norm.max(norm(&th));
    });
    let amp = tr.max_abs(&tr.ym, 0.0, 1e9);
    let early = tr.max_diff(&tr.y, &tr.ym, 0.0, 5.0) / amp;
    let late = tr.rms_last_quarter() / amp;
    let settle = settle_time(&tr, &tr.y, &tr.ym, 0.1 * amp);
    let th = law.estimates();
    figure(
        "mrac_sine",
        "about 40 % error in the first 5 s, more than 10 s to adapt, Θ̂ bounded but not at Θ*",
        &format!(
            "max |e| in 0–5 s = {:.1} % of the amplitude {amp:.3}; |e| < 10 % after {settle:.1} s; last-quarter RMS {:.2} %; \
             max ||Θ̂|| = {max_norm:.2}; final Θ̂ = [{:.2}, {:.2}, {:.2}, {:.2}] vs Θ* = [1.5, −6.9, −0.3, d]",
            100.0 * early,
            100.0 * late,
            th[0], th[1], th[2], th[3]
        ),
        "Γ = 2 (not given in the seed) chosen to reproduce the 40 %/10 s transient",
    );
    assert!(early > 0.25, "early error {early}");
    assert!(late < 0.05, "last-quarter RMS {late}");
    assert!(settle > 5.0, "adapts in {settle} s");
    assert!(finite);
    // the switching σ-modification keeps ‖Θ̂‖ in the order of its bound ‖Θ*‖_max = 15
    assert!(max_norm < 2.0 * 15.0, "max ||Θ̂|| = {max_norm}");
}

/// With f_d = 0.4 sin 30t the seed reports "almost zero" error.
#[test]
fn mrac_disturbance_is_rejected() {
    let clean = run(&load("mrac_sine"), None);
    let s = load("mrac_sine_disturbed");
    let dist = run(&s, None);
    let amp = clean.max_abs(&clean.ym, 0.0, 1e9);
    let (c, d) = (
        clean.rms_last_quarter() / amp,
        dist.rms_last_quarter() / amp,
    );
    figure(
        "mrac_sine_disturbed",
        "with f_d = 0.4 sin 30t the tracking error is almost zero, estimates close to Θ*",
        &format!(
            "last-quarter RMS {:.3} % with the load vs {:.3} % without; max |y − y_m| over the last quarter {:.4}",
            100.0 * d,
            100.0 * c,
            dist.max_diff(&dist.y, &dist.ym, 15.0, 20.0)
        ),
        "the load reaches y only through 1/(1.5s² + 1.8s + 8.1), |·| ≈ 7e-4 at 30 rad/s, so it changes little either way",
    );
    assert!(d < 0.05);
    assert!(d <= c * 1.02, "with the load {d}, without {c}");
}

/// r = 4t: the error settles to a small constant lag while u grows with r (§4.4: "the control
/// signal is unbounded").
#[test]
fn mrac_ramp() {
    let s = load("mrac_ramp");
    let tr = run(&s, None);
    let d = s.duration_s;
    let e_end = tr.max_diff(&tr.y, &tr.ym, 0.75 * d, d);
    let u_mid = tr.max_abs(&tr.u_d, 0.25 * d, 0.5 * d);
    let u_end = tr.max_abs(&tr.u_d, 0.75 * d, d);
    figure(
        "mrac_ramp",
        "tracking error converges to a small value, the control signal grows without bound",
        &format!(
            "max |e| over the last quarter {e_end:.3} (y_m reaches {:.2}); max |u_d| {u_mid:.1} at 2.5–5 s, {u_end:.1} at 7.5–10 s",
            tr.max_abs(&tr.ym, 0.0, 1e9)
        ),
        "",
    );
    assert!(e_end < 0.05 * tr.max_abs(&tr.ym, 0.0, 1e9));
    assert!(u_end > 1.3 * u_mid);
}

/// r = 4: bounded, with a steady offset — bᵀe = ė in (4.11) does not see a constant position
/// error, so adaptation stops once ė = 0.
#[test]
fn mrac_step() {
    let s = load("mrac_step");
    let tr = run(&s, None);
    let ym_end = tr.ym[tr.len() - 1];
    let e_end = tr.y[tr.len() - 1] - ym_end;
    figure(
        "mrac_step",
        "Figure 4.5 only (no statement)",
        &format!(
            "y_m → {ym_end:.3}; steady error {e_end:.4} ({:.1} %); max |u_d| {:.2}",
            100.0 * e_end.abs() / ym_end,
            tr.max_abs(&tr.u_d, 0.0, 1e9)
        ),
        "with bᵀe = ė (erratum 3) a constant error is an equilibrium of (4.11); no persistent excitation",
    );
    assert!(tr.y.iter().all(|v| v.is_finite() && v.abs() < 10.0));
    // bounded and not growing: the offset at the end is no larger than after the transient
    assert!(
        e_end.abs() <= tr.max_diff(&tr.y, &tr.ym, 2.0, 5.0),
        "{e_end}"
    );
}

/// The switching σ-modification (4.12): with no tracking error to adapt on, an estimate above
/// ‖Θ*‖_max leaks back to the bound and stops there; below it nothing moves.
#[test]
fn switching_sigma_modification() {
    use controllers::{ControlLaw, Observation};
    let mut cfg = load("mrac_sine").controller;
    cfg.mrac.initial_estimates = [16.0, -8.0, 4.0, 2.0]; // ‖Θ̂(0)‖ = 18.4 > 15
    cfg.mrac.leakage = 1.0;
    let dt = 1e-3;
    let mut law = Mrac::new(&cfg, dt).unwrap();
    // r = 0 and y = ẏ = 0 keep the reference model at rest and ė = 0: only F(t) acts
    let zero = Observation {
        seq: 0,
        t: 0.0,
        r: 0.0,
        y: 0.0,
        ydot: 0.0,
        u_measured: f64::NAN,
    };
    for k in 0..20_000 {
        law.step(&Observation {
            seq: k,
            t: k as f64 * dt,
            ..zero
        });
    }
    let n = norm(&law.estimates());
    // Euler with Γζ₀Δt = 2e-3 per step overshoots the switching surface by at most that fraction
    assert!(n <= 15.0 && n > 15.0 * (1.0 - 3e-3), "||Θ̂|| = {n}");
    let dir = law.estimates();
    assert!(
        (dir[0] / dir[1] - 16.0 / -8.0).abs() < 1e-9,
        "the leakage only scales Θ̂"
    );
    // inside the bound, no leakage
    cfg.mrac.initial_estimates = [1.5, -6.9, -0.3, 0.0];
    let mut law = Mrac::new(&cfg, dt).unwrap();
    for k in 0..1000 {
        law.step(&Observation {
            seq: k,
            t: k as f64 * dt,
            ..zero
        });
    }
    assert_eq!(law.estimates(), [1.5, -6.9, -0.3, 0.0]);
}
