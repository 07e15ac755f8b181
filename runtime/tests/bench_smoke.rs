//! The CI smoke bench: `hysteron bench` at one rate for half a second per part (about
//! 10 s in all with a debug build), then the shape of every report it writes — never its
//! numbers (this machine's timing is not a test result; the verdict may pass or fail, the exit
//! code only has to be the verdict's).

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn object<'a>(v: &'a Value, key: &str, what: &str) -> &'a serde_json::Map<String, Value> {
    v.get(key)
        .and_then(|x| x.as_object())
        .unwrap_or_else(|| panic!("{what}: `{key}` is not an object in {v}"))
}

fn array<'a>(v: &'a Value, key: &str) -> &'a Vec<Value> {
    v.get(key)
        .and_then(|x| x.as_array())
        .unwrap_or_else(|| panic!("`{key}` is not an array"))
}

fn numbers(v: &Value, keys: &[&str], what: &str) {
    for k in keys {
        let x = v
            .get(*k)
            .unwrap_or_else(|| panic!("{what}: missing `{k}` in {v}"));
        assert!(x.is_number(), "{what}: `{k}` is not a number: {x}");
    }
}

fn check_hgrm(path: &Path) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(
        text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)\n\n"),
        "{}: header",
        path.display()
    );
    let footer: Vec<&str> = text.lines().rev().take(3).collect();
    assert!(footer[0].starts_with("#[Buckets = "), "{}", path.display());
    assert!(footer[1].starts_with("#[Max     = "), "{}", path.display());
    assert!(footer[2].starts_with("#[Mean    = "), "{}", path.display());
}

fn check_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 1000, "{}: too small", path.display());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
}

