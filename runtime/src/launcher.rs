//! `hysteron up`: validate, clean stale resources, create the group's services, start the
//! node processes, wait until all are connected, start the clock, record every trace row,
//! supervise, stop in order, write summary and report.
//!
//! Supervision: a controller or estimator that ends, or that the watchdog finds alive but
//! silent (realtime: `group.watchdog_periods` without a valid command, or without a parameter
//! update — a new version or the estimator's `ACK_ONLY` heartbeat, which it sends at least
//! every publishing interval, also while it warms up — beyond that interval, in the record
//! and in wall time alike) is killed if
//! need be and restarted after its backoff, while fewer than `max` restarts happened within
//! its `window_s`; otherwise the run fails naming the spent budget. The backoff is a
//! scheduled time, never a sleep: the recorder keeps draining meanwhile.
//!
//! The launcher never sits in the loop: the plant publishes one trace row per period and the
//! launcher drains them into `trace.csv` at normal priority, with a two-second buffer.

use crate::bridge::BridgeProc;
use crate::config::group::{GroupConfig, Mode, Policy, RestartPolicy};
use crate::config::{self, Loaded, RunConfig};
use crate::estimation::ParameterRecorder;
use crate::process::{describe, log_block, signal, spawn_node, NodeSpawn};
use crate::record::{Outlets, RecordStats, Recorder};
use crate::samples::{
    control_kind, trace_flags, ActuatorCommand, Control, ExternalAnswer, ExternalObservation,
    ParameterUpdate, Sample, SensorSample, TraceRow,
};
use crate::signals;
use crate::summary::{self, IdleBound, NodeReports, NodeSummary, RestartRecord, RunInfo, Summary};
use crate::swap::supervisor::Supervisor;
use crate::transport::{self, events, Endpoint, Event, PubSub, Qos, Role, Svc};
use crate::util;
use anyhow::{bail, Context, Result};
use hysteron_base::rt::IdleHold;
use iceoryx2::port::{
    listener::Listener, notifier::Notifier, publisher::Publisher, subscriber::Subscriber,
};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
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
    /// `--live [ADDR]`: serve the record over the Foxglove WebSocket protocol on `ADDR`.
    pub live: Option<String>,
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

/// One node process the launcher supervises (the latest instance of its role).
struct NodeProc {
    role: Role,
    instance: u32,
    child: Child,
    log: PathBuf,
    pids: Vec<u32>,
    restarts: u32,
    policy: RestartPolicy,
    exited: Option<ExitStatus>,
    /// When each restart happened, oldest first; pruned to the policy's window.
    restarted_at: VecDeque<Instant>,
    /// A restart waiting for its backoff to pass.
    pending: Option<PendingRestart>,
}

/// A failed node's restart, scheduled after its backoff (the recorder keeps running meanwhile).
struct PendingRestart {
    due: Instant,
    cause: &'static str,
    reason: String,
    at_seq: u64,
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
            signal(&self.child, sig);
        }
    }

    /// The process is now `child` (a restart or a confirmed swap).
    fn replace(&mut self, child: Child, instance: u32, log: PathBuf) -> Child {
        self.pids.push(child.id());
        self.instance = instance;
        self.log = log;
        self.exited = None;
        std::mem::replace(&mut self.child, child)
    }
}

fn spawn(role: Role, instance: u32, config: &Path, out: &Path) -> Result<(Child, PathBuf)> {
    spawn_node(&NodeSpawn {
        role: role.as_str(),
        instance,
        config,
        out,
        env: &[],
    })
}

/// The services of a group, created by the launcher (the nodes open them), and the launcher's
/// own ports on them.
struct Ports {
    _sensor: PubSub<SensorSample>,
    _command: PubSub<ActuatorCommand>,
    _external: (PubSub<ExternalObservation>, PubSub<ExternalAnswer>),
    _params: PubSub<ParameterUpdate>,
    _trace: PubSub<TraceRow>,
    _control: PubSub<Control>,
    _events: Vec<Event>,
    trace: Subscriber<Svc, TraceRow, ()>,
    params: Subscriber<Svc, ParameterUpdate, ()>,
    control: Publisher<Svc, Control, ()>,
    control_ev: Notifier<Svc>,
    ready: Listener<Svc>,
}

impl Ports {
    fn create(ep: &Endpoint, qos: &Qos) -> Result<Ports> {
        let mut evs = Vec::new();
        for name in [
            events::SENSOR,
            events::COMMAND,
            events::PARAMETERS,
            events::READY,
            events::CONTROL,
            events::EXTERNAL_OBSERVATION,
            events::EXTERNAL_ANSWER,
        ] {
            evs.push(ep.event(name, true)?);
        }
        let trace_svc = ep.pubsub::<TraceRow>(qos, true)?;
        let params_svc = ep.pubsub::<ParameterUpdate>(qos, true)?;
        let control_svc = ep.pubsub::<Control>(qos, true)?;
        Ok(Ports {
            trace: trace_svc
                .subscriber_builder()
                .buffer_size(qos.trace_buffer)
                .create()
                .context("trace subscriber")?,
            // The estimator's updates, for parameters.csv (see `estimation`).
            params: params_svc
                .subscriber_builder()
                .buffer_size(transport::PARAMETER_RECORD_BUFFER)
                .create()
                .context("parameter subscriber")?,
            control: control_svc
                .publisher_builder()
                .create()
                .context("control publisher")?,
            control_ev: evs[4]
                .notifier_builder()
                .create()
                .context("control notifier")?,
            ready: evs[3]
                .listener_builder()
                .create()
                .context("ready listener")?,
            _sensor: ep.pubsub(qos, true)?,
            _command: ep.pubsub(qos, true)?,
            // Opened only by controllers of kind "external" and their programs (or a swap to
            // one); created with the rest so any controller can become external.
            _external: (ep.pubsub(qos, true)?, ep.pubsub(qos, true)?),
            _params: params_svc,
            _trace: trace_svc,
            _control: control_svc,
            _events: evs,
        })
    }

    /// Tell the nodes `kind` (best effort: a node that is gone does not need it).
    fn send(&self, c: Control) {
        let _ = self.control.send_copy(c);
        let _ = self.control_ev.notify();
    }

