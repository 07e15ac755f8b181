//! `hysteron up`: validate, clean stale resources, create the group's services, start the
//! node processes, wait until all are connected, start the clock, record every trace row,
//! supervise (restart per policy), stop in order, write summary and report.
//!
//! The launcher never sits in the loop: the plant publishes one trace row per period and the
//! launcher drains them into `trace.csv` at normal priority, with a two-second buffer.

use crate::config::group::{Mode, Policy, RestartPolicy};
use crate::config::{self, Loaded, RunConfig};
use crate::estimation::ParameterRecorder;
use crate::node::report_path;
use crate::record::Recorder;
use crate::samples::{control_kind, Control, ParameterUpdate, Sample, TraceRow};
use crate::signals;
use crate::summary::{self, NodeSummary, RestartRecord, RunInfo};
use crate::transport::{self, events, Endpoint, Event, PubSub, Qos, Role};
use crate::util;
use anyhow::{anyhow, bail, Context, Result};
use std::fs::File;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Options of `hysteron up`.
#[derive(Debug, Clone, Default)]
pub struct UpOptions {
    /// Config file; `None` = the embedded default.
    pub config: Option<PathBuf>,
    /// Override of `group.duration_s`.
    pub duration: Option<f64>,
    /// Run folder; default `<record.dir>/<group>-<UTC timestamp>/`.
    pub out: Option<PathBuf>,
    /// `--set key.path=value`.
    pub sets: Vec<String>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Every period ran.
    Complete,
    /// SIGINT/SIGTERM: stopped in order, record flushed.
    Interrupted,
    /// A node failed beyond its restart policy, or start-up failed after the record began.
    Failed(String),
}

impl Outcome {
    /// Text for summary.json.
    pub fn label(&self) -> String {
        match self {
            Outcome::Complete => "complete".into(),
            Outcome::Interrupted => "interrupted".into(),
            Outcome::Failed(why) => format!("failed: {why}"),
        }
    }
}

struct NodeProc {
    role: Role,
    instance: u32,
    child: Child,
    log: PathBuf,
    pids: Vec<u32>,
    restarts: u32,
    policy: RestartPolicy,
    exited: Option<ExitStatus>,
}

impl NodeProc {
    fn alive(&mut self) -> bool {
        if self.exited.is_some() {
            return false;
        }
        match self.child.try_wait() {
            Ok(Some(st)) => {
                self.exited = Some(st);
                false
            }
            Ok(None) => true,
            Err(_) => false,
        }
    }

    fn signal(&mut self, sig: i32) {
        if self.alive() {
            // SAFETY: signalling our own child by pid.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }
}

fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    let from = all.len().saturating_sub(lines);
    let tail = all[from..].join("\n    ");
    if tail.is_empty() {
        "(no output)".into()
    } else {
        format!("\n    {tail}")
    }
}

fn describe(st: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}

fn spawn(role: Role, instance: u32, cfg_path: &Path, out: &Path) -> Result<(Child, PathBuf)> {
    let exe = std::env::current_exe().context("cannot find the hysteron executable")?;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs)?;
    let log = logs.join(format!("{}-{instance}.log", role.as_str()));
    let file = File::create(&log)?;
    let mut cmd = Command::new(exe);
    cmd.arg("node")
        .arg(role.as_str())
        .arg("--config")
        .arg(cfg_path)
        .arg("--out")
        .arg(out)
        .arg("--instance")
        .arg(instance.to_string())
        .stdin(Stdio::null())
        .stdout(file.try_clone()?)
        .stderr(file)
        // Own process group: a Ctrl-C at the terminal reaches the launcher only, which then
        // stops the nodes in order.
        .process_group(0);
    // SAFETY: prctl is async-signal-safe; it makes the node get SIGTERM if the launcher dies.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("cannot start the {} node", role.as_str()))?;
    Ok((child, log))
}

/// The services of a group, created by the launcher (the nodes open them).
struct Services {
    _sensor: PubSub<crate::samples::SensorSample>,
    _command: PubSub<crate::samples::ActuatorCommand>,
    _params: PubSub<crate::samples::ParameterUpdate>,
    trace: PubSub<TraceRow>,
    control: PubSub<Control>,
    _events: Vec<Event>,
    ready: Event,
    control_ev: Event,
}

