//! Live controller swaps as real processes: `hysteron up` with `hysteron swap` or
//! `[[swap]]`. Each test has its own group name. The tests that start a group take a lock so
//! they do not share the two cores with each other — a lockstep group runs flat out at
//! SCHED_FIFO on the same cores (the deadline checks compare with the plant's own timer in the
//! same run, never with a fixed time).

mod common;
use common::{group, hysteron, show, stalls_in, summary, tempdir, trace_rows, wait_rows};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::Duration;

static REALTIME: Mutex<()> = Mutex::new(());

fn realtime_lock() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The default config (or `base`) with `extra` TOML appended, written to `dir/name.toml`.
fn config(dir: &Path, name: &str, base: Option<&str>, extra: &str) -> PathBuf {
    let text = match base {
        Some(p) => {
            std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p))
                .unwrap()
        }
        None => runtime::config::DEFAULT_CONFIG.to_string(),
    };
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

fn up_cmd(cfg: &Path, out: &Path, sets: &[String]) -> Command {
    let mut c = hysteron();
    c.arg("up").arg(cfg).arg("--out").arg(out);
    for s in sets {
        c.arg("--set").arg(s);
    }
    c
}

fn spawn_up(cfg: &Path, out: &Path, sets: &[String]) -> Child {
    up_cmd(cfg, out, sets)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hysteron up")
}

fn finish(child: Child) -> Output {
    let o = child.wait_with_output().expect("wait for up");
    assert!(o.status.success(), "{}", show(&o));
    o
}

fn swap(group: &str, args: &[&str]) -> (Output, Value) {
    let mut c = hysteron();
    c.arg("swap").arg("--group").arg(group).arg("--json");
    c.args(args);
    let o = c.output().expect("run hysteron swap");
    let v = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
    (o, v)
}

struct Row {
    seq: u64,
    y: f64,
    ym: f64,
    v: f64,
    cid: u32,
    missed: bool,
    safe: bool,
    flags: u32,
    wake_late_us: f64,
}

fn trace(out: &Path) -> Vec<Row> {
    trace_rows(out)
        .iter()
        .map(|r| Row {
            seq: r.parse("seq"),
            y: r.num("y"),
            ym: r.num("ym"),
            v: r.num("v"),
            cid: r.parse("controller_id"),
            missed: r.flag("missed"),
            safe: r.flag("safe_state"),
            flags: r.parse("flags"),
            wake_late_us: r.num("wake_late_us"),
        })
        .collect()
}

fn assert_contiguous(rows: &[Row], cycles: u64) {
    assert_eq!(rows.len() as u64, cycles, "one row per period");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.seq, i as u64, "trace has a gap at row {i}");
    }
}

/// Asserts that the `swaps` cost the loop no misses beyond what this machine costs it
/// elsewhere in the same run.
///
/// Misses the plant's timer does not explain are stalls of the controller's core
/// ([`common::core_stalls`]). Over 30 runs of the NaN test they took 0.4 % of the periods,
/// spread evenly over the run, and one landed within the 100 periods around the switch in
/// about one run in eight: "none there" cannot be asked of one run. What is asked: the stalls
/// around the switches are no more than a binomial draw of the run's stalls puts there (tail
/// ≥ 1e-4). A swap that takes the core in its window (the candidate's start-up, a rollback's
/// exit) more than twice fails this; two stalls there when the run had none elsewhere pass
/// (tail 1e-3 at 3000 periods).
fn assert_no_misses_from_the_swaps(swaps: &[Value], rows: &[Row]) {
    let plain: Vec<_> = rows
        .iter()
        .map(|r| (r.seq, r.missed, r.wake_late_us))
        .collect();
    let around = runtime::swap::record::AROUND;
    let s = stalls_in(&plain, |k| {
        swaps
            .iter()
            .filter_map(|w| w["at_seq"].as_u64())
            .any(|at| k + around >= at && k < at + around)
    });
    assert!(
        s.tail >= 1e-4,
        "{} of the run's {} stalls without a timer overrun fall within ±{around} periods of a \
         switch (binomial tail {:.1e}); stalls (first, last seq): {:?}; {swaps:?}",
        s.near,
        s.stalls.len(),
        s.tail,
        s.stalls
    );
}

/// [`assert_no_misses_from_the_swaps`] for a run's one swap.
fn assert_no_misses_from_the_swap(sw: &Value, rows: &[Row]) {
    assert_no_misses_from_the_swaps(std::slice::from_ref(sw), rows);
}

