//! The in-process loop built from the nodes' period state machines: deterministic, the
//! estimator's versions applied at their named sample boundary through the controller's
//! pending queue, and (run with `--ignored`, needs `target/release/hysteron`) equal, for every
//! `configs/*.toml`, to the trace of the real lockstep processes.

use hysteron_base::samples::{parameter_flags, sensor_flags, trace_flags, TraceRow};
use hysteron_config::{Input, RunConfig};
use hysteron_nodes::estimator::{EstimatorPeriod, RESTART_WARMUP_S};
use hysteron_nodes::inprocess::Lockstep;
use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn config(name: &str, sets: &[&str]) -> RunConfig {
    let path = root().join("configs").join(format!("{name}.toml"));
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    hysteron_config::load(&Input::File(path), &sets)
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .config
}

/// Bits of `x`, every NaN as one (the CSV writes them all as `NaN`).
fn bits(x: f64) -> u64 {
    if x.is_nan() {
        f64::NAN.to_bits()
    } else {
        x.to_bits()
    }
}

/// The values a lockstep `trace.csv` keeps (every column but the wall-clock ones).
fn values(r: &TraceRow) -> (u64, [u64; 9], u32, u64, u32) {
    let f = [r.t, r.r, r.ym, r.y, r.ydot, r.u_d, r.v, r.u, r.sigma].map(bits);
    (r.seq, f, r.controller_id, r.parameter_version, r.flags)
}

#[test]
fn two_in_process_runs_are_bit_identical() {
    let cfg = config("default", &["group.mode=lockstep", "group.duration_s=2"]);
    let a = Lockstep::from_config(&cfg).unwrap().run().unwrap();
    let b = Lockstep::from_config(&cfg).unwrap().run().unwrap();
    assert_eq!(a.len() as u64, cfg.group.cycles());
    assert!(a.iter().map(values).eq(b.iter().map(values)));
    assert_ne!(a.last().unwrap().flags & trace_flags::LAST, 0);
}

#[test]
fn estimator_versions_take_effect_at_their_sample_boundary() {
    let cfg = config(
        "l1_estimator",
        &["group.mode=lockstep", "group.duration_s=1"],
    );
    let mut g = Lockstep::from_config(&cfg).unwrap();
    let mut published = vec![];
    let mut rows = vec![];
    while !g.done() {
        let x = g.period().unwrap();
        let u = x.update.expect("in lockstep every sample is answered");
        assert_eq!(u.source_seq, x.sample.seq);
        if u.len > 0 {
            published.push((u.version, u.effective_seq));
        }
        rows.push(x.row);
    }
    assert!(published.len() > 10, "{} versions", published.len());
    for &(version, at) in &published {
        let Some(row) = rows.get(at as usize) else {
            continue; // due after the run
        };
        assert_eq!(row.parameter_version, version, "version {version} at {at}");
        assert_ne!(row.flags & trace_flags::PARAMETERS_APPLIED, 0);
        assert!(rows[at as usize - 1].parameter_version < version);
    }
    let c = g.controller.report();
    assert_eq!(
        c.parameter_updates_rejected + c.parameter_updates_dropped,
        0
    );
    assert_eq!(c.parameter_version, published.last().unwrap().0);
}

#[test]
fn a_restarted_estimator_warms_up_and_continues_the_versions_in_use() {
    let cfg = config(
        "l1_estimator",
        &["group.mode=lockstep", "group.duration_s=1"],
    );
    let mut g = Lockstep::from_config(&cfg).unwrap();
    let mut samples = vec![];
    while !g.done() {
        samples.push(g.period().unwrap().sample);
    }
    // A second instance, in realtime, taking over at sample 500.
    let rt = config(
        "l1_estimator",
        &["group.mode=realtime", "group.duration_s=1"],
    );
    let mut e = EstimatorPeriod::new(&rt, 2).unwrap();
    let in_use = samples[500].parameter_version;
    assert!(in_use > 0);
    let interval = {
        let c = rt.estimator.as_ref().unwrap();
        c.publish_every as u64 * c.every_n as u64
    };
    let mut beats = vec![];
    for s in &samples[500..samples.len() - 1] {
        assert_eq!(s.flags & sensor_flags::LAST, 0);
        // warming up: no coefficients are published; realtime sends only the heartbeat, an
        // acknowledgement every publishing interval, so the watchdog can judge this instance
        if let Some(u) = e.on_sample(s).unwrap() {
            assert_eq!(
                (u.flags, u.len, u.source_seq),
                (parameter_flags::ACK_ONLY, 0, s.seq),
                "sample {}",
                s.seq
            );
            beats.push(s.seq);
        }
    }
    assert_eq!(beats.first(), Some(&500), "a heartbeat at once");
    assert!(
        beats.windows(2).all(|w| w[1] - w[0] == interval),
        "{beats:?}"
    );
    assert_eq!(beats.len() as u64, 499u64.div_ceil(interval));
    let last = e
        .on_sample(samples.last().unwrap())
        .unwrap()
        .copied()
        .unwrap();
    assert_eq!(
        last.flags,
        parameter_flags::ACK_ONLY,
        "the last sample is answered"
    );
    assert!(e.done());
    let r = e.report();
    assert_eq!(
        r.resumed_after_version,
        samples.last().unwrap().parameter_version
    );
    assert!(r.resumed_after_version >= in_use);
    assert_eq!(r.warmup_samples, (RESTART_WARMUP_S * 1000.0).ceil() as u64);
    assert_eq!(
        (r.samples, r.samples_missed, r.updates_published),
        (500, 0, 0)
    );
}

