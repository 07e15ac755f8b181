//! What real time the calling user will get, found without changing the calling process:
//! SCHED_FIFO and pinning are tried on a short-lived thread (both are per thread and end with
//! it); mlockall is judged from RLIMIT_MEMLOCK and CAP_IPC_LOCK, since trying it would lock
//! the whole process.
//!
//! ```
//! use hysteron_base::rights::{probe, Wanted};
//! let r = probe(&Wanted { fifo_priority: 0, mlockall: false, cores: vec![], idle_latency_us: None });
//! assert!(r.fixes().is_empty());
//! ```

/// Bit of CAP_IPC_LOCK in the capability sets (linux/capability.h).
const CAP_IPC_LOCK: u32 = 14;
/// Bit of CAP_SYS_NICE.
const CAP_SYS_NICE: u32 = 23;

/// What a config asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Wanted {
    /// SCHED_FIFO priority of the real-time nodes; 0: none asked.
    pub fifo_priority: i32,
    /// mlockall in the real-time nodes.
    pub mlockall: bool,
    /// `(node, core)` for every node pinned to a core.
    pub cores: Vec<(String, usize)>,
    /// The idle-state bound to hold (`group.scheduling.cpu_dma_latency_us`; `None`: off).
    pub idle_latency_us: Option<u32>,
}

/// A resource limit: soft value, `None` for unlimited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limit(pub Option<u64>);

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            None => f.write_str("unlimited"),
            Some(v) => write!(f, "{v}"),
        }
    }
}

/// What the caller gets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rights {
    /// The effective uid.
    pub uid: u32,
    /// The user name, when the passwd database has one.
    pub user: Option<String>,
    /// RLIMIT_RTPRIO (highest SCHED_FIFO priority without CAP_SYS_NICE).
    pub rtprio: Limit,
    /// RLIMIT_MEMLOCK in bytes.
    pub memlock: Limit,
    /// CAP_SYS_NICE in the effective set.
    pub cap_sys_nice: bool,
    /// CAP_IPC_LOCK in the effective set.
    pub cap_ipc_lock: bool,
    /// The request.
    pub wanted: Wanted,
    /// SCHED_FIFO at the wanted priority was granted to a probe thread (`None`: not asked).
    pub fifo: Option<Result<(), String>>,
    /// `(node, core, pinned)` per wanted core.
    pub cores: Vec<(String, usize, bool)>,
    /// The idle-state bound file could be opened for writing (`None`: not asked).
    pub idle_hold: Option<Result<(), String>>,
}

/// mlockall of a node needs room for its pages and every shared-memory segment it maps; less
/// than this is reported as too little. Measured: the plant of the default scenario (1 kHz)
/// locks 37 MB (`VmLck`), the controller 36 MB; the trace buffer grows with the rate (ten
/// times at 10 kHz) and a live swap maps the candidate's segments too, hence the margin.
pub const MEMLOCK_NEEDED: u64 = 256 << 20;

impl Rights {
    /// Whether mlockall will be granted (`None`: not asked).
    pub fn mlockall(&self) -> Option<bool> {
        self.wanted
            .mlockall
            .then(|| self.cap_ipc_lock || self.memlock.0.is_none_or(|b| b >= MEMLOCK_NEEDED))
    }

    fn who(&self) -> String {
        self.user
            .clone()
            .unwrap_or_else(|| format!("#{}", self.uid))
    }

