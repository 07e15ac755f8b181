//! A controller in Python (`controller.kind = "external"`, examples/python) as real
//! processes: the generated sample module is current, the example drives the default plant
//! at 200 Hz in lockstep and in realtime, and a live swap goes from L1 to it and back.
//!
//! The set-up makes its own virtual environment (under the target directory) and installs
//! iceoryx2's Python package from the registry into it, once per test binary. Without
//! `python3`, `venv` or the registry the Python tests print why and pass without running:
//! they test the Python side, which such a machine cannot have.

mod common;
use common::{group, hysteron, show, summary, tempdir, trace_rows};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

/// The version of iceoryx2's Python package that speaks to this build's iceoryx2 crate.
const ICEORYX2_PYTHON: &str = "iceoryx2==0.10.0";

static REALTIME: Mutex<()> = Mutex::new(());

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The virtual environment's interpreter, or `None` (with the reason printed) when this
/// machine cannot make one.
fn python() -> Option<PathBuf> {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let r = PYTHON.get_or_init(|| {
        common::python_venv(
            &Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-venv"),
            &[ICEORYX2_PYTHON],
        )
    });
    match r {
        Ok(p) => Some(p.clone()),
        Err(why) => {
            eprintln!("skipping: no Python with iceoryx2 on this machine ({why})");
            None
        }
    }
}

fn controller_command(py: &Path) -> String {
    format!(
        "controller.command=[{:?}, {:?}]",
        py.display().to_string(),
        repo()
            .join("examples/python/pi_controller.py")
            .display()
            .to_string()
    )
}

/// `hysteron up` of the example config with `extra` TOML appended, into `out`.
fn up(py: &Path, out: &Path, extra: &str, sets: &[String]) -> std::process::Output {
    let base = std::fs::read_to_string(repo().join("examples/python/pi_controller.toml")).unwrap();
    let cfg = out.with_extension("toml");
    std::fs::write(&cfg, format!("{base}\n{extra}\n")).unwrap();
    let mut c = hysteron();
    c.arg("up")
        .arg(&cfg)
        .arg("--out")
        .arg(out)
        .arg("--set")
        .arg(controller_command(py));
    for s in sets {
        c.arg("--set").arg(s);
    }
    c.output().expect("run hysteron up")
}

fn controller_report(out: &Path, instance: u32) -> Value {
    let text = std::fs::read_to_string(out.join(format!("nodes/controller-{instance}.json")))
        .expect("controller report");
    serde_json::from_str(&text).unwrap()
}

#[test]
fn the_python_module_in_the_repository_is_the_generated_one() {
    let o = hysteron().args(["schema", "--python"]).output().unwrap();
    assert!(o.status.success(), "{}", show(&o));
    let generated = String::from_utf8(o.stdout).unwrap();
    let kept = std::fs::read_to_string(repo().join("examples/python/hysteron_samples.py")).unwrap();
    assert!(
        kept == generated,
        "examples/python/hysteron_samples.py is stale: a sample changed; regenerate it with \
         `hysteron schema --python --out examples/python/hysteron_samples.py`"
    );
}

#[test]
fn the_python_module_imports_with_the_rust_layouts_and_finds_the_groups() {
    let Some(py) = python() else { return };
    // The import itself asserts every size, alignment and offset against the Rust ones.
    let o = Command::new(&py)
        .current_dir(repo().join("examples/python"))
        .args([
            "-c",
            "import hysteron_samples as h; r, p = h.ipc_location(); print(r); print(p)",
        ])
        .env_remove("HYSTERON_IPC_ROOT")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", show(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let mut lines = text.lines();
    let loc = runtime::transport::root::location();
    if !loc.overridden {
        assert_eq!(
            lines.next(),
            Some(format!("{}/", loc.root.display()).as_str())
        );
        assert_eq!(lines.next(), Some(loc.prefix.as_str()));
    }
}

#[test]
fn python_controller_drives_the_default_plant_in_lockstep() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let out = dir.path().join("lockstep");
    let g = group("py-lockstep");
    let o = up(
        &py,
        &out,
        "",
        &[
            format!("group.name={g}"),
            "group.mode=lockstep".into(),
            "group.duration_s=3".into(),
        ],
    );
    assert!(o.status.success(), "{}", show(&o));
    let rows = trace_rows(&out);
    assert_eq!(rows.len(), 600, "3 s at 200 Hz");
    for r in &rows {
        assert!(!r.flag("missed"), "lockstep waits for every answer");
        assert_eq!(r.parse::<u32>("controller_id"), 1);
        assert!(r.num("v").is_finite());
    }
    // The Python law's own output: ym = r, so the commands came from it, not a default.
    let e: Vec<f64> = rows[300..]
        .iter()
        .map(|r| r.num("y") - r.num("r"))
        .collect();
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    eprintln!("python PI in lockstep: RMS(y - r) over the last 1.5 s {rms:.4}");
    assert!(
        rms < 0.5,
        "the PI with rate feedback holds the unstable plant: {rms}"
    );
    let ext = &controller_report(&out, 1)["counters"]["external"];
    assert_eq!(ext["answered"], 600, "{ext}");
    assert_eq!(ext["unanswered"], 0, "{ext}");
}

