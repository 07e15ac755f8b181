//! The Zenoh bridge of a group (`[bridge]`) as real processes, on loopback only: a remote
//! `status` and `swap` from another process, the bridge killed mid-run (restarted; the loop
//! does not notice), commands turned off, and a Python `eclipse-zenoh` client reading the
//! telemetry. Each test has its own group and port; the tests that start a group take a lock
//! so they do not share the two cores.

mod common;
use common::{group, hysteron, show, stalls_in, summary, tempdir, trace_rows, wait_rows, StallsIn};
use runtime::samples::{Sample, TraceRow};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The version of the Python package that speaks to this build's `zenoh` crate (1.10.2).
const ZENOH_PYTHON: &str = "eclipse-zenoh==1.10.2";

static REALTIME: Mutex<()> = Mutex::new(());

fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// A loopback endpoint no other test (or concurrent run) uses.
fn endpoint(k: u16) -> String {
    let port = 20_000 + (std::process::id() % 8_000) as u16 * 4 + k;
    format!("tcp/127.0.0.1:{port}")
}

/// The default config with a bridge listening at `ep` and `extra` TOML in its table.
fn config(dir: &Path, ep: &str, extra: &str) -> PathBuf {
    let path = dir.join("cfg.toml");
    let text = format!(
        "{}\n[bridge]\nzenoh = {{ listen = [\"{ep}\"] }}\n{extra}\n",
        runtime::config::DEFAULT_CONFIG
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn spawn_up(cfg: &Path, out: &Path, sets: &[String]) -> Child {
    let mut c = hysteron();
    c.arg("up").arg(cfg).arg("--out").arg(out);
    for s in sets {
        c.arg("--set").arg(s);
    }
    c.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hysteron up")
}

fn run(args: &[&str]) -> Output {
    hysteron().args(args).output().expect("run hysteron")
}

/// The remote status of `g` as JSON, once its bridge answers and lists the controller.
fn remote_status(ep: &str, g: &str) -> Value {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let o = run(&["status", "--remote", ep, "--group", g, "--json"]);
        if o.status.success() {
            let v: Value = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
            if let Some(s) = v.as_array().and_then(|a| a.first()) {
                let nodes = s["nodes"].as_array().cloned().unwrap_or_default();
                if nodes.iter().any(|n| n["role"] == "controller") {
                    return s.clone();
                }
            }
        }
        assert!(
            Instant::now() < until,
            "no remote status of {g} at {ep}: {}",
            show(&o)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The pid of the group's bridge of `instance`, from the local `hysteron status`.
fn bridge_pid(g: &str, instance: u32) -> Option<i32> {
    let o = run(&["status"]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let mut in_group = false;
    for line in text.lines() {
        if let Some(name) = line.strip_prefix("group ") {
            in_group = name.trim() == g;
            continue;
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        if in_group && w.len() == 5 && w[0] == "bridge" && w[2] == instance.to_string() {
            return w[4].parse().ok();
        }
    }
    None
}

#[test]
fn a_remote_status_and_swap_from_another_process_go_through_the_bridge() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("zenoh-swap");
    let ep = endpoint(0);
    let out = dir.path().join("run");
    let up = spawn_up(
        &config(dir.path(), &ep, ""),
        &out,
        &[format!("group.name={g}"), "group.duration_s=6".into()],
    );
    wait_rows(&out, 500);
    let s = remote_status(&ep, &g);
    assert_eq!(s["group"], g.as_str());
    assert_eq!(s["controller"], "l1");
    assert_eq!(s["bridge"]["commands"], true, "loopback: commands on");
    let roles: Vec<&str> = s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["role"].as_str().unwrap())
        .collect();
    for r in ["launcher", "plant", "controller"] {
        assert!(roles.contains(&r), "{r} missing from {s}");
    }
    let text = run(&["status", "--remote", &ep, "--group", &g]);
    let text = String::from_utf8_lossy(&text.stdout).to_string();
    assert!(text.contains(&format!("group {g} (via {ep}")), "{text}");
    assert!(text.contains("plant") && text.contains("bridge"), "{text}");

    // The launcher's own validation, across the bridge: an unknown key is refused.
    let o = run(&[
        "swap",
        "--remote",
        &ep,
        "--group",
        &g,
        "--controller",
        "l1",
        "--set",
        "controller.l1.no_such_key=1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("refused"),
        "{}",
        show(&o)
    );

    let t0 = Instant::now();
    let o = run(&[
        "swap",
        "--remote",
        &ep,
        "--group",
        &g,
        "--controller",
        "l1",
        "--json",
    ]);
    let wall = t0.elapsed();
    assert!(o.status.success(), "{}", show(&o));
    let rec: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rec["outcome"], "confirmed", "{rec}");
    eprintln!(
        "remote swap l1 → l1: {:.0} ms wall, handover {} µs, jump {}, misses during {}",
        wall.as_secs_f64() * 1e3,
        rec["handover_us"],
        rec["jump"],
        rec["misses_during"]
    );
    let o = up.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    assert_eq!(s["swaps"].as_array().unwrap().len(), 1, "{s}");
    assert_eq!(s["swaps"][0]["outcome"], "confirmed");
    assert_eq!(s["swaps"][0]["trigger"], "live");
    assert_eq!(s["samples"]["lost"], 0);
    // Nobody left at the endpoint: the named group's status fails (exit 1, naming it and the
    // endpoint), and so does a swap (3).
    let o = run(&["status", "--remote", &ep, "--group", &g]);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("no hysteron bridge of group {g} answered at {ep}"))
            || err.contains(&format!("cannot reach a hysteron bridge at {ep}")),
        "{}",
        show(&o)
    );
    let o = run(&["swap", "--remote", &ep, "--group", &g, "--controller", "l1"]);
    assert_eq!(o.status.code(), Some(3), "{}", show(&o));
}

#[test]
fn a_killed_bridge_is_restarted_and_the_loop_does_not_notice() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("zenoh-kill");
    let ep = endpoint(1);
    let out = dir.path().join("run");
    let mut up = spawn_up(
        &config(dir.path(), &ep, ""),
        &out,
        &[format!("group.name={g}"), "group.duration_s=30".into()],
    );
    wait_rows(&out, 1000);
    let before = remote_status(&ep, &g);
    let pid = bridge_pid(&g, 1).expect("bridge instance 1 in `hysteron status`");
    assert_eq!(before["bridge"]["pid"], pid);
    let kill_seq = before["trace"]["last_seq"].as_u64().unwrap();
    // SAFETY: a process of this test's group.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let until = Instant::now() + Duration::from_secs(20);
    while bridge_pid(&g, 2).is_none() {
        assert!(Instant::now() < until, "the bridge was not restarted");
        assert!(up.try_wait().unwrap().is_none(), "the run ended");
        std::thread::sleep(Duration::from_millis(50));
    }
    let after = remote_status(&ep, &g);
    assert_eq!(after["bridge"]["instance"], 2, "{after}");
    // The 2000 periods after the kill are judged against the rest of the run: 1000 before
    // it and 4000 after them.
    wait_rows(&out, kill_seq as usize + 6000);
    // The restarted bridge serves commands: stop the run as Ctrl-C does.
    let o = run(&["stop", "--remote", &ep, "--group", &g]);
    assert!(o.status.success(), "{}", show(&o));
    let o = up.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "interrupted: {}", show(&o));
    assert!(out.join("logs/bridge-2.log").exists());

    let s = summary(&out);
    assert_eq!(s["outcome"], "interrupted");
    assert_eq!(s["samples"]["lost"], 0, "{s}");
    let rows = trace_rows(&out);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.parse::<u64>("seq"), i as u64, "trace gap at row {i}");
    }
    // The periods after the kill and the restart stall no more often than the rest of the
    // run: the stalls of the controller's core (misses the plant's timer does not explain,
    // common::core_stalls) in the 2000 periods after the kill are no more than a binomial
    // draw of the run's stalls puts there (tail ≥ 1e-4). The rate is compared within the
    // run, since the shared machine's load sets it.
    let plain: Vec<_> = rows
        .iter()
        .map(|r| (r.parse("seq"), r.flag("missed"), r.num("wake_late_us")))
        .collect();
    let after = kill_seq..kill_seq + 2000;
    let StallsIn { near, stalls, tail } = stalls_in(&plain, |k| after.contains(&k));
    eprintln!(
        "bridge killed at seq {kill_seq}: {near} of the run's {} stalls in the 2000 periods \
         after (binomial tail {tail:.1e}); run: {} misses in {} rows",
        stalls.len(),
        s["deadline"]["misses"],
        rows.len()
    );
    assert!(
        rows.len() as u64 >= after.end + 4000,
        "the run went on after the kill"
    );
    assert!(
        tail >= 1e-4,
        "{near} of the run's {} stalls of the controller's core fall in the 2000 periods \
         after the bridge was killed (binomial tail {tail:.1e}): {stalls:?}",
        stalls.len()
    );
}

