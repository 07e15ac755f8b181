//! `hysteron fit` end to end: model-made CSV in, actuator TOML and report out; the TOML is
//! read as it is by `hysteron model --params`, `[plant.actuator]` and
//! `[controller.inverse.model]`; bad data are refused with exit 2 naming file and line; and a
//! fitted model drives the inverse filter of a lockstep scenario as the true one does.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plant::hem::DensityParams;
use plant::{ActuatorParams, InitialState};
use runtime::config::Input;
use runtime::node::inprocess::Lockstep;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Five major loops with minor loops on every branch (a sixfold harmonic at 25 %).
fn minor_loops(e_max: f64, n: usize) -> Vec<f64> {
    let w = 2.0 * std::f64::consts::PI * 5.0 / n as f64;
    let raw: Vec<f64> = (0..n)
        .map(|k| (w * k as f64).sin() + 0.25 * (6.0 * w * k as f64).sin())
        .collect();
    let top = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    raw.iter().map(|v| e_max * v / top).collect()
}

/// Normal deviates from a fixed-seed xorshift and Box–Muller (no dependency for a test).
struct Noise(u64);
impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

/// `t,E,P` of the model on `field` at 1 kHz with `noise`·P_sat normal noise.
fn write_data(path: &Path, p: &ActuatorParams, field: Vec<f64>, noise: f64) {
    let n = field.len();
    let t = fit::Trajectory {
        time: (0..n).map(|k| k as f64 * 1e-3).collect(),
        field,
        polarization: vec![0.0; n],
    };
    let model = fit::simulate(p, &t).unwrap();
    let p_sat = model.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut rng = Noise(0x9e37_79b9_7f4a_7c15);
    let mut csv = String::from("t,E,P\n");
    for ((time, e), p) in t.time.iter().zip(&t.field).zip(&model) {
        let y = p + noise * p_sat * rng.normal();
        writeln!(csv, "{time},{e},{y}").unwrap();
    }
    std::fs::write(path, csv).unwrap();
}

fn run_fit(args: &[&str]) -> std::process::Output {
    common::hysteron()
        .arg("fit")
        .args(args)
        .output()
        .expect("run hysteron fit")
}

fn table_2_1_boundary() -> ActuatorParams {
    let mut p = ActuatorParams::table_2_1();
    p.kernel = plant::KernelKind::Boundary;
    p
}

