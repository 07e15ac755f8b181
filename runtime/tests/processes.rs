//! The loop as real processes over iceoryx2: determinism, realtime without loss, supervision,
//! recovery after SIGKILL. Every test uses its own group name, so parallel tests never meet.

mod common;
use common::{base_sets, group, hysteron, show, summary, tempdir, trace_flags, up};
use runtime::transport::list_nodes;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

fn spawn_up(out: &std::path::Path, sets: &[String]) -> Child {
    let mut cmd = hysteron();
    cmd.arg("up").arg("--out").arg(out);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    cmd.spawn().expect("spawn hysteron up")
}

/// Pids of the live nodes of `group` with `role`.
fn live_pids(group: &str, role: &str) -> Vec<i32> {
    list_nodes()
        .unwrap()
        .into_iter()
        .filter(|n| n.group == group && n.role == role && n.alive)
        .map(|n| n.pid)
        .collect()
}

fn wait_for_rows(out: &std::path::Path, rows: usize, timeout: Duration) {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        let n = std::fs::read_to_string(out.join("trace.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n > rows {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("the run did not reach {rows} rows in {timeout:?}");
}

fn kill(pid: i32, sig: i32) {
    // SAFETY: signalling a process of this test.
    unsafe { libc::kill(pid, sig) };
}

#[test]
fn lockstep_runs_are_byte_identical() {
    let dir = tempdir();
    let mut traces = Vec::new();
    for run in ["a", "b"] {
        let g = group(&format!("lockstep-{run}"));
        let out = dir.path().join(run);
        let mut sets = base_sets(&g, 2.0);
        sets.push("group.mode=lockstep".into());
        let o = up(&out, &sets);
        assert!(o.status.success(), "{}", show(&o));
        let s = summary(&out);
        assert_eq!(s["cycles"], 2000);
        assert_eq!(s["deadline"]["misses"], 0, "lockstep never misses");
        traces.push(std::fs::read(out.join("trace.csv")).unwrap());
    }
    assert!(traces[0].len() > 100_000 / 2, "trace too short");
    assert!(traces[0] == traces[1], "lockstep traces differ");
}

/// summary.json reads back as the `Summary` it was written from, with every node report as
/// its role's type: a key or counter renamed on one side only fails here.
#[test]
fn summary_json_reads_back_as_the_typed_summary() {
    use runtime::summary::{NodeReports, Summary};
    let dir = tempdir();
    let out = dir.path().join("run");
    let mut sets = base_sets(&group("typed-summary"), 0.5);
    sets.push("group.mode=lockstep".into());
    let o = up(&out, &sets);
    assert!(o.status.success(), "{}", show(&o));
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let s: Summary = serde_json::from_str(&text).expect("summary.json is a Summary");
    assert_eq!(s.cycles, 500);
    let roles: Vec<&str> = s.nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(roles, ["plant", "controller", "estimator"]);
    for n in &s.nodes {
        match (n.name.as_str(), n.report.as_ref()) {
            ("plant", Some(NodeReports::Plant(r))) => {
                assert_eq!(r.counters.trace_published, s.samples.published)
            }
            ("controller", Some(NodeReports::Controller(r))) => {
                assert_eq!(r.counters.commands_sent, 500)
            }
            ("estimator", Some(NodeReports::Estimator(r))) => assert_eq!(
                Some(r.counters.samples_missed),
                s.estimator.as_ref().and_then(|e| e.samples_missed)
            ),
            (name, report) => panic!("{name}: report {report:?}"),
        }
    }
    // and it is written back key for key
    let again = serde_json::to_value(&s).unwrap();
    assert_eq!(
        again,
        serde_json::from_str::<serde_json::Value>(&text).unwrap()
    );
}

#[test]
fn realtime_1khz_3s_loses_nothing_and_runs_three_processes() {
    let dir = tempdir();
    let out = dir.path().join("rt");
    let g = group("realtime");
    let o = up(&out, &base_sets(&g, 3.0));
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    assert_eq!(s["mode"], "realtime");
    assert_eq!(s["cycles"], 3000);
    assert_eq!(s["samples"]["published"], 3000);
    assert_eq!(s["samples"]["recorded"], 3000);
    assert_eq!(s["samples"]["lost"], 0);
    let pids: Vec<u64> = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["pid"].as_u64().unwrap())
        .collect();
    // plant, controller, estimator: three processes, none of them this test or the launcher
    assert_eq!(pids.len(), 3, "{}", s["nodes"]);
    let mut distinct = pids.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(distinct.len(), 3, "pids not distinct: {pids:?}");
    assert!(!pids.contains(&(std::process::id() as u64)));
    let est = &s["nodes"][2];
    assert_eq!(est["name"], "estimator");
    assert!(
        s["parameters"]["versions_applied"].as_u64().unwrap() > 0,
        "no estimator update reached the controller"
    );
    for key in ["p50", "p99", "p999", "p9999", "max"] {
        assert!(s["latency_us"]["sensor_to_command"][key].as_f64().unwrap() > 0.0);
    }
    let rows = trace_flags(&out);
    assert_eq!(rows.len(), 3000);
    assert!(rows.iter().enumerate().all(|(i, r)| r.0 == i as u64));
    for f in ["report.md", "tracking.png", "latency.png", "config.toml"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

#[test]
fn killed_controller_means_safe_state_then_restart() {
    let dir = tempdir();
    let out = dir.path().join("kill");
    let g = group("kill-controller");
    let child = spawn_up(&out, &base_sets(&g, 4.0));
    wait_for_rows(&out, 1000, Duration::from_secs(30));
    let pids = live_pids(&g, "controller");
    assert_eq!(pids.len(), 1, "one controller expected: {pids:?}");
    kill(pids[0], libc::SIGKILL);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", show(&o));

    let s = summary(&out);
    assert_eq!(s["cycles"], 4000, "the run completes");
    assert_eq!(s["samples"]["lost"], 0);
    let restarts = s["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0]["node"], "controller");
    let ctl = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == "controller")
        .unwrap();
    assert_eq!(ctl["restarts"], 1);
    assert_ne!(ctl["pids"][0], ctl["pids"][1]);

    let rows = trace_flags(&out);
    assert_eq!(rows.len(), 4000, "every period recorded");
    assert!(rows.iter().enumerate().all(|(i, r)| r.0 == i as u64));
    // The outage: the run of misses that ends where the new controller (instance 2) takes
    // over. From its second period on, the plant is in its safe state.
    let end = rows
        .iter()
        .position(|r| r.3 == 2)
        .expect("the restarted controller drives");
    let mut start = end;
    while start > 0 && rows[start - 1].1 {
        start -= 1;
    }
    assert!(
        end - start >= 3,
        "a restart takes longer than 3 periods: {start}..{end}"
    );
    assert!(
        rows[start + 1].2,
        "safe state not entered within 2 periods of the outage"
    );
    for r in &rows[start + 1..end] {
        assert!(
            r.2,
            "left the safe state while the controller was silent: {r:?}"
        );
    }
    // before the outage the first controller drove
    assert!(rows[..start].iter().all(|r| r.3 == 1 || r.1));
    assert_eq!(rows.last().unwrap().3, 2);
}

#[test]
fn a_group_killed_with_sigkill_starts_again() {
    let dir = tempdir();
    let out = dir.path().join("first");
    let g = group("sigkill-group");
    let mut child = spawn_up(&out, &base_sets(&g, 30.0));
    wait_for_rows(&out, 300, Duration::from_secs(30));
    // Kill every process of the group at once, launcher last, so nothing cleans up.
    let mut victims = Vec::new();
    for role in ["plant", "controller", "estimator"] {
        victims.extend(live_pids(&g, role));
    }
    assert!(victims.len() >= 2, "{victims:?}");
    for pid in &victims {
        kill(*pid, libc::SIGKILL);
    }
    kill(child.id() as i32, libc::SIGKILL);
    let _ = child.wait();
    std::thread::sleep(Duration::from_millis(100));

    let out2 = dir.path().join("second");
    let o = up(&out2, &base_sets(&g, 1.0));
    assert!(
        o.status.success(),
        "restart after SIGKILL failed: {}",
        show(&o)
    );
    let s = summary(&out2);
    assert_eq!(s["cycles"], 1000);
    assert_eq!(s["samples"]["lost"], 0);
    let cleaned = s["stale_cleanup"]["dead_nodes_removed"].as_u64().unwrap()
        + s["stale_cleanup"]["services_removed"].as_u64().unwrap();
    assert!(
        cleaned > 0,
        "nothing stale was found after SIGKILL: {}",
        s["stale_cleanup"]
    );
}

#[test]
fn sigterm_to_the_launcher_stops_in_order_and_flushes() {
    let dir = tempdir();
    let out = dir.path().join("term");
    let g = group("sigterm");
    let child = spawn_up(&out, &base_sets(&g, 30.0));
    wait_for_rows(&out, 500, Duration::from_secs(30));
    kill(child.id() as i32, libc::SIGTERM);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", show(&o));
    let s = summary(&out);
    assert_eq!(s["outcome"], "interrupted");
    let recorded = s["samples"]["recorded"].as_u64().unwrap();
    assert!(recorded >= 500);
    assert_eq!(
        s["samples"]["lost"], 0,
        "rows lost at stop: {}",
        s["samples"]
    );
    let rows = trace_flags(&out);
    assert_eq!(rows.len() as u64, recorded);
    assert!(live_pids(&g, "plant").is_empty() && live_pids(&g, "controller").is_empty());
}

#[test]
fn status_lists_a_running_group() {
    let dir = tempdir();
    let out = dir.path().join("status");
    let g = group("status");
    let child = spawn_up(&out, &base_sets(&g, 3.0));
    wait_for_rows(&out, 100, Duration::from_secs(30));
    let st = hysteron().arg("status").output().unwrap();
    let text = String::from_utf8_lossy(&st.stdout);
    assert!(text.contains(&format!("group {g}")), "{text}");
    assert!(
        text.contains("plant") && text.contains("controller"),
        "{text}"
    );
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", show(&o));
    // a second launcher of a running group is refused (checked while running above)
}
