//! The launcher's side of a swap: take requests (`hysteron swap`) and the config's scheduled
//! swaps, start the candidate process, prepare the plant, watch the candidate, stop the old
//! process once the plant confirms (or the candidate once it is abandoned), answer the
//! requester and keep the record for `summary.json`.
//!
//! One swap runs at a time; requests that arrive meanwhile wait in a short queue. The
//! launcher never sits in the loop: every decision at the sample level is the plant's
//! ([`super::plant`]); the launcher acts on processes and on time-outs.

use super::channel::{self, ExchangePub, ExchangeSub, MsgPub, MsgSub, Services};
use super::config::{at_seq, candidate_controller, HandoverMode, SwapSpec};
use super::controller::{ENV_LIVE_PRIORITY, ENV_SWAP_ID};
use super::messages::{
    count, flags as mflags, value, Exchange, MsgKind, Outcome, Reason, SwapMsg, UnknownCode,
};
use super::record::SwapRecord;
use crate::clock::now_ns;
use crate::config::group::Mode;
use crate::config::{self, Input, Loaded, RunConfig};
use crate::node::controller::fault::ENV_FAULT;
use crate::process::{describe, log_line, signal, spawn_node, NodeSpawn};
use crate::samples::Sample;
use crate::transport::Endpoint;
use anyhow::{Context, Result};
use controllers::{ControllerConfig, ControllerKind};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

/// Requests waiting while a swap runs.
const QUEUE: usize = 8;
/// Realtime: a scheduled swap's candidate is started this long before its `at_s`.
const SCHEDULED_LEAD_S: f64 = 0.5;
/// How long the launcher waits for the plant's word after it aborted a swap.
const ABORT_GRACE: Duration = Duration::from_secs(2);

/// The controller that drives the plant, as the launcher knows it.
#[derive(Debug, Clone)]
struct Active {
    instance: u32,
    kind: ControllerKind,
    controller: ControllerConfig,
    /// Config a restart of this controller must use (None: the run's config).
    config_path: Option<PathBuf>,
}

#[derive(Debug, Clone)]
struct Pending {
    spec: SwapSpec,
    request: u64,
    requested_ns: u64,
    index: u32,
}

struct InFlight {
    swap_id: u32,
    pending: Pending,
    from: Active,
    to_kind: ControllerKind,
    controller: ControllerConfig,
    mode: HandoverMode,
    instance: u32,
    child: Child,
    log: PathBuf,
    started: Instant,
    ready_ns: Option<u64>,
    begin: Option<SwapMsg>,
    switched: Option<SwapMsg>,
    failed_text: Option<String>,
    abort: Option<(String, Instant)>,
}

/// A confirmed swap: the launcher's controller entry now is this process; hand the old
/// process to [`Supervisor::retire`].
#[derive(Debug)]
pub struct Promotion {
    /// The new controller process.
    pub child: Child,
    /// Its instance number.
    pub instance: u32,
    /// Its log file.
    pub log: PathBuf,
}

/// The launcher's swap supervisor.
pub struct Supervisor {
    group: String,
    out: PathBuf,
    base_config: PathBuf,
    cfg: RunConfig,
    _services: Services,
    _exchange: crate::transport::PubSub<Exchange>,
    msg_pub: MsgPub,
    msg_sub: MsgSub,
    ex_pub: ExchangePub,
    ex_sub: ExchangeSub,
    active: Active,
    floor: u32,
    next_swap_id: u32,
    next_scheduled: usize,
    queue: VecDeque<Pending>,
    current: Option<InFlight>,
    records: Vec<SwapRecord>,
    retiring: Vec<(Child, Instant)>,
    done: Option<Done>,
}

/// The plant's `DONE` for the swap in flight, its codes decoded.
#[derive(Debug, Clone, Copy)]
struct Done {
    msg: SwapMsg,
    outcome: Outcome,
    reason: Reason,
}