    fn send_stop(&self) {
        self.send(Control::new(control_kind::STOP));
    }

    /// Every trace row waiting → the recorder (each also shown to `watch`); returns how many.
    /// A row the recorder cannot write is an error naming the file.
    fn drain_trace_watched(
        &self,
        rec: &mut Recorder,
        mut watch: impl FnMut(&TraceRow),
    ) -> Result<usize> {
        let mut n = 0;
        while let Some(row) = self.trace.receive().context("trace receive")? {
            if !row.layout_ok() {
                bail!("trace row with a foreign layout: rebuild every node from one binary");
            }
            rec.push(&row).with_context(|| {
                format!(
                    "cannot write {} at row {} (the rows written before stay readable)",
                    rec.path().display(),
                    rec.rows()
                )
            })?;
            watch(&row);
            n += 1;
        }
        Ok(n)
    }

    /// Every trace row waiting → the recorder; returns how many.
    fn drain_trace(&self, rec: &mut Recorder) -> Result<usize> {
        self.drain_trace_watched(rec, |_| {})
    }

    /// Every estimator update waiting → parameters.csv (none: keep the queue empty), each
    /// also shown to `watch`.
    fn drain_parameters_watched(
        &self,
        rec: Option<&mut ParameterRecorder>,
        mut watch: impl FnMut(&ParameterUpdate),
    ) -> Result<()> {
        let Some(rec) = rec else {
            while let Ok(Some(p)) = self.params.receive() {
                watch(&p);
            }
            return Ok(());
        };
        while let Some(p) = self.params.receive().context("parameter receive")? {
            rec.push(&p)?;
            watch(&p);
        }
        Ok(())
    }
}

/// The run folder with the resolved config the nodes read.
struct RunFolder {
    out: PathBuf,
    config: PathBuf,
    started_unix: u64,
    wall: Instant,
}

impl RunFolder {
    fn prepare(loaded: &Loaded, opts: &UpOptions) -> Result<RunFolder> {
        let out = opts
            .out
            .clone()
            .unwrap_or_else(|| default_out(&loaded.config));
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create the run folder {}", out.display()))?;
        let out = out.canonicalize()?;
        let config = out.join("config.toml");
        std::fs::write(&config, &loaded.resolved_text)
            .with_context(|| format!("cannot write {}", config.display()))?;
        Ok(RunFolder {
            out,
            config,
            started_unix: util::unix_now(),
            wall: Instant::now(),
        })
    }
}

fn default_out(cfg: &RunConfig) -> PathBuf {
    PathBuf::from(&cfg.record.dir).join(format!(
        "{}-{}",
        cfg.group.name,
        util::utc_stamp(util::unix_now())
    ))
}

/// The launcher's progress bar: drawn only when stdout is a terminal, with the misses and
/// restarts in its message.
struct Progress {
    bar: Option<ProgressBar>,
    last: Instant,
    total: u64,
    rate: f64,
}

impl Progress {
    fn new(total: u64, rate: f64) -> Progress {
        let bar = util::stdout_is_tty().then(|| {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stdout());
            bar.set_style(
                ProgressStyle::with_template("[{bar:30}] {percent:>3}%  {msg}")
                    .expect("a valid template")
                    .progress_chars("#>."),
            );
            bar
        });
        Progress {
            bar,
            last: Instant::now(),
            total,
            rate,
        }
    }

    /// At most every 100 ms unless `force`.
    fn draw(&mut self, rows: u64, misses: u64, restarts: u32, force: bool) {
        let Some(bar) = &self.bar else { return };
        if !force && self.last.elapsed() < Duration::from_millis(100) {
            return;
        }
        self.last = Instant::now();
        bar.set_position(rows.min(self.total));
        bar.set_message(format!(
            "{:.1}/{:.1} s  misses {misses}  restarts {restarts}",
            rows as f64 / self.rate,
            self.total as f64 / self.rate
        ));
    }

    /// Leave the bar drawn at its last state; what follows starts on a line of its own.
    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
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
    let run = RunFolder::prepare(loaded, opts)?;
    let cleanup = transport::cleanup_group(&g.name)?;
    // Held until `up` returns: the nodes' wake-ups, not only the launcher's.
    let (_idle_hold, cpu_dma_latency) = hold_idle_states(g);
    let ep = Endpoint::new(&g.name, Role::Launcher, 0)?;
    let ports = Ports::create(&ep, &g.qos())?;
    // Live swaps: requests, scheduled swaps, candidate processes.
    let mut swaps = Supervisor::new(&ep, loaded, &run.config, &run.out)?;
    // The Zenoh bridge opens the services created above; nothing waits for it.
    let mut bridge = BridgeProc::start(cfg, &run.config, &run.out)?;
    let mut nodes = start_nodes(cfg, &run)?;
    if let Err(why) = wait_ready(&mut nodes, &ports, g) {
        ports.send_stop();
        stop_all(&mut nodes, &ports, None);
        bail!("{why}");
    }
    let mut sinks = Sinks::create(cfg, &run.out, opts.live.as_deref())?;
    ports
        .control
        .send_copy(Control::new(control_kind::START))
        .context("control send")?;
    let _ = ports.control_ev.notify();

    let mut progress = Progress::new(g.cycles(), g.rate_hz);
    let mut sup = Supervision {
        g,
        run: &run,
        ports: &ports,
        nodes: &mut nodes,
        swaps: &mut swaps,
        sinks: &mut sinks,
        restarts: Vec::new(),
        swaps_recorded: 0,
        watchdog: Watchdog::new(cfg),
        bridge: &mut bridge,
    };
    let outcome = match sup.record_loop(&mut progress) {
        Ok(o) => o,
        Err(e) => {
            // The record cannot go on (e.g. its disk is full): stop the group in order, so
            // no node outlives the launcher, and say why.
            progress.finish();
            stop_all(&mut nodes, &ports, None);
            swaps.shutdown();
            live_file::remove(&g.name);
            return Err(e);
        }
    };
    let restarts = std::mem::take(&mut sup.restarts);
    let (stats, outlets) = stop(&mut nodes, &ports, sinks, &mut swaps, &mut progress)?;

    let info = RunInfo {
        out: run.out.clone(),
        started_utc: util::utc_iso(run.started_unix),
        wall_s: run.wall.elapsed().as_secs_f64(),
        outcome: outcome.label(),
        stale_nodes_removed: cleanup.dead_nodes_removed,
        stale_services_removed: cleanup.services_removed,
        cpu_dma_latency,
    };
    let summary = write_outputs(cfg, &info, &stats, &nodes, &restarts, &swaps);
    let closed = close_outlets(outlets, &run.out, summary.as_ref().ok(), &g.name);
    // Last: the bridge publishes the summary just written as it ends.
    if let Some(b) = bridge.as_mut() {
        b.stop();
    }
    summary?;
    closed?;
    Ok(UpResult {
        out: run.out,
        outcome,
    })
}