/// 3000 on-time periods with a swap at 1000 and a stall of the controller's core (missed, the
/// plant's timer on time) starting at each of `stalls`.
fn stalled_run(stalls: &[u64]) -> (Value, Vec<Row>) {
    let rows = (0..3000)
        .map(|seq| Row {
            seq,
            y: 0.0,
            ym: 0.0,
            v: 0.0,
            cid: 1,
            missed: stalls.iter().any(|&s| (s..s + 4).contains(&seq)),
            safe: false,
            flags: 0,
            wake_late_us: 20.0,
        })
        .collect();
    (serde_json::json!({ "at_seq": 1000 }), rows)
}

#[test]
fn the_swap_miss_check_allows_the_machine_its_stalls() {
    let (sw, rows) = stalled_run(&[400, 990, 2200]);
    assert_no_misses_from_the_swap(&sw, &rows);
    let (sw, rows) = stalled_run(&[960, 1020]);
    assert_no_misses_from_the_swap(&sw, &rows);
}

#[test]
#[should_panic(expected = "3 of the run's 3 stalls")]
fn the_swap_miss_check_fails_a_swap_that_takes_the_core() {
    let (sw, rows) = stalled_run(&[960, 990, 1020]);
    assert_no_misses_from_the_swap(&sw, &rows);
}

const SWITCH: u32 = runtime::swap::trace_bits::SWITCH;
const FALLBACK: u32 = runtime::swap::trace_bits::FALLBACK;
const INVALID: u32 = runtime::samples::trace_flags::INVALID_COMMAND;

#[test]
fn same_kind_l1_swap_at_1khz_is_bumpless_and_continuous() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("l1l1");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = dir.path().join("run");
    let up = spawn_up(
        &cfg,
        &out,
        &[format!("group.name={g}"), "group.duration_s=4".into()],
    );
    wait_rows(&out, 1000);
    let (o, rec) = swap(&g, &["--controller", "l1"]);
    assert!(o.status.success(), "{}", show(&o));
    assert_eq!(rec["outcome"], "confirmed");
    finish(up);

    let s = summary(&out);
    let sw = &s["swaps"][0];
    assert_eq!(s["swaps"].as_array().unwrap().len(), 1);
    assert_eq!(sw["outcome"], "confirmed");
    assert_eq!(sw["same_kind"], true);
    assert_eq!(sw["handover"], "import");
    assert_eq!(sw["trigger"], "live");
    // Bumpless: the old controller computed the same period; the new one's command equals it.
    assert!(sw["jump_rel"].as_f64().unwrap() <= 1e-9, "{sw}");
    assert!(
        sw["warm_max_diff"].as_f64().unwrap() <= 1e-9 * 1.8e6,
        "{sw}"
    );
    assert_eq!(s["samples"]["lost"], 0);

    // Continuous trace: every period, the old instance up to the switch, the new one after.
    let rows = trace(&out);
    assert_contiguous(&rows, 4000);
    assert_no_misses_from_the_swap(sw, &rows);
    let at = sw["at_seq"].as_u64().unwrap();
    let (from, to) = (
        sw["from_id"].as_u64().unwrap() as u32,
        sw["to_id"].as_u64().unwrap() as u32,
    );
    assert_eq!((from, to), (1, 2));
    for r in rows.iter().filter(|r| !r.missed) {
        let want = if r.seq < at { from } else { to };
        assert_eq!(r.cid, want, "row {} driven by {}", r.seq, r.cid);
    }
    assert_ne!(
        rows[at as usize].flags & SWITCH,
        0,
        "the switch row is marked"
    );
    // The applied field is what the old controller computed for the same period (jump 0
    // above); no period around the switch lacks one.
    assert!(rows[at as usize - 50..at as usize + 50]
        .iter()
        .all(|r| r.v.is_finite()));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Swaps") && md.contains("confirmed"), "{md}");
}

