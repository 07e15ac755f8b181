//! The bridge process of a group (`hysteron bridge-node`, started by the launcher).
//!
//! It opens its own subscribers on the group's `trace`, `parameters` and `swap_request`
//! services — beside the launcher's recorder, never in the loop: the plant publishes to every
//! subscriber without waiting for any (safe overflow), so a bridge that stalls or dies loses
//! only its own rows. It runs at normal priority (SCHED_OTHER) on the cores the loop is not
//! pinned to (all of them when the loop holds every core). Every few ms it republishes what
//! arrived, answers queries, and at its status interval lists the group's nodes: a node that
//! appeared or went away (a restart, a swap) is an event.
//!
//! It ends on SIGTERM/SIGINT (the launcher stops it after the run's outputs are written): it
//! then publishes `summary.json` of the run folder when there is one.

use crate::keys::{self, key};
use crate::{json, session, BridgeError};
use hysteron_base::clock::now_ns;
use hysteron_base::samples::{trace_flags, ParameterUpdate, Sample, TraceRow};
use hysteron_base::signals;
use hysteron_base::swap::channel::{self, ExchangeSub, Services};
use hysteron_base::swap::messages::{Exchange, MsgKind, Outcome};
use hysteron_base::transport::{self, Endpoint, Svc};
use hysteron_config::bridge::BridgeConfig;
use hysteron_config::group::GroupConfig;
use hysteron_config::swap::SwapSpec;
use hysteron_config::{Input, RunConfig};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::query::Query;
use zenoh::Wait;

/// Role name of the bridge's iceoryx2 node (`hysteron/<group>/bridge/<instance>`).
pub const ROLE: &str = "bridge";

/// Exit codes carried in a command's answer, the local commands' own.
pub mod exit {
    /// Done (a confirmed swap, a stop under way).
    pub const OK: u8 = 0;
    /// Abandoned, rolled back or interrupted.
    pub const ABANDONED: u8 = 1;
    /// Refused: invalid request, or commands are off.
    pub const REFUSED: u8 = 2;
    /// The group did not answer.
    pub const UNREACHABLE: u8 = 3;
}

/// What the launcher gives the bridge.
#[derive(Debug, Clone)]
pub struct Options {
    /// The run's resolved config.
    pub config: PathBuf,
    /// The run folder (for `summary.json`).
    pub out: PathBuf,
    /// Instance number (1, 2, … across restarts).
    pub instance: u32,
}

/// The keys the bridge publishes on, each with a declared publisher.
const PUBLISHED: [&str; 5] = [
    keys::TRACE,
    keys::PARAMETERS,
    keys::EVENTS,
    keys::STATUS,
    keys::SUMMARY,
];

/// How often the bridge looks at its subscribers and queryables.
const POLL: Duration = Duration::from_millis(2);

/// A swap query waiting for the launcher's answer.
struct PendingSwap {
    request: u64,
    query: Query,
    accepted: bool,
    accept_by: Instant,
    result_by: Instant,
}

/// One live node of the group as the status lists it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct NodeKey {
    role: String,
    instance: u32,
    pid: i32,
}

/// Run the bridge until a signal ends it.
pub fn run(opts: &Options) -> Result<(), BridgeError> {
    signals::install();
    transport::quiet_iceoryx();
    let loaded = hysteron_config::load(&Input::File(opts.config.clone()), &[])
        .map_err(|e| BridgeError::Config(e.to_string()))?;
    let cfg = loaded.config;
    let b = cfg.bridge.clone().unwrap_or_default();
    let g = &cfg.group;
    eprintln!("bridge: {}", off_the_loop(g));
    // A bridge killed before this one left its ports behind; the catalogue has room for one
    // stale bridge, removed here so restarts never run out of subscriber slots.
    let removed = transport::remove_dead_nodes(&g.name, Duration::from_secs(1));
    if removed > 0 {
        eprintln!("bridge: removed {removed} dead node(s) of the group");
    }
    let ep = Endpoint::named(&g.name, ROLE, opts.instance)?;
    let mut br = Bridge::open(&ep, &cfg, &b, opts)?;
    eprintln!(
        "bridge: instance {} publishing under hysteron/{}/ on {:?} ({} mode), commands {}",
        opts.instance,
        g.name,
        b.zenoh.listen,
        b.zenoh.mode,
        if br.commands { "on" } else { "off" }
    );
    br.event(
        json!({"event": "bridge_started", "instance": opts.instance, "pid": std::process::id()}),
    );
    while !signals::stop_requested() {
        br.step()?;
        std::thread::sleep(POLL);
    }
    br.finish();
    Ok(())
}

