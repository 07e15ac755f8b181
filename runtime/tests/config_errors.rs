//! Malformed configs: `hysteron check` (and `up`) exit with code 2 and name the key.

mod common;
use common::{hysteron, show, tempdir};
use std::path::Path;

const DEFAULT: &str = include_str!("../../configs/default.toml");

fn check_file(path: &Path, sets: &[&str]) -> std::process::Output {
    let mut cmd = hysteron();
    cmd.arg("check").arg(path);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    cmd.output().expect("run hysteron check")
}

fn expect_config_error(out: &std::process::Output, key: &str) {
    assert_eq!(out.status.code(), Some(2), "{}", show(out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("`{key}`")),
        "key {key} not named:\n{err}"
    );
    assert!(err.contains("fix:"), "no fix given:\n{err}");
}

#[test]
fn malformed_overrides_exit_2_naming_the_key() {
    let dir = tempdir();
    let path = dir.path().join("default.toml");
    std::fs::write(&path, DEFAULT).unwrap();
    let cases: &[(&str, &str)] = &[
        ("group.rat_hz=1000", "group.rat_hz"),       // unknown key
        ("group.rate_hz=\"fast\"", "group.rate_hz"), // wrong type
        ("group.rate_hz=-5", "group.rate_hz"),       // negative rate
        ("group.duration_s=0", "group.duration_s"),  // zero duration
        ("controller.kind=pid", "controller.kind"),  // unknown controller kind
        ("group.cores.controller=4096", "group.cores.controller"), // bad core id
        ("group.cores.plant=-1", "group.cores.plant"), // negative core id
        ("group.mode=fast", "group.mode"),           // unknown mode
        ("group.name=a/b", "group.name"),            // name unusable as a prefix
        ("plant.silent_periods=-2", "plant.silent_periods"), // wrong sign for an unsigned key
        ("plant.substeps=0", "plant.substeps"),      // library range check
        ("group.wake.strategy=sleepy", "group.wake.strategy"),
        (
            "group.scheduling.fifo_priority=120",
            "group.scheduling.fifo_priority",
        ),
        (
            "group.restart.controller.policy=always",
            "group.restart.controller.policy",
        ),
        ("record.unknown=1", "record.unknown"),
        ("estimator.gain=3", "estimator.gain"),
    ];
    for (set, key) in cases {
        let out = check_file(&path, &[set]);
        expect_config_error(&out, key);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--set"), "origin of {set} not named:\n{err}");
    }
}

#[test]
fn malformed_files_exit_2_with_the_line() {
    let dir = tempdir();
    let cases: Vec<(String, &str)> = vec![
        // missing table
        (
            DEFAULT.split("[reference]").next().unwrap().to_string(),
            "reference",
        ),
        // missing key
        (DEFAULT.replace("name = \"default\"\n", ""), "group.name"),
        // unknown top-level table
        (format!("{DEFAULT}\n[extras]\nfoo = 1\n"), "extras"),
        // unknown key inside a library table, with its line
        (
            DEFAULT.replace("substeps = 10", "substeps = 10\nsub_steps = 3"),
            "plant.sub_steps",
        ),
        // out of range inside a library table
        (
            DEFAULT.replace(
                "remanence = 0.045            # P_R",
                "remanence = -1.0 # P_R",
            ),
            "plant.actuator.remanence",
        ),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("bad{i}.toml"));
        std::fs::write(&path, text).unwrap();
        let out = check_file(&path, &[]);
        expect_config_error(&out, key);
        // a missing top-level table has no line of its own; everything else does
        if i > 0 {
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains("line"), "no line for {key}:\n{err}");
        }
    }
    // the line is the one of the key
    let text = DEFAULT.replace("rate_hz = 1000", "rate_hz = 0");
    let line = text.lines().position(|l| l.starts_with("rate_hz")).unwrap() + 1;
    let path = dir.path().join("rate.toml");
    std::fs::write(&path, &text).unwrap();
    let out = check_file(&path, &[]);
    expect_config_error(&out, "group.rate_hz");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(&format!("line {line}")),
        "{}",
        show(&out)
    );
}

#[test]
fn syntax_errors_and_up_also_exit_2() {
    let dir = tempdir();
    let path = dir.path().join("syntax.toml");
    std::fs::write(&path, "[group\nname = 1\n").unwrap();
    let out = check_file(&path, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 1"));
    // `up` validates before starting anything
    let out = hysteron()
        .args(["up", "--set", "group.rate_hz=-1", "--out"])
        .arg(dir.path().join("never"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    assert!(
        !dir.path().join("never").exists(),
        "up created a run folder for a bad config"
    );
    let out = hysteron()
        .args(["check", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn every_scenario_in_configs_passes_check() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            let out = check_file(&p, &[]);
            assert!(out.status.success(), "{}: {}", p.display(), show(&out));
            n += 1;
        }
    }
    assert!(n >= 1);
}

/// `hysteron model --params … --input … --out …` in `dir`.
fn model(dir: &Path, params: &str, csv: &str, out: &Path) -> std::process::Output {
    std::fs::write(dir.join("a.toml"), params).unwrap();
    std::fs::write(dir.join("e.csv"), csv).unwrap();
    hysteron()
        .arg("model")
        .arg("--params")
        .arg(dir.join("a.toml"))
        .arg("--input")
        .arg(dir.join("e.csv"))
        .arg("--out")
        .arg(out)
        .output()
        .expect("run hysteron model")
}

#[test]
fn model_exits_2_for_invalid_params_and_csv_and_1_when_it_cannot_write() {
    let dir = tempdir();
    let d = dir.path();
    // a whole run config works as a parameter file (its [plant.actuator] table)
    let actuator = DEFAULT.to_string();
    let out = d.join("p.csv");
    let good = model(d, &actuator, "t,E\n0,1\n0.001,2\n", &out);
    assert!(good.status.success(), "{}", show(&good));

    // a parameter the library rejects (ParamError): exit 2, naming the file and the key
    let bad = actuator.replacen("remanence = 0.045 ", "remanence = -1.0 ", 1);
    assert_ne!(bad, actuator, "the default actuator has remanence = 0.045");
    let o = model(d, &bad, "t,E\n0,1\n", &out);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("a.toml") && err.contains("remanence"), "{err}");
    // not TOML at all
    let o = model(d, "kernel = [", "t,E\n0,1\n", &out);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    // a CSV without the column, and one with a value that is not a number
    let o = model(d, &actuator, "t,field\n0,1\n", &out);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    let o = model(d, &actuator, "t,E\n0,1\n0.001,abc\n", &out);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    // an output that cannot be written is a failure while running, not invalid input
    let o = model(d, &actuator, "t,E\n0,1\n", &d.join("no/such/dir/p.csv"));
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
}