fn python() -> Option<PathBuf> {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let r = PYTHON.get_or_init(|| common::python_venv("python-venv-zenoh", &[ZENOH_PYTHON]));
    match r {
        Ok(p) => Some(p.clone()),
        Err(why) => {
            eprintln!("skipping the Python client: no Python with eclipse-zenoh ({why})");
            None
        }
    }
}

/// The clients' prologue: a Zenoh client session config `conf` for the endpoint `argv[1]`,
/// the group in `argv[2]` (`group`).
const PY_SESSION: &str = r#"
import json, sys, time, zenoh
ep, group = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([ep]))
conf.insert_json5("scouting/multicast/enabled", "false")
"#;

/// Reads the documented telemetry as a Zenoh client: trace rows, the status query, events.
const PY_CLIENT: &str = r#"
with zenoh.open(conf) as s:
    sub = s.declare_subscriber(f"hysteron/{group}/trace")
    rows = []
    until = time.time() + 20
    while len(rows) < 200 and time.time() < until:
        sample = sub.try_recv()
        if sample is None:
            time.sleep(0.005)
            continue
        rows.append(json.loads(sample.payload.to_string()))
    status = [json.loads(r.ok.payload.to_string()) for r in s.get(f"hysteron/{group}/status") if r.ok]
    refused = [json.loads(r.err.payload.to_string()) for r in s.get(f"hysteron/{group}/stop") if r.err]
    seqs = [r["seq"] for r in rows]
    # "none" (u64::MAX) is null on the wire: no integer is that large.
    none_as_int = [k for r in rows for k, x in r.items() if isinstance(x, int) and x >= 2**64 - 1]
    wall = sorted({type(r[k]).__name__ for r in rows for k in ("latency_ns", "compute_ns")})
    print(json.dumps({"rows": len(rows), "first": rows[0] if rows else None,
        "decimated": all((b - a) % 10 == 0 for a, b in zip(seqs, seqs[1:])),
        "none_as_int": none_as_int, "wall_clock_types": wall,
        "status": status, "refused": refused}))