fn create_services(ep: &Endpoint, qos: &Qos) -> Result<Services> {
    let mut evs = Vec::new();
    for name in [events::SENSOR, events::COMMAND, events::PARAMETERS] {
        evs.push(ep.event(name, true)?);
    }
    Ok(Services {
        _sensor: ep.pubsub(qos, true)?,
        _command: ep.pubsub(qos, true)?,
        _params: ep.pubsub(qos, true)?,
        trace: ep.pubsub(qos, true)?,
        control: ep.pubsub(qos, true)?,
        _events: evs,
        ready: ep.event(events::READY, true)?,
        control_ev: ep.event(events::CONTROL, true)?,
    })
}

fn default_out(cfg: &RunConfig) -> PathBuf {
    PathBuf::from(&cfg.record.dir).join(format!(
        "{}-{}",
        cfg.group.name,
        util::utc_stamp(util::unix_now())
    ))
}

struct Progress {
    enabled: bool,
    last: Instant,
    total: u64,
    rate: f64,
}

impl Progress {
    fn draw(&mut self, rows: u64, misses: u64, restarts: u32, force: bool) {
        if !self.enabled || (!force && self.last.elapsed() < Duration::from_millis(100)) {
            return;
        }
        self.last = Instant::now();
        let frac = if self.total == 0 {
            1.0
        } else {
            (rows as f64 / self.total as f64).min(1.0)
        };
        let width = 30;
        let filled = (frac * width as f64) as usize;
        let bar: String = "#".repeat(filled) + &".".repeat(width - filled);
        print!(
            "\r[{bar}] {:>5.1}%  {:.1}/{:.1} s  misses {misses}  restarts {restarts} ",
            frac * 100.0,
            rows as f64 / self.rate,
            self.total as f64 / self.rate
        );
        let _ = std::io::stdout().flush();
    }

    fn finish(&mut self) {
        if self.enabled {
            println!();
        }
    }
}

/// What `up` produced.
#[derive(Debug)]
pub struct UpResult {
    /// Run folder.
    pub out: PathBuf,
    /// How it ended.
    pub outcome: Outcome,
}

/// Load and validate the config; a [`config::source::ConfigError`] is the caller's exit 2.
pub fn resolve(opts: &UpOptions) -> Result<Loaded, config::source::ConfigError> {
    let mut sets = opts.sets.clone();
    if let Some(d) = opts.duration {
        sets.push(format!("group.duration_s={d}"));
    }
    config::load_path(opts.config.as_deref(), &sets)
}