impl Supervisor {
    /// Create the group's swap services (after the transport's stale clean-up succeeded, so
    /// leftovers of a killed run are removed first) and take the run's scheduled swaps.
    pub fn new(ep: &Endpoint, loaded: &Loaded, base_config: &Path, out: &Path) -> Result<Self> {
        channel::remove_stale(ep);
        let services = Services::new(ep, true)?;
        let exchange = Services::exchange(ep, true)?;
        let cfg = loaded.config.clone();
        Ok(Supervisor {
            ex_pub: channel::exchange_pub(&exchange)?,
            ex_sub: channel::exchange_sub(&exchange)?,
            _exchange: exchange,
            group: cfg.group.name.clone(),
            out: out.to_path_buf(),
            base_config: base_config.to_path_buf(),
            msg_pub: services.msg_pub()?,
            msg_sub: services.msg_sub()?,
            _services: services,
            active: Active {
                instance: 1,
                kind: cfg.controller.kind,
                controller: cfg.controller.clone(),
                config_path: None,
            },
            floor: 1,
            next_swap_id: 1,
            next_scheduled: 0,
            queue: VecDeque::new(),
            current: None,
            records: Vec::new(),
            retiring: Vec::new(),
            done: None,
            cfg,
        })
    }

    /// The config a restarted controller must be given (the swapped-in one, once confirmed).
    pub fn config_for_controller<'a>(&'a self, run_config: &'a Path) -> &'a Path {
        self.active.config_path.as_deref().unwrap_or(run_config)
    }

    /// Instance number for a restarted controller: never one a candidate has.
    pub fn next_instance(&mut self, current: u32) -> u32 {
        self.floor = self.floor.max(current) + 1;
        self.floor
    }

    /// Swaps recorded so far.
    pub fn records(&self) -> &[SwapRecord] {
        &self.records
    }

    /// The swaps of the run for `summary.json`, with their trace-derived counts (see
    /// [`super::record::finalize`]).
    pub fn summary_records(&self, out: &Path) -> Result<Vec<SwapRecord>> {
        let g = &self.cfg.group;
        let half_window_us = 0.5 * g.command_window * g.period_s() * 1e6;
        super::record::finalize(out, &self.records, g.rate_hz, half_window_us)
    }

    /// A swap is running.
    pub fn busy(&self) -> bool {
        self.current.is_some()
    }

    fn reply(
        &self,
        kind: MsgKind,
        request: u64,
        outcome: Option<Outcome>,
        swap_id: u32,
        to_id: u32,
        text: &str,
    ) {
        if request == 0 {
            return;
        }
        let mut m = Exchange::new(kind);
        m.request = request;
        if let Some(o) = outcome {
            m.set_outcome(o);
        }
        m.swap_id = swap_id;
        m.to_id = to_id;
        m.set_text(text);
        channel::send(&self.ex_pub, &m);
    }

    fn refuse(&self, request: u64, why: &str) {
        self.reply(MsgKind::Result, request, Some(Outcome::Refused), 0, 0, why);
    }

    /// Call from the launcher's loop (every few ms). `seq_end`: the recorder's position;
    /// `controller`: the instance of the launcher's controller entry and whether it runs.
    pub fn poll(
        &mut self,
        seq_end: u64,
        controller: u32,
        controller_alive: bool,
    ) -> Option<Promotion> {
        if self.current.is_none() && controller != self.active.instance {
            // Restarted by the supervisor: same kind and config, new instance.
            self.active.instance = controller;
            self.floor = self.floor.max(controller);
        }
        while let Ok(Some(m)) = self.ex_sub.receive() {
            if m.layout_ok() && m.kind() == Ok(MsgKind::Request) {
                self.take_request(&m);
            }
        }
        while let Ok(Some(m)) = self.msg_sub.receive() {
            if m.layout_ok() {
                self.on_message(&m);
            }
        }
        let mut promotion = None;
        if self.current.is_some() {
            promotion = self.watch(controller, controller_alive);
        }
        if self.current.is_none() {
            self.start_next(seq_end);
        }
        self.reap(false);
        promotion
    }

