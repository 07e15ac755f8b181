//! What the machine is and what the real-time set-up achieved, for the report's header: the
//! figures of a bench run mean nothing without them.
//!
//! ```
//! let m = bench::machine::MachineInfo::probe(true, false);
//! assert!(m.cores >= 1);
//! assert!(!m.kernel.is_empty());
//! ```

use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct MachineInfo {
    /// Cores this process may run on.
    pub cores: usize,
    /// `uname -r`.
    pub kernel: String,
    /// `uname -v`: says PREEMPT / PREEMPT_RT / PREEMPT_DYNAMIC.
    pub kernel_version: String,
    pub cpu_model: String,
    /// Whether the measuring threads ran at SCHED_FIFO.
    pub sched_fifo: bool,
    /// Whether mlockall(MCL_CURRENT | MCL_FUTURE) succeeded in the measuring process.
    pub mlockall: bool,
    /// `/proc/sys/kernel/sched_rt_runtime_us`: below the period (1 s) the kernel throttles
    /// real-time tasks, which shows as multi-ms stalls of any spinning SCHED_FIFO thread.
    pub sched_rt_runtime_us: Option<i64>,
    /// `/sys/devices/system/cpu/isolated`: cores kept free of the scheduler's other work.
    pub isolated_cpus: String,
    pub clock_source: String,
}

fn read_trimmed(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

fn uname() -> (String, String) {
    // SAFETY: utsname is plain old data; uname fills it.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable utsname.
    if unsafe { libc::uname(&mut u) } != 0 {
        return (String::new(), String::new());
    }
    let field = |f: &[libc::c_char]| {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|c| **c != 0)
            .map(|c| *c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    (field(&u.release), field(&u.version))
}

impl MachineInfo {
    pub fn probe(sched_fifo: bool, mlockall: bool) -> MachineInfo {
        let (kernel, kernel_version) = uname();
        let cores = core_affinity::get_core_ids()
            .map(|c| c.len())
            .filter(|n| *n > 0)
            .unwrap_or_else(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            });
        let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_default();
        MachineInfo {
            cores,
            kernel,
            kernel_version,
            cpu_model,
            sched_fifo,
            mlockall,
            sched_rt_runtime_us: read_trimmed("/proc/sys/kernel/sched_rt_runtime_us")
                .parse()
                .ok(),
            isolated_cpus: read_trimmed("/sys/devices/system/cpu/isolated"),
            clock_source: read_trimmed(
                "/sys/devices/system/clocksource/clocksource0/current_clocksource",
            ),
        }
    }
}