/// SCHED_OTHER, and off the cores the plant and the controller are pinned to when another
/// core is left; says what it did.
fn off_the_loop(g: &GroupConfig) -> String {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscalls on this process with valid arguments.
    let other = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) } == 0;
    let loop_cores: BTreeSet<usize> = [g.cores.plant.core(), g.cores.controller.core()]
        .into_iter()
        .flatten()
        .collect();
    // SAFETY: cpu_set_t is plain data; the calls get its size.
    let cores = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return "cannot read the CPU affinity; left as it is".into();
        }
        let mine: Vec<usize> = (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect();
        let free: Vec<usize> = mine
            .iter()
            .copied()
            .filter(|c| !loop_cores.contains(c))
            .collect();
        if free.is_empty() || free.len() == mine.len() {
            format!("on cores {mine:?} (the loop's cores {loop_cores:?} leave no other)")
        } else {
            let mut s: libc::cpu_set_t = std::mem::zeroed();
            for &c in &free {
                libc::CPU_SET(c, &mut s);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &s) == 0 {
                format!("on cores {free:?}, off the loop's {loop_cores:?}")
            } else {
                format!("on cores {mine:?} (cannot leave the loop's {loop_cores:?})")
            }
        }
    };
    format!(
        "{}, {cores}",
        if other {
            "SCHED_OTHER"
        } else {
            "scheduling policy unchanged"
        }
    )
}

struct Bridge<'a> {
    group: String,
    cfg: &'a RunConfig,
    b: &'a BridgeConfig,
    opts: &'a Options,
    commands: bool,
    _trace_svc: transport::PubSub<TraceRow>,
    _params_svc: transport::PubSub<ParameterUpdate>,
    _exchange_svc: transport::PubSub<Exchange>,
    trace: Subscriber<Svc, TraceRow, ()>,
    params: Subscriber<Svc, ParameterUpdate, ()>,
    exchange: ExchangeSub,
    exchange_pub: Publisher<Svc, Exchange, ()>,
    session: zenoh::Session,
    q_status: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
    q_swap: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
    q_stop: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
    publishers: Vec<(&'static str, zenoh::pubsub::Publisher<'static>)>,
    pending: Vec<PendingSwap>,
    requests: u64,
    rows_seen: u64,
    rows_published: u64,
    last_seq: Option<u64>,
    ended: bool,
    controller: String,
    nodes: BTreeSet<NodeKey>,
    next_status: Instant,
    put_failures: u64,
}

fn zerr(op: &str) -> impl FnOnce(zenoh::Error) -> BridgeError + '_ {
    move |e| BridgeError::Zenoh {
        op: op.to_string(),
        detail: e.to_string(),
    }
}

impl<'a> Bridge<'a> {
    fn open(
        ep: &Endpoint,
        cfg: &'a RunConfig,
        b: &'a BridgeConfig,
        opts: &'a Options,
    ) -> Result<Self, BridgeError> {
        let g = &cfg.group;
        let qos = g.qos();
        let trace_svc = ep.pubsub::<TraceRow>(&qos, false)?;
        let trace = trace_svc
            .subscriber_builder()
            .buffer_size(qos.trace_buffer)
            .create()
            .map_err(|e| {
                transport::TransportError::iceoryx("create the bridge's trace subscriber", e)
            })?;
        let params_svc = ep.pubsub::<ParameterUpdate>(&qos, false)?;
        let params = params_svc
            .subscriber_builder()
            .buffer_size(256)
            .create()
            .map_err(|e| {
                transport::TransportError::iceoryx("create the bridge's parameter subscriber", e)
            })?;
        let exchange_svc = Services::exchange(ep, false)?;
        let exchange = channel::exchange_sub(&exchange_svc)?;
        let exchange_pub = channel::exchange_pub(&exchange_svc)?;
        let session = session::open(session::bridge_config(b)?, "bridge")?;
        let queryable = |leaf: &str| {
            session
                .declare_queryable(key(&g.name, leaf))
                .wait()
                .map_err(zerr("declare a queryable"))
        };
        let mut publishers = Vec::new();
        for leaf in PUBLISHED {
            let p = session
                .declare_publisher(key(&g.name, leaf))
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(zenoh::qos::CongestionControl::Drop)
                .wait()
                .map_err(zerr("declare a publisher"))?;
            publishers.push((leaf, p));
        }
        Ok(Bridge {
            publishers,
            group: g.name.clone(),
            cfg,
            b,
            opts,
            commands: b.commands_allowed(),
            q_status: queryable(keys::STATUS)?,
            q_swap: queryable(keys::SWAP)?,
            q_stop: queryable(keys::STOP)?,
            _trace_svc: trace_svc,
            _params_svc: params_svc,
            _exchange_svc: exchange_svc,
            trace,
            params,
            exchange,
            exchange_pub,
            session,
            pending: Vec::new(),
            requests: 0,
            rows_seen: 0,
            rows_published: 0,
            last_seq: None,
            ended: false,
            controller: cfg.controller.kind.name().to_string(),
            nodes: BTreeSet::new(),
            next_status: Instant::now(),
            put_failures: 0,
        })
    }

