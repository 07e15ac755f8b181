//! A stall of the plant itself (SIGSTOP for 0.3 s, as a VM pause would do) in realtime:
//! `group.overrun = "skip"` goes on at the grid point it is in — the stalled periods are
//! recorded as skipped, one row each, and the periods after them run on their grid again —
//! while `"catch_up"` runs every missed period back to back, each one late. Both runs keep a
//! row for every period. The checks count periods, never µs, so a noisy machine only moves the
//! counts by the stalls it adds itself.

mod common;

use common::{base_sets, group, show, tempdir, trace_rows};
use runtime::samples::trace_flags;
use runtime::transport::list_nodes;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const STALL_S: f64 = 0.3;
const PERIOD_US: f64 = 1000.0; // 1 kHz, the default config

struct Row {
    seq: u64,
    flags: u32,
    wake_late_us: f64,
}

fn trace(out: &Path) -> Vec<Row> {
    trace_rows(out)
        .iter()
        .map(|r| Row {
            seq: r.parse("seq"),
            flags: r.parse("flags"),
            wake_late_us: r.parse("wake_late_us"),
        })
        .collect()
}

fn plant_pid(group: &str) -> Option<i32> {
    list_nodes()
        .ok()?
        .into_iter()
        .find(|n| n.group == group && n.role == "plant" && n.alive)
        .map(|n| n.pid)
}

/// Runs the default config for 3 s in realtime with `overrun`, stopping the plant for
/// [`STALL_S`] 1.5 s in; returns the trace.
fn stalled_run(overrun: &str) -> Vec<Row> {
    let dir = tempdir();
    let out = dir.path().join("run");
    let g = group(&format!("overrun-{overrun}"));
    let mut sets = base_sets(&g, 3.0);
    sets.push(format!("group.overrun={overrun}"));
    sets.push("record.plots=false".into());
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hysteron"));
    cmd.arg("up").arg("--out").arg(&out);
    for s in &sets {
        cmd.arg("--set").arg(s);
    }
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let until = Instant::now() + Duration::from_secs(30);
    let pid = loop {
        if let Some(p) = plant_pid(&g) {
            break p;
        }
        assert!(Instant::now() < until, "the plant never started");
        std::thread::sleep(Duration::from_millis(10));
    };
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: signalling this test's own plant process.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs_f64(STALL_S));
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", show(&o));
    let rows = trace(&out);
    assert_eq!(rows.len(), 3000, "a row for every period");
    assert!(rows.iter().enumerate().all(|(i, r)| r.seq == i as u64));
    rows
}

#[test]
fn a_stalled_plant_skips_to_its_grid_or_catches_up() {
    let skip = stalled_run("skip");
    let skipped: Vec<&Row> = skip
        .iter()
        .filter(|r| r.flags & trace_flags::SKIPPED != 0)
        .collect();
    let stall_periods = (STALL_S * 1e6 / PERIOD_US) as usize;
    assert!(
        skipped.len() >= stall_periods * 2 / 3,
        "{} periods skipped for a {STALL_S} s stall",
        skipped.len()
    );
    assert!(skipped.iter().all(|r| r.flags & trace_flags::MISSED != 0));
    // After the longest run of skipped periods the plant is on its grid at once: the period
    // that follows is not a backlog (plant time = wall time; catching up, it would be the
    // stall's length late).
    let (mut best, mut start, mut run) = (0usize, 0usize, 0usize);
    for (i, r) in skip.iter().enumerate() {
        if r.flags & trace_flags::SKIPPED != 0 {
            run += 1;
            if run > best {
                (best, start) = (run, i + 1 - run);
            }
        } else {
            run = 0;
        }
    }
    let after = &skip[start + best];
    assert!(
        after.wake_late_us < 2.0 * PERIOD_US && after.flags & trace_flags::SKIPPED == 0,
        "period {} after the stall is {} µs late",
        after.seq,
        after.wake_late_us
    );
    let skip_overruns = skip
        .iter()
        .filter(|r| r.flags & trace_flags::OVERRUN != 0)
        .count();

    let catch_up = stalled_run("catch_up");
    assert!(catch_up.iter().all(|r| r.flags & trace_flags::SKIPPED == 0));
    let catch_up_overruns = catch_up
        .iter()
        .filter(|r| r.flags & trace_flags::OVERRUN != 0)
        .count();
    assert!(
        catch_up_overruns >= stall_periods * 2 / 3,
        "catching up runs the stalled periods late: {catch_up_overruns} overruns"
    );
    assert!(
        skip_overruns < catch_up_overruns / 4,
        "skipping leaves no backlog of late periods: {skip_overruns} vs {catch_up_overruns}"
    );
}