#[test]
fn same_kind_swap_reproduces_the_running_controller_while_the_estimator_publishes_every_sample() {
    // Every sample a new coefficient version, each in effect 5 samples later: at the export
    // the running controller holds about five updates not in effect yet, and the candidate's
    // start (mlockall, real-time set-up: far more than 8 periods) leaves it tens of updates to
    // drain at once. Both must apply the same versions at the same boundaries, or the commands
    // differ from the first sample after the import (CI once: 1.9e-7 relative). Before the fix
    // the candidate's queue kept the oldest 8 of that backlog and dropped the updates still to
    // come, and took parameter version 0 from the import.
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("l1est");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = dir.path().join("run");
    let up = spawn_up(
        &cfg,
        &out,
        &[
            format!("group.name={g}"),
            "group.duration_s=3".into(),
            "estimator.publish_every=1".into(),
            "estimator.apply_delay=5".into(),
        ],
    );
    wait_rows(&out, 500);
    let (o, rec) = swap(&g, &["--controller", "l1"]);
    assert!(o.status.success(), "{}", show(&o));
    assert_eq!(rec["outcome"], "confirmed");
    finish(up);

    let s = summary(&out);
    let sw = &s["swaps"][0];
    assert_eq!(sw["handover"], "import");
    assert!(sw["jump_rel"].as_f64().unwrap() <= 1e-9, "{sw}");
    assert!(
        sw["warm_max_diff"].as_f64().unwrap() <= 1e-9 * 1.8e6,
        "{sw}"
    );
    // The estimator did publish across the handover (else this tests nothing) …
    let begin = sw["begin_seq"].as_u64().unwrap();
    let params = std::fs::read_to_string(out.join("parameters.csv")).unwrap();
    let published_near = params
        .lines()
        .skip(1)
        .filter_map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c.get(4) == Some(&"0")).then(|| c[2].parse::<u64>().unwrap())
        })
        .filter(|&src| src + 20 >= begin && src <= begin + 20)
        .count();
    assert!(
        published_near >= 20,
        "{published_near} versions within ±20 samples of BEGIN"
    );
    // … and the new controller applied versions of its own and dropped none.
    let node: Value = serde_json::from_str(
        &std::fs::read_to_string(
            out.join("nodes")
                .join(format!("controller-{}.json", sw["to_id"].as_u64().unwrap())),
        )
        .unwrap(),
    )
    .unwrap();
    let counters = &node["counters"];
    assert!(
        counters["parameter_updates_applied"].as_u64().unwrap() > 100,
        "{node}"
    );
    assert_eq!(counters["parameter_updates_dropped"], 0, "{node}");
}

#[test]
fn cross_kind_mrac_to_l1_warms_up_in_shadow() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("mrac-l1");
    // A second of shadow on this VM: in six runs the candidate missed 0 to 2 deadlines the
    // old controller met, in the period after a host stall (the old one, a priority higher,
    // resumes first), twice in a row once; 3 in a row abandon it under the default
    // `max_misses`. The abandon rule has tests of its own; this one is about the warm-up.
    let cfg = config(
        dir.path(),
        "cfg",
        Some("configs/l1_vs_mrac.toml"),
        "[[swap]]\nat_s = 1.5\ncontroller = \"l1\"\nshadow_periods = 1000\nmax_misses = 10\n",
    );
    let out = dir.path().join("run");
    let o = up_cmd(
        &cfg,
        &out,
        &[
            format!("group.name={g}"),
            "group.duration_s=6".into(),
            "controller.kind=mrac".into(),
        ],
    )
    .output()
    .unwrap();
    assert!(o.status.success(), "{}", show(&o));
    let s = summary(&out);
    let sw = &s["swaps"][0];
    assert_eq!(sw["outcome"], "confirmed", "{sw}");
    assert_eq!(
        (sw["from"].as_str(), sw["to"].as_str()),
        (Some("mrac"), Some("l1"))
    );
    assert_eq!(sw["handover"], "shadow");
    assert_eq!(sw["trigger"], "scheduled");
    let (begin, at) = (
        sw["begin_seq"].as_u64().unwrap(),
        sw["at_seq"].as_u64().unwrap(),
    );
    assert!(
        begin >= 1500,
        "a scheduled swap never begins before its at_s: {sw}"
    );
    assert!(
        at >= begin + 1000,
        "the warm-up lasts the shadow periods: {sw}"
    );
    // Bounded jump: reported, finite, within the actuator's range.
    let jump = sw["jump"].as_f64().unwrap();
    assert!(jump.is_finite() && jump <= 2.0 * 1.8e6, "{sw}");

    let rows = trace(&out);
    assert_contiguous(&rows, 6000);
    assert_no_misses_from_the_swap(sw, &rows);
    assert!(
        rows.iter().all(|r| !r.safe || r.missed),
        "no safe state from the swap"
    );
    // Tracking recovers: the candidate ran its predictor, filter and inverse-filter model on
    // the applied field in shadow (ControlLaw::track), so right after the switch it tracks
    // about as well as L1 that drove from t = 0 (same config, same windows). Judged in
    // lockstep, the same loop every time: in realtime a stall of this VM's host holds the
    // field for ms and then ramps it to zero, and on this unstable plant the transient that
    // follows moved either run's error by up to 30× from one run to the next.
    let lockstep = |name: &str, cfg: &Path, kind: &str| {
        let out = dir.path().join(name);
        let o = up_cmd(
            cfg,
            &out,
            &[
                format!("group.name={g}-{name}"),
                "group.duration_s=6".into(),
                "group.mode=lockstep".into(),
                format!("controller.kind={kind}"),
            ],
        )
        .output()
        .unwrap();
        assert!(o.status.success(), "{}", show(&o));
        (summary(&out), trace(&out))
    };
    let (s, swapped) = lockstep("swapped", &cfg, "mrac");
    assert_eq!(s["swaps"][0]["outcome"], "confirmed", "{s}");
    let switch = s["swaps"][0]["at_seq"].as_u64().unwrap() as usize;
    let plain_cfg = config(dir.path(), "plain", Some("configs/l1_vs_mrac.toml"), "");
    let (_, plain) = lockstep("plain", &plain_cfg, "l1");
    let rms = |rows: &[Row], a: usize, b: usize| {
        let e = &rows[a..b];
        (e.iter().map(|r| (r.y - r.ym).powi(2)).sum::<f64>() / e.len() as f64).sqrt()
    };
    let (first, last) = (
        rms(&swapped, switch, switch + 250),
        rms(&swapped, 5000, 6000),
    );
    let (plain_first, plain_last) = (rms(&plain, switch, switch + 250), rms(&plain, 5000, 6000));
    eprintln!(
        "MRAC -> L1 at seq {switch} (lockstep): RMS(y - ym) first 250 periods {first:.5}, \
         last second {last:.5}; plain L1 {plain_first:.5}, {plain_last:.5}"
    );
    assert!(
        first.is_finite() && first < 5.0 * plain_first.max(1e-3),
        "right after the switch {first}, plain L1 {plain_first}"
    );
    assert!(
        last.is_finite() && last < 3.0 * plain_last.max(1e-3),
        "last second {last}, plain L1 {plain_last}"
    );
    assert!(
        rows[at as usize..].iter().all(|r| r.y.abs() < 10.0),
        "the stage stays bounded"
    );
}

