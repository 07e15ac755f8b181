//! Faults of the controller as real processes, judged from the run's own record: a SIGKILL
//! (restart, safe state on time, the plant's clock undisturbed), a SIGSTOP (the watchdog
//! restarts the hung controller, every period of the stop runs on its grid), and the restart
//! budget within its window with its backoff.
//!
//! Every test runs a realtime group at 1 kHz, so they take a lock and never share the two
//! cores with each other. No assertion compares with a fixed number of µs (the machine is
//! shared and noisy): lateness is counted in periods, the safe state in the run's own periods
//! of wall time.

mod common;
use common::{group, hysteron, show, summary, tempdir, trace_rows, wait_rows};
use runtime::transport::list_nodes;
use serde_json::Value;
use std::path::Path;
use std::process::{Child, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

static REALTIME: Mutex<()> = Mutex::new(());

fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

const PERIOD_US: f64 = 1000.0;

fn spawn_up(out: &Path, sets: &[String]) -> Child {
    let mut cmd = hysteron();
    cmd.arg("up").arg("--out").arg(out);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hysteron up")
}

fn sets(group: &str, duration_s: f64, extra: &[&str]) -> Vec<String> {
    let mut v = vec![
        format!("group.name={group}"),
        format!("group.duration_s={duration_s}"),
        "group.mode=realtime".to_string(),
        "group.rate_hz=1000".to_string(),
    ];
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

/// Pid of the newest live controller of `group`, waiting up to 10 s for one other than `not`.
fn controller_pid(group: &str, not: Option<i32>) -> i32 {
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until {
        let pid = list_nodes()
            .unwrap_or_default()
            .into_iter()
            .filter(|n| n.group == group && n.role == "controller" && n.alive)
            .filter(|n| Some(n.pid) != not)
            .max_by_key(|n| n.instance)
            .map(|n| n.pid);
        if let Some(p) = pid {
            return p;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    panic!("no live controller in {group}");
}

fn kill(pid: i32, sig: i32) {
    // SAFETY: signalling a node process of the test's own group.
    unsafe { libc::kill(pid, sig) };
}

/// One trace row: what the tests judge.
#[derive(Debug, Clone, Copy)]
struct Row {
    seq: u64,
    missed: bool,
    safe: bool,
    controller_id: u32,
    wake_late_us: f64,
    /// A period the plant skipped after a stall of its own (`group.overrun = "skip"`).
    skipped: bool,
}

fn rows(out: &Path) -> Vec<Row> {
    trace_rows(out)
        .iter()
        .map(|r| Row {
            seq: r.parse("seq"),
            missed: r.flag("missed"),
            safe: r.flag("safe_state"),
            controller_id: r.parse("controller_id"),
            wake_late_us: r.num("wake_late_us"),
            skipped: r.parse::<u32>("flags") & runtime::samples::trace_flags::SKIPPED != 0,
        })
        .collect()
}

fn assert_contiguous(rows: &[Row]) {
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.seq, i as u64, "the record has a gap before row {i}");
    }
}

fn finish(child: Child) -> Output {
    child.wait_with_output().expect("wait for up")
}

fn restarts(s: &Value) -> Vec<Value> {
    s["restarts"].as_array().cloned().unwrap_or_default()
}

#[test]
fn a_killed_controller_is_restarted_and_the_plant_clock_does_not_stall() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("fault-kill");
    let out = dir.path().join("run");
    let silent = runtime::config::load(&runtime::config::Input::Embedded, &[])
        .unwrap()
        .config
        .plant
        .silent_periods as f64;
    let up = spawn_up(&out, &sets(&g, 4.0, &[]));
    wait_rows(&out, 1500);
    kill(controller_pid(&g, None), libc::SIGKILL);
    let o = finish(up);
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    assert_eq!(s["samples"]["lost"], 0, "{s}");
    let rows = rows(&out);
    assert_eq!(rows.len(), 4000);
    assert_contiguous(&rows);

    let r = restarts(&s);
    assert_eq!(r.len(), 1, "the controller's restart only: {s}");
    assert_eq!(r[0]["cause"], "crashed", "{s}");
    assert_eq!(r[0]["node"], "controller");
    let new = r[0]["new_instance"].as_u64().unwrap() as u32;
    assert!(r[0]["down_us"].as_f64().is_some(), "{s}");
    // Restarted and driving again.
    let first_new = rows
        .iter()
        .position(|r| !r.missed && r.controller_id == new)
        .unwrap_or_else(|| panic!("the restarted controller never drove: {s}"));
    let last_old = rows[..first_new]
        .iter()
        .rposition(|r| !r.missed)
        .expect("a valid command before the outage");
    assert!(
        rows[first_new..].iter().filter(|r| !r.missed).count() > 1000,
        "the restarted controller keeps driving"
    );
    // The safe state came, within silent_periods + 1 periods of wall time.
    let entries = s["safe_state"]["entries"].as_array().unwrap();
    assert!(!entries.is_empty(), "{s}");
    assert!(rows[last_old..first_new].iter().any(|r| r.safe));
    let entry = entries
        .iter()
        .find(|e| {
            let at = e["at_seq"].as_u64().unwrap();
            at > rows[last_old].seq && at < rows[first_new].seq
        })
        .unwrap_or_else(|| panic!("no safe-state entry in the outage: {s}"));
    let after = entry["after_last_valid_us"].as_f64().unwrap();
    assert!(
        after <= (silent + 1.0) * PERIOD_US,
        "safe state {after} µs after the last valid command (budget {silent} + 1 periods): {s}"
    );
    // During the outage the plant stays on its grid: no run of 3 periods in a row each more
    // than a period late (a wait that rounds up to scheduler ticks makes every one late). A
    // stall of the plant itself is one block of skipped periods; the same wait would instead
    // show as a ladder — a missed period, a block skipped, again and again.
    let outage = &rows[last_old..(first_new + 10).min(rows.len())];
    let mut run = 0;
    for r in outage.iter().filter(|r| !r.skipped) {
        run = if r.wake_late_us > PERIOD_US {
            run + 1
        } else {
            0
        };
        assert!(
            run < 3,
            "the plant fell behind during the outage at seq {}",
            r.seq
        );
    }
    // Starting the new controller process costs a handful of short stalls on this 2-core VM
    // (up to ~10 seen, allowed 25); the VM's own, in the second before the kill, are allowed too. The
    // ladder is one block per missed period: the outage's hundred-odd.
    let skip_blocks = |rows: &[Row]| {
        rows.windows(2)
            .filter(|p| p[1].skipped && !p[0].skipped)
            .count()
    };
    let (during, baseline) = (
        skip_blocks(outage),
        skip_blocks(&rows[last_old.saturating_sub(1000)..last_old]),
    );
    assert!(
        during <= baseline + 25,
        "{during} separate stalls during the outage ({baseline} in the second before): the \
         plant's waits are not on its grid"
    );
}

#[test]
fn a_stopped_controller_is_restarted_by_the_watchdog_and_every_period_runs() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("fault-stop");
    let out = dir.path().join("run");
    let up = spawn_up(&out, &sets(&g, 5.0, &[]));
    wait_rows(&out, 1500);
    let pid = controller_pid(&g, None);
    kill(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(1));
    kill(pid, libc::SIGCONT); // the watchdog has killed it by now: nothing to continue
    let o = finish(up);
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    assert_eq!(s["samples"]["lost"], 0, "{s}");
    // Every period of the stop ran: the record is whole and contiguous.
    let rows = rows(&out);
    assert_eq!(rows.len(), 5000, "{s}");
    assert_contiguous(&rows);
    let r = restarts(&s);
    assert!(
        r.iter()
            .any(|r| r["cause"] == "hung" && r["node"] == "controller"),
        "the watchdog restarted the hung controller: {s}"
    );
    let hung = r.iter().find(|r| r["cause"] == "hung").unwrap();
    assert!(
        hung["reason"]
            .as_str()
            .unwrap()
            .contains("no valid command for"),
        "{hung}"
    );
    let new = hung["new_instance"].as_u64().unwrap() as u32;
    assert!(
        rows.iter().any(|r| !r.missed && r.controller_id == new),
        "the restarted controller drove"
    );
    // The second of the stop (from the watchdog's count back) runs on the grid: never more
    // than a couple of periods behind, but for a few isolated spikes of the shared VM (each
    // an episode of late rows while the plant catches up). A wait that rounds up to ticks, or
    // a plant that waits on the stopped controller, makes the whole second one long episode.
    // The VM's own stalls are counted in the second before the stop, in the same run, and
    // allowed again, plus the handful that starting the new controller process costs on this
    // 2-core VM (up to 13 short extra stalls seen). The failures this guards against are of
    // another order: a plant that waits on the stopped controller, or a wait rounded to
    // ticks, is behind for the whole second or in every period of it.
    let at = hung["at_seq"].as_u64().unwrap().saturating_sub(110) as usize;
    let stop = &rows[at..(at + 1000).min(rows.len())];
    let before = &rows[at.saturating_sub(1000)..at];
    let episodes = |rows: &[Row]| {
        let mut episodes = 0;
        let mut behind = false;
        for r in rows {
            let late = r.wake_late_us > 2.0 * PERIOD_US;
            episodes += (late && !behind) as u32;
            behind = late;
        }
        episodes
    };
    let (during, baseline) = (episodes(stop), episodes(before));
    let worst = stop.iter().map(|r| r.wake_late_us).fold(0.0, f64::max);
    let skipped = stop.iter().filter(|r| r.skipped).count();
    assert!(
        during <= baseline + 25 && skipped <= stop.len() / 4 && worst < 200_000.0,
        "{during} episodes more than 2 periods behind the grid in the stop's second \
         ({baseline} in the second before), {skipped} periods skipped, worst {worst} µs"
    );
}