    /// Put `payload` (JSON text) on `hysteron/<group>/<leaf>` (one of [`PUBLISHED`]); a
    /// failure is counted, never fatal. Zenoh's congestion control is `Drop` for these
    /// publishers: a stalled network loses samples, it never blocks the bridge.
    fn put(&mut self, leaf: &str, payload: String) {
        let r = match self.publishers.iter().find(|(l, _)| *l == leaf) {
            Some((_, p)) => p.put(payload).wait(),
            None => self
                .session
                .put(key(&self.group, leaf), payload)
                .encoding(Encoding::APPLICATION_JSON)
                .wait(),
        };
        if r.is_err() {
            self.put_failures += 1;
        }
    }

    fn event(&mut self, v: Value) {
        self.put(keys::EVENTS, v.to_string());
    }

    /// One pass: telemetry, swap answers, queries, the periodic status.
    fn step(&mut self) -> Result<(), BridgeError> {
        let every = u64::from(self.b.trace_every);
        while let Ok(Some(row)) = self.trace.receive() {
            if !row.layout_ok() {
                continue;
            }
            let row = *row;
            self.rows_seen += 1;
            self.last_seq = Some(row.seq);
            let last = row.has(trace_flags::LAST);
            if row.seq % every == 0 || last {
                self.rows_published += 1;
                self.put(keys::TRACE, json::sample(&row));
            }
            if last && !self.ended {
                self.ended = true;
                self.event(json!({"event": "run_ended", "last_seq": row.seq}));
            }
        }
        while let Ok(Some(p)) = self.params.receive() {
            if p.layout_ok() {
                let v = json::sample(&*p);
                self.put(keys::PARAMETERS, v);
            }
        }
        self.swap_answers();
        while let Ok(Some(q)) = self.q_status.try_recv() {
            let s = self.status_json().to_string();
            reply(&q, &s, true);
        }
        while let Ok(Some(q)) = self.q_swap.try_recv() {
            self.swap_query(q);
        }
        while let Ok(Some(q)) = self.q_stop.try_recv() {
            self.stop_query(&q);
        }
        if Instant::now() >= self.next_status {
            self.next_status =
                Instant::now() + Duration::from_millis(u64::from(self.b.status_interval_ms));
            self.watch_nodes();
            let s = self.status_json().to_string();
            self.put(keys::STATUS, s);
        }
        Ok(())
    }

    /// The group's live nodes (not this bridge, not transient `hysteron swap` commands).
    fn live_nodes(&self) -> BTreeSet<NodeKey> {
        let me = std::process::id() as i32;
        transport::running_groups()
            .ok()
            .and_then(|mut m| m.remove(&self.group))
            .unwrap_or_default()
            .into_iter()
            .filter(|n| n.role != "swap" && n.pid != me)
            .map(|n| NodeKey {
                role: n.role,
                instance: n.instance,
                pid: n.pid,
            })
            .collect()
    }