/// Cross-kind from a state the new law disagrees with: the default scenario, MRAC from 1 s, L1
/// again from 5 s. Lockstep makes it the same run every time; without conditioning the field
/// jumped 160 739 V/m (8.9 % of the ±1.8e6 V/m range) at the second switch.
#[test]
fn cross_kind_switch_is_bumpless_from_a_state_the_new_law_disagrees_with() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("bumpless");
    let schedule = "[[swap]]\nat_s = 1.0\ncontroller = \"mrac\"\n\
                    [[swap]]\nat_s = 5.0\ncontroller = \"l1\"\n";
    let run = |name: &str, extra: &str| {
        let cfg = config(dir.path(), name, None, extra);
        let out = dir.path().join(name);
        let o = up_cmd(
            &cfg,
            &out,
            &[
                format!("group.name={g}-{name}"),
                "group.duration_s=7".into(),
                "group.mode=lockstep".into(),
                "record.plots=false".into(),
            ],
        )
        .output()
        .unwrap();
        assert!(o.status.success(), "{}", show(&o));
        out
    };
    let out = run("swaps", schedule);
    let s = summary(&out);
    let rows = trace(&out);
    assert_contiguous(&rows, 7000);
    let one_percent = 0.01 * 1.8e6;
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 2, "{s}");
    for sw in swaps {
        assert_eq!(sw["outcome"], "confirmed", "{sw}");
        assert_eq!(sw["handover"], "shadow", "{sw}");
        // The switch period: the new controller's command against the old one's.
        let jump = sw["jump"].as_f64().unwrap();
        assert!(jump <= one_percent, "jump {jump} V/m at the switch: {sw}");
        // The first command it drives with against the field applied before it.
        let at = sw["at_seq"].as_u64().unwrap() as usize;
        let step = (rows[at].v - rows[at - 1].v).abs();
        assert!(
            step <= one_percent,
            "the field stepped {step} V/m at the switch (seq {at}): {} -> {}",
            rows[at - 1].v,
            rows[at].v
        );
        assert!(rows[at..].iter().all(|r| r.v.is_finite() && !r.safe));
    }
    // It then moves to its own law: in the last second L1 tracks as well as an L1 that drove
    // from the start.
    let rms = |rows: &[Row]| {
        let e = &rows[6000..7000];
        (e.iter().map(|r| (r.y - r.ym).powi(2)).sum::<f64>() / e.len() as f64).sqrt()
    };
    let plain = trace(&run("plain", ""));
    let (last, plain_last) = (rms(&rows), rms(&plain));
    eprintln!(
        "after MRAC -> L1: RMS(y - ym) in the last second {last:.5}, plain L1 {plain_last:.5}"
    );
    assert!(
        last.is_finite() && last < 3.0 * plain_last.max(1e-3),
        "last second {last}, plain L1 {plain_last}"
    );
}