#[test]
fn python_controller_drives_the_default_plant_in_realtime_and_its_misses_are_counted() {
    let Some(py) = python() else { return };
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempdir();
    let out = dir.path().join("realtime");
    let g = group("py-realtime");
    let o = up(
        &py,
        &out,
        "",
        &[format!("group.name={g}"), "group.duration_s=3".into()],
    );
    assert!(o.status.success(), "{}", show(&o));
    let rows = trace_rows(&out);
    assert_eq!(rows.len(), 600);
    let missed = rows.iter().filter(|r| r.flag("missed")).count() as u64;
    let s = summary(&out);
    assert_eq!(
        s["deadline"]["misses"].as_u64(),
        Some(missed),
        "the summary counts what the trace shows"
    );
    let driven = rows
        .iter()
        .filter(|r| !r.flag("missed") && r.parse::<u32>("controller_id") == 1)
        .count();
    let ext = &controller_report(&out, 1)["counters"]["external"];
    let latency: Vec<f64> = rows
        .iter()
        .map(|r| r.num("latency_us"))
        .filter(|x| x.is_finite())
        .collect();
    let mut sorted = latency.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "python PI at 200 Hz realtime: {missed} misses of 600, {driven} periods driven by it, \
         latency p50 {:.0} µs, counters {ext}",
        sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN)
    );
    assert!(
        driven as u64 + missed == 600,
        "every period is either the Python law's or a counted miss"
    );
    assert!(
        ext["answered"].as_u64().unwrap() >= driven as u64,
        "an applied command is an answer: {ext}"
    );
}

#[test]
fn a_live_swap_goes_from_l1_to_the_python_controller_and_back() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    // 50 periods of shadow warm-up each (0.25 s at 200 Hz).
    let swaps = "[[swap]]\nat_s = 1.0\ncontroller = \"external\"\nshadow_periods = 50\n\n\
                 [[swap]]\nat_s = 2.0\ncontroller = \"l1\"\nshadow_periods = 50\n";
    for mode in ["lockstep", "realtime"] {
        let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
        let out = dir.path().join(mode);
        let g = group(&format!("py-swap-{mode}"));
        let o = up(
            &py,
            &out,
            swaps,
            &[
                format!("group.name={g}"),
                format!("group.mode={mode}"),
                "group.duration_s=3".into(),
                "controller.kind=l1".into(),
            ],
        );
        assert!(o.status.success(), "{mode}: {}", show(&o));
        let s = summary(&out);
        let sw = s["swaps"].as_array().expect("swaps in summary.json");
        assert_eq!(sw.len(), 2, "{mode}: {sw:?}");
        for (w, (from, to)) in sw.iter().zip([("l1", "external"), ("external", "l1")]) {
            assert_eq!(w["outcome"], "confirmed", "{mode}: {w}");
            assert_eq!(
                (w["from"].as_str(), w["to"].as_str()),
                (Some(from), Some(to))
            );
        }
        let rows = trace_rows(&out);
        let at = |i: usize| sw[i]["at_seq"].as_u64().unwrap() as usize;
        let python_rows = &rows[at(0)..at(1)];
        let by_python = python_rows
            .iter()
            .filter(|r| r.parse::<u32>("controller_id") == 2)
            .count();
        let missed = python_rows.iter().filter(|r| r.flag("missed")).count();
        // A period the candidate answered late, while the old controller still ran, is the
        // old one's (the plant's fallback, flagged), not a miss.
        let fallback = python_rows
            .iter()
            .filter(|r| r.parse::<u32>("flags") & runtime::swap::trace_bits::FALLBACK != 0)
            .count();
        eprintln!(
            "{mode}: L1 -> Python at seq {} (jump {}), Python -> L1 at seq {} (jump {}); \
             {by_python} of {} periods between driven by Python, {missed} missed, {fallback} \
             fallbacks",
            at(0),
            sw[0]["jump"],
            at(1),
            sw[1]["jump"],
            python_rows.len()
        );
        assert_eq!(
            by_python + missed + fallback,
            python_rows.len(),
            "{mode}: between the swaps every period is the Python controller's, a counted \
             miss or a flagged fallback"
        );
        assert!(
            by_python * 2 >= python_rows.len(),
            "{mode}: the Python controller drove between the swaps"
        );
        assert!(
            rows[at(1)..]
                .iter()
                .filter(|r| !r.flag("missed"))
                .all(|r| r.parse::<u32>("controller_id") == 3),
            "{mode}: L1 again after the second swap"
        );
        assert!(
            rows.iter().all(|r| r.num("y").abs() < 10.0),
            "{mode}: bounded"
        );
    }
}
