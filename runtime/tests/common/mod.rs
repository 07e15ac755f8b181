//! Helpers shared by the process tests: real `hysteron` processes, unique group names.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The binary under test.
pub fn hysteron() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hysteron"))
}

/// A group name no other test (or test run) uses.
pub fn group(name: &str) -> String {
    format!("t-{name}-{}", std::process::id())
}

/// A fresh folder for one test.
pub fn tempdir() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("hysteron-test-")
        .tempdir()
        .expect("temp dir")
}

/// `hysteron up` with the default config and these overrides, into `out`.
pub fn up(out: &Path, sets: &[String]) -> Output {
    let mut cmd = hysteron();
    cmd.arg("up").arg("--out").arg(out);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    cmd.output().expect("run hysteron up")
}

/// Overrides every test uses: its own group, a short run.
pub fn base_sets(group: &str, duration_s: f64) -> Vec<String> {
    vec![
        format!("group.name={group}"),
        format!("group.duration_s={duration_s}"),
    ]
}

/// Parse `summary.json` of a run folder.
pub fn summary(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("valid json")
}

/// One parsed trace row: (seq, missed, safe_state, controller_id).
pub fn trace_flags(out: &Path) -> Vec<(u64, bool, bool, u32)> {
    let text = std::fs::read_to_string(out.join("trace.csv")).expect("trace.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (seq, missed, safe, cid) = (
        col("seq"),
        col("missed"),
        col("safe_state"),
        col("controller_id"),
    );
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[seq].parse().unwrap(),
                c[missed] == "1",
                c[safe] == "1",
                c[cid].parse().unwrap(),
            )
        })
        .collect()
}

/// Print a failed command's output (assert messages stay short).
pub fn show(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Path helper.
pub fn run_dir(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

/// Wait until the run's recorder has written more than `rows` rows (it flushes in blocks, so
/// this is a lower bound on where the plant is); panics after 30 s.
pub fn wait_rows(out: &Path, rows: usize) {
    let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while std::time::Instant::now() < until {
        let n = std::fs::read_to_string(out.join("trace.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n > rows {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    panic!("the run did not reach {rows} rows");
}