#[test]
fn a_candidate_that_crashes_at_start_is_abandoned_and_the_loop_goes_on() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("crash");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = dir.path().join("run");
    let up = spawn_up(
        &cfg,
        &out,
        &[format!("group.name={g}"), "group.duration_s=4".into()],
    );
    wait_rows(&out, 500);
    let (o, _) = swap(&g, &["--controller", "l1", "--fault", "crash_at_start:0"]);
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("did not start"), "{err}");
    // The group is unharmed: a good swap right after works (the crashed ports were cleaned).
    let (o, rec) = swap(&g, &["--controller", "l1"]);
    assert!(o.status.success(), "{}", show(&o));
    finish(up);

    let s = summary(&out);
    assert_eq!(s["outcome"], "complete");
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 2);
    assert_eq!(swaps[0]["outcome"], "abandoned");
    assert!(swaps[0]["at_seq"].is_null(), "the crashed one never drove");
    assert_eq!(swaps[1]["outcome"], "confirmed");
    let crashed = swaps[0]["to_id"].as_u64().unwrap() as u32;
    let good = rec["to_id"].as_u64().unwrap() as u32;
    let at = swaps[1]["at_seq"].as_u64().unwrap();
    let rows = trace(&out);
    assert_contiguous(&rows, 4000);
    for r in rows.iter().filter(|r| !r.missed) {
        assert_ne!(r.cid, crashed);
        assert_eq!(r.cid, if r.seq < at { 1 } else { good }, "row {}", r.seq);
    }
}

#[test]
fn a_candidate_that_sends_nan_is_rolled_back_in_the_same_period() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("nan");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = dir.path().join("run");
    let up = spawn_up(
        &cfg,
        &out,
        &[format!("group.name={g}"), "group.duration_s=3".into()],
    );
    wait_rows(&out, 500);
    // 10 verification periods, the switch at its 11th command, NaN from its 16th: it drives
    // five periods, then fails.
    let (o, _) = swap(
        &g,
        &[
            "--controller",
            "l1",
            "--verify-periods",
            "10",
            "--confirm-periods",
            "50",
            "--fault",
            "nan:15",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("rolled_back") && err.contains("invalid command"),
        "{err}"
    );
    finish(up);

    let s = summary(&out);
    let sw = &s["swaps"][0];
    assert_eq!(sw["outcome"], "rolled_back", "{sw}");
    assert_eq!(sw["fallbacks"], 1, "{sw}");
    let at = sw["at_seq"].as_u64().unwrap() as usize;
    let rows = trace(&out);
    assert_contiguous(&rows, 3000);
    let nan_at = (at..rows.len())
        .find(|&k| rows[k].flags & FALLBACK != 0)
        .expect("a fallback period");
    // The fault counts the commands the candidate computed. A period the whole loop missed
    // (its core was taken: it took the newest sample when it ran again) is none of them.
    let driven: Vec<&Row> = rows[at..nan_at].iter().filter(|r| !r.missed).collect();
    assert_eq!(driven.len(), 5, "the new controller drove five periods");
    assert!(driven.iter().all(|r| r.cid == 2), "driven by the new one");
    assert_ne!(
        rows[nan_at].flags & INVALID,
        0,
        "the invalid command is recorded"
    );
    assert_eq!(
        rows[nan_at].cid, 1,
        "the old controller's command of the same period applied"
    );
    assert!(rows[nan_at].v.is_finite() && !rows[nan_at].missed);
    for r in rows[nan_at..].iter().filter(|r| !r.missed) {
        assert_eq!(r.cid, 1, "back to the old controller at row {}", r.seq);
    }
    assert_no_misses_from_the_swap(sw, &rows);
}

