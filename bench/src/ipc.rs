//! The raw iceoryx2 ping-pong baseline between two processes: 64-byte samples over
//! publish-subscribe, the receiver woken by an iceoryx2 event (a blocking listener), by
//! busy-polling its subscriber (the upstream benchmarks' way), or the runtime's default hybrid
//! (sleep until just before the sample is due, spin a bounded window, then block). The wait is
//! the nodes' own, `hysteron_base::wake::wait_for`, so the baseline measures what the loop runs.
//!
//! Each sample carries CLOCK_MONOTONIC stamps written by both sides (one clock for the whole
//! machine), so the two one-way legs are measured directly, not halved from a round trip.
//! Pacing: back to back (what upstream measures: the cores never idle) or one ping per period
//! at a loop rate (what the loop sees: the receiver's core may idle between samples and has to
//! wake up — the larger cost on a VM).
//!
//! The initiator lives in the measuring process (`hysteron bench`), the responder in a child
//! process (`hysteron bench-peer`) that the launcher starts; this module holds both sides but
//! starts no process.
//!
//! ```no_run
//! use bench::ipc::{measure_with_peer, PingPongConfig, WakeMode, new_tag};
//! let tag = new_tag();
//! let cfg = PingPongConfig { rate_hz: Some(1000.0), duration_s: 1.0, core: Some(0), fifo: true };
//! let (result, peer) = measure_with_peer(&tag, WakeMode::Event, &cfg, || {
//!     Ok(std::process::Command::new("hysteron")
//!         .args(["bench-peer", "--role", "ping-pong", "--tag", &tag, "--mode", "event"])
//!         .spawn()?)
//! });
//! println!("{:?}", result.unwrap().one_way.summary());
//! peer.unwrap().wait().unwrap();
//! ```

use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::hist::Distribution;
use crate::rt::{self, ThreadSetup};
use hysteron_base::clock::{now_ns, sleep_until};
use hysteron_base::rt::sched_other;
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};

/// The 64-byte sample of the ping-pong: the size of the runtime's `SensorSample` order.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
pub struct Ping {
    pub seq: u64,
    /// Initiator's CLOCK_MONOTONIC at send.
    pub sent_ns: u64,
    /// Responder's CLOCK_MONOTONIC when it had the ping in hand (zero on the way out).
    pub peer_received_ns: u64,
    /// Responder's CLOCK_MONOTONIC at its send.
    pub peer_sent_ns: u64,
    /// The initiator's period deadline this ping belongs to (zero when not paced): what the
    /// hybrid wake-up anchors its next expected arrival on, as the runtime's controller does
    /// with the sensor sample's deadline.
    pub deadline_ns: u64,
    /// Filler up to 64 bytes, so the copy into shared memory is the size that matters.
    pub filler: [u64; 3],
}

const _: () = assert!(core::mem::size_of::<Ping>() == 64);

/// Sequence number that tells the responder to exit.
pub const STOP_SEQ: u64 = u64::MAX;

/// How the receiving side of each leg wakes up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WakeMode {
    /// Blocks on an iceoryx2 listener; the sender notifies after each sample.
    Event,
    /// Spins on the subscriber; no notification is sent.
    Poll,
    /// The runtime's default (`group.wake.strategy = "hybrid"`): sleep until `lead_ns` before
    /// the sample is expected, spin at most `spin_ns`, then block on the listener.
    Hybrid { lead_ns: u64, spin_ns: u64 },
}