"#;

/// Waits for the run's end as a Zenoh client: the events, then the summary.
const PY_END: &str = r#"
with zenoh.open(conf) as s:
    ev = s.declare_subscriber(f"hysteron/{group}/events")
    su = s.declare_subscriber(f"hysteron/{group}/summary")
    print("ready", flush=True)
    events, summary = [], None
    until = time.time() + 30
    while summary is None and time.time() < until:
        e = ev.try_recv()
        if e is not None:
            events.append(json.loads(e.payload.to_string()))
        m = su.try_recv()
        if m is not None:
            summary = json.loads(m.payload.to_string())
        time.sleep(0.002)
    while (e := ev.try_recv()) is not None:
        events.append(json.loads(e.payload.to_string()))
    print(json.dumps({"events": events, "summary": summary}))
"#;

#[test]
fn commands_off_and_a_python_client_reads_the_telemetry() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("zenoh-py");
    let ep = endpoint(2);
    let out = dir.path().join("run");
    let up = spawn_up(
        &config(dir.path(), &ep, "allow_commands = false\ntrace_every = 10"),
        &out,
        &[format!("group.name={g}"), "group.duration_s=30".into()],
    );
    wait_rows(&out, 300);
    let s = remote_status(&ep, &g);
    assert_eq!(s["bridge"]["commands"], false);
    assert_eq!(s["bridge"]["trace_every"], 10);
    let o = run(&["swap", "--remote", &ep, "--group", &g, "--controller", "pi"]);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("commands are off"),
        "{}",
        show(&o)
    );
    let o = run(&["stop", "--remote", &ep, "--group", &g]);
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));

    if let Some(py) = python() {
        let o = Command::new(&py)
            .args(["-c", &format!("{PY_SESSION}{PY_CLIENT}"), &ep, &g])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", show(&o));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(v["rows"].as_u64().unwrap() >= 200, "{v}");
        assert_eq!(v["decimated"], true, "every tenth row: {v}");
        let first = &v["first"];
        for f in TraceRow::FIELDS {
            assert!(first.get(f.name).is_some(), "{} missing: {first}", f.name);
        }
        assert_eq!(first["layout"].as_u64(), Some(TraceRow::LAYOUT_HASH));
        assert_eq!(
            v["none_as_int"],
            serde_json::json!([]),
            "u64::MAX is null: {v}"
        );
        for t in v["wall_clock_types"].as_array().unwrap() {
            assert!(
                t == "int" || t == "NoneType",
                "latency_ns, compute_ns: an integer or null: {v}"
            );
        }
        assert_eq!(v["status"][0]["group"], g.as_str(), "{v}");
        assert_eq!(v["refused"][0]["outcome"], "refused", "{v}");
    }
    // Locally the group stops as ever; a client sees the end: events, then the summary.
    let end = python().map(|py| {
        use std::io::BufRead;
        let mut c = Command::new(&py)
            .args(["-c", &format!("{PY_SESSION}{PY_END}"), &ep, &g])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        let mut out = std::io::BufReader::new(c.stdout.take().unwrap());
        out.read_line(&mut line).unwrap();
        assert_eq!(line.trim(), "ready");
        (c, out)
    });
    let o = run(&["stop", "--group", &g]);
    assert!(o.status.success(), "{}", show(&o));
    let o = up.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", show(&o));
    if let Some((mut c, mut out)) = end {
        use std::io::Read;
        let mut text = String::new();
        out.read_to_string(&mut text).unwrap();
        assert!(c.wait().unwrap().success(), "{text}");
        let v: Value = serde_json::from_str(text.trim()).unwrap();
        assert_eq!(v["summary"]["outcome"], "interrupted", "{v}");
        assert_eq!(v["summary"]["group"], g.as_str(), "{v}");
        let names: Vec<&str> = v["events"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|e| e["event"].as_str())
            .collect();
        for want in ["run_ended", "node_ended", "bridge_stopped"] {
            assert!(names.contains(&want), "no {want} in {names:?}");
        }
    }
}