#[test]
fn a_candidate_that_stalls_is_abandoned_before_it_drives() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("stall");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = dir.path().join("run");
    let up = spawn_up(
        &cfg,
        &out,
        &[format!("group.name={g}"), "group.duration_s=3".into()],
    );
    wait_rows(&out, 500);
    let (o, _) = swap(
        &g,
        &[
            "--controller",
            "mrac",
            "--shadow-periods",
            "100",
            "--max-misses",
            "3",
            "--fault",
            "stall:0",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("missed 3 deadlines"),
        "{}",
        show(&o)
    );
    finish(up);
    let s = summary(&out);
    assert_eq!(s["swaps"][0]["outcome"], "abandoned");
    assert_eq!(s["swaps"][0]["candidate_misses"], 3);
    assert!(trace(&out).iter().filter(|r| !r.missed).all(|r| r.cid == 1));
}

#[test]
fn late_stale_and_duplicate_candidates_are_judged_by_the_plant() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("late");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = dir.path().join("run");
    let up = spawn_up(
        &cfg,
        &out,
        &[format!("group.name={g}"), "group.duration_s=4".into()],
    );
    wait_rows(&out, 500);
    let args = |fault: &'static str| {
        [
            "--controller",
            "l1",
            "--verify-periods",
            "10",
            "--confirm-periods",
            "50",
            "--fault",
            fault,
        ]
    };
    // Late (0.6 period, past the 0.5 command window) and stale commands are misses from the
    // first faulty one on: the candidate is abandoned for its misses, the old controller
    // drives on.
    let mut failed = vec![];
    for fault in ["late:15", "stale_seq:15"] {
        let (o, _) = swap(&g, &args(fault));
        assert_eq!(o.status.code(), Some(1), "{fault}: {}", show(&o));
        failed.push(String::from_utf8_lossy(&o.stderr).into_owned());
    }
    // Each command twice: the plant takes one per period, the swap completes (misses are not
    // this fault's matter: a generous budget for the loaded VM's own).
    let mut dup = args("duplicate:15").to_vec();
    dup.extend(["--max-misses", "20"]);
    let (o, rec) = swap(&g, &dup);
    assert!(o.status.success(), "{}", show(&o));
    finish(up);

    let s = summary(&out);
    assert_eq!(s["outcome"], "complete", "{s}");
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 3, "{s}");
    let rows = trace(&out);
    assert_contiguous(&rows, 4000);
    for (i, (sw, err)) in swaps[..2].iter().zip(&failed).enumerate() {
        assert_eq!(sw["outcome"], "rolled_back", "{sw}");
        assert!(err.contains("missed 3 deadlines"), "{err}");
        // the faulty periods fell back to the old controller's command of the same period
        // (a miss of the loaded VM's own may add one)
        assert!(sw["candidate_misses"].as_u64().unwrap() >= 3, "{sw}");
        assert!(sw["fallbacks"].as_u64().unwrap() >= 3, "{sw}");
        let end = sw["end_seq"].as_u64().unwrap() as usize;
        let back = rows[..=end]
            .iter()
            .rev()
            .take(3)
            .filter(|r| r.flags & FALLBACK != 0 && r.cid == 1)
            .count();
        assert!(
            back >= 2,
            "the last faulty periods were the old controller's: {sw}"
        );
        // and it drives alone again, until the next swap begins (`hysteron swap` returns at
        // the rollback and the next one starts at once)
        let next = swaps[i + 1]["begin_seq"].as_u64().unwrap() as usize;
        for r in rows[end + 1..next.min(end + 200)]
            .iter()
            .filter(|r| !r.missed)
        {
            assert_eq!(r.cid, 1, "row {}", r.seq);
        }
    }
    assert_eq!(swaps[2]["outcome"], "confirmed");
    assert!(
        s["deadline"]["late_commands"].as_u64().unwrap() >= 2 * 3,
        "the plant counted the late and stale commands: {}",
        s["deadline"]
    );
    let dup = rec["to_id"].as_u64().unwrap() as u32;
    let at = swaps[2]["at_seq"].as_u64().unwrap() as usize;
    // its commands drive from the switch on (or, during the confirmation, the old
    // controller's covers a period it missed)
    for r in rows[at..].iter().filter(|r| !r.missed) {
        assert!(
            r.cid == dup || r.flags & FALLBACK != 0,
            "row {} by {}",
            r.seq,
            r.cid
        );
    }
    assert!(
        rows[at..]
            .iter()
            .all(|r| r.v.is_finite() && r.y.abs() < 10.0),
        "the duplicating controller drives a bounded loop"
    );
}

const SCHEDULE: &str = "[[swap]]\nat_s = 0.5\ncontroller = \"l1\"\n\n[[swap]]\nat_s = 1.0\ncontroller = \"mrac\"\nshadow_periods = 100\n\n[[swap]]\nat_s = 1.5\ncontroller = \"l1\"\nshadow_periods = 200\n";