impl WakeMode {
    pub fn as_str(self) -> &'static str {
        match self {
            WakeMode::Event => "event",
            WakeMode::Poll => "poll",
            WakeMode::Hybrid { .. } => "hybrid",
        }
    }

    /// `event`, `poll` or `hybrid` (with the given lead and spin window).
    pub fn parse(s: &str, lead_ns: u64, spin_ns: u64) -> Result<WakeMode> {
        match s {
            "event" => Ok(WakeMode::Event),
            "poll" | "busy" => Ok(WakeMode::Poll),
            "hybrid" => Ok(WakeMode::Hybrid { lead_ns, spin_ns }),
            other => bail!("unknown ping-pong mode `{other}`: use `event`, `poll` or `hybrid`"),
        }
    }

    fn notifies(self) -> bool {
        !matches!(self, WakeMode::Poll)
    }

    /// The base layer's wait this mode measures.
    pub fn strategy(self) -> WakeStrategy {
        match self {
            WakeMode::Event => WakeStrategy::Event,
            WakeMode::Poll => WakeStrategy::Busy,
            WakeMode::Hybrid { lead_ns, spin_ns } => WakeStrategy::Hybrid { lead_ns, spin_ns },
        }
    }

    /// Whether this mode keeps its thread spinning for the whole run.
    fn spins_forever(self) -> bool {
        matches!(self, WakeMode::Poll)
    }
}

/// A tag unique on this machine (pid and monotonic time), so parallel runs never share services.
pub fn new_tag() -> String {
    format!("{}-{}", std::process::id(), now_ns())
}

fn service_name(tag: &str, leg: &str, kind: &str) -> Result<ServiceName> {
    let s = format!("hysteron-bench/{tag}/{leg}/{kind}");
    ServiceName::new(&s).map_err(|e| anyhow!("invalid iceoryx2 service name `{s}`: {e:?}"))
}

/// One side's ports: it publishes on `out_leg` and subscribes to `in_leg`.
struct Ports {
    _node: Node<ipc::Service>,
    publisher: Publisher<ipc::Service, Ping, ()>,
    subscriber: Subscriber<ipc::Service, Ping, ()>,
    /// Only when the mode notifies: a busy-polling sender sends no wake-up.
    notifier: Option<Notifier<ipc::Service>>,
    /// Always there (the wait takes one); a busy-polling receiver never blocks on it.
    listener: Listener<ipc::Service>,
    mode: WakeMode,
}

impl Ports {
    fn open(tag: &str, out_leg: &str, in_leg: &str, mode: WakeMode) -> Result<Ports> {
        set_log_level(LogLevel::Error);
        // Signal handling off: SIGTERM/SIGINT keep their default meaning for both processes.
        let node = hysteron_base::transport::node_builder()?
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("creating the iceoryx2 node: {e:?}"))?;
        // Residue of a killed earlier run would otherwise hold shared memory forever.
        let _ = node.try_cleanup_dead_nodes();
        let pubsub = |leg: &str| {
            node.service_builder(&service_name(tag, leg, "data")?)
                .publish_subscribe::<Ping>()
                .max_publishers(1)
                .max_subscribers(1)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                .enable_safe_overflow(true)
                .open_or_create()
                .map_err(|e| anyhow!("opening the ping-pong service `{leg}`: {e:?}"))
        };
        let out_service = pubsub(out_leg)?;
        let in_service = pubsub(in_leg)?;
        let publisher = out_service
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("creating the publisher: {e:?}"))?;
        let subscriber = in_service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("creating the subscriber: {e:?}"))?;
        let event = |leg: &str| {
            node.service_builder(&service_name(tag, leg, "wake")?)
                .event()
                .max_notifiers(1)
                .max_listeners(1)
                .open_or_create()
                .map_err(|e| anyhow!("opening the wake-up event `{leg}`: {e:?}"))
        };
        let notifier = match mode.notifies() {
            false => None,
            true => Some(
                event(out_leg)?
                    .notifier_builder()
                    .create()
                    .map_err(|e| anyhow!("creating the notifier: {e:?}"))?,
            ),
        };
        let listener = event(in_leg)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("creating the listener: {e:?}"))?;
        Ok(Ports {
            _node: node,
            publisher,
            subscriber,
            notifier,
            listener,
            mode,
        })
    }

    #[inline]
    fn send(&self, ping: Ping) -> Result<()> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loaning a sample: {e:?}"))?;
        sample
            .write_payload(ping)
            .send()
            .map_err(|e| anyhow!("sending a sample: {e:?}"))?;
        if let Some(n) = &self.notifier {
            n.notify().map_err(|e| anyhow!("notifying: {e:?}"))?;
        }
        Ok(())
    }

    /// The next sample, waiting at most `timeout_ns` with the base layer's wait in this mode.
    /// `expected_ns` is when it should arrive (the hybrid mode sleeps until just before it).
    #[inline]
    fn receive(&self, timeout_ns: u64, expected_ns: Option<u64>) -> Result<Option<Ping>> {
        let give_up = now_ns().saturating_add(timeout_ns);
        let mut got = None;
        let mut err = None;
        let w = wait_for(
            self.mode.strategy(),
            &self.listener,
            expected_ns,
            give_up,
            || match self.subscriber.receive() {
                Ok(Some(s)) => {
                    got = Some(*s);
                    true
                }
                Ok(None) => false,
                Err(e) => {
                    err = Some(e);
                    true
                }
            },
        );
        if let Some(e) = err {
            bail!("receiving: {e:?}");
        }
        match w {
            Waited::Got => Ok(got),
            Waited::TimedOut => Ok(None),
            Waited::Stopped => bail!("interrupted by a stop request"),
        }
    }
}