    /// A message whose codes this version does not know is ignored, and said on stderr.
    fn ignore(m: &SwapMsg, e: UnknownCode) {
        eprintln!(
            "hysteron: swap {}: ignored a message of the swap service: {e}",
            m.swap_id
        );
    }

    fn on_message(&mut self, m: &SwapMsg) {
        let kind = match m.kind() {
            Ok(k) => k,
            Err(e) => return Self::ignore(m, e),
        };
        match kind {
            MsgKind::Ready => {
                if let Some(c) = &mut self.current {
                    if m.swap_id == c.swap_id && m.to_id == c.instance {
                        c.ready_ns = Some(m.stamp_ns);
                    }
                }
            }
            MsgKind::Failed => {
                if let Some(c) = &mut self.current {
                    if m.swap_id == c.swap_id {
                        c.failed_text = Some(m.text().to_string());
                    }
                }
            }
            MsgKind::Begin => {
                if let Some(c) = &mut self.current {
                    if m.swap_id == c.swap_id && c.begin.is_none() {
                        c.begin = Some(*m);
                    }
                }
            }
            MsgKind::Switched => {
                if let Some(c) = &mut self.current {
                    if m.swap_id == c.swap_id {
                        c.switched = Some(*m);
                    }
                }
            }
            MsgKind::Done
                if self
                    .current
                    .as_ref()
                    .is_some_and(|c| c.swap_id == m.swap_id) =>
            {
                match (m.outcome(), m.reason()) {
                    (Ok(outcome), Ok(reason)) => {
                        self.done = Some(Done {
                            msg: *m,
                            outcome,
                            reason,
                        })
                    }
                    (Err(e), _) | (_, Err(e)) => Self::ignore(m, e),
                }
            }
            _ => {}
        }
    }

    fn take_request(&mut self, m: &Exchange) {
        let spec: SwapSpec = match toml::from_str(m.text()) {
            Ok(s) => s,
            Err(e) => {
                self.refuse(
                    m.request,
                    &format!("malformed swap request: {}", e.message().trim()),
                );
                return;
            }
        };
        // Validated against the kind that will be running when it starts: the last queued.
        let from = self
            .queue
            .back()
            .map(|p| p.spec.controller)
            .or(self.current.as_ref().map(|c| c.to_kind))
            .unwrap_or(self.active.kind);
        if let Err(e) = spec.validate("swap", &self.cfg, from) {
            self.refuse(m.request, &format!("`{}` = {}: {}", e.key, e.value, e.fix));
            return;
        }
        if self.queue.len() >= QUEUE {
            self.refuse(
                m.request,
                &format!("{QUEUE} swaps are already waiting; try again later"),
            );
            return;
        }
        self.queue.push_back(Pending {
            spec,
            request: m.request,
            requested_ns: m.stamp_ns,
            index: 0,
        });
    }

    fn start_next(&mut self, seq_end: u64) {
        let rate = self.cfg.group.rate_hz;
        let lockstep = self.cfg.group.mode == Mode::Lockstep;
        let next = if let Some(spec) = self.cfg.swap.get(self.next_scheduled) {
            let due = at_seq(spec.at_s.unwrap_or(0.0), rate);
            let lead = if lockstep {
                0
            } else {
                (SCHEDULED_LEAD_S * rate) as u64
            };
            if seq_end + lead >= due {
                self.next_scheduled += 1;
                Some(Pending {
                    spec: spec.clone(),
                    request: 0,
                    requested_ns: now_ns(),
                    index: self.next_scheduled as u32,
                })
            } else {
                None
            }
        } else {
            None
        };
        let Some(p) = next.or_else(|| self.queue.pop_front()) else {
            return;
        };
        if let Err(e) = self.start(p.clone()) {
            let why = format!("{e:#}");
            self.reply(
                MsgKind::Result,
                p.request,
                Some(Outcome::Abandoned),
                0,
                0,
                &why,
            );
            if p.index > 0 {
                let mut m = SwapMsg::new(MsgKind::Abort);
                m.index = p.index;
                channel::send(&self.msg_pub, &m);
            }
            self.records.push(SwapRecord::not_started(
                &p.spec,
                self.active.kind,
                self.active.instance,
                p.index,
                why,
            ));
        }
    }