    /// One line per refused right: what the user needs to do.
    pub fn fixes(&self) -> Vec<String> {
        let mut out = Vec::new();
        let limits = "/etc/security/limits.d/hysteron.conf";
        if let Some(Err(_)) = &self.fifo {
            out.push(format!(
                "SCHED_FIFO {}: add `{} - rtprio {}` to {limits} and log in again, or grant \
                 the binary `sudo setcap cap_sys_nice,cap_ipc_lock+ep $(command -v hysteron)`",
                self.wanted.fifo_priority,
                self.who(),
                self.wanted.fifo_priority
            ));
        }
        if self.mlockall() == Some(false) {
            out.push(format!(
                "mlockall: add `{} - memlock unlimited` to {limits} and log in again, or grant \
                 the binary `sudo setcap cap_sys_nice,cap_ipc_lock+ep $(command -v hysteron)`",
                self.who()
            ));
        }
        if let (Some(Err(_)), Some(us)) = (&self.idle_hold, self.wanted.idle_latency_us) {
            out.push(format!(
                "idle states ({us} µs): run as root, or let {} write {} (a udev rule: \
                 KERNEL==\"cpu_dma_latency\", GROUP=\"<a group of {}>\", MODE=\"0660\"), or set \
                 group.scheduling.cpu_dma_latency_us = \"off\"",
                self.who(),
                crate::rt::CPU_DMA_LATENCY,
                self.who()
            ));
        }
        for (node, core, ok) in &self.cores {
            if !ok {
                out.push(format!(
                    "core {core} ({node}): not in this process's CPU set (taskset, cgroup \
                     cpuset); set group.cores.{node} to a core of `nproc`/`taskset -p $$`, or \
                     \"none\""
                ));
            }
        }
        out
    }

    /// The report `hysteron check` prints, one line per right, then the fixes.
    pub fn report(&self) -> String {
        let mut s = format!("real time for {} (uid {}):\n", self.who(), self.uid);
        let caps = |has: bool, name: &str| {
            if has {
                format!(", {name}")
            } else {
                String::new()
            }
        };
        match &self.fifo {
            None => s.push_str("  SCHED_FIFO: not asked (group.scheduling.fifo_priority = 0)\n"),
            Some(r) => s.push_str(&format!(
                "  SCHED_FIFO {}: {} (RLIMIT_RTPRIO {}{})\n",
                self.wanted.fifo_priority,
                match r {
                    Ok(()) => "granted".to_string(),
                    Err(e) => format!("refused: {e}"),
                },
                self.rtprio,
                caps(self.cap_sys_nice, "CAP_SYS_NICE")
            )),
        }
        match self.mlockall() {
            None => s.push_str("  mlockall: not asked\n"),
            Some(ok) => s.push_str(&format!(
                "  mlockall: {} (RLIMIT_MEMLOCK {}{})\n",
                if ok { "granted" } else { "refused" },
                match self.memlock.0 {
                    None => "unlimited".to_string(),
                    Some(b) => format!("{} KiB", b / 1024),
                },
                caps(self.cap_ipc_lock, "CAP_IPC_LOCK")
            )),
        }
        match (&self.idle_hold, self.wanted.idle_latency_us) {
            (Some(r), Some(us)) => s.push_str(&format!(
                "  idle states held at {us} µs ({}): {}\n",
                crate::rt::CPU_DMA_LATENCY,
                match r {
                    Ok(()) => "granted".to_string(),
                    Err(e) => format!("refused: {e}"),
                }
            )),
            _ => s.push_str(
                "  idle states: not held (group.scheduling.cpu_dma_latency_us = \"off\")\n",
            ),
        }
        if self.cores.is_empty() {
            s.push_str("  cores: none pinned\n");
        } else {
            let list: Vec<String> = self
                .cores
                .iter()
                .map(|(n, c, ok)| format!("{n} {c} {}", if *ok { "ok" } else { "refused" }))
                .collect();
            s.push_str(&format!("  cores: {}\n", list.join(", ")));
        }
        for f in self.fixes() {
            s.push_str(&format!("  fix: {f}\n"));
        }
        s
    }
}

fn rlimit(resource: libc::__rlimit_resource_t) -> Limit {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: valid out-pointer; getrlimit only reads the process's limits.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return Limit(Some(0));
    }
    Limit((r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur))
}

/// The effective capability set, from /proc/self/status (0 when unreadable).
fn cap_eff() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .unwrap_or(0)
}