/// Realtime: keep every core out of idle states slower to leave than
/// `group.scheduling.cpu_dma_latency_us` while the group runs. A refusal is a warning with
/// the fix, and the summary says so: the loop runs, with the longer wake-ups.
pub fn hold_idle_states(g: &GroupConfig) -> (Option<IdleHold>, IdleBound) {
    let requested_us = match g.mode {
        Mode::Realtime => g.scheduling.cpu_dma_latency_us.bound_us(),
        Mode::Lockstep => None,
    };
    let Some(us) = requested_us else {
        return (None, IdleBound::default());
    };
    match IdleHold::new(us) {
        Ok(hold) => (
            Some(hold),
            IdleBound {
                requested_us,
                held: true,
                refused: None,
            },
        ),
        Err(e) => {
            let why = format!(
                "cannot hold {} at {us} µs ({e}): idle cores may sleep deep and wake tens of µs \
                 late. Run as root, or let this user write the file (a udev rule: \
                 KERNEL==\"cpu_dma_latency\", GROUP=\"<group>\", MODE=\"0660\"), or set \
                 group.scheduling.cpu_dma_latency_us = \"off\"",
                hysteron_base::rt::CPU_DMA_LATENCY
            );
            eprintln!("hysteron: warning: {why}");
            (
                None,
                IdleBound {
                    requested_us,
                    held: false,
                    refused: Some(why),
                },
            )
        }
    }
}

/// Start the plant, the controller and (when enabled) the estimator, instance 1 each.
fn start_nodes(cfg: &RunConfig, run: &RunFolder) -> Result<Vec<NodeProc>> {
    let r = &cfg.group.restart;
    let mut roles = vec![(Role::Plant, r.plant), (Role::Controller, r.controller)];
    if cfg.estimator_enabled() {
        roles.push((Role::Estimator, r.estimator));
    }
    let mut nodes = Vec::new();
    for (role, policy) in roles {
        let (child, log) = spawn(role, 1, &run.config, &run.out)?;
        nodes.push(NodeProc {
            role,
            instance: 1,
            pids: vec![child.id()],
            child,
            log,
            restarts: 0,
            policy,
            exited: None,
            restarted_at: VecDeque::new(),
            pending: None,
        });
    }
    Ok(nodes)
}

/// Wait until every node has its ports (its READY event); `Err(why)` when one exits, the
/// run is interrupted or `group.connect_timeout_s` passes first.
fn wait_ready(nodes: &mut [NodeProc], ports: &Ports, g: &GroupConfig) -> Result<(), String> {
    let mut connected = vec![false; nodes.len()];
    let deadline = Instant::now() + Duration::from_secs_f64(g.connect_timeout_s);
    while connected.iter().any(|c| !c) {
        let _ = ports.ready.timed_wait(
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
            return Err(format!(
                "the {} node exited during start-up ({st}); its log {}:{}",
                n.role.as_str(),
                n.log.display(),
                log_block(&n.log, 12)
            ));
        }
        if signals::stop_requested() {
            return Err("interrupted during start-up".into());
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
                        log_block(&n.log, 6)
                    )
                })
                .collect();
            return Err(format!(
                "not every node connected within {} s (group.connect_timeout_s): {}",
                g.connect_timeout_s,
                missing.join("; ")
            ));
        }
    }
    Ok(())
}

/// Where the recorded rows go: trace.csv, and parameters.csv with an estimator.
struct Sinks {
    trace: Recorder,
    params: Option<ParameterRecorder>,
}

impl Sinks {
    fn create(cfg: &RunConfig, out: &Path, live: Option<&str>) -> Result<Sinks> {
        let path = out.join("trace.csv");
        let lockstep = cfg.group.mode == Mode::Lockstep;
        let shape = hysteron_telemetry::RunShape { lockstep };
        let mut outlets = Outlets::default();
        if cfg.record.mcap {
            let p = out.join(hysteron_telemetry::MCAP_FILE);
            outlets.mcap = Some(
                hysteron_telemetry::McapFile::create(&p, shape, cfg.group.rate_hz)
                    .with_context(|| format!("cannot create {}", p.display()))?,
            );
        }
        if let Some(addr) = live {
            let l = hysteron_telemetry::Live::start(addr, shape, cfg.group.rate_hz)
                .context("cannot start the live view (--live)")?;
            println!(
                "live: {} (Foxglove: open connection, Foxglove WebSocket, this URL; layout examples/foxglove/hysteron.json)",
                l.url()
            );
            live_file::write(&cfg.group.name, &l.url());
            outlets.live = Some(l);
        }
        let trace = Recorder::create_with(&path, !lockstep, outlets)
            .with_context(|| format!("cannot create {}", path.display()))?;
        let params = match cfg.estimator_model().filter(|_| cfg.estimator_enabled()) {
            Some(m) => Some(ParameterRecorder::create(
                &out.join(crate::estimation::PARAMETERS_FILE),
                m.galerkin_len(),
            )?),
            None => None,
        };
        Ok(Sinks { trace, params })
    }
}

/// The launcher's loop while the group runs: record, acknowledge, supervise.
struct Supervision<'a> {
    g: &'a GroupConfig,
    run: &'a RunFolder,
    ports: &'a Ports,
    nodes: &'a mut Vec<NodeProc>,
    swaps: &'a mut Supervisor,
    sinks: &'a mut Sinks,
    restarts: Vec<RestartRecord>,
    /// Swaps that ended and went to the record's outlets as events (the supervisor's records
    /// before this index).
    swaps_recorded: usize,
    watchdog: Watchdog,
    bridge: &'a mut Option<BridgeProc>,
}