    /// Compare the node list with the last one: each change is an event.
    fn watch_nodes(&mut self) {
        let now = self.live_nodes();
        let ended: Vec<NodeKey> = self.nodes.difference(&now).cloned().collect();
        let started: Vec<NodeKey> = now.difference(&self.nodes).cloned().collect();
        for (what, list) in [("node_ended", ended), ("node_started", started)] {
            for n in list {
                self.event(
                    json!({"event": what, "role": n.role, "instance": n.instance, "pid": n.pid}),
                );
            }
        }
        self.nodes = now;
    }

    fn status_json(&self) -> Value {
        let g = &self.cfg.group;
        json!({
            "group": self.group,
            "mode": g.mode.name(),
            "rate_hz": g.rate_hz,
            "controller": self.controller,
            "nodes": self.live_nodes().iter().map(|n| json!({"role": n.role, "instance": n.instance, "pid": n.pid})).collect::<Vec<_>>(),
            "bridge": {
                "instance": self.opts.instance,
                "pid": std::process::id(),
                "commands": self.commands,
                "trace_every": self.b.trace_every,
                "put_failures": self.put_failures,
            },
            "trace": {
                "rows_seen": self.rows_seen,
                "rows_published": self.rows_published,
                "last_seq": self.last_seq,
                "ended": self.ended,
            },
        })
    }

    fn refused(&self, why: &str) -> String {
        json!({"group": self.group, "outcome": "refused", "exit_code": exit::REFUSED, "reason": why})
            .to_string()
    }

    fn commands_off(&self) -> String {
        self.refused(
            "commands are off on this bridge (bridge.allow_commands = false, or it listens on a \
             non-loopback address and the config does not set allow_commands = true)",
        )
    }

    /// A swap query: the payload is a swap spec as JSON (`{"controller": "pi"}` and the
    /// optional keys of a `[[swap]]` entry); the launcher validates it as it validates
    /// `hysteron swap`'s, and the query is answered with its result.
    fn swap_query(&mut self, q: Query) {
        if !self.commands {
            reply(&q, &self.commands_off(), false);
            return;
        }
        let text = q
            .payload()
            .and_then(|p| p.try_to_string().ok().map(|s| s.into_owned()))
            .unwrap_or_default();
        let spec: SwapSpec = match serde_json::from_str(&text) {
            Ok(s) => s,
            Err(e) => {
                let why = format!(
                    "the payload is not a swap request ({e}); send JSON such as {{\"controller\": \"pi\"}}"
                );
                reply(&q, &self.refused(&why), false);
                return;
            }
        };
        let toml_text = match toml::to_string(&spec) {
            Ok(t) => t,
            Err(e) => {
                reply(
                    &q,
                    &self.refused(&format!("cannot encode the request: {e}")),
                    false,
                );
                return;
            }
        };
        self.requests += 1;
        let request = now_ns() ^ (u64::from(std::process::id()) << 40) ^ (self.requests << 32);
        let mut m = Exchange::new(MsgKind::Request);
        m.request = request;
        m.set_text(&toml_text);
        if !channel::send(&self.exchange_pub, &m) {
            let v = json!({"group": self.group, "outcome": "unreachable", "exit_code": exit::UNREACHABLE,
                "reason": "cannot send the request to the launcher"});
            reply(&q, &v.to_string(), false);
            return;
        }
        let now = Instant::now();
        self.pending.push(PendingSwap {
            request,
            query: q,
            accepted: false,
            accept_by: now + Duration::from_secs(5),
            result_by: now + Duration::from_secs_f64(spec.timeout_s.max(0.0) + 15.0),
        });
    }

    /// The launcher's answers on `swap_request`: events for every swap (also a local
    /// `hysteron swap`'s), and the result of a pending query.
    fn swap_answers(&mut self) {
        let mut answers = Vec::new();
        while let Ok(Some(r)) = self.exchange.receive() {
            if r.layout_ok() {
                answers.push(*r);
            }
        }
        for r in answers {
            match r.kind() {
                Ok(MsgKind::Accepted) => {
                    self.event(json!({"event": "swap_accepted", "swap_id": r.swap_id,
                        "to_instance": r.to_id, "request": r.request}));
                    if let Some(p) = self.pending.iter_mut().find(|p| p.request == r.request) {
                        p.accepted = true;
                    }
                }
                Ok(MsgKind::Result) => {
                    let v = result_json(&self.group, &r);
                    if v["outcome"] == "confirmed" {
                        if let Some(to) = v["record"]["to"].as_str() {
                            self.controller = to.to_string();
                        }
                    }
                    let mut ev = v.clone();
                    ev["event"] = json!("swap_result");
                    self.event(ev);
                    if let Some(i) = self.pending.iter().position(|p| p.request == r.request) {
                        let p = self.pending.swap_remove(i);
                        reply(&p.query, &v.to_string(), true);
                    }
                }
                _ => {}
            }
        }
        let now = Instant::now();
        let group = self.group.clone();
        self.pending.retain(|p| {
            let late = (!p.accepted && now > p.accept_by) || now > p.result_by;
            if late {
                let why = if p.accepted {
                    "the handover did not end in time"
                } else {
                    "no answer from the launcher"
                };
                let v = json!({"group": group, "outcome": "unreachable", "exit_code": exit::UNREACHABLE, "reason": why});
                reply(&p.query, &v.to_string(), false);
            }
            !late
        });
    }