/// How to pace and place the initiator.
#[derive(Clone, Debug)]
pub struct PingPongConfig {
    /// One ping per period at this rate; `None` sends the next ping as soon as the pong is back.
    pub rate_hz: Option<f64>,
    pub duration_s: f64,
    pub core: Option<usize>,
    /// SCHED_FIFO for the initiator (ignored for back-to-back busy-poll, see `run`).
    pub fifo: bool,
}

#[derive(Clone, Debug)]
pub struct PingPongResult {
    pub mode: WakeMode,
    pub rate_hz: Option<f64>,
    /// Initiator → responder.
    pub forward: Distribution,
    /// Responder → initiator.
    pub backward: Distribution,
    /// Both legs together: the one-way latency distribution.
    pub one_way: Distribution,
    /// Send to pong in hand, as the initiator sees it (includes the responder's turnaround).
    pub round_trip: Distribution,
    /// Pings whose pong did not come back within the timeout.
    pub lost: u64,
    pub rt: ThreadSetup,
}

/// The measuring side.
pub struct Initiator {
    ports: Ports,
}

impl Initiator {
    pub fn open(tag: &str, mode: WakeMode) -> Result<Initiator> {
        Ok(Initiator {
            ports: Ports::open(tag, "a2b", "b2a", mode)?,
        })
    }