#[test]
fn injected_estimator_faults_publish_fresh_versions_and_keep_the_numbering_monotonic() {
    use hysteron_nodes::estimator::fault::{EstimatorFault, FLOOD_PER_SAMPLE};
    let cfg = config(
        "l1_estimator",
        &["group.mode=realtime", "group.duration_s=1"],
    );
    let mut g = Lockstep::from_config(&config(
        "l1_estimator",
        &["group.mode=lockstep", "group.duration_s=1"],
    ))
    .unwrap();
    let mut samples = vec![];
    while !g.done() {
        samples.push(g.period().unwrap().sample);
    }
    let f = EstimatorFault::decode("flood:100:105,bad_coefficients:200:204").unwrap();
    let mut e = EstimatorPeriod::new(&cfg, 1).unwrap().with_fault(Some(f));
    let mut versions = vec![];
    let (mut flood, mut bad) = (0, 0);
    for s in &samples {
        if let Some(u) = e.on_sample(s).unwrap() {
            if u.flags & parameter_flags::ACK_ONLY == 0 {
                versions.push(u.version);
            }
        }
        while let Some(u) = e.injected() {
            assert_eq!(u.flags, 0);
            assert_eq!(u.source_seq, s.seq);
            assert_eq!(u.effective_seq, s.seq + 2);
            versions.push(u.version);
            match s.seq {
                100..105 => {
                    assert!(u
                        .coefficients()
                        .is_some_and(|c| c.iter().all(|&x| x >= 0.0)));
                    flood += 1;
                }
                200..204 => bad += 1,
                k => panic!("an injected update at {k}"),
            }
        }
    }
    assert_eq!((flood, bad), (5 * FLOOD_PER_SAMPLE, 4));
    assert!(
        versions.windows(2).all(|w| w[1] == w[0] + 1),
        "one numbering, no gap, no repeat"
    );
    assert_eq!(e.report().updates_injected, (flood + bad) as u64);
}

/// `cargo test --release -p hysteron-nodes --test inprocess -- --ignored` after building the
/// binary (`HYSTERON` names another one).
#[test]
#[ignore = "runs the hysteron binary"]
fn in_process_rows_equal_the_lockstep_processes_trace() {
    let mut names: Vec<String> = std::fs::read_dir(root().join("configs"))
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "toml").then(|| p.file_stem().unwrap().to_string_lossy().into())
        })
        .collect();
    names.sort();
    for name in &names {
        equal_to_processes(name);
    }
}

fn equal_to_processes(name: &str) {
    let bin = std::env::var("HYSTERON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root().join("target/release/hysteron"));
    let out = std::env::temp_dir().join(format!("hysteron-{name}-{}", std::process::id()));
    let sets = ["group.mode=lockstep", "group.duration_s=2"];
    let mut cmd = std::process::Command::new(&bin);
    cmd.arg("up")
        .arg(root().join(format!("configs/{name}.toml")));
    for s in sets.iter().chain(&["record.plots=false"]) {
        cmd.args(["--set", s]);
    }
    let group = format!("group.name=inproc-{name}-{}", std::process::id());
    let status = cmd.args(["--set", &group]).arg("--out").arg(&out).status();
    assert!(status.unwrap().success(), "{} up failed", bin.display());
    let text = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    let rows = Lockstep::from_config(&config(name, &sets))
        .unwrap()
        .run()
        .unwrap();
    let lines: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(lines.len(), rows.len());
    for (line, r) in lines.iter().zip(&rows) {
        let c: Vec<&str> = line.split(',').collect();
        let f = |i: usize| bits(c[i].parse::<f64>().unwrap());
        let ours = values(r);
        let theirs = (
            c[0].parse().unwrap(),
            [f(1), f(2), f(3), f(4), f(5), f(6), f(7), f(8), f(9)],
            c[10].parse().unwrap(),
            c[16].parse().unwrap(),
            c[17].parse().unwrap(),
        );
        assert_eq!(ours, theirs, "{name}: row {line}");
    }
}