fn user_name(uid: u32) -> Option<String> {
    let passwd = std::fs::read_to_string("/etc/passwd").ok()?;
    passwd.lines().find_map(|l| {
        let mut f = l.split(':');
        let name = f.next()?;
        let id: u32 = f.nth(1)?.parse().ok()?;
        (id == uid).then(|| name.to_string())
    })
}

/// Find what the caller gets for `wanted`; the calling thread and process are unchanged.
pub fn probe(wanted: &Wanted) -> Rights {
    // SAFETY: geteuid has no preconditions.
    let uid = unsafe { libc::geteuid() };
    let caps = cap_eff();
    let priority = wanted.fifo_priority;
    let cores = wanted.cores.clone();
    // The probe thread ends with its policy and affinity: nothing outlives it.
    let (fifo, pinned) = std::thread::spawn(move || {
        let fifo = (priority > 0).then(|| {
            if crate::rt::try_sched_fifo(priority) {
                crate::rt::sched_other();
                Ok(())
            } else {
                Err(std::io::Error::last_os_error().to_string())
            }
        });
        let pinned: Vec<(String, usize, bool)> = cores
            .into_iter()
            .map(|(n, c)| {
                let ok = crate::rt::pin_to_core(c);
                (n, c, ok)
            })
            .collect();
        (fifo, pinned)
    })
    .join()
    .unwrap_or((None, Vec::new()));
    // Opening registers a request only until the file is closed, right here.
    let idle_hold = wanted.idle_latency_us.map(|_| {
        std::fs::OpenOptions::new()
            .write(true)
            .open(crate::rt::CPU_DMA_LATENCY)
            .map(drop)
            .map_err(|e| e.to_string())
    });
    Rights {
        uid,
        user: user_name(uid),
        rtprio: rlimit(libc::RLIMIT_RTPRIO),
        memlock: rlimit(libc::RLIMIT_MEMLOCK),
        cap_sys_nice: caps & (1 << CAP_SYS_NICE) != 0,
        cap_ipc_lock: caps & (1 << CAP_IPC_LOCK) != 0,
        wanted: wanted.clone(),
        fifo,
        cores: pinned,
        idle_hold,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_leaves_the_caller_unchanged() {
        let r = probe(&Wanted {
            fifo_priority: 10,
            mlockall: true,
            cores: vec![("plant".into(), 0)],
            idle_latency_us: Some(0),
        });
        assert!(!crate::rt::current_policy_is_fifo());
        assert!(r.fifo.is_some());
        assert_eq!(r.cores.len(), 1);
        assert!(r.report().contains("SCHED_FIFO 10"), "{}", r.report());
    }

    #[test]
    fn refusals_come_with_their_fix() {
        let r = Rights {
            uid: 1000,
            user: Some("alice".into()),
            rtprio: Limit(Some(0)),
            memlock: Limit(Some(8 << 20)),
            cap_sys_nice: false,
            cap_ipc_lock: false,
            wanted: Wanted {
                fifo_priority: 80,
                mlockall: true,
                cores: vec![("controller".into(), 7)],
                idle_latency_us: Some(0),
            },
            fifo: Some(Err("Operation not permitted".into())),
            cores: vec![("controller".into(), 7, false)],
            idle_hold: Some(Err("Permission denied (os error 13)".into())),
        };
        let f = r.fixes();
        assert_eq!(f.len(), 4, "{f:?}");
        assert!(f[0].contains("alice - rtprio 80"), "{}", f[0]);
        assert!(f[1].contains("alice - memlock unlimited"), "{}", f[1]);
        assert!(f[2].contains("cpu_dma_latency_us = \"off\""), "{}", f[2]);
        assert!(f[3].contains("group.cores.controller"), "{}", f[3]);
        assert!(
            r.report().contains("RLIMIT_MEMLOCK 8192 KiB"),
            "{}",
            r.report()
        );
    }
}