    fn write_config(&self, swap_id: u32, sets: &[String], suffix: &str) -> Result<PathBuf> {
        let loaded = config::load(&Input::File(self.base_config.clone()), sets)?;
        let dir = self.out.join("swaps");
        std::fs::create_dir_all(&dir)?;
        let path = dir.join(format!("swap-{swap_id}{suffix}.toml"));
        std::fs::write(&path, loaded.resolved_text)?;
        Ok(path)
    }

    fn start(&mut self, p: Pending) -> Result<()> {
        let swap_id = self.next_swap_id;
        self.next_swap_id += 1;
        let from = self.active.clone();
        let controller = candidate_controller(&self.cfg.controller, &p.spec, "swap")
            .map_err(|e| anyhow::anyhow!("`{}` = {}: {}", e.key, e.value, e.fix))?;
        let mode = p.spec.mode(from.kind);
        let import = mode == HandoverMode::Import;
        let identical = import
            && serde_json::to_value(&controller).ok()
                == serde_json::to_value(&from.controller).ok();
        let prio = self.cfg.group.scheduling.fifo_priority;
        let mut sets = p.spec.sets();
        // The candidate shares the running controller's core: one priority below it until the
        // plant confirms, so its start-up never preempts the command that drives. (A restart
        // after the swap uses the config with the run's priority, written at confirmation.)
        if prio > 1 {
            sets.push(format!("group.scheduling.fifo_priority={}", prio - 1));
        }
        let start_config = self.write_config(swap_id, &sets, "-start")?;
        let instance = self.floor.max(from.instance) + 1;
        self.floor = instance;
        let (child, log) = self.spawn(instance, &start_config, swap_id, &p.spec, prio)?;

        let mut m = SwapMsg::new(MsgKind::Prepare);
        m.swap_id = swap_id;
        m.from_id = from.instance;
        m.to_id = instance;
        m.flags = if import { mflags::EXPORT } else { 0 }
            | if identical {
                mflags::EXPECT_IDENTICAL
            } else {
                0
            };
        m.index = p.index;
        m.seq = if p.index > 0 {
            at_seq(p.spec.at_s.unwrap_or(0.0), self.cfg.group.rate_hz)
        } else {
            0
        };
        m.warm_periods = p.spec.warm_periods(from.kind);
        m.confirm_periods = p.spec.confirm_periods;
        m.max_misses = p.spec.max_misses;
        channel::send(&self.msg_pub, &m);
        self.reply(MsgKind::Accepted, p.request, None, swap_id, instance, "");
        self.current = Some(InFlight {
            swap_id,
            to_kind: p.spec.controller,
            pending: p,
            from,
            controller,
            mode,
            instance,
            child,
            log,
            started: Instant::now(),
            ready_ns: None,
            begin: None,
            switched: None,
            failed_text: None,
            abort: None,
        });
        self.done = None;
        Ok(())
    }

    fn spawn(
        &self,
        instance: u32,
        cfg_path: &Path,
        swap_id: u32,
        spec: &SwapSpec,
        prio: i32,
    ) -> Result<(Child, PathBuf)> {
        let mut env = vec![
            (ENV_SWAP_ID, swap_id.to_string()),
            (ENV_LIVE_PRIORITY, prio.max(0).to_string()),
        ];
        if let Some(f) = &spec.fault {
            env.push((ENV_FAULT, f.encode()));
        }
        spawn_node(&NodeSpawn {
            role: "controller",
            instance,
            config: cfg_path,
            out: &self.out,
            env: &env,
        })
        .context("cannot start the new controller process")
    }