/// Run a group to completion. Config errors must have been handled by [`resolve`].
pub fn up(loaded: &Loaded, opts: &UpOptions) -> Result<UpResult> {
    let cfg = &loaded.config;
    let g = &cfg.group;
    signals::install();
    transport::quiet_iceoryx();
    let out = opts.out.clone().unwrap_or_else(|| default_out(cfg));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the run folder {}", out.display()))?;
    let out = out.canonicalize()?;
    let cfg_path = out.join("config.toml");
    std::fs::write(&cfg_path, &loaded.resolved_text)?;
    let started_unix = util::unix_now();
    let wall = Instant::now();

    let cleanup = transport::cleanup_group(&g.name)?;
    let ep = Endpoint::new(&g.name, Role::Launcher, 0)?;
    let qos = g.qos();
    let svc = create_services(&ep, &qos)?;
    // Live swap (issue 8): requests, scheduled swaps, candidate processes.
    let mut swaps = crate::swap::supervisor::Supervisor::new(&ep, loaded, &cfg_path, &out)?;
    let trace_sub = svc
        .trace
        .subscriber_builder()
        .buffer_size(qos.trace_buffer)
        .create()
        .map_err(|e| anyhow!("trace subscriber: {e:?}"))?;
    // The estimator's updates, for parameters.csv (see `estimation`).
    let params_sub = svc
        ._params
        .subscriber_builder()
        .buffer_size(transport::PARAMETER_RECORD_BUFFER)
        .create()
        .map_err(|e| anyhow!("parameter subscriber: {e:?}"))?;
    let control_pub = svc
        .control
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("control publisher: {e:?}"))?;
    let control_ev = svc
        .control_ev
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("control notifier: {e:?}"))?;
    let ready = svc
        .ready
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("ready listener: {e:?}"))?;

    let mut roles = vec![
        (Role::Plant, g.restart.plant),
        (Role::Controller, g.restart.controller),
    ];
    if cfg.estimator_enabled() {
        roles.push((Role::Estimator, g.restart.estimator));
    }
    let mut nodes: Vec<NodeProc> = Vec::new();
    for (role, policy) in &roles {
        let (child, log) = spawn(*role, 1, &cfg_path, &out)?;
        nodes.push(NodeProc {
            role: *role,
            instance: 1,
            pids: vec![child.id()],
            child,
            log,
            restarts: 0,
            policy: *policy,
            exited: None,
        });
    }

    // Wait until every node has its ports.
    let mut connected = vec![false; nodes.len()];
    let deadline = Instant::now() + Duration::from_secs_f64(g.connect_timeout_s);
    let mut start_error = None;
    while connected.iter().any(|c| !c) {
        let _ = ready.timed_wait(
            |ev| {
                let id = ev.id.as_value();
                for (i, n) in nodes.iter().enumerate() {
                    if n.role.ready_id() == id {
                        connected[i] = true;
                    }
                }
            },
            Duration::from_millis(20),
        );
        if let Some(n) = nodes.iter_mut().find_map(|n| (!n.alive()).then_some(n)) {
            let st = n.exited.map(|s| describe(&s)).unwrap_or_default();
            start_error = Some(format!(
                "the {} node exited during start-up ({st}); its log {}:{}",
                n.role.as_str(),
                n.log.display(),
                log_tail(&n.log, 12)
            ));
            break;
        }
        if signals::stop_requested() {
            start_error = Some("interrupted during start-up".into());
            break;
        }
        if Instant::now() > deadline {
            let missing: Vec<String> = nodes
                .iter()
                .zip(&connected)
                .filter(|(_, c)| !**c)
                .map(|(n, _)| {
                    format!(
                        "{} (log {}:{})",
                        n.role.as_str(),
                        n.log.display(),
                        log_tail(&n.log, 6)
                    )
                })
                .collect();
            start_error = Some(format!(
                "not every node connected within {} s (group.connect_timeout_s): {}",
                g.connect_timeout_s,
                missing.join("; ")
            ));
            break;
        }
    }
    let send_stop = || {
        let _ = control_pub.send_copy(Control::new(control_kind::STOP));
        let _ = control_ev.notify();
    };
    if let Some(why) = start_error {
        send_stop();
        stop_all(&mut nodes, &trace_sub, None, &send_stop);
        bail!("{why}");
    }

    let rec_path = out.join("trace.csv");
    let lockstep = g.mode == Mode::Lockstep;
    let mut recorder = Recorder::create(&rec_path, !lockstep)?;
    let mut params_rec = match cfg.estimator_model().filter(|_| cfg.estimator_enabled()) {
        Some(m) => Some(ParameterRecorder::create(
            &out.join(crate::estimation::PARAMETERS_FILE),
            m.galerkin_len(),
        )?),
        None => None,
    };
    control_pub
        .send_copy(Control::new(control_kind::START))
        .map_err(|e| anyhow!("control send: {e:?}"))?;
    let _ = control_ev.notify();

    let mut progress = Progress {
        enabled: util::stdout_is_tty(),
        last: Instant::now(),
        total: g.cycles(),
        rate: g.rate_hz,
    };
    let mut restarts: Vec<RestartRecord> = Vec::new();
    let mut outcome = None;
    let mut stop_sent = false;
    while outcome.is_none() {
        if drain(&trace_sub, &mut recorder)? > 0 && lockstep {
            let mut c = Control::new(control_kind::RECORDED);
            c.at_seq = recorder.seq_end();
            let _ = control_pub.send_copy(c);
            let _ = control_ev.notify();
        }
        drain_parameters(&params_sub, params_rec.as_mut())?;
        if recorder.saw_last() && !stop_sent {
            // Every row is here: the plant may release its shared memory and exit.
            send_stop();
            stop_sent = true;
        }
        let total_restarts: u32 = nodes.iter().map(|n| n.restarts).sum();
        progress.draw(recorder.rows(), recorder.misses(), total_restarts, false);
        if signals::stop_requested() {
            outcome = Some(Outcome::Interrupted);
            break;
        }
        if let Some(ctrl) = nodes.iter_mut().find(|n| n.role == Role::Controller) {
            let alive = ctrl.alive();
            if let Some(p) = swaps.poll(recorder.seq_end(), ctrl.instance, alive) {
                // Confirmed: the swapped-in process is the controller now; stop the old one.
                let old = std::mem::replace(&mut ctrl.child, p.child);
                ctrl.pids.push(ctrl.child.id());
                ctrl.instance = p.instance;
                ctrl.log = p.log;
                ctrl.exited = None;
                swaps.retire(old);
            }
        }
        for n in nodes.iter_mut() {
            if n.alive() {
                continue;
            }
            let st = n.exited.expect("exited");
            if n.role == Role::Plant {
                outcome = Some(if st.success() {
                    Outcome::Complete
                } else {
                    Outcome::Failed(format!(
                        "the plant node ended with {} (log {}:{})",
                        describe(&st),
                        n.log.display(),
                        log_tail(&n.log, 8)
                    ))
                });
                break;
            }
            // A controller or estimator ends by itself (exit 0) only after the last sample;
            // any other end before the plant's is a failure.
            if st.success() {
                continue;
            }
            let at_seq = recorder.seq_end();
            if n.policy.policy == Policy::OnFailure && n.restarts < n.policy.max {
                let (instance, node_cfg) = if n.role == Role::Controller {
                    // Never an instance a swap candidate has; a swapped-in controller restarts as itself.
                    (
                        swaps.next_instance(n.instance),
                        swaps.config_for_controller(&cfg_path),
                    )
                } else {
                    (n.instance + 1, cfg_path.as_path())
                };
                let (child, log) = spawn(n.role, instance, node_cfg, &out)?;
                restarts.push(RestartRecord {
                    node: n.role.as_str().to_string(),
                    old_instance: n.instance,
                    new_instance: instance,
                    old_pid: n.child.id(),
                    new_pid: child.id(),
                    at_seq,
                    at_s: at_seq as f64 / g.rate_hz,
                    reason: describe(&st),
                });
                n.pids.push(child.id());
                n.child = child;
                n.instance = instance;
                n.log = log;
                n.restarts += 1;
                n.exited = None;
            } else {
                outcome = Some(Outcome::Failed(format!(
                    "the {} node ended with {} at seq {at_seq} and its restart policy ({:?}, max {}) allows no restart (log {}:{})",
                    n.role.as_str(),
                    describe(&st),
                    n.policy.policy,
                    n.policy.max,
                    n.log.display(),
                    log_tail(&n.log, 8)
                )));
                break;
            }
        }
        if outcome.is_none() {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let outcome = outcome.expect("loop ends with an outcome");
    stop_all(&mut nodes, &trace_sub, Some(&mut recorder), &send_stop);
    // A stopped publisher's undelivered updates stay receivable.
    drain_parameters(&params_sub, params_rec.as_mut())?;
    if let Some(p) = params_rec {
        p.finish()?;
    }
    swaps.shutdown();
    let total_restarts: u32 = nodes.iter().map(|n| n.restarts).sum();
    progress.draw(recorder.rows(), recorder.misses(), total_restarts, true);
    progress.finish();
    let stats = recorder.finish()?;

    let node_summaries: Vec<NodeSummary> = nodes
        .iter()
        .map(|n| NodeSummary {
            name: n.role.as_str().to_string(),
            pid: *n.pids.last().expect("spawned"),
            pids: n.pids.clone(),
            restarts: n.restarts,
            report: read_report(&out, n.role, n.instance),
        })
        .collect();
    let info = RunInfo {
        out: out.clone(),
        started_utc: util::utc_iso(started_unix),
        wall_s: wall.elapsed().as_secs_f64(),
        outcome: outcome.label(),
        stale_nodes_removed: cleanup.dead_nodes_removed,
        stale_services_removed: cleanup.services_removed,
    };
    let mut summary = summary::write(cfg, &info, &stats, &node_summaries, &restarts)?;
    swaps.attach(&out, &mut summary)?;
    if cfg.record.plots {
        summary::write_report(cfg, &out, &summary, &stats, &restarts)?;
    }
    summary::print(&summary);
    // The nodes' real-time set-up went to their logs; say once here what was not granted.
    let mut warned = std::collections::BTreeSet::new();
    for n in &node_summaries {
        let warnings = n
            .report
            .as_ref()
            .and_then(|r| r["rt"]["warnings"].as_array().cloned());
        for w in warnings.unwrap_or_default() {
            if let Some(w) = w.as_str() {
                if warned.insert(w.to_string()) {
                    eprintln!("hysteron: warning: {} node: {w}", n.name);
                }
            }
        }
    }
    Ok(UpResult { out, outcome })
}

fn read_report(out: &Path, role: Role, instance: u32) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(report_path(out, role.as_str(), instance)).ok()?;
    serde_json::from_str(&text).ok()
}