    /// Waits until the responder answers (it may still be starting), then measures.
    pub fn run(&mut self, cfg: &PingPongConfig) -> Result<PingPongResult> {
        let ports = &self.ports;
        let mode = ports.mode;
        // A back-to-back busy-poll spins the whole time; under SCHED_FIFO the kernel throttles it
        // to sched_rt_runtime_us (95 %) of every second and the baseline would show 50 ms
        // stalls that are an artefact of the measurement, so it stays at normal priority.
        let fifo = cfg.fifo && !(mode.spins_forever() && cfg.rate_hz.is_none());
        let rt_outcome = rt::setup_thread(cfg.core, fifo);

        handshake(ports)?;

        let label = match cfg.rate_hz {
            Some(r) => format!("ipc {} {} Hz", mode.as_str(), r),
            None => format!("ipc {} back-to-back", mode.as_str()),
        };
        let mut forward = Distribution::new(&format!("{label} forward"));
        let mut backward = Distribution::new(&format!("{label} backward"));
        let mut round_trip = Distribution::new(&format!("{label} round trip"));
        let mut lost = 0u64;
        let period_ns = cfg.rate_hz.map(|r| (1e9 / r).round() as u64);
        let timeout_ns = period_ns
            .map(|p| (10 * p).max(100_000_000))
            .unwrap_or(100_000_000);
        let start = now_ns() + period_ns.unwrap_or(0);
        let end = start + (cfg.duration_s * 1e9) as u64;
        let mut seq = 1u64;
        loop {
            let mut deadline_ns = 0;
            if let Some(p) = period_ns {
                deadline_ns = start + (seq - 1) * p;
                if deadline_ns >= end {
                    break;
                }
                sleep_until(deadline_ns);
            } else if now_ns() >= end {
                break;
            }
            let sent = now_ns();
            ports.send(Ping {
                seq,
                sent_ns: sent,
                deadline_ns,
                ..Ping::default()
            })?;
            // Stale pongs (from a ping counted as lost) are skipped by their sequence number.
            loop {
                match ports.receive(timeout_ns, Some(sent))? {
                    Some(pong) if pong.seq == seq => {
                        let now = now_ns();
                        forward.record_ns(pong.peer_received_ns.saturating_sub(pong.sent_ns));
                        backward.record_ns(now.saturating_sub(pong.peer_sent_ns));
                        round_trip.record_ns(now.saturating_sub(sent));
                        break;
                    }
                    Some(_) => continue,
                    None => {
                        lost += 1;
                        if lost > 100 {
                            bail!("the ping-pong peer stopped answering ({lost} pings lost)");
                        }
                        break;
                    }
                }
            }
            seq += 1;
        }
        // Tell the responder to leave, and keep the ports open until it echoes the stop:
        // samples still queued for a subscriber vanish when their publisher is dropped, so
        // leaving at once could strand the responder waiting for a stop it never sees. It may
        // already be gone, which is fine: then the wait ends after a second.
        let _ = ports.send(Ping {
            seq: STOP_SEQ,
            ..Ping::default()
        });
        let give_up = now_ns() + 1_000_000_000;
        while now_ns() < give_up {
            match ports.receive(10_000_000, None) {
                Ok(Some(p)) if p.seq == STOP_SEQ => break,
                Ok(_) => {}
                Err(_) => break,
            }
        }
        if rt_outcome.sched_fifo {
            sched_other();
        }
        let mut one_way = Distribution::new(&format!("{label} one-way"));
        one_way.merge(&forward);
        one_way.merge(&backward);
        Ok(PingPongResult {
            mode,
            rate_hz: cfg.rate_hz,
            forward,
            backward,
            one_way,
            round_trip,
            lost,
            rt: rt_outcome,
        })
    }
}

/// Opens the initiator on a fresh thread, starts the peer process with `start_peer` from there
/// (before the thread pins itself, so the peer inherits an unpinned affinity and the caller's
/// thread keeps its own), measures, and hands the peer back for the caller to reap. The peer is
/// `None` only when it could not be started.
pub fn measure_with_peer<P, F>(
    tag: &str,
    mode: WakeMode,
    cfg: &PingPongConfig,
    start_peer: F,
) -> (Result<PingPongResult>, Option<P>)
where
    P: Send,
    F: FnOnce() -> Result<P> + Send,
{
    std::thread::scope(|scope| {
        let handle = std::thread::Builder::new()
            .name("bench-ipc".into())
            .spawn_scoped(scope, move || {
                let mut initiator = match Initiator::open(tag, mode) {
                    Ok(i) => i,
                    Err(e) => return (Err(e), None),
                };
                let peer = match start_peer() {
                    Ok(p) => p,
                    Err(e) => return (Err(e), None),
                };
                (initiator.run(cfg), Some(peer))
            });
        match handle {
            Ok(h) => h
                .join()
                .unwrap_or_else(|_| (Err(anyhow!("the ping-pong thread panicked")), None)),
            Err(e) => (Err(anyhow!("spawning the ping-pong thread: {e}")), None),
        }
    })
}

/// Pings with sequence 0 every 10 ms until one comes back: the responder is up and connected.
fn handshake(ports: &Ports) -> Result<()> {
    let give_up = now_ns() + 20_000_000_000;
    while now_ns() < give_up {
        ports.send(Ping::default())?;
        if let Some(p) = ports.receive(10_000_000, None)? {
            if p.seq == 0 {
                // Drain any duplicate answers to the repeated handshake pings.
                while ports.receive(2_000_000, None)?.is_some() {}
                return Ok(());
            }
        }
    }
    Err(anyhow!(
        "the ping-pong peer did not answer within 20 s (is `hysteron bench-peer` running?)"
    ))
}

