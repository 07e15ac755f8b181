//! Real-time set-up of a node process: core pinning, SCHED_FIFO and mlockall, each applied
//! when the process is permitted and reported (one warning per process) when it is not.
//!
//! ```
//! use hysteron_base::rt::{apply, RtRequest};
//! let got = apply("doc", &RtRequest { core: None, fifo_priority: 0, mlockall: false });
//! assert!(!got.fifo);
//! ```

use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, Ordering};

/// What a node asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// Core to pin to, if any.
    pub core: Option<usize>,
    /// SCHED_FIFO priority 1..=99; 0 keeps the normal scheduler.
    pub fifo_priority: i32,
    /// Lock current and future pages (no page faults in the loop).
    pub mlockall: bool,
}

/// What the node got; written into the node's report.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct RtOutcome {
    /// Pinned core, if pinning succeeded.
    pub core: Option<usize>,
    /// SCHED_FIFO active.
    pub fifo: bool,
    /// Priority in effect (0 if not FIFO).
    pub priority: i32,
    /// mlockall succeeded.
    pub mlocked: bool,
    /// Human-readable reasons for anything that was asked for and not granted.
    pub warnings: Vec<String>,
}

static WARNED: AtomicBool = AtomicBool::new(false);

/// Apply `req` to the calling thread/process. Never fails: a refused request is recorded in
/// [`RtOutcome::warnings`] and printed once per process.
pub fn apply(role: &str, req: &RtRequest) -> RtOutcome {
    let mut out = RtOutcome::default();
    if let Some(core) = req.core {
        let ids = core_affinity::get_core_ids().unwrap_or_default();
        match ids.iter().find(|c| c.id == core) {
            Some(id) if core_affinity::set_for_current(*id) => out.core = Some(core),
            Some(_) => out.warnings.push(format!("could not pin to core {core}")),
            None => out
                .warnings
                .push(format!("core {core} does not exist on this machine")),
        }
    }
    // Lock the memory before taking SCHED_FIFO: mlockall faults in every mapped page (the
    // binary's tens of MB of text among them) inside one system call, and a FIFO thread doing
    // that on a shared core holds it against the other FIFO thread there — the running
    // controller, while a swap's candidate starts — until it is done. At normal priority the
    // running controller preempts it whenever it wakes.
    if req.mlockall {
        if try_mlockall() {
            out.mlocked = true;
        } else {
            out.warnings.push(format!(
                "mlockall refused ({}); page faults may add latency",
                std::io::Error::last_os_error()
            ));
        }
    }
    if req.fifo_priority > 0 {
        if try_sched_fifo(req.fifo_priority) {
            out.fifo = true;
            out.priority = req.fifo_priority;
        } else {
            out.warnings.push(format!(
                "SCHED_FIFO {} refused ({}); running at normal priority",
                req.fifo_priority,
                std::io::Error::last_os_error()
            ));
        }
    }
    // A SCHED_OTHER thread's timers may fire up to its slack late (50 µs by default); the
    // absolute sleep and the wait's `ppoll` must end on their deadline with or without FIFO.
    set_timer_slack_ns(1);
    if !out.warnings.is_empty() && !WARNED.swap(true, Ordering::Relaxed) {
        eprintln!("hysteron {role}: warning: {}", out.warnings.join("; "));
    }
    out
}

/// CLOCK_MONOTONIC in nanoseconds (vDSO on Linux: no syscall).
#[inline]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time the calling thread has used (user + system), ns: what a periodic thread costs,
/// its wake-ups included, independent of how busy the rest of the machine is.
///
/// ```
/// let t0 = hysteron_base::rt::thread_cpu_ns();
/// let mut x = 0u64;
/// for i in 0..100_000u64 { x = x.wrapping_add(std::hint::black_box(i)); }
/// assert!(hysteron_base::rt::thread_cpu_ns() >= t0, "{x}");
/// ```
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer; CLOCK_THREAD_CPUTIME_ID always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Set the calling thread's timer slack (how late the kernel may fire its timers to batch
/// wake-ups; SCHED_FIFO threads have none). Inherited by threads and processes it starts.
pub fn set_timer_slack_ns(ns: u64) {
    // SAFETY: PR_SET_TIMERSLACK takes a plain integer argument for the calling thread.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns.max(1) as libc::c_ulong) };
}