    /// A stop query: SIGINT to the group's launcher, what Ctrl-C in its terminal does.
    fn stop_query(&mut self, q: &Query) {
        if !self.commands {
            reply(q, &self.commands_off(), false);
            return;
        }
        let launcher = transport::running_groups()
            .ok()
            .and_then(|mut m| m.remove(&self.group))
            .unwrap_or_default()
            .into_iter()
            .find(|n| n.role == "launcher")
            .map(|n| n.pid);
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() };
        match launcher {
            // Only the launcher that started this bridge: a pid read from the node list is
            // never signalled unless it is our parent.
            Some(pid) if pid == parent => {
                // SAFETY: signalling our parent process.
                unsafe { libc::kill(pid, libc::SIGINT) };
                self.event(json!({"event": "stop_requested", "launcher_pid": pid}));
                let v = json!({"group": self.group, "outcome": "stopping", "exit_code": exit::OK, "launcher_pid": pid});
                reply(q, &v.to_string(), true);
            }
            _ => {
                let v = json!({"group": self.group, "outcome": "unreachable", "exit_code": exit::UNREACHABLE,
                    "reason": "this bridge's launcher is not running"});
                reply(q, &v.to_string(), false);
            }
        }
    }

    /// The end: answer what is pending, publish the summary when the run wrote one.
    fn finish(mut self) {
        // The launcher stops the bridge only after the run's outputs are written: the last
        // rows, the nodes' ends, then the summary.
        self.step().ok();
        self.watch_nodes();
        for p in std::mem::take(&mut self.pending) {
            let v = json!({"group": self.group, "outcome": "interrupted", "exit_code": exit::ABANDONED,
                "reason": "the bridge stopped before the swap ended"});
            reply(&p.query, &v.to_string(), false);
        }
        let path = self.opts.out.join("summary.json");
        if let Ok(text) = std::fs::read_to_string(&path) {
            self.put(keys::SUMMARY, text);
        }
        self.event(json!({"event": "bridge_stopped", "instance": self.opts.instance}));
        let _ = self.session.close().wait();
    }
}

/// Reply `payload` (JSON) to `q`, as a reply (`ok`) or an error reply.
fn reply(q: &Query, payload: &str, ok: bool) {
    let r = if ok {
        q.reply(q.key_expr().clone(), payload.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
    } else {
        q.reply_err(payload.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
    };
    if let Err(e) = r {
        eprintln!("bridge: cannot answer a query on {}: {e}", q.key_expr());
    }
}

/// A swap RESULT as JSON: outcome, exit code, the launcher's swap record (or its reason).
pub fn result_json(group: &str, r: &Exchange) -> Value {
    let outcome = r.outcome().ok();
    let label = outcome.map_or("unknown", Outcome::label);
    let code = match outcome {
        Some(Outcome::Confirmed) => exit::OK,
        Some(Outcome::Refused) => exit::REFUSED,
        _ => exit::ABANDONED,
    };
    let record: Option<Value> = serde_json::from_str(r.text()).ok();
    let mut v = json!({"group": group, "outcome": label, "exit_code": code, "swap_id": r.swap_id,
        "to_instance": r.to_id});
    match record {
        Some(rec) if rec.is_object() => {
            v["reason"] = rec.get("reason").cloned().unwrap_or(Value::Null);
            v["record"] = rec;
        }
        _ => {
            v["reason"] = json!(r.text());
            v["record"] = Value::Null;
        }
    }
    v
}