#[test]
fn fit_output_is_read_by_model_and_by_both_config_tables() {
    let dir = common::tempdir();
    let d = dir.path();
    let truth = table_2_1_boundary();
    write_data(
        &d.join("loops.csv"),
        &truth,
        minor_loops(1.8e6, 3000),
        0.005,
    );
    let out = d.join("fitted.toml");
    let o = run_fit(&[
        "--data",
        d.join("loops.csv").to_str().unwrap(),
        "--density",
        "lognormal_normal",
        "--out",
        out.to_str().unwrap(),
        "--report",
        d.join("report").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::show(&o));
    for f in ["fit.md", "loop_0.png", "time_0.png", "residual_0.png"] {
        assert!(d.join("report").join(f).is_file(), "{f}");
    }
    let md = std::fs::read_to_string(d.join("report/fit.md")).unwrap();
    assert!(md.contains("95 % CI"), "{md}");
    assert!(md.contains("Unit-mass density"), "{md}");

    // `hysteron model --params` reads it.
    let fitted = runtime::model_cmd::read_params(&out).unwrap();
    fitted.validate().unwrap();
    assert!(matches!(
        fitted.density,
        DensityParams::LognormalNormal { scale: None, .. }
    ));
    let mut csv = String::from("E\n");
    for e in minor_loops(1.8e6, 200) {
        writeln!(csv, "{e}").unwrap();
    }
    std::fs::write(d.join("e.csv"), csv).unwrap();
    let o = common::hysteron()
        .args(["model", "--params", out.to_str().unwrap(), "--input"])
        .arg(d.join("e.csv"))
        .arg("--out")
        .arg(d.join("p.csv"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", common::show(&o));

    // A run config takes it as [plant.actuator] and as [controller.inverse.model].
    let text = std::fs::read_to_string(root().join("configs/l1_cos.toml")).unwrap();
    let mut cfg: toml::Table = toml::from_str(&text).unwrap();
    let table: toml::Table = toml::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    cfg["plant"].as_table_mut().unwrap()["actuator"] = toml::Value::Table(table.clone());
    cfg["controller"].as_table_mut().unwrap()["inverse"]
        .as_table_mut()
        .unwrap()["model"] = toml::Value::Table(table);
    let path = d.join("run.toml");
    std::fs::write(&path, toml::to_string(&cfg).unwrap()).unwrap();
    let loaded = runtime::config::load(&Input::File(path), &[])
        .unwrap()
        .config;
    assert_eq!(loaded.plant.actuator.as_ref(), Some(&fitted));
    assert_eq!(loaded.controller.inverse.as_ref().unwrap().model, fitted);
}

#[test]
fn galerkin_fit_runs_from_the_command() {
    let dir = common::tempdir();
    let d = dir.path();
    let mut truth = table_2_1_boundary();
    truth.density = DensityParams::Galerkin {
        coercive_mean: 1.05e5,
        coercive_shape: 0.3018,
        interaction_variance: 2.1924e11,
        coercive_spread: 0.5,
        interaction_spread: 0.5,
        coercive_basis: 3,
        interaction_basis: 2,
        coefficients: Some(vec![0.3, 0.05, 0.2, 0.0, 0.15, 0.3]),
    };
    write_data(&d.join("g.csv"), &truth, minor_loops(1.8e6, 3000), 0.0);
    let mut basis = truth.clone();
    if let DensityParams::Galerkin { coefficients, .. } = &mut basis.density {
        *coefficients = None;
    }
    std::fs::write(d.join("basis.toml"), toml::to_string(&basis).unwrap()).unwrap();
    let out = d.join("g.toml");
    let o = run_fit(&[
        "--data",
        d.join("g.csv").to_str().unwrap(),
        "--density",
        "galerkin",
        "--init",
        d.join("basis.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::show(&o));
    let fitted = runtime::model_cmd::read_params(&out).unwrap();
    let DensityParams::Galerkin {
        coefficients: Some(c),
        ..
    } = &fitted.density
    else {
        panic!("{fitted:?}")
    };
    for (got, want) in c.iter().zip([0.3, 0.05, 0.2, 0.0, 0.15, 0.3]) {
        // the CSV carries 17 significant digits, so rounding stays far below this
        assert!((got - want).abs() < 1e-9, "{c:?}");
    }
}

#[test]
fn bad_data_are_refused_with_file_line_and_fix() {
    let dir = common::tempdir();
    let d = dir.path();
    let mut good = String::from("t,E,P\n");
    for k in 0..200 {
        writeln!(good, "{},{},{}", k as f64 * 1e-3, k as f64, 0.0).unwrap();
    }
    let mut unsorted = good.clone();
    unsorted.push_str("0.1,1,0\n"); // line 202: t goes back
    let mut word = good.clone();
    word.push_str("0.5,abc,0\n"); // line 202
    let cases: [(&str, String, &str); 5] = [
        ("word.csv", word, "word.csv:202"),
        ("unsorted.csv", unsorted, "unsorted.csv:202"),
        ("short.csv", "t,E,P\n0,0,0\n1,1,1\n".into(), "too few"),
        ("header.csv", "time,field\n0,0\n".into(), "header.csv:1"),
        // a monotone ramp never saturates in both directions
        ("flat.csv", good, "no saturation excursion"),
    ];
    for (name, text, want) in cases {
        let path = d.join(name);
        std::fs::write(&path, text).unwrap();
        let o = run_fit(&[
            "--data",
            path.to_str().unwrap(),
            "--density",
            "lognormal_normal",
            "--out",
            d.join("x.toml").to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", common::show(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(want), "{name}: {err}");
    }
}

/// RMS after the first second of (y − y_m), the tracking of the reference model, and of
/// (u − u_d), the inverse filter's error: the actuator output against the one the controller
/// asked for.
fn tracking_rms(cfg: &runtime::config::RunConfig) -> (f64, f64) {
    let rows = Lockstep::from_config(cfg).unwrap().run().unwrap();
    let rms = |f: &dyn Fn(&runtime::samples::TraceRow) -> f64| {
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| r.t >= 1.0 && r.u_d.is_finite())
            .map(f)
            .collect();
        (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
    };
    (rms(&|r| r.y - r.ym), rms(&|r| r.u - r.u_d))
}

/// `l1_cos` with its inverse filter on the plant's own actuator model (the true parameters,
/// the plant's quadrature) against the same filter on a lognormal × normal fit to loops
/// measured on the plant with 0.5 % noise: the loop tracks the reference model as well, and
/// the filter's error is as small; a model 20 % off in P_R shows the comparison can tell.
#[test]
fn a_fitted_model_drives_the_inverse_filter_as_the_true_one() {
    let dir = common::tempdir();
    let d = dir.path();
    let path = root().join("configs/l1_cos.toml");
    let sets = [
        "group.mode=lockstep".to_string(),
        "group.duration_s=5".into(),
    ];
    let cfg = runtime::config::load(&Input::File(path), &sets)
        .unwrap()
        .config;
    let mut cfg = cfg;
    let plant = cfg.plant.actuator.clone().unwrap();
    let model = cfg.controller.inverse.as_ref().unwrap().model.clone();
    let mut truth_model = plant.clone();
    truth_model.initial_state = model.initial_state;
    truth_model.output = model.output.clone();
    cfg.controller.inverse.as_mut().unwrap().model = truth_model;
    let mut measured = plant.clone();
    measured.initial_state = InitialState::Negative;
    write_data(
        &d.join("plant.csv"),
        &measured,
        minor_loops(plant.field_max, 5000),
        0.005,
    );
    // The start and every key the fit keeps (quadrature, E_max, output) from the filter's
    // own table; the data begin in negative remanence.
    std::fs::write(d.join("init.toml"), toml::to_string(&model).unwrap()).unwrap();
    let q = &plant.quadrature;
    let (ci, pp) = (
        format!("quadrature.coercive_intervals={}", q.coercive_intervals),
        format!("quadrature.points_per_interval={}", q.points_per_interval),
    );
    let out = d.join("fitted.toml");
    let o = run_fit(&[
        "--data",
        d.join("plant.csv").to_str().unwrap(),
        "--density",
        "lognormal_normal",
        "--init",
        d.join("init.toml").to_str().unwrap(),
        "--set",
        "initial_state=\"negative\"",
        "--set",
        &ci,
        "--set",
        &pp,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::show(&o));
    let mut fitted = runtime::model_cmd::read_params(&out).unwrap();
    fitted.initial_state = model.initial_state;

    let truth = tracking_rms(&cfg);
    let mut with_fit = cfg.clone();
    with_fit.controller.inverse.as_mut().unwrap().model = fitted;
    let fit = tracking_rms(&with_fit);
    // A model 20 % off in P_R, for scale: the comparison must be able to tell.
    let mut wrong = cfg.clone();
    wrong.controller.inverse.as_mut().unwrap().model.remanence *= 1.2;
    let off = tracking_rms(&wrong);
    eprintln!(
        "rms after 1 s of (y − y_m), (u − u_d): true model {truth:.4?}, fitted {fit:.4?}, P_R + 20 % {off:.4?}"
    );
    // Measured: tracking 1.8166e-3 (true), 1.8221e-3 (fitted), 2.4e-3 (P_R + 20 %); the
    // filter's error 0 (the true model is the plant's), 0.078 (fitted; |u| reaches ~97),
    // 1.14 (P_R + 20 %).
    assert!(
        fit.0 <= 1.05 * truth.0,
        "tracking: fitted {fit:?} vs true {truth:?}"
    );
    assert!(
        off.0 > 1.2 * truth.0,
        "the comparison cannot tell a wrong model: {off:?}"
    );
    assert!(
        fit.1 < 0.1 * off.1,
        "inverse: fitted {fit:?} vs P_R + 20 % {off:?}"
    );
}

/// `t,V,y` with `--input-scale` and `--output-scale` is the same record as `t,E,P`: the same
/// fitted table; without the scales it is refused with exit 2.
#[test]
fn volts_and_displacement_with_scales_fit_as_field_and_polarization() {
    let dir = common::tempdir();
    let d = dir.path();
    let truth = table_2_1_boundary();
    let tep = d.join("tep.csv");
    write_data(&tep, &truth, minor_loops(1.8e6, 2000), 0.005);
    // V in MV/m and y in mC/m²: E = 1e6·V, P = 1e-3·y.
    let text = std::fs::read_to_string(&tep).unwrap();
    let mut vy = String::from("t,V,y\n");
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
        writeln!(vy, "{},{},{}", v[0], v[1] / 1e6, v[2] * 1e3).unwrap();
    }
    std::fs::write(d.join("vy.csv"), vy).unwrap();
    let a = d.join("a.toml");
    let b = d.join("b.toml");
    let o = run_fit(&[
        "--data",
        tep.to_str().unwrap(),
        "--density",
        "lognormal_normal",
        "--out",
        a.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::show(&o));
    let vy = d.join("vy.csv");
    let o = run_fit(&[
        "--data",
        vy.to_str().unwrap(),
        "--input-scale",
        "1e6",
        "--output-scale",
        "1e-3",
        "--density",
        "lognormal_normal",
        "--out",
        b.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::show(&o));
    let (pa, pb) = (
        runtime::model_cmd::read_params(&a).unwrap(),
        runtime::model_cmd::read_params(&b).unwrap(),
    );
    assert!(
        (pa.remanence / pb.remanence - 1.0).abs() < 1e-6,
        "{pa:?} vs {pb:?}"
    );
    assert!((pa.reciprocal_slope / pb.reciprocal_slope - 1.0).abs() < 1e-6);
    let o = run_fit(&[
        "--data",
        vy.to_str().unwrap(),
        "--density",
        "lognormal_normal",
        "--out",
        b.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", common::show(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--input-scale"));
}