    fn abort(&mut self, why: String) {
        let Some(c) = &mut self.current else { return };
        if c.abort.is_some() {
            return;
        }
        let mut m = SwapMsg::new(MsgKind::Abort);
        m.swap_id = c.swap_id;
        m.index = c.pending.index;
        channel::send(&self.msg_pub, &m);
        c.abort = Some((why, Instant::now()));
    }

    fn watch(&mut self, controller: u32, controller_alive: bool) -> Option<Promotion> {
        if let Some(done) = self.done.take() {
            return self.finish(Some(done));
        }
        let c = self.current.as_mut().expect("in flight");
        let connect = Duration::from_secs_f64(self.cfg.group.connect_timeout_s);
        let why = if let Ok(Some(st)) = c.child.try_wait() {
            let text = c.failed_text.clone().unwrap_or_default();
            Some(if c.ready_ns.is_none() {
                format!(
                    "the new controller did not start: it ended with {} ({}log {}: {})",
                    describe(&st),
                    if text.is_empty() {
                        String::new()
                    } else {
                        format!("{text}; ")
                    },
                    c.log.display(),
                    log_line(&c.log, 3)
                )
            } else {
                format!(
                    "the new controller ended with {} during the handover (log {}: {})",
                    describe(&st),
                    c.log.display(),
                    log_line(&c.log, 3)
                )
            })
        } else if c.ready_ns.is_none() && c.started.elapsed() > connect {
            Some(format!(
                "the new controller did not connect within {} s (group.connect_timeout_s); log {}: {}",
                self.cfg.group.connect_timeout_s,
                c.log.display(),
                log_line(&c.log, 3)
            ))
        } else if c.started.elapsed() > Duration::from_secs_f64(c.pending.spec.timeout_s) {
            Some(format!(
                "the handover did not finish within {} s (timeout_s)",
                c.pending.spec.timeout_s
            ))
        } else if controller != c.from.instance || !controller_alive {
            Some("the running controller ended during the handover; it is restarted by the supervisor".into())
        } else {
            None
        };
        if let Some(why) = why {
            self.abort(why);
        }
        let c = self.current.as_ref().expect("in flight");
        if let Some((_, at)) = &c.abort {
            if at.elapsed() > ABORT_GRACE {
                return self.finish(None);
            }
        }
        None
    }

    fn finish(&mut self, done: Option<Done>) -> Option<Promotion> {
        let c = self.current.take().expect("in flight");
        let code = done.map_or(
            if c.switched.is_some() {
                Outcome::RolledBack
            } else {
                Outcome::Abandoned
            },
            |d| d.outcome,
        );
        let reason_text = match (&done, &c.abort, &c.failed_text) {
            (Some(d), _, _) if d.outcome == Outcome::Confirmed => String::new(),
            (_, Some((why, _)), _) => why.clone(),
            (Some(d), None, Some(t)) if d.reason == Reason::CandidateFailed => {
                format!("the new controller gave up: {t}")
            }
            (Some(d), None, _) => explain(d.reason, &d.msg),
            (None, None, _) => "no answer from the plant".into(),
        };
        self.conclude(&c, done.as_ref().map(|d| &d.msg), code, reason_text);
        if code == Outcome::Confirmed {
            let restart_config = match self.write_config(c.swap_id, &c.pending.spec.sets(), "") {
                Ok(p) => Some(p),
                Err(_) => Some(
                    self.out
                        .join("swaps")
                        .join(format!("swap-{}-start.toml", c.swap_id)),
                ),
            };
            self.active = Active {
                instance: c.instance,
                kind: c.to_kind,
                controller: c.controller.clone(),
                config_path: restart_config,
            };
            return Some(Promotion {
                child: c.child,
                instance: c.instance,
                log: c.log,
            });
        }
        signal(&c.child, libc::SIGTERM);
        self.retiring.push((c.child, Instant::now()));
        channel::remove_dead_nodes(&self.group);
        None
    }