#[test]
fn kills_spaced_beyond_the_window_keep_the_run_going() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("fault-budget-ok");
    let out = dir.path().join("run");
    let up = spawn_up(
        &out,
        &sets(
            &g,
            7.0,
            &[
                "group.restart.controller.max=2",
                "group.restart.controller.window_s=1",
            ],
        ),
    );
    wait_rows(&out, 1000);
    let mut pid = controller_pid(&g, None);
    for _ in 0..3 {
        kill(pid, libc::SIGKILL);
        let old = pid;
        pid = controller_pid(&g, Some(old));
        std::thread::sleep(Duration::from_millis(1600));
    }
    let o = finish(up);
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    let r = restarts(&s);
    assert_eq!(
        r.iter().filter(|r| r["node"] == "controller").count(),
        3,
        "{s}"
    );
    assert_eq!(s["outcome"], "complete");
}

#[test]
fn three_kills_within_the_window_end_the_run_after_backoffs() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("fault-budget-spent");
    let out = dir.path().join("run");
    let up = spawn_up(
        &out,
        &sets(
            &g,
            10.0,
            &[
                "group.restart.controller.max=2",
                "group.restart.controller.window_s=5",
                "group.restart.controller.backoff_ms=100",
            ],
        ),
    );
    wait_rows(&out, 1000);
    let mut pid = controller_pid(&g, None);
    for _ in 0..3 {
        kill(pid, libc::SIGKILL);
        let old = pid;
        let until = Instant::now() + Duration::from_secs(3);
        // The next instance (none after the third kill: the run ends).
        loop {
            let next = list_nodes()
                .unwrap_or_default()
                .into_iter()
                .filter(|n| n.group == g && n.role == "controller" && n.alive && n.pid != old)
                .map(|n| n.pid)
                .next();
            if let Some(p) = next {
                pid = p;
                // Let it drive before the next kill, so its outage has an end.
                std::thread::sleep(Duration::from_millis(400));
                break;
            }
            if Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let o = finish(up);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("restart budget") && err.contains("window_s 5"),
        "{err}"
    );
    let s = summary(&out);
    assert!(s["outcome"].as_str().unwrap().starts_with("failed"), "{s}");
    let r: Vec<Value> = restarts(&s)
        .into_iter()
        .filter(|r| r["node"] == "controller")
        .collect();
    assert_eq!(r.len(), 2, "{s}");
    // The backoff doubles within the window: 100 ms, then 200 ms of periods without a
    // controller at least (a lower bound: the start-up adds to it).
    assert!(r[0]["down_periods"].as_u64().unwrap() >= 100, "{s}");
    assert!(r[1]["down_periods"].as_u64().unwrap() >= 200, "{s}");
}