/// The launcher's watch on live nodes that have gone silent, judged from what it records:
/// the controller by the MISSED/INVALID flags and `controller_id` of the trace rows, the
/// estimator by its parameter updates against the plant's sequence. Realtime only: in
/// lockstep the plant itself waits for its peers, and a silent peer is its timeout's matter.
struct Watchdog {
    /// `group.watchdog_periods`; 0: off.
    periods: u64,
    period_ms: f64,
    /// `group.watchdog_min_ms`.
    min_ms: f64,
    /// The estimator's publishing interval, periods (`publish_every·every_n`).
    estimator_interval: u64,
    /// The controller instance the counts below are about.
    controller: u32,
    /// That instance has driven (a valid command of its own in a row): only then does a
    /// silence count; a starting instance is the connect timeout's matter.
    controller_drove: bool,
    /// Consecutive rows without a valid command since then.
    silent: u64,
    /// When the launcher last saw a valid command (or the instance changed): a silence must
    /// last in wall time as well, since rows replayed back to back after a stall of the plant
    /// are many periods in a few ms.
    controller_ok_at: Instant,
    /// The estimator instance the figures below are about.
    estimator: u32,
    /// That instance has published (a starting instance is not judged). Its heartbeat counts:
    /// a restarted instance that warms up sends only that, and is judged from the first one.
    estimator_published: bool,
    /// Driven rows (a valid command, not in safe state, not replayed after a stall of the
    /// plant) since its last update: the estimator learns only from periods a controller
    /// drove, so a safe state or an outage of the controller is no silence of its own.
    estimator_silent: u64,
    /// When the launcher last saw an update of that instance (or the instance changed).
    estimator_ok_at: Instant,
}

impl Watchdog {
    fn new(cfg: &RunConfig) -> Watchdog {
        let g = &cfg.group;
        let periods = if g.mode == Mode::Realtime {
            g.watchdog_periods
        } else {
            0
        };
        let estimator_interval = cfg
            .estimator
            .as_ref()
            .map_or(1, |e| e.publish_every as u64 * e.every_n as u64);
        Watchdog {
            periods,
            period_ms: 1e3 / g.rate_hz,
            min_ms: g.watchdog_min_ms,
            estimator_interval,
            controller: 1,
            controller_drove: false,
            silent: 0,
            controller_ok_at: Instant::now(),
            estimator: 1,
            estimator_published: false,
            estimator_silent: 0,
            estimator_ok_at: Instant::now(),
        }
    }

    /// A row was recorded. A valid command by any controller (also a swap candidate that
    /// drives) ends a silence; only rows after the current instance drove count.
    fn row(&mut self, row: &TraceRow) {
        if self.periods == 0 {
            return;
        }
        let valid = !row.has(trace_flags::MISSED) && !row.has(trace_flags::INVALID_COMMAND);
        if valid {
            self.silent = 0;
            self.controller_ok_at = Instant::now();
            self.controller_drove |= row.controller_id == self.controller;
            // Rows the plant replays back to back after a stall of its own (OVERRUN) come
            // faster than an estimator at normal priority can follow: no silence of its own.
            if self.estimator_published
                && !row.has(trace_flags::SAFE_STATE)
                && !row.has(trace_flags::OVERRUN)
            {
                self.estimator_silent += 1;
            }
        } else if self.controller_drove
            && !row.has(trace_flags::OVERRUN)
            && !row.has(trace_flags::SKIPPED)
        {
            // A period the plant ran late or skipped after a stall of its own is the plant's
            // miss, not the controller's silence.
            self.silent += 1;
        }
    }

    /// An estimator update arrived: a new version or a heartbeat (`ACK_ONLY`), both signs of
    /// life.
    fn update(&mut self, p: &ParameterUpdate) {
        if p.estimator_instance == self.estimator {
            self.estimator_published = true;
            self.estimator_silent = 0;
            self.estimator_ok_at = Instant::now();
        }
    }

    /// The node of `role` is now `instance` (a restart, or a confirmed swap): start over.
    fn follow(&mut self, role: Role, instance: u32) {
        match role {
            Role::Controller if self.controller != instance => {
                self.controller = instance;
                self.controller_drove = false;
                self.silent = 0;
                self.controller_ok_at = Instant::now();
            }
            Role::Estimator if self.estimator != instance => {
                self.estimator = instance;
                self.estimator_published = false;
                self.estimator_silent = 0;
                self.estimator_ok_at = Instant::now();
            }
            _ => {}
        }
    }

    /// What shows the live node of `role` hung, as the restart's reason; `None`: it is not.
    /// Silent for the limit in periods of the record and in periods of wall time both, and
    /// for `group.watchdog_min_ms` at least.
    fn hung(&self, role: Role) -> Option<String> {
        if self.periods == 0 {
            return None;
        }
        let (silent, limit, since) = match role {
            Role::Controller => (self.silent, self.periods, self.controller_ok_at),
            Role::Estimator => (
                self.estimator_silent,
                self.periods + self.estimator_interval,
                self.estimator_ok_at,
            ),
            _ => return None,
        };
        let wall_ms = since.elapsed().as_secs_f64() * 1e3;
        if silent < limit || wall_ms < (limit as f64 * self.period_ms).max(self.min_ms) {
            return None;
        }
        Some(match role {
            Role::Controller => {
                format!("no valid command for {silent} periods ({wall_ms:.1} ms)")
            }
            _ => format!(
                "no parameter update for {silent} driven periods ({wall_ms:.1} ms; it publishes every {} periods)",
                self.estimator_interval
            ),
        })
    }
}

