//! `hysteron reproduce`: every claim's verdict can fail (a mis-set gain through `--set`
//! regresses the claim it feeds, exit 1, the claim named), two lockstep runs write the same
//! `reproduce.json`, and an invalid input is exit 2.

mod common;
use common::{hysteron, show, tempdir};
use std::path::Path;
use std::process::Output;

fn reproduce(out: &Path, args: &[&str]) -> Output {
    hysteron()
        .arg("reproduce")
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .expect("run hysteron reproduce")
}

fn json(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("reproduce.json")).expect("reproduce.json");
    serde_json::from_str(&text).expect("reproduce.json parses")
}

fn regressed(out: &Path) -> Vec<String> {
    json(out)["claims"]
        .as_array()
        .expect("claims")
        .iter()
        .filter(|r| r["regressed"].as_bool() == Some(true))
        .map(|r| r["id"].as_str().unwrap_or_default().to_string())
        .collect()
}

#[test]
fn every_claim_is_at_least_what_it_is_recorded_as() {
    let dir = tempdir();
    let out = reproduce(dir.path(), &["--quick"]);
    assert_eq!(out.status.code(), Some(0), "{}", show(&out));
    assert!(regressed(dir.path()).is_empty());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| all |"), "no summary table:\n{stdout}");
}

/// A mis-set adaptation gain: MRAC adapts at once, so the seed's slow transient (about 40 %
/// error in the first 5 s, more than 10 s to adapt) is no longer reproduced.
#[test]
fn a_mis_set_mrac_gain_regresses_the_transient_claims() {
    let dir = tempdir();
    let out = reproduce(
        dir.path(),
        &[
            "--chapter",
            "4",
            "--set",
            "mrac_sine:controller.mrac.adaptation_gain=50",
        ],
    );
    assert_eq!(out.status.code(), Some(1), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    for id in ["mrac-early-error", "mrac-adaptation-time"] {
        assert!(
            err.contains(&format!("claim {id} regressed")),
            "{id} not named:\n{err}"
        );
    }
    // scoped to mrac_sine: the disturbed scenario's claim is untouched
    assert_eq!(
        regressed(dir.path()),
        ["mrac-early-error", "mrac-adaptation-time"]
    );
}

/// A mis-set estimator gain (γ far below the one recorded): the prediction error no longer
/// goes to zero within the run.
#[test]
fn a_mis_set_estimator_gain_regresses_theorem_6_1() {
    let dir = tempdir();
    let out = reproduce(
        dir.path(),
        &[
            "--claim",
            "estimator-gamma-1",
            "--set",
            "l1_estimator:estimator.gain=1e-4",
        ],
    );
    assert_eq!(out.status.code(), Some(1), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("claim estimator-gamma-1 regressed"), "{err}");
}

#[test]
fn two_runs_write_the_same_reproduce_json() {
    let (a, b) = (tempdir(), tempdir());
    for d in [&a, &b] {
        let out = reproduce(d.path(), &[]);
        assert_eq!(out.status.code(), Some(0), "{}", show(&out));
    }
    let read = |d: &tempfile::TempDir| std::fs::read(d.path().join("reproduce.json")).unwrap();
    assert_eq!(
        read(&a),
        read(&b),
        "reproduce.json differs between two runs"
    );
    // every claim was measured (no --quick) and every figure drawn
    let j = json(a.path());
    let claims = j["claims"].as_array().unwrap();
    assert!(claims.len() >= 20, "{} claims", claims.len());
    assert!(claims.iter().all(|r| r["measured"].is_number()));
    let md = std::fs::read_to_string(a.path().join("reproduce.md")).unwrap();
    for line in md.lines().filter(|l| l.starts_with("![")) {
        let file = &line[line.rfind('(').unwrap() + 1..line.len() - 1];
        assert!(a.path().join(file).is_file(), "{file} missing");
    }
    assert!(md.contains("## Chapter 7"), "{md}");
}

#[test]
fn invalid_input_exits_2() {
    let dir = tempdir();
    for args in [
        &["--chapter", "9"][..],
        &["--claim", "no-such-claim"],
        &[
            "--chapter",
            "4",
            "--set",
            "controller.mrac.adaptation_gian=1",
        ],
    ] {
        let out = reproduce(dir.path(), args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", show(&out));
    }
}
