//! The plant's link to the launcher: the control channel that starts the run, paces a
//! lossless trace to the recorder, and ends the process once the recorder has every row.

use crate::ports::{listener, subscriber};
use crate::{NodeError, PortResult};
use hysteron_base::clock::now_ns;
use hysteron_base::samples::{control_kind, Control, Sample};
use hysteron_base::signals;
use hysteron_base::transport::{events, Endpoint, Svc};
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, subscriber::Subscriber};
use std::time::Duration;

/// How long the plant waits for the recorder (a lossless trace that is too far behind), and,
/// after the last period, for the launcher's STOP.
const RECORDER_WAIT_NS: u64 = 10_000_000_000;

/// The control channel from the launcher.
pub(crate) struct LauncherLink {
    sub: Subscriber<Svc, Control, ()>,
    ev: Listener<Svc>,
    /// The launcher's process id (a different parent later means it died).
    pid: u32,
    /// Lockstep flow control: rows the recorder may be behind (None: lossy trace).
    ahead_max: Option<u64>,
    /// Rows the recorder has acknowledged.
    recorded: u64,
}

impl LauncherLink {
    /// Open the control channel of the group; the launcher is this process's parent.
    pub(crate) fn open(ep: &Endpoint, cfg: &RunConfig) -> Result<Self, NodeError> {
        let qos = cfg.group.qos();
        Ok(LauncherLink {
            sub: subscriber(ep, &qos, None, "control subscriber")?,
            ev: listener(ep, events::CONTROL, "control listener")?,
            pid: std::os::unix::process::parent_id(),
            ahead_max: qos.lossless_trace.then_some((qos.trace_buffer / 2) as u64),
            recorded: 0,
        })
    }

    /// Wait for START (every node connected); false: STOP or a signal came first.
    pub(crate) fn wait_for_start(&mut self) -> Result<bool, NodeError> {
        loop {
            while let Some(c) = self.sub.receive().port("control receive")? {
                if !c.layout_ok() {
                    return Err(NodeError::ForeignLayout {
                        what: "control message",
                        found: c.layout,
                        expected: Control::LAYOUT_HASH,
                    });
                }
                match c.kind {
                    control_kind::START => return Ok(true),
                    control_kind::STOP => return Ok(false),
                    _ => {}
                }
            }
            if signals::stop_requested() {
                return Ok(false);
            }
            let _ = self.ev.timed_wait(|_| {}, Duration::from_millis(50));
        }
    }

    /// Lockstep with a lossless trace: before period k, wait (up to 10 s) until the recorder
    /// is less than half its buffer behind. True: the wait gave up (a stall, rows may be lost).
    pub(crate) fn pace(&mut self, k: u64) -> bool {
        let Some(ahead_max) = self.ahead_max else {
            return false;
        };
        if k < self.recorded + ahead_max {
            return false;
        }
        let until = now_ns() + RECORDER_WAIT_NS;
        while k >= self.recorded + ahead_max && now_ns() < until && !signals::stop_requested() {
            while let Ok(Some(c)) = self.sub.receive() {
                if c.layout_ok() && c.kind == control_kind::RECORDED {
                    self.recorded = self.recorded.max(c.at_seq);
                }
            }
            if k >= self.recorded + ahead_max {
                let _ = self.ev.timed_wait(|_| {}, Duration::from_millis(5));
            }
        }
        k >= self.recorded + ahead_max
    }

    /// Rows still in the recorder's queue live in this process's shared memory: stay until
    /// the launcher has them all and says STOP (or 10 s pass, or it is gone).
    pub(crate) fn wait_for_stop(&mut self) {
        let until = now_ns() + RECORDER_WAIT_NS;
        'wait: while now_ns() < until {
            while let Ok(Some(c)) = self.sub.receive() {
                if c.layout_ok() && c.kind == control_kind::STOP {
                    break 'wait;
                }
            }
            if std::os::unix::process::parent_id() != self.pid {
                break; // the launcher died (we were re-parented)
            }
            let _ = self.ev.timed_wait(|_| {}, Duration::from_millis(20));
        }
    }
}