#[test]
fn lockstep_scheduled_swaps_are_deterministic() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let cfg = config(dir.path(), "cfg", None, SCHEDULE);
    let mut traces = Vec::new();
    let mut at = Vec::new();
    for run in ["a", "b"] {
        let out = dir.path().join(run);
        let o = up_cmd(
            &cfg,
            &out,
            &[
                format!("group.name={}", group(&format!("det-{run}"))),
                "group.duration_s=2.5".into(),
                "group.mode=lockstep".into(),
            ],
        )
        .output()
        .unwrap();
        assert!(o.status.success(), "{}", show(&o));
        let s = summary(&out);
        let swaps = s["swaps"].as_array().unwrap();
        assert_eq!(swaps.len(), 3);
        assert!(swaps.iter().all(|w| w["outcome"] == "confirmed"), "{s}");
        assert_eq!(s["deadline"]["misses"], 0);
        at.push(
            swaps
                .iter()
                .map(|w| (w["begin_seq"].clone(), w["at_seq"].clone()))
                .collect::<Vec<_>>(),
        );
        traces.push(std::fs::read(out.join("trace.csv")).unwrap());
        // Each swap is an event of the record, at the plant time of its first driven period.
        let (_, msgs) = hysteron_telemetry::replay::read(&out.join("trace.mcap")).unwrap();
        let events: Vec<Value> = msgs
            .iter()
            .filter(|m| m.topic == "/hysteron/events")
            .map(|m| serde_json::from_slice(&m.data).unwrap())
            .filter(|e: &Value| e["kind"] == "swap")
            .collect();
        assert_eq!(events.len(), 3, "{events:?}");
        for (e, w) in events.iter().zip(swaps) {
            assert_eq!(e["at_seq"], w["at_seq"], "{e}");
            assert_eq!(e["detail"]["outcome"], "confirmed", "{e}");
        }
    }
    assert_eq!(at[0], at[1]);
    // Scheduled swaps begin exactly at their sequence in lockstep.
    assert_eq!(at[0][0].0, 500);
    assert_eq!(at[0][1].0, 1000);
    assert!(
        traces[0] == traces[1],
        "lockstep traces with swaps differ run to run"
    );
}

#[test]
fn lockstep_same_kind_swap_leaves_the_trace_unchanged_but_for_the_controller_id() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let with = config(
        dir.path(),
        "with",
        None,
        "[[swap]]\nat_s = 0.7\ncontroller = \"l1\"\n",
    );
    let without = config(dir.path(), "without", None, "");
    let mut rows = Vec::new();
    for (name, cfg) in [("with", &with), ("without", &without)] {
        let out = dir.path().join(name);
        let o = up_cmd(
            cfg,
            &out,
            &[
                format!("group.name={}", group(&format!("same-{name}"))),
                "group.duration_s=1.5".into(),
                "group.mode=lockstep".into(),
            ],
        )
        .output()
        .unwrap();
        assert!(o.status.success(), "{}", show(&o));
        rows.push(trace(&out));
    }
    let at = summary(&dir.path().join("with"))["swaps"][0]["at_seq"]
        .as_u64()
        .unwrap() as usize;
    assert!(at > 700);
    for (a, b) in rows[0].iter().zip(&rows[1]) {
        assert_eq!(a.v.to_bits(), b.v.to_bits(), "field differs at {}", a.seq);
        assert_eq!(a.y.to_bits(), b.y.to_bits(), "output differs at {}", a.seq);
        assert_eq!(a.ym.to_bits(), b.ym.to_bits());
        assert_eq!(a.cid, if (a.seq as usize) < at { 1 } else { 2 });
    }
}