impl Supervision<'_> {
    /// Every 2 ms: drain the trace (lockstep: acknowledge what is recorded) and the
    /// estimator's updates, stop the plant once its last row is in, draw the progress,
    /// advance the swaps and restart failed nodes per policy — until the plant ends, a node
    /// fails beyond its policy or a signal asks to stop.
    fn record_loop(&mut self, progress: &mut Progress) -> Result<Outcome> {
        let lockstep = self.g.mode == Mode::Lockstep;
        let mut stop_sent = false;
        loop {
            let rec = &mut self.sinks.trace;
            let watchdog = &mut self.watchdog;
            if self.ports.drain_trace_watched(rec, |r| watchdog.row(r))? > 0 && lockstep {
                let mut c = Control::new(control_kind::RECORDED);
                c.at_seq = rec.seq_end();
                self.ports.send(c);
            }
            let mut forward = Ok(());
            self.ports
                .drain_parameters_watched(self.sinks.params.as_mut(), |p| {
                    watchdog.update(p);
                    if forward.is_ok() {
                        forward = rec.push_update(p);
                    }
                })?;
            forward.with_context(|| {
                format!(
                    "cannot record a parameter update in {}",
                    self.run.out.display()
                )
            })?;
            if rec.saw_last() && !stop_sent {
                // Every row is here: the plant may release its shared memory and exit.
                self.ports.send_stop();
                stop_sent = true;
            }
            progress.draw(rec.rows(), rec.misses(), total_restarts(self.nodes), false);
            if signals::stop_requested() {
                return Ok(Outcome::Interrupted);
            }
            self.advance_swaps();
            if let Some(b) = self.bridge.as_mut() {
                b.poll();
            }
            if let Some(outcome) = self.supervise()? {
                return Ok(outcome);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Let the swap supervisor act; a confirmed swap makes its process the controller.
    fn advance_swaps(&mut self) {
        let seq_end = self.sinks.trace.seq_end();
        let Some(ctrl) = self.nodes.iter_mut().find(|n| n.role == Role::Controller) else {
            return;
        };
        let alive = ctrl.alive();
        if let Some(p) = self.swaps.poll(seq_end, ctrl.instance, alive) {
            // Confirmed: the swapped-in process is the controller now; stop the old one.
            let old = ctrl.replace(p.child, p.instance, p.log);
            self.swaps.retire(old);
            self.watchdog.follow(Role::Controller, ctrl.instance);
        }
        // A swap that ended (confirmed, abandoned, rolled back) goes to the viewers now, at
        // its plant time; summary.json and the MCAP's attachment get its final figures.
        for rec in &self.swaps.records()[self.swaps_recorded..] {
            if let Some(e) = swap_event(rec, self.g.rate_hz) {
                // The MCAP writer's failure surfaces at the next row's push, which ends the
                // run with its message; an event is not worth ending it for here.
                let _ = self.sinks.trace.push_event(e);
            }
        }
        self.swaps_recorded = self.swaps.records().len();
    }

    /// Look at every node: the plant's end is the run's; a controller or estimator that
    /// failed (ended, or hung by the watchdog's account and killed) gets a restart scheduled
    /// after its backoff when its budget within the window allows one, else the run fails; a
    /// scheduled restart whose time has come is started.
    fn supervise(&mut self) -> Result<Option<Outcome>> {
        let at_seq = self.sinks.trace.seq_end();
        let now = Instant::now();
        for i in 0..self.nodes.len() {
            let n = &mut self.nodes[i];
            if let Some(p) = &n.pending {
                if now >= p.due {
                    self.restart(i)?;
                }
                continue;
            }
            let (cause, why) = if n.alive() {
                let Some(why) = self.watchdog.hung(n.role) else {
                    continue;
                };
                // Alive but silent: kill it (SIGKILL: a hung process may not handle SIGTERM)
                // and reap it, then restart it like one that crashed.
                n.signal(libc::SIGKILL);
                n.exited = n.child.wait().ok();
                (RestartRecord::HUNG, why)
            } else {
                let st = n.exited.expect("exited");
                if n.role == Role::Plant {
                    return Ok(Some(if st.success() {
                        Outcome::Complete
                    } else {
                        Outcome::Failed(format!(
                            "the plant node ended with {} (log {}:{})",
                            describe(&st),
                            n.log.display(),
                            log_block(&n.log, 8)
                        ))
                    }));
                }
                // A controller or estimator ends by itself (exit 0) only after the last
                // sample; any other end before the plant's is a failure.
                if st.success() {
                    continue;
                }
                (RestartRecord::CRASHED, describe(&st))
            };
            let window = Duration::from_secs_f64(n.policy.window_s);
            while n
                .restarted_at
                .front()
                .is_some_and(|t| now.duration_since(*t) >= window)
            {
                n.restarted_at.pop_front();
            }
            let in_window = n.restarted_at.len() as u32;
            if n.policy.policy == Policy::OnFailure && in_window < n.policy.max {
                let backoff = n.policy.backoff_ms_after(in_window);
                n.pending = Some(PendingRestart {
                    due: now + Duration::from_secs_f64(backoff / 1e3),
                    cause,
                    reason: why,
                    at_seq,
                });
                continue;
            }
            let budget = match n.policy.policy {
                Policy::Never => "its restart policy is never".to_string(),
                Policy::OnFailure => format!(
                    "its restart budget is spent: {in_window} restarts within the last {} s (group.restart.{}: max {} in window_s {})",
                    n.policy.window_s,
                    n.role.as_str(),
                    n.policy.max,
                    n.policy.window_s
                ),
            };
            let what = if cause == RestartRecord::HUNG {
                format!("hung ({why}) and was killed")
            } else {
                format!("ended with {why}")
            };
            return Ok(Some(Outcome::Failed(format!(
                "the {} node {what} at seq {at_seq} and {budget} (log {}:{})",
                n.role.as_str(),
                n.log.display(),
                log_block(&n.log, 8)
            ))));
        }
        Ok(None)
    }

    /// Start the new instance of node `i`, whose restart is due, and record the restart.
    fn restart(&mut self, i: usize) -> Result<()> {
        let n = &mut self.nodes[i];
        let p = n.pending.take().expect("a restart is pending");
        let (instance, node_cfg) = if n.role == Role::Controller {
            // Never an instance a swap candidate has; a swapped-in controller restarts as itself.
            (
                self.swaps.next_instance(n.instance),
                self.swaps.config_for_controller(&self.run.config),
            )
        } else {
            (n.instance + 1, self.run.config.as_path())
        };
        let (child, log) = spawn(n.role, instance, node_cfg, &self.run.out)?;
        let record = RestartRecord {
            node: n.role.as_str().to_string(),
            old_instance: n.instance,
            new_instance: instance,
            old_pid: n.child.id(),
            new_pid: child.id(),
            at_seq: p.at_seq,
            at_s: p.at_seq as f64 / self.g.rate_hz,
            reason: p.reason,
            cause: p.cause.to_string(),
            down_us: None,
            down_periods: None,
        };
        self.sinks
            .trace
            .push_event(restart_event(&record))
            .context("cannot record a restart")?;
        self.restarts.push(record);
        // The ended instance: already reaped, so this returns at once.
        let _ = n.replace(child, instance, log).wait();
        n.restarts += 1;
        n.restarted_at.push_back(Instant::now());
        self.watchdog.follow(n.role, instance);
        Ok(())
    }
}

fn total_restarts(nodes: &[NodeProc]) -> u32 {
    nodes.iter().map(|n| n.restarts).sum()
}

/// Stop the nodes in order, flush the record, end the swaps; returns the recording's counts.
fn stop(
    nodes: &mut [NodeProc],
    ports: &Ports,
    mut sinks: Sinks,
    swaps: &mut Supervisor,
    progress: &mut Progress,
) -> Result<(RecordStats, Outlets)> {
    stop_all(nodes, ports, Some(&mut sinks.trace));
    // A stopped publisher's undelivered updates stay receivable.
    let mut forward = Ok(());
    let trace = &mut sinks.trace;
    ports.drain_parameters_watched(sinks.params.as_mut(), |p| {
        if forward.is_ok() {
            forward = trace.push_update(p);
        }
    })?;
    forward.context("cannot record a parameter update")?;
    if let Some(p) = sinks.params {
        p.finish()?;
    }
    swaps.shutdown();
    let rec = &sinks.trace;
    progress.draw(rec.rows(), rec.misses(), total_restarts(nodes), true);
    progress.finish();
    Ok(sinks.trace.finish_parts()?)
}

/// summary.json, report.md with its plots, the console summary, and once each the real-time
/// set-up the nodes asked for and did not get.
fn write_outputs(
    cfg: &RunConfig,
    info: &RunInfo,
    stats: &RecordStats,
    nodes: &[NodeProc],
    restarts: &[RestartRecord],
    swaps: &Supervisor,
) -> Result<Summary> {
    let node_summaries: Vec<NodeSummary> = nodes
        .iter()
        .map(|n| NodeSummary {
            name: n.role.as_str().to_string(),
            pid: *n.pids.last().expect("spawned"),
            pids: n.pids.clone(),
            restarts: n.restarts,
            report: NodeReports::read(&info.out, n.role, n.instance),
        })
        .collect();
    let swap_records = swaps.summary_records(&info.out)?;
    let summary = Summary::build(cfg, info, stats, node_summaries, restarts, swap_records)?;
    summary.write(&info.out)?;
    if cfg.record.plots {
        summary::write_report(cfg, &info.out, &summary, stats)?;
    }
    summary::print(&summary);
    warn_rt(&summary);
    Ok(summary)
}

/// A restart as a record event.
pub fn restart_event(r: &RestartRecord) -> hysteron_telemetry::Event {
    hysteron_telemetry::Event {
        kind: "restart".into(),
        at_seq: r.at_seq,
        at_s: r.at_s,
        text: format!(
            "{} restarted: instance {} → {} ({}: {})",
            r.node, r.old_instance, r.new_instance, r.cause, r.reason
        ),
        detail: serde_json::to_value(r).unwrap_or_default(),
    }
}

/// A swap as a record event, at the first period the new controller drove, or — abandoned
/// before it drove — at the period its handover ended (or began); `None` for a swap that never
/// reached the plant (its candidate did not start). `rate_hz` places a sequence without its
/// plant time.
pub fn swap_event(
    s: &crate::swap::record::SwapRecord,
    rate_hz: f64,
) -> Option<hysteron_telemetry::Event> {
    let at_seq = s.at_seq.or(s.end_seq).or(s.begin_seq)?;
    let at_s = match (s.at_seq, s.at_s) {
        (Some(_), Some(t)) => t,
        _ => at_seq as f64 / rate_hz,
    };
    let detail = serde_json::to_value(s).unwrap_or_default();
    Some(hysteron_telemetry::Event {
        kind: "swap".into(),
        at_seq,
        at_s,
        text: format!(
            "swap {}: {} → {} ({})",
            s.swap_id,
            s.from,
            s.to,
            detail.get("outcome").and_then(|v| v.as_str()).unwrap_or("")
        ),
        detail,
    })
}

/// The run's files the MCAP carries as attachments: the resolved config, the node reports and
/// the summary (when the run wrote one).
pub fn attach_run_files(mcap: &hysteron_telemetry::McapFile, out: &Path) -> Result<()> {
    let mut files = vec![
        (out.join("config.toml"), "application/toml"),
        (out.join("summary.json"), "application/json"),
    ];
    if let Ok(dir) = std::fs::read_dir(out.join("nodes")) {
        let mut reports: Vec<PathBuf> = dir
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        reports.sort();
        files.extend(reports.into_iter().map(|p| (p, "application/json")));
    }
    for (path, media) in files {
        let Ok(data) = std::fs::read(&path) else {
            continue;
        };
        let name = path
            .strip_prefix(out)
            .unwrap_or(&path)
            .display()
            .to_string();
        mcap.attach(&name, media, data)?;
    }
    Ok(())
}

/// Add the run's files to the MCAP and close it; stop the live view. (The swaps went out as
/// events when each ended.)
fn close_outlets(
    outlets: Outlets,
    out: &Path,
    summary: Option<&Summary>,
    group: &str,
) -> Result<()> {
    if let Some(live) = outlets.live {
        let st = live.finish();
        live_file::remove(group);
        if st.dropped > 0 {
            eprintln!(
                "hysteron: the live view dropped {} of {} records (a client or the feed was behind; the files have every one)",
                st.dropped,
                st.dropped + st.sent
            );
        }
    }
    let Some(mcap) = outlets.mcap else {
        return Ok(());
    };
    let path = mcap.path().to_path_buf();
    let fill = (|| -> Result<()> {
        if let Some(s) = summary {
            let mut meta = std::collections::BTreeMap::new();
            meta.insert("group".to_string(), s.group.clone());
            meta.insert("controller".to_string(), s.controller.clone());
            meta.insert("mode".to_string(), s.mode.clone());
            meta.insert("rate_hz".to_string(), s.rate_hz.to_string());
            meta.insert("outcome".to_string(), s.outcome.clone());
            mcap.metadata("hysteron.run", meta)?;
        }
        attach_run_files(&mcap, out)
    })();
    let finished = mcap.finish();
    fill.with_context(|| format!("cannot complete {}", path.display()))?;
    finished.with_context(|| format!("cannot complete {}", path.display()))?;
    Ok(())
}

/// Where a running group's live address is kept for `hysteron status`: a file per group in
/// the user's IPC folder, written when the live view starts and removed when it stops.
pub mod live_file {
    use std::path::PathBuf;

    fn path(group: &str) -> PathBuf {
        crate::transport::root::location()
            .dir
            .join("live")
            .join(group)
    }

    /// Best effort: `status` then does not show the address.
    pub fn write(group: &str, url: &str) {
        let p = path(group);
        if let Some(d) = p.parent() {
            let _ = std::fs::create_dir_all(d);
        }
        let _ = std::fs::write(p, url);
    }

    /// Forget the address.
    pub fn remove(group: &str) {
        let _ = std::fs::remove_file(path(group));
    }

    /// The address of `group`'s live view, if one was started.
    pub fn read(group: &str) -> Option<String> {
        std::fs::read_to_string(path(group))
            .ok()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    }
}

/// The nodes' real-time set-up went to their logs; say once here what was not granted.
fn warn_rt(summary: &Summary) {
    let mut warned = std::collections::BTreeSet::new();
    for n in &summary.nodes {
        let Some(report) = &n.report else { continue };
        for w in &report.rt().warnings {
            if warned.insert(w.clone()) {
                eprintln!("hysteron: warning: {} node: {w}", n.name);
            }
        }
    }
}

fn wait_exit(n: &mut NodeProc, timeout: Duration, ports: &Ports, rec: &mut Option<&mut Recorder>) {
    let until = Instant::now() + timeout;
    while n.alive() && Instant::now() < until {
        if let Some(r) = rec.as_deref_mut() {
            let _ = ports.drain_trace(r);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if n.alive() {
        n.signal(libc::SIGKILL);
        let _ = n.child.wait();
        n.exited = n.child.try_wait().ok().flatten();
    }
}

/// Stop in order: the plant first — it ends its period, publishes the row flagged LAST and
/// waits; once the recorder has that row the plant is told STOP and exits — then the rest.
fn stop_all(nodes: &mut [NodeProc], ports: &Ports, mut rec: Option<&mut Recorder>) {
    for n in nodes.iter_mut().filter(|n| n.role == Role::Plant) {
        n.signal(libc::SIGTERM);
        let until = Instant::now() + Duration::from_secs(3);
        while let Some(r) = rec.as_deref_mut() {
            let _ = ports.drain_trace(r);
            if r.saw_last() || !n.alive() || Instant::now() > until {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        ports.send_stop();
        wait_exit(n, Duration::from_secs(3), ports, &mut rec);
    }
    if let Some(r) = rec.as_deref_mut() {
        let _ = ports.drain_trace(r);
    }
    for n in nodes.iter_mut().filter(|n| n.role != Role::Plant) {
        n.signal(libc::SIGTERM);
    }
    for n in nodes.iter_mut().filter(|n| n.role != Role::Plant) {
        wait_exit(n, Duration::from_secs(3), ports, &mut rec);
    }
}

/// `hysteron status`: the calling user's running groups and their nodes.
pub fn status() -> Result<String> {
    transport::quiet_iceoryx();
    let groups = transport::running_groups()?;
    let mut s = String::new();
    if groups.is_empty() {
        // Each user has its own IPC root: another user's groups are not listed.
        let ipc = transport::root::location();
        s.push_str(&format!(
            "no hysteron group of yours is running (uid {}, {})\n",
            ipc.uid,
            ipc.root.display()
        ));
        return Ok(s);
    }
    for (group, nodes) in groups {
        s.push_str(&format!("group {group}\n"));
        if let Some(url) = live_file::read(&group) {
            s.push_str(&format!("  live        {url}\n"));
        }
        for n in nodes {
            s.push_str(&format!(
                "  {:<11} instance {:<3} pid {}\n",
                n.role, n.instance, n.pid
            ));
        }
    }
    Ok(s)
}

/// `hysteron stop` here: SIGINT to the launcher of `group`, what Ctrl-C in its terminal
/// does; returns the exit code (0 stopping, 3 no such group).
pub fn stop_local(group: &str) -> u8 {
    transport::quiet_iceoryx();
    let launcher = transport::running_groups()
        .ok()
        .and_then(|mut m| m.remove(group))
        .unwrap_or_default()
        .into_iter()
        .find(|n| n.role == Role::Launcher.as_str());
    match launcher {
        Some(n) => {
            // SAFETY: a signal to a process of this user's group.
            unsafe { libc::kill(n.pid, libc::SIGINT) };
            println!(
                "hysteron stop: group {group} is stopping (launcher pid {})",
                n.pid
            );
            0
        }
        None => {
            eprintln!("hysteron stop: group {group:?} is not running (see `hysteron status`)");
            3
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swaps_and_restarts_become_events_at_their_plant_time() {
        let mut s = crate::swap::record::SwapRecord {
            at_seq: Some(1500),
            swap_id: 2,
            from: "l1".into(),
            to: "mrac".into(),
            ..Default::default()
        };
        let e = swap_event(&s, 1000.0).expect("a swap that drove is an event");
        assert_eq!((e.kind.as_str(), e.at_seq, e.at_s), ("swap", 1500, 1.5));
        assert!(e.text.contains("l1 → mrac"), "{}", e.text);
        s.at_s = Some(1.25);
        assert_eq!(
            swap_event(&s, 1000.0).unwrap().at_s,
            1.25,
            "its own time first"
        );
        // Abandoned before it drove: at the end of its handover.
        s.at_seq = None;
        s.end_seq = Some(1700);
        let e = swap_event(&s, 1000.0).expect("an abandoned swap is an event");
        assert_eq!((e.at_seq, e.at_s), (1700, 1.7));
        s.end_seq = None;
        assert!(
            swap_event(&s, 1000.0).is_none(),
            "a swap that never reached the plant has no time"
        );
        let r = RestartRecord {
            node: "controller".into(),
            old_instance: 1,
            new_instance: 2,
            old_pid: 10,
            new_pid: 11,
            at_seq: 700,
            at_s: 0.7,
            reason: "signal 9".into(),
            cause: RestartRecord::CRASHED.to_string(),
            down_us: None,
            down_periods: None,
        };
        let e = restart_event(&r);
        assert_eq!((e.kind.as_str(), e.at_seq, e.at_s), ("restart", 700, 0.7));
        assert_eq!(e.detail["new_pid"], 11);
    }

    /// The default config's watchdog, judging after 5 periods (1 kHz) and `min_ms` of wall
    /// time.
    fn watchdog(min_ms: f64) -> Watchdog {
        let cfg = config::load(
            &config::Input::Embedded,
            &[
                "group.watchdog_periods=5".into(),
                format!("group.watchdog_min_ms={min_ms}"),
            ],
        )
        .unwrap()
        .config;
        Watchdog::new(&cfg)
    }

    /// The periods alone.
    fn watchdog_of_5() -> Watchdog {
        watchdog(0.0)
    }

    #[test]
    fn the_watchdog_waits_its_wall_time_floor_however_many_periods_passed() {
        let mut w = watchdog(200.0);
        w.row(&row(0, 0, 1));
        for k in 1..40 {
            w.row(&row(k, trace_flags::MISSED, 0));
        }
        // 39 silent periods and 10 ms: a host stall of a healthy node, not a hang.
        std::thread::sleep(Duration::from_millis(10));
        assert!(w.hung(Role::Controller).is_none());
        std::thread::sleep(Duration::from_millis(200));
        let why = w.hung(Role::Controller).expect("hung");
        assert!(why.starts_with("no valid command for 39 periods"), "{why}");
    }

    fn row(seq: u64, flags: u32, controller_id: u32) -> TraceRow {
        TraceRow {
            seq,
            flags,
            controller_id,
            ..TraceRow::new()
        }
    }

    #[test]
    fn the_watchdog_judges_only_an_instance_that_drove_and_in_wall_time_too() {
        let mut w = watchdog_of_5();
        // A starting instance that never drove is not judged.
        for k in 0..10 {
            w.row(&row(k, trace_flags::MISSED, 0));
        }
        assert!(w.hung(Role::Controller).is_none());
        w.row(&row(10, 0, 1));
        for k in 11..20 {
            w.row(&row(
                k,
                trace_flags::MISSED | trace_flags::INVALID_COMMAND,
                0,
            ));
        }
        // Nine silent rows in a moment: not yet (replayed rows are not wall time).
        assert!(w.hung(Role::Controller).is_none());
        std::thread::sleep(Duration::from_millis(10));
        let why = w.hung(Role::Controller).expect("hung");
        assert!(why.starts_with("no valid command for 9 periods"), "{why}");
        // A valid command ends the silence; a new instance starts over.
        w.row(&row(20, 0, 1));
        assert!(w.hung(Role::Controller).is_none());
        w.follow(Role::Controller, 2);
        for k in 21..40 {
            w.row(&row(k, trace_flags::MISSED, 0));
        }
        assert!(w.hung(Role::Controller).is_none());
    }

    #[test]
    fn periods_the_plant_itself_ran_late_or_skipped_are_no_controller_silence() {
        let mut w = watchdog_of_5();
        w.row(&row(0, 0, 1));
        for k in 1..40 {
            let own = if k % 2 == 0 {
                trace_flags::OVERRUN
            } else {
                trace_flags::SKIPPED
            };
            w.row(&row(k, trace_flags::MISSED | own, 0));
        }
        std::thread::sleep(Duration::from_millis(10));
        assert!(w.hung(Role::Controller).is_none());
        for k in 40..46 {
            w.row(&row(k, trace_flags::MISSED, 0));
        }
        std::thread::sleep(Duration::from_millis(10));
        assert!(w.hung(Role::Controller).is_some());
    }

    #[test]
    fn a_warming_up_estimator_is_judged_by_its_heartbeat() {
        let mut w = watchdog_of_5();
        let limit = 5 + w.estimator_interval;
        w.follow(Role::Estimator, 2);
        let beat = ParameterUpdate {
            estimator_instance: 2,
            flags: crate::samples::parameter_flags::ACK_ONLY,
            ..ParameterUpdate::new()
        };
        // Heartbeats every interval keep it alive however long it warms up.
        let mut k = 0;
        for _ in 0..5 {
            w.update(&beat);
            for _ in 0..w.estimator_interval {
                w.row(&row(k, 0, 1));
                k += 1;
            }
            std::thread::sleep(Duration::from_millis(2));
            assert!(w.hung(Role::Estimator).is_none(), "row {k}");
        }
        // Rows replayed after a stall of the plant are no silence of its own.
        for _ in 0..limit {
            w.row(&row(k, trace_flags::OVERRUN, 1));
            k += 1;
        }
        std::thread::sleep(Duration::from_millis(limit + 5));
        assert!(w.hung(Role::Estimator).is_none(), "replayed rows");
        // Then it hangs: judged once the limit passed in rows and in wall time.
        for _ in 0..limit {
            w.row(&row(k, 0, 1));
            k += 1;
        }
        std::thread::sleep(Duration::from_millis(limit + 5));
        let why = w.hung(Role::Estimator).expect("hung");
        assert!(why.starts_with("no parameter update for"), "{why}");
        // A heartbeat of another instance is not this one's.
        w.update(&ParameterUpdate {
            estimator_instance: 1,
            ..beat
        });
        assert!(w.hung(Role::Estimator).is_some());
    }
}