/// Pin the calling thread to `core`; false when refused or the core does not exist.
pub fn pin_to_core(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// Switch the calling thread to SCHED_FIFO at `priority`; false when refused.
pub fn try_sched_fifo(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain syscall on the calling thread with a valid sched_param.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    rc == 0 && current_policy_is_fifo()
}

/// Back to the normal scheduler (SCHED_OTHER).
pub fn sched_other() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread with a valid sched_param.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

/// True when the calling thread runs under SCHED_FIFO.
pub fn current_policy_is_fifo() -> bool {
    // SAFETY: plain query of the calling thread's policy.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}

/// Lock current and future pages; false when refused (RLIMIT_MEMLOCK, no CAP_IPC_LOCK).
pub fn try_mlockall() -> bool {
    // SAFETY: mlockall has no memory-safety preconditions.
    unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0 }
}

/// The PM QoS file that bounds how deep an idle core may sleep (the kernel's
/// `Documentation/power/pm_qos_interface.rst`): the bound holds while the file is open.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Keeps every core out of idle states whose exit latency exceeds the bound, while it lives
/// (what `cyclictest` does by default): a core woken from a deep idle state takes tens of µs
/// to run the woken thread, which is most of a loop's tail on a machine without a real-time
/// kernel.
///
/// ```no_run
/// let hold = hysteron_base::rt::IdleHold::new(0).expect("root or write access to the file");
/// // ... the loop runs with cores kept out of deep idle ...
/// drop(hold); // the bound is lifted
/// ```
#[derive(Debug)]
pub struct IdleHold {
    _file: std::fs::File,
    latency_us: u32,
}

impl IdleHold {
    /// Holds the idle exit latency at `latency_us` µs (0: cores only poll when idle). Fails
    /// when the file cannot be opened for writing (it is root's, mode 0600, unless a udev rule
    /// says otherwise) or the kernel refuses the value.
    pub fn new(latency_us: u32) -> std::io::Result<IdleHold> {
        use std::io::Write;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(CPU_DMA_LATENCY)?;
        // The kernel takes a 32-bit binary value (or a hex string); it counts while open.
        file.write_all(&(latency_us.min(i32::MAX as u32) as i32).to_ne_bytes())?;
        Ok(IdleHold {
            _file: file,
            latency_us,
        })
    }

    /// The bound held, µs.
    pub fn latency_us(&self) -> u32 {
        self.latency_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_nothing_done() {
        let got = apply(
            "test",
            &RtRequest {
                core: None,
                fifo_priority: 0,
                mlockall: false,
            },
        );
        assert_eq!(got, RtOutcome::default());
    }

    #[test]
    fn apply_sets_a_timer_slack_of_one_ns() {
        std::thread::spawn(|| {
            apply(
                "test",
                &RtRequest {
                    core: None,
                    fifo_priority: 0,
                    mlockall: false,
                },
            );
            // SAFETY: PR_GET_TIMERSLACK only reads the calling thread's slack.
            let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK) };
            assert_eq!(slack, 1);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn fifo_reports_what_the_kernel_did() {
        // Run on a helper thread so that the test runner's thread keeps its policy.
        std::thread::spawn(|| {
            let took = try_sched_fifo(80);
            assert_eq!(took, current_policy_is_fifo());
            sched_other();
            assert!(!current_policy_is_fifo());
        })
        .join()
        .unwrap();
    }

    #[test]
    fn missing_core_is_reported_not_fatal() {
        let got = apply(
            "test",
            &RtRequest {
                core: Some(100_000),
                fifo_priority: 0,
                mlockall: false,
            },
        );
        assert_eq!(got.core, None);
        assert!(got.warnings[0].contains("100000"));
    }
}