    /// Record how the swap in flight `c` ended and answer its requester with the record.
    fn conclude(&mut self, c: &InFlight, done: Option<&SwapMsg>, code: Outcome, reason: String) {
        let rec = SwapRecord::finished(
            c.swap_id,
            &c.pending.spec,
            c.pending.index,
            (c.from.kind, c.from.instance),
            (c.to_kind, c.instance),
            c.mode,
            c.pending.requested_ns,
            c.ready_ns,
            c.begin.as_ref(),
            done,
            code,
            reason,
        );
        let json = serde_json::to_string(&rec).unwrap_or_default();
        self.reply(
            MsgKind::Result,
            c.pending.request,
            Some(code),
            c.swap_id,
            c.instance,
            &json,
        );
        self.records.push(rec);
    }

    /// Stop the process a confirmed swap replaced.
    pub fn retire(&mut self, old: Child) {
        signal(&old, libc::SIGTERM);
        self.retiring.push((old, Instant::now()));
    }

    fn reap(&mut self, all: bool) {
        let grace = Duration::from_secs(3);
        self.retiring.retain_mut(|(child, since)| {
            if let Ok(Some(_)) = child.try_wait() {
                return false;
            }
            if all || since.elapsed() > grace {
                if since.elapsed() > grace {
                    signal(child, libc::SIGKILL);
                    let _ = child.wait();
                    return false;
                }
                return true;
            }
            true
        });
    }

    /// The run ends: abandon a swap in flight, stop every process this supervisor started
    /// that is not the launcher's controller entry, answer waiting requesters.
    pub fn shutdown(&mut self) {
        if let Some(c) = &mut self.current {
            signal(&c.child, libc::SIGTERM);
        }
        if self.current.is_some() {
            let mut c = self.current.take().expect("in flight");
            let until = Instant::now() + Duration::from_secs(2);
            while Instant::now() < until && matches!(c.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(5));
            }
            if matches!(c.child.try_wait(), Ok(None)) {
                signal(&c.child, libc::SIGKILL);
                let _ = c.child.wait();
            }
            let done = self.done.map(|d| d.msg);
            self.conclude(
                &c,
                done.as_ref(),
                Outcome::Interrupted,
                "the run ended before the handover did".into(),
            );
        }
        for p in std::mem::take(&mut self.queue) {
            self.reply(
                MsgKind::Result,
                p.request,
                Some(Outcome::Interrupted),
                0,
                0,
                "the run ended before this swap could start",
            );
        }
        let until = Instant::now() + Duration::from_secs(3);
        while !self.retiring.is_empty() && Instant::now() < until {
            self.reap(true);
            std::thread::sleep(Duration::from_millis(5));
        }
        for (child, _) in &mut self.retiring {
            signal(child, libc::SIGKILL);
            let _ = child.wait();
        }
        self.retiring.clear();
    }
}

/// A person-readable reason from the plant's `DONE` `d` (its `reason`, decoded).
pub fn explain(reason: Reason, d: &SwapMsg) -> String {
    let seq = d.counts[count::SEQ];
    let v = d.values[value::VALUE];
    match reason {
        Reason::InvalidCommand => {
            format!("the new controller sent an invalid command (v = {v}) at seq {seq}")
        }
        Reason::MissedDeadlines => {
            format!("the new controller missed {v} deadlines in a row (the last at seq {seq})")
        }
        Reason::NotReproduced => format!(
            "with the imported state and the same config the new controller's command differed \
             from the running one's by {v:e} relative at seq {seq} (tolerance 1e-9)"
        ),
        Reason::StateLost => {
            format!("the exported state did not reach the new controller ({v} attempts)")
        }
        Reason::CandidateFailed => "the new controller gave up".into(),
        Reason::Aborted => "aborted by the launcher".into(),
        Reason::None => String::new(),
    }
}