fn drain(
    sub: &iceoryx2::port::subscriber::Subscriber<transport::Svc, TraceRow, ()>,
    rec: &mut Recorder,
) -> Result<usize> {
    let mut n = 0;
    while let Some(row) = sub.receive().map_err(|e| anyhow!("trace receive: {e:?}"))? {
        if !row.layout_ok() {
            bail!("trace row with a foreign layout: rebuild every node from one binary");
        }
        rec.push(&row)?;
        n += 1;
    }
    Ok(n)
}

fn drain_parameters(
    sub: &iceoryx2::port::subscriber::Subscriber<transport::Svc, ParameterUpdate, ()>,
    rec: Option<&mut ParameterRecorder>,
) -> Result<()> {
    let Some(rec) = rec else {
        // no estimator: keep the queue empty
        while let Ok(Some(_)) = sub.receive() {}
        return Ok(());
    };
    while let Some(p) = sub
        .receive()
        .map_err(|e| anyhow!("parameter receive: {e:?}"))?
    {
        rec.push(&p)?;
    }
    Ok(())
}

fn wait_exit(n: &mut NodeProc, timeout: Duration, sub: &TraceSub, rec: &mut Option<&mut Recorder>) {
    let until = Instant::now() + timeout;
    while n.alive() && Instant::now() < until {
        if let Some(r) = rec.as_deref_mut() {
            let _ = drain(sub, r);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if n.alive() {
        n.signal(libc::SIGKILL);
        let _ = n.child.wait();
        n.exited = n.child.try_wait().ok().flatten();
    }
}

type TraceSub = iceoryx2::port::subscriber::Subscriber<transport::Svc, TraceRow, ()>;

/// Stop in order: the plant first — it ends its period, publishes the row flagged LAST and
/// waits; once the recorder has that row the plant is told STOP and exits — then the rest.
fn stop_all(
    nodes: &mut [NodeProc],
    sub: &TraceSub,
    mut rec: Option<&mut Recorder>,
    send_stop: &dyn Fn(),
) {
    for n in nodes.iter_mut().filter(|n| n.role == Role::Plant) {
        n.signal(libc::SIGTERM);
        let until = Instant::now() + Duration::from_secs(3);
        while let Some(r) = rec.as_deref_mut() {
            let _ = drain(sub, r);
            if r.saw_last() || !n.alive() || Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        send_stop();
        wait_exit(n, Duration::from_secs(3), sub, &mut rec);
    }
    if let Some(r) = rec.as_deref_mut() {
        let _ = drain(sub, r);
    }
    for n in nodes.iter_mut().filter(|n| n.role != Role::Plant) {
        n.signal(libc::SIGTERM);
    }
    for n in nodes.iter_mut().filter(|n| n.role != Role::Plant) {
        wait_exit(n, Duration::from_secs(3), sub, &mut rec);
    }
}

/// `hysteron status`: running groups and their nodes.
pub fn status() -> Result<String> {
    transport::quiet_iceoryx();
    let groups = transport::running_groups()?;
    let mut s = String::new();
    if groups.is_empty() {
        s.push_str("no hysteron group is running\n");
        return Ok(s);
    }
    for (group, nodes) in groups {
        s.push_str(&format!("group {group}\n"));
        for n in nodes {
            s.push_str(&format!(
                "  {:<11} instance {:<3} pid {}\n",
                n.role, n.instance, n.pid
            ));
        }
    }
    Ok(s)
}
