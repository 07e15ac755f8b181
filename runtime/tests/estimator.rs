//! The estimator as a real process: in `l1_estimator` the inversion error of the
//! last tenth is at least 10× below the first tenth's, and a SIGKILLed estimator leaves the
//! loop running on its last coefficients until the restarted one continues the versions, and a
//! restarted one that hangs while it warms up is judged by its heartbeat.
//! Every test uses its own group name.

mod common;
use common::{group, hysteron, show, summary, tempdir, trace_rows};
use runtime::transport::list_nodes;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(format!("{name}.toml"))
}

fn up_cmd(cfg: &Path, out: &Path, duration_s: f64, sets: &[String]) -> Command {
    let mut cmd = hysteron();
    cmd.arg("up")
        .arg(cfg)
        .arg("--duration")
        .arg(duration_s.to_string())
        .arg("--out")
        .arg(out);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    cmd
}

/// (seq, parameter_version) of every trace row.
fn versions(out: &Path) -> Vec<(u64, u64)> {
    trace_rows(out)
        .iter()
        .map(|r| (r.parse("seq"), r.parse("parameter_version")))
        .collect()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn l1_estimator_inversion_error_falls_tenfold_and_is_reported() {
    let dir = tempdir();
    let out = dir.path().join("l1");
    let g = group("est-l1");
    // 3 s of the 20 s scenario, lockstep (deterministic, no timing involved)
    let o: Output = up_cmd(
        &config("l1_estimator"),
        &out,
        3.0,
        &[format!("group.name={g}"), "group.mode=lockstep".into()],
    )
    .output()
    .expect("run hysteron up");
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    assert_eq!(s["cycles"], 3000);
    let e = &s["estimator"];
    assert!(e.is_object(), "no estimator block: {s}");
    assert!(e["updates"].as_u64().unwrap() > 100, "{e}");
    assert_eq!(e["coefficients_final"].as_array().unwrap().len(), 3, "{e}");
    assert_eq!(e["samples_missed"], 0, "{e}");
    let (pe_first, pe_last) = (
        f(&e["prediction_error_rms_first_tenth"]),
        f(&e["prediction_error_rms_last_tenth"]),
    );
    assert!(
        pe_last < pe_first / 10.0,
        "prediction error {pe_first} → {pe_last}"
    );
    let inv = &s["inversion_error"];
    let (first, last) = (f(&inv["rmse_first_tenth"]), f(&inv["rmse_last_tenth"]));
    assert!(first > 0.0);
    assert!(
        last * 10.0 <= first,
        "inversion-error RMS first tenth {first}, last tenth {last}: not 10× smaller"
    );
    // the record: one row per update, and the report's plots
    let csv = std::fs::read_to_string(out.join("parameters.csv")).unwrap();
    assert!(csv.starts_with("instance,version,source_seq,effective_seq"));
    assert!(csv.lines().count() > 3000, "lockstep answers every sample");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for png in ["coefficients.png", "prediction_error.png"] {
        assert!(report.contains(png), "report.md lacks {png}");
        assert!(std::fs::metadata(out.join(png)).unwrap().len() > 1000);
    }
}

#[test]
fn killed_estimator_leaves_the_loop_on_its_last_parameters() {
    let dir = tempdir();
    let out = dir.path().join("kill");
    let g = group("est-kill");
    let child = up_cmd(
        &config("l1_estimator"),
        &out,
        5.0,
        &[
            format!("group.name={g}"),
            "group.mode=realtime".into(),
            // a short warm-up, so the restarted instance publishes within the run
            "estimator.warmup_samples=500".into(),
        ],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("spawn hysteron up");
    // let it learn for a while, then SIGKILL the estimator
    let until = Instant::now() + Duration::from_secs(30);
    let first_pid = loop {
        let rows = std::fs::read_to_string(out.join("trace.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        let pids: Vec<i32> = list_nodes()
            .unwrap()
            .into_iter()
            .filter(|n| n.group == g && n.role == "estimator" && n.alive)
            .map(|n| n.pid)
            .collect();
        if rows > 1500 && pids.len() == 1 {
            break pids[0];
        }
        assert!(Instant::now() < until, "the run did not get going");
        std::thread::sleep(Duration::from_millis(20));
    };
    // SAFETY: signalling a node of this test's own group.
    unsafe { libc::kill(first_pid, libc::SIGKILL) };
    let o = child.wait_with_output().expect("wait for up");
    assert!(o.status.success(), "{}", show(&o));

    let s = summary(&out);
    assert_eq!(s["outcome"], "complete", "{s}");
    // every period recorded
    assert_eq!(s["cycles"], 5000);
    assert_eq!(s["samples"]["recorded"], s["samples"]["published"]);
    assert_eq!(s["samples"]["gaps"], 0);
    let v = versions(&out);
    assert_eq!(v.len(), 5000);
    assert!(v.iter().enumerate().all(|(i, r)| r.0 == i as u64));
    // the supervisor restarted it
    let restarts = s["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{s}");
    assert_eq!(restarts[0]["node"], "estimator");
    assert_eq!(restarts[0]["old_pid"], first_pid);
    let killed_at = restarts[0]["at_seq"].as_u64().unwrap() as usize;
    // the controller kept its last parameters: the version never goes back, it holds while
    // no estimator publishes (the new one warms up for 500 samples after it connects), and
    // the restarted instance's versions continue after it instead of being taken for stale
    // (an update the dead instance published just before dying takes effect 2 samples after
    // its source: read the held version a few periods after the launcher noticed the death)
    let held = v[killed_at + 10].1;
    assert!(held > 0, "no version was in use when the estimator died");
    assert!(
        v.windows(2).all(|w| w[1].1 >= w[0].1),
        "a version went back"
    );
    let first_new = v
        .iter()
        .position(|r| r.1 > held)
        .expect("the restarted estimator's versions were never applied");
    assert!(
        (first_new - killed_at) as f64 >= 500.0,
        "a version changed {} periods after the kill, during the warm-up",
        first_new - killed_at
    );
    let ctrl = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == "controller")
        .unwrap();
    assert_eq!(ctrl["restarts"], 0, "the controller was not disturbed");
    assert_eq!(ctrl["report"]["counters"]["parameter_updates_rejected"], 0);
    let est = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == "estimator")
        .unwrap();
    assert!(
        est["report"]["counters"]["resumed_after_version"]
            .as_u64()
            .unwrap()
            >= held,
        "{est}"
    );
    // the record has both instances' error sums
    let e = &s["estimator"];
    assert!(f(&e["prediction_error_rms_last_tenth"]).is_finite(), "{e}");
}

/// Pids of the live estimators of group `g`.
fn estimator_pids(g: &str) -> Vec<i32> {
    list_nodes()
        .unwrap()
        .into_iter()
        .filter(|n| n.group == g && n.role == "estimator" && n.alive)
        .map(|n| n.pid)
        .collect()
}

#[test]
fn a_restarted_estimator_that_hangs_while_it_warms_up_is_restarted_again() {
    // The restarted instance warms up for 7 s, longer than the run: it publishes no version,
    // only its heartbeat, and the watchdog must judge it by that.
    let dir = tempdir();
    let out = dir.path().join("hang");
    let g = group("est-hang");
    let child = up_cmd(
        &config("l1_estimator"),
        &out,
        4.0,
        &[format!("group.name={g}"), "group.mode=realtime".into()],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("spawn hysteron up");
    let until = Instant::now() + Duration::from_secs(30);
    let wait_for = |what: &str, f: &dyn Fn() -> Option<i32>| loop {
        if let Some(p) = f() {
            break p;
        }
        assert!(Instant::now() < until, "{what}");
        std::thread::sleep(Duration::from_millis(10));
    };
    let rows = || {
        std::fs::read_to_string(out.join("trace.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0)
    };
    let first = wait_for("the run did not get going", &|| {
        let p = estimator_pids(&g);
        (rows() > 500 && p.len() == 1).then(|| p[0])
    });
    // SAFETY: signalling a node of this test's own group.
    unsafe { libc::kill(first, libc::SIGKILL) };
    let second = wait_for("no second estimator", &|| {
        estimator_pids(&g).into_iter().find(|&p| p != first)
    });
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: as above.
    unsafe { libc::kill(second, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(1000));
    // SAFETY: as above (it may be gone already).
    unsafe { libc::kill(second, libc::SIGCONT) };
    let o = child.wait_with_output().expect("wait for up");
    assert!(o.status.success(), "{}", show(&o));

    let s = summary(&out);
    let restarts: Vec<_> = s["restarts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["node"] == "estimator")
        .collect();
    assert_eq!(restarts.len(), 2, "{s}");
    let hung = restarts[1];
    assert_eq!(hung["old_pid"], second, "{hung}");
    assert_eq!(hung["cause"], "hung", "{hung}");
    assert!(
        hung["reason"]
            .as_str()
            .unwrap()
            .starts_with("no parameter update"),
        "{hung}"
    );
    // stopped 0.3 s after it started, judged within the watchdog's bound (100 + 10 periods)
    // and the launcher's polling, with room for the loaded VM
    let after = hung["at_s"].as_f64().unwrap() - restarts[0]["at_s"].as_f64().unwrap();
    assert!(after < 1.5, "judged {after} s after the first restart: {s}");
}