#[test]
fn invalid_swap_configs_and_requests_are_refused() {
    let dir = tempdir();
    for (extra, key) in [
        ("[[swap]]\ncontroller = \"l1\"\n", "swap[0].at_s"),
        ("[[swap]]\nat_s = 1.0\ncontroller = \"pid\"\n", "swap[0].controller"),
        ("[[swap]]\nat_s = 1.0\ncontroller = \"l1\"\noverrides = [\"plant.substeps=3\"]\n", "swap[0].overrides[0]"),
        ("[[swap]]\nat_s = 1.0\ncontroller = \"mrac\"\nhandover = \"import\"\n", "swap[0].handover"),
        ("[[swap]]\nat_s = 2.0\ncontroller = \"l1\"\n[[swap]]\nat_s = 1.0\ncontroller = \"l1\"\n", "swap[1].at_s"),
        ("[[swap]]\nat_s = 1.0\ncontroller = \"l1\"\nshadow = 3\n", "swap[0].shadow"),
    ] {
        let cfg = config(dir.path(), "bad", None, extra);
        let o = hysteron().arg("check").arg(&cfg).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{extra}: {}", show(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(key), "{extra}: expected {key} in {err}");
    }
    // No such group: exit 3 with a pointer to `hysteron status`.
    let (o, _) = swap(&group("nobody"), &["--controller", "l1"]);
    assert_eq!(o.status.code(), Some(3), "{}", show(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("not running"),
        "{}",
        show(&o)
    );
    let o = hysteron()
        .args(["swap", "--controller", "pid"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", show(&o));
}

/// The live-swap figures: 20 consecutive live L1 → L1 swaps at 1 kHz (handover time, jump,
/// misses around each switch).
/// `cargo test --release -p runtime --test swap -- --ignored twenty --nocapture`
#[test]
#[ignore = "a 16 s measurement; run it by name"]
fn twenty_consecutive_live_swaps_at_1khz() {
    let _rt = realtime_lock();
    let dir = tempdir();
    let g = group("twenty");
    let cfg = config(dir.path(), "cfg", None, "");
    let out = std::env::var_os("HYSTERON_SWAP_OUT")
        .map(PathBuf::from)
        .unwrap_or_else(|| dir.path().join("run"));
    let up = spawn_up(
        &cfg,
        &out,
        &[format!("group.name={g}"), "group.duration_s=16".into()],
    );
    wait_rows(&out, 1000);
    let mut codes = Vec::new();
    for _ in 0..20 {
        let (o, _) = swap(&g, &["--controller", "l1"]);
        codes.push(o.status.code());
        std::thread::sleep(Duration::from_millis(100));
    }
    finish(up);
    let s = summary(&out);
    let swaps = s["swaps"].as_array().unwrap().clone();
    let f = |k: &str| -> Vec<f64> {
        let mut v: Vec<f64> = swaps.iter().filter_map(|w| w[k].as_f64()).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let pct = |v: &[f64], p: f64| v[((p / 100.0) * (v.len() - 1) as f64).round() as usize];
    let sum = |k: &str| {
        swaps
            .iter()
            .map(|w| w[k].as_u64().unwrap_or(0))
            .sum::<u64>()
    };
    let (h, b, st, j, jr) = (
        f("handover_us"),
        f("begin_to_switch_us"),
        f("start_us"),
        f("jump"),
        f("jump_rel"),
    );
    println!("run folder {}", out.display());
    println!(
        "swaps {} confirmed {}",
        swaps.len(),
        swaps.iter().filter(|w| w["outcome"] == "confirmed").count()
    );
    println!(
        "loop misses during handovers (BEGIN..confirmation) {}; within ±50 periods of the switches {} of which the plant's timer explains {}; run total {} in {} periods",
        sum("misses_during"),
        sum("misses_around_switch"),
        sum("timer_misses_around_switch"),
        s["deadline"]["misses"],
        s["cycles"]
    );
    println!("candidate misses {}", sum("candidate_misses"));
    for (name, v) in [
        ("handover_us (request → switch)", &h),
        ("start_us (request → new process ready)", &st),
        ("begin_to_switch_us", &b),
    ] {
        println!(
            "{name}: p50 {:.0} p90 {:.0} p99 {:.0} max {:.0}",
            pct(v, 50.0),
            pct(v, 90.0),
            pct(v, 99.0),
            v[v.len() - 1]
        );
    }
    println!(
        "largest jump {} V/m, largest relative jump {}",
        j[j.len() - 1],
        jr[jr.len() - 1]
    );
    println!(
        "latency µs p50 {} p99 {} max {}; timer wake-up p99 {} max {}",
        s["latency_us"]["sensor_to_command"]["p50"],
        s["latency_us"]["sensor_to_command"]["p99"],
        s["latency_us"]["sensor_to_command"]["max"],
        s["latency_us"]["timer_wake_late"]["p99"],
        s["latency_us"]["timer_wake_late"]["max"]
    );
    assert!(codes.iter().all(|c| *c == Some(0)), "{codes:?}");
    assert_eq!(swaps.len(), 20);
    assert!(jr[jr.len() - 1] <= 1e-9);
    let rows = trace(&out);
    assert_contiguous(&rows, 16_000);
    assert_no_misses_from_the_swaps(&swaps, &rows);
}