#[test]
fn smoke_bench_writes_every_report_in_its_documented_shape() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let output = Command::new(env!("CARGO_BIN_EXE_hysteron"))
        .args([
            "bench",
            "--rate",
            "1000",
            "--duration",
            "0.5",
            "--compute-samples",
            "100",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("running hysteron bench");
    let stderr = String::from_utf8_lossy(&output.stderr);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let code = output.status.code();
    assert!(
        code == Some(0) || code == Some(1),
        "exit {code:?} (0 = pass, 1 = verdict failed)\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );

    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();

    let compute = array(&json, "compute_us");
    assert!(compute.len() >= 8, "eight variants and the configured one");
    for c in compute {
        for k in ["name", "quadrature", "kernel", "inverse"] {
            assert!(
                c.get(k).is_some_and(|v| v.is_string()),
                "compute `{k}` in {c}"
            );
        }
        numbers(c, &["p50", "p99", "p999", "max", "n"], "compute_us[]");
    }
    for q in ["8x8", "32x32"] {
        for kernel in ["relaxation_free", "thermal"] {
            assert!(
                compute
                    .iter()
                    .any(|c| c["quadrature"] == q && c["kernel"] == kernel),
                "a {q} {kernel} variant"
            );
        }
    }
    assert!(compute.iter().any(|c| c["inverse"] == "step"));
    assert!(compute.iter().any(|c| c["inverse"] == "exact"));
    for c in compute {
        numbers(c, &["machine_floor_p999"], "compute_us[]");
        assert!(
            c["machine_floor_p999"].as_f64() >= c["p50"].as_f64(),
            "the floor is at least the step: {c}"
        );
    }

    let stalls = object(&json, "machine_stalls", "root");
    let stalls = Value::Object(stalls.clone());
    numbers(
        &stalls,
        &["spun_s", "reads", "read_ns", "gap_floor_us"],
        "machine_stalls",
    );
    assert!(stalls["spun_s"].as_f64().unwrap() >= 0.5, "{stalls}");
    numbers(
        &stalls["gaps_us"],
        &["p50", "p99", "max", "n"],
        "machine_stalls.gaps_us",
    );
    let above = array(&stalls, "above");
    assert_eq!(above.len(), 8, "1, 2, 5, 10, 20, 50, 100 µs and 1 ms");
    for a in above {
        numbers(a, &["above_us", "count", "per_s"], "machine_stalls.above[]");
    }
    assert!(
        above
            .windows(2)
            .all(|w| w[0]["count"].as_u64() >= w[1]["count"].as_u64()),
        "counts do not increase with the threshold: {stalls}"
    );

    let plant_steps = array(&json, "plant_step");
    assert_eq!(plant_steps.len(), 1, "one plant step row per rate");
    numbers(&plant_steps[0], &["rate_hz", "budget_us"], "plant_step[]");
    numbers(
        &plant_steps[0]["step_us"],
        &["p50", "p99", "p999", "max"],
        "plant_step[].step_us",
    );

    let loops = array(&json, "loop");
    assert_eq!(
        loops.len(),
        1,
        "one loop per rate; stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    let l = &loops[0];
    numbers(
        l,
        &["rate_hz", "period_us", "cycles", "misses", "miss_rate"],
        "loop[]",
    );
    numbers(
        &Value::Object(object(l, "latency_us", "loop[]").clone()),
        &["p50", "p99", "p999", "p9999", "max"],
        "loop[].latency_us",
    );
    numbers(
        &Value::Object(object(l, "jitter_us", "loop[]").clone()),
        &["p50", "p99", "p999", "max"],
        "loop[].jitter_us",
    );
    assert_eq!(l["rate_hz"], 1000.0);
    assert!(l["cycles"].as_u64().unwrap() > 0);

    let timers = array(&json, "baseline_timer");
    assert_eq!(timers.len(), 1);
    numbers(
        &timers[0],
        &["rate_hz", "overruns", "overrun_rate"],
        "baseline_timer[]",
    );
    numbers(
        &timers[0]["wake_latency_us"],
        &["p50", "p99", "p999", "p9999", "max"],
        "baseline_timer[].wake_latency_us",
    );

    let ipc = object(&json, "baseline_ipc_us", "root");
    for k in ["event_one_way", "poll_one_way"] {
        numbers(&ipc[k], &["p50", "p99", "p999", "max"], k);
    }

    let cpu = object(&json, "cpu_percent", "root");
    for node in ["plant", "controller"] {
        assert!(
            cpu.get(node).is_some_and(|v| v.is_number()),
            "cpu_percent.{node} in {cpu:?}"
        );
    }

    let verdict = array(&json, "verdict");
    assert_eq!(verdict.len(), 1);
    assert!(verdict[0]["pass"].is_boolean());
    assert!(verdict[0]["reason"].as_str().is_some_and(|r| !r.is_empty()));
    numbers(&verdict[0], &["rate_hz"], "verdict[]");
    let pass = verdict[0]["pass"].as_bool().unwrap();
    assert_eq!(
        code,
        Some(if pass { 0 } else { 1 }),
        "exit code follows the verdict"
    );

    let machine = object(&json, "machine", "root");
    assert!(machine["cores"].is_number());
    assert!(machine["kernel"].is_string());
    assert!(machine["sched_fifo"].is_boolean());
    assert!(machine["mlockall"].is_boolean());

    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    for section in [
        "## Verdict",
        "## Compute",
        "## Machine stalls (oslat-style)",
        "## Plant",
        "## Loop",
        "## Baseline: absolute-deadline timer",
        "## Baseline: raw iceoryx2",
    ] {
        assert!(md.contains(section), "bench.md lacks {section}");
    }
    assert!(
        md.contains("| machine floor p99.9 |"),
        "bench.md's compute table lacks the machine floor column"
    );
    for png in [
        "histogram-1000hz.png",
        "percentiles-1000hz.png",
        "histogram-compute.png",
        "percentiles-compute.png",
    ] {
        check_png(&out.join(png));
        assert!(md.contains(png), "bench.md does not show {png}");
    }

    let hgrm: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "hgrm"))
        .collect();
    // compute variants + loop latency and jitter + timer + ipc one-way and round trip.
    assert!(
        hgrm.len() >= compute.len() + 3 + 4,
        "{} .hgrm files",
        hgrm.len()
    );
    for h in &hgrm {
        check_hgrm(h);
    }
}

#[test]
fn a_bad_rate_is_refused_with_exit_code_2() {
    let output = Command::new(env!("CARGO_BIN_EXE_hysteron"))
        .args(["bench", "--rate=0", "--out"])
        .arg(std::env::temp_dir().join(format!("bench-bad-{}", std::process::id())))
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("--rate"));
}