/// The answering side: echoes every ping with its own stamps until told to stop, or until
/// nothing has arrived for `idle_timeout` (the initiator died). `period_ns` is the initiator's
/// pacing, which tells the hybrid mode when the next ping is due.
pub fn run_responder(
    tag: &str,
    mode: WakeMode,
    period_ns: Option<u64>,
    core: Option<usize>,
    fifo: bool,
    idle_timeout: Duration,
) -> Result<ThreadSetup> {
    let ports = Ports::open(tag, "b2a", "a2b", mode).context("opening the responder's ports")?;
    // The busy-polling responder spins for the whole run: see `Initiator::run` on throttling.
    let rt_outcome = rt::setup_thread(core, fifo && !mode.spins_forever());
    let idle_ns = idle_timeout.as_nanos() as u64;
    let mut last_ping = now_ns();
    let mut expected: Option<u64> = None;
    loop {
        let Some(ping) = ports.receive(100_000_000, expected)? else {
            if now_ns() - last_ping > idle_ns {
                bail!("no ping for {idle_timeout:?}: the initiator is gone");
            }
            expected = None;
            continue;
        };
        let received = now_ns();
        last_ping = received;
        if ping.seq == STOP_SEQ {
            // Echo it so the initiator knows it may drop its ports (see `Initiator::run`).
            let _ = ports.send(ping);
            return Ok(rt_outcome);
        }
        ports.send(Ping {
            peer_received_ns: received,
            peer_sent_ns: now_ns(),
            ..ping
        })?;
        // Pings after the handshake come on the initiator's period grid: the next one is due
        // one period after this one's deadline (not after its send time, which carries this
        // period's wake-up lateness into the next sleep).
        expected = match (ping.deadline_ns, period_ns) {
            (0, _) | (_, None) => None,
            (d, Some(p)) => Some(d + p),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ping_pong_in_threads(mode: WakeMode, rate: Option<f64>) -> PingPongResult {
        let tag = format!("test-{}-{}", mode.as_str(), new_tag());
        let cfg = PingPongConfig {
            rate_hz: rate,
            duration_s: 0.2,
            core: None,
            fifo: false,
        };
        let t = tag.clone();
        let (r, peer) = measure_with_peer(&tag, mode, &cfg, move || {
            Ok(std::thread::spawn(move || {
                let period = rate.map(|r| (1e9 / r) as u64);
                run_responder(&t, mode, period, None, false, Duration::from_secs(10)).unwrap()
            }))
        });
        peer.unwrap().join().unwrap();
        r.unwrap()
    }

    #[test]
    fn event_ping_pong_at_a_rate_counts_every_period() {
        let r = ping_pong_in_threads(WakeMode::Event, Some(500.0));
        assert_eq!(r.round_trip.len() + r.lost, 100);
        assert_eq!(r.one_way.len(), 2 * r.round_trip.len());
        let s = r.round_trip.summary();
        assert!(s.max >= r.forward.summary().p50, "{s:?}");
    }

    #[test]
    fn poll_ping_pong_back_to_back_measures_many() {
        let r = ping_pong_in_threads(WakeMode::Poll, None);
        // How many fit in 0.2 s depends on the machine's load: only the bookkeeping is tested.
        assert!(!r.round_trip.is_empty());
        assert_eq!(r.forward.len(), r.backward.len());
        assert_eq!(r.one_way.len(), r.forward.len() + r.backward.len());
    }

    #[test]
    fn hybrid_ping_pong_at_a_rate() {
        let r = ping_pong_in_threads(
            WakeMode::Hybrid {
                lead_ns: 30_000,
                spin_ns: 100_000,
            },
            Some(1000.0),
        );
        assert_eq!(r.round_trip.len() + r.lost, 200);
    }

    #[test]
    fn modes_parse() {
        assert_eq!(WakeMode::parse("event", 0, 0).unwrap(), WakeMode::Event);
        assert_eq!(WakeMode::parse("poll", 0, 0).unwrap(), WakeMode::Poll);
        assert_eq!(
            WakeMode::parse("hybrid", 1, 2).unwrap(),
            WakeMode::Hybrid {
                lead_ns: 1,
                spin_ns: 2
            }
        );
        assert!(WakeMode::parse("spin", 0, 0).is_err());
    }
}
