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

/// One row of a run's trace.csv, its fields looked up by column name: a test names the
/// columns it judges, and a column added to the record never breaks it.
pub struct TraceFields {
    header: std::rc::Rc<[String]>,
    values: Vec<String>,
}

impl TraceFields {
    /// The field as written; panics naming a column the record does not have.
    pub fn text(&self, name: &str) -> &str {
        let i = self
            .header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("trace.csv has no column {name}"));
        &self.values[i]
    }

    /// The field parsed; panics when it does not parse.
    pub fn parse<T: std::str::FromStr>(&self, name: &str) -> T {
        let t = self.text(name);
        t.parse()
            .unwrap_or_else(|_| panic!("trace.csv column {name}: cannot parse {t:?}"))
    }

    /// The field as a number, NaN when it is empty or not one.
    pub fn num(&self, name: &str) -> f64 {
        self.text(name).parse().unwrap_or(f64::NAN)
    }

    /// A 0/1 column.
    pub fn flag(&self, name: &str) -> bool {
        self.text(name) == "1"
    }
}

/// Every row of `out/trace.csv`.
pub fn trace_rows(out: &Path) -> Vec<TraceFields> {
    let text = std::fs::read_to_string(out.join("trace.csv")).expect("trace.csv");
    let mut lines = text.lines();
    let header: std::rc::Rc<[String]> = lines
        .next()
        .expect("header")
        .split(',')
        .map(String::from)
        .collect();
    lines
        .map(|l| TraceFields {
            header: header.clone(),
            values: l.split(',').map(String::from).collect(),
        })
        .collect()
}

/// One parsed trace row: (seq, missed, safe_state, controller_id).
pub fn trace_flags(out: &Path) -> Vec<(u64, bool, bool, u32)> {
    trace_rows(out)
        .iter()
        .map(|r| {
            (
                r.parse("seq"),
                r.flag("missed"),
                r.flag("safe_state"),
                r.parse("controller_id"),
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

/// A virtual environment under the target directory (`CARGO_TARGET_TMPDIR/<name>`) with
/// `packages` installed from the registry; its interpreter, or why this machine cannot make
/// one (no `python3`, no `venv`, no registry).
pub fn python_venv(name: &str, packages: &[&str]) -> Result<PathBuf, String> {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let py = venv.join("bin").join("python");
    let run = |c: &mut Command, what: &str| -> Result<(), String> {
        let o = c.output().map_err(|e| format!("{what}: {e}"))?;
        if o.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{what} failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
    };
    if !py.exists() {
        run(
            Command::new("python3").args(["-m", "venv"]).arg(&venv),
            "python3 -m venv",
        )?;
    }
    run(
        Command::new(&py)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args(packages),
        &format!("pip install {}", packages.join(" ")),
    )?;
    Ok(py)
}

/// Half the command window of the default config (1 kHz, `command_window` 0.5), µs: a plant
/// that woke later than this in a period or the one before explains a miss there.
pub const HALF_WINDOW_US: f64 = 250.0;

/// Stalls of the controller's core in a run: `(first, last)` seq of each run of misses (gaps
/// of at most 3 periods are one stall) that the plant's timer does not explain. `rows` are
/// `(seq, missed, wake_late_us)` in seq order from seq 0; a miss is the timer's when the plant
/// woke more than `half_window_us` late in that period or the one before (as the swap record's
/// `timer_misses_around_switch` counts). The first `START_PERIODS`, before the controller's
/// first answer, are left out.
///
/// Why a run of misses and not each miss: on this VM the host leaves the controller's vCPU
/// unscheduled for 2 to 100 ms about once a second (`perf sched` shows the core idle while
/// the woken controller waits), so misses come in bursts and one burst is one event.
pub fn core_stalls(rows: &[(u64, bool, f64)], half_window_us: f64) -> Vec<(u64, u64)> {
    const SAME_STALL: u64 = 3;
    let late = |k: usize| rows[k].2 > half_window_us;
    let mut stalls: Vec<(u64, u64)> = Vec::new();
    for (k, &(seq, missed, _)) in rows.iter().enumerate() {
        if !missed || seq < START_PERIODS || late(k) || (k > 0 && late(k - 1)) {
            continue;
        }
        match stalls.last_mut() {
            Some(last) if seq - last.1 <= SAME_STALL => last.1 = seq,
            _ => stalls.push((seq, seq)),
        }
    }
    stalls
}

/// Periods at a run's start that [`core_stalls`] leaves out: the loop's first periods miss
/// in most runs, before the controller has answered once.
pub const START_PERIODS: u64 = 10;

/// How a run's stalls of the controller's core ([`core_stalls`], default config) fall in a
/// stretch of it.
#[derive(Debug)]
pub struct StallsIn {
    /// Stalls with a period in the stretch.
    pub near: usize,
    /// All the run's stalls, `(first, last)` seq.
    pub stalls: Vec<(u64, u64)>,
    /// P(`near` or more in the stretch), were the stalls spread by chance.
    pub tail: f64,
}

/// [`StallsIn`] for the periods `in_stretch` says are in it. `rows` as for [`core_stalls`].
pub fn stalls_in(rows: &[(u64, bool, f64)], in_stretch: impl Fn(u64) -> bool) -> StallsIn {
    let stalls = core_stalls(rows, HALF_WINDOW_US);
    let judged = rows.len() as u64 - START_PERIODS;
    let stretch = (START_PERIODS..rows.len() as u64)
        .filter(|&k| in_stretch(k))
        .count();
    let near = stalls
        .iter()
        .filter(|s| (s.0..=s.1).any(&in_stretch))
        .count();
    let tail = binomial_tail(near, stalls.len(), stretch as f64 / judged as f64);
    StallsIn { near, stalls, tail }
}

/// P(X ≥ k) for X ~ Binomial(n, p): how likely `k` or more of a run's `n` stalls fall in a
/// stretch holding the share `p` of its periods, were they spread by chance.
pub fn binomial_tail(k: usize, n: usize, p: f64) -> f64 {
    (k..=n)
        .map(|j| {
            let choose = (0..j).fold(1.0, |c, i| c * (n - i) as f64 / (i + 1) as f64);
            choose * p.powi(j as i32) * (1.0 - p).powi((n - j) as i32)
        })
        .sum()
}