#[test]
fn with_auth_only_a_listed_user_reaches_the_bridge() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("zenoh-auth");
    let ep = endpoint(3);
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let pw = file("stage.pw", "stage-secret\n");
    let users = file("users", "stage:stage-secret\nlab:lab-secret\n");
    let lab = file("lab.pw", "lab-secret\n");
    let bad = file("bad.pw", "guess\n");
    let out = dir.path().join("run");
    let up = spawn_up(
        &config(
            dir.path(),
            &ep,
            &format!("auth = {{ user = \"stage\", password_file = \"{pw}\", dictionary_file = \"{users}\" }}"),
        ),
        &out,
        &[format!("group.name={g}"), "group.duration_s=30".into()],
    );
    wait_rows(&out, 300);
    let with = |extra: &[&str]| {
        let mut a = vec!["status", "--remote", ep.as_str(), "--group", g.as_str()];
        a.extend_from_slice(extra);
        run(&a)
    };
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        let o = with(&["--user", "lab", "--password-file", &lab]);
        if String::from_utf8_lossy(&o.stdout).contains(&format!("group {g}")) {
            break;
        }
        assert!(
            Instant::now() < until,
            "a listed user is refused: {}",
            show(&o)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    for extra in [&[][..], &["--user", "lab", "--password-file", &bad][..]] {
        let o = with(extra);
        assert!(!o.status.success(), "{extra:?} got in: {}", show(&o));
    }
    let o = run(&["stop", "--group", &g]);
    assert!(o.status.success(), "{}", show(&o));
    let o = up.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", show(&o));
}
