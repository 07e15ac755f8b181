//! What the machine is and what the real-time set-up achieved, for the report's header: the
//! figures of a bench run mean nothing without them.
//!
//! ```
//! let m = bench::machine::MachineInfo::probe(true, false);
//! assert!(m.cores >= 1);
//! assert!(!m.kernel.is_empty());
//! assert!(!m.preempt_model.is_empty());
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
    /// The kernel's preemption model in force (`none`, `voluntary`, `full`, `lazy`; or `rt`),
    /// from debugfs or the boot log. `none` means a SCHED_FIFO wake-up waits until whatever
    /// kernel work another process is doing reaches a preemption point: under load, the
    /// millisecond tails of every figure.
    pub preempt_model: String,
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

/// The active preemption model: `/sys/kernel/debug/sched/preempt` marks it in parentheses;
/// without debugfs, the boot log's "Dynamic Preempt: X" line (read from `/dev/kmsg`, which
/// needs root); otherwise what `uname -v` says was compiled in.
fn preempt_model(kernel_version: &str) -> String {
    if let Ok(s) = std::fs::read_to_string("/sys/kernel/debug/sched/preempt") {
        if let (Some(a), Some(b)) = (s.find('('), s.find(')')) {
            if a < b {
                return s[a + 1..b].to_string();
            }
        }
    }
    if let Some(m) = kmsg_dynamic_preempt() {
        return m;
    }
    if kernel_version.contains("PREEMPT_RT") {
        "rt".into()
    } else if kernel_version.contains("PREEMPT_DYNAMIC") {
        "dynamic (active model unknown)".into()
    } else if kernel_version.contains("PREEMPT") {
        "full".into()
    } else {
        "unknown".into()
    }
}

fn kmsg_dynamic_preempt() -> Option<String> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open("/dev/kmsg")
        .ok()?;
    let mut buf = vec![0u8; 8192];
    // One record per read; EAGAIN at the end of the buffer. Bounded in case the log is huge.
    for _ in 0..20_000 {
        match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                let rec = String::from_utf8_lossy(&buf[..n]);
                if let Some(i) = rec.find("Dynamic Preempt: ") {
                    let rest = &rec[i + "Dynamic Preempt: ".len()..];
                    return Some(rest.split_whitespace().next().unwrap_or("").to_string());
                }
            }
            // EPIPE: records overwritten while reading; keep going.
            Err(e) if e.raw_os_error() == Some(libc::EPIPE) => continue,
            Err(_) => break,
        }
    }
    None
}

impl MachineInfo {
    pub fn probe(sched_fifo: bool, mlockall: bool) -> MachineInfo {
        let (kernel, kernel_version) = uname();
        let kernel_version_for_model = kernel_version.clone();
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
            preempt_model: preempt_model(&kernel_version_for_model),
        }
    }
}
