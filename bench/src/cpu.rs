//! CPU use per process, from `/proc/<pid>/stat` (utime + stime, in clock ticks).
//!
//! The sampler follows a process tree (the launcher and the nodes it starts) while the loop
//! runs, and keeps the first and last reading of each process; processes that exit keep their
//! last reading, so a node that stops a little before the launcher still counts.
//!
//! ```
//! let me = std::process::id();
//! let s = bench::cpu::read_stat(me).unwrap();
//! assert_eq!(s.pid, me);
//! ```

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One reading of `/proc/<pid>/stat`.
#[derive(Clone, Debug, PartialEq)]
pub struct ProcStat {
    pub pid: u32,
    pub ppid: u32,
    pub comm: String,
    /// utime + stime, in clock ticks (`sysconf(_SC_CLK_TCK)`).
    pub cpu_ticks: u64,
}

/// Parses the text of `/proc/<pid>/stat`. The command name is in parentheses and may itself
/// contain spaces and parentheses, so the fields are counted from the last `)`.
pub fn parse_stat(text: &str) -> Option<ProcStat> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let pid: u32 = text[..open].trim().parse().ok()?;
    let comm = text[open + 1..close].to_string();
    // After ")": state(3) ppid(4) ... utime(14) stime(15), numbered as in proc(5).
    let rest: Vec<&str> = text[close + 1..].split_whitespace().collect();
    let field = |n: usize| rest.get(n - 3).and_then(|s| s.parse::<u64>().ok());
    Some(ProcStat {
        pid,
        ppid: field(4)? as u32,
        comm,
        cpu_ticks: field(14)? + field(15)?,
    })
}

pub fn read_stat(pid: u32) -> Option<ProcStat> {
    parse_stat(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
}

pub fn clock_ticks_per_second() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// The arguments of a process, from `/proc/<pid>/cmdline`.
pub fn cmdline(pid: u32) -> Vec<String> {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| {
            b.split(|c| *c == 0)
                .filter(|s| !s.is_empty())
                .map(|s| String::from_utf8_lossy(s).into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The role of a process of the tree: the word after `node` for `hysteron node <role> …`,
/// `launcher` for the root, otherwise the command name.
pub fn role_of(pid: u32, root: u32, args: &[String], comm: &str) -> String {
    if pid == root {
        return "launcher".into();
    }
    if let Some(i) = args.iter().position(|a| a == "node") {
        if let Some(role) = args.get(i + 1) {
            return role.clone();
        }
    }
    comm.to_string()
}

/// Every live descendant of `root` (not `root` itself), found by scanning `/proc`.
pub fn descendants(root: u32) -> Vec<ProcStat> {
    let mut all = Vec::new();
    if let Ok(dir) = std::fs::read_dir("/proc") {
        for e in dir.flatten() {
            if let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) {
                if let Some(st) = read_stat(pid) {
                    all.push(st);
                }
            }
        }
    }
    let mut tree = vec![root];
    let mut out = Vec::new();
    let mut grew = true;
    while grew {
        grew = false;
        for st in &all {
            if tree.contains(&st.ppid) && !tree.contains(&st.pid) {
                tree.push(st.pid);
                out.push(st.clone());
                grew = true;
            }
        }
    }
    out
}

/// Whether the role of a process is final: the root, or a `node <role>` command line.
fn is_resolved(pid: u32, root: u32, args: &[String]) -> bool {
    pid == root || args.iter().any(|a| a == "node")
}

#[derive(Clone, Debug)]
struct Track {
    role: String,
    resolved: bool,
    first_ticks: u64,
    first_at: Instant,
    last_ticks: u64,
    last_at: Instant,
}

/// CPU use of one role, summed over its processes (a restarted node counts once per process).
#[derive(Clone, Debug, PartialEq)]
pub struct RoleCpu {
    pub role: String,
    pub pids: Vec<u32>,
    /// Percent of ONE core over the role's observed lifetime.
    pub percent_of_core: f64,
}

/// Samples a process tree every `interval` until stopped.
pub struct TreeSampler {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<BTreeMap<u32, Track>>>,
}

impl TreeSampler {
    pub fn start(root: u32, interval: Duration) -> TreeSampler {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("bench-cpu".into())
            .spawn(move || {
                let mut tracks: BTreeMap<u32, Track> = BTreeMap::new();
                while !flag.load(Ordering::Relaxed) {
                    let now = Instant::now();
                    let mut seen = descendants(root);
                    if let Some(r) = read_stat(root) {
                        seen.push(r);
                    }
                    for st in seen {
                        match tracks.get_mut(&st.pid) {
                            Some(t) => {
                                t.last_ticks = st.cpu_ticks;
                                t.last_at = now;
                                // A child seen between fork and exec still shows its parent's
                                // command line: look again until it names its role.
                                if !t.resolved {
                                    let args = cmdline(st.pid);
                                    t.role = role_of(st.pid, root, &args, &st.comm);
                                    t.resolved = is_resolved(st.pid, root, &args);
                                }
                            }
                            None => {
                                let args = cmdline(st.pid);
                                let role = role_of(st.pid, root, &args, &st.comm);
                                tracks.insert(
                                    st.pid,
                                    Track {
                                        role,
                                        resolved: is_resolved(st.pid, root, &args),
                                        first_ticks: st.cpu_ticks,
                                        first_at: now,
                                        last_ticks: st.cpu_ticks,
                                        last_at: now,
                                    },
                                );
                            }
                        }
                    }
                    std::thread::sleep(interval);
                }
                tracks
            })
            .expect("spawning the CPU sampler");
        TreeSampler {
            stop,
            handle: Some(handle),
        }
    }

    /// Stops sampling and returns the CPU use of each role.
    pub fn finish(mut self) -> Vec<RoleCpu> {
        self.stop.store(true, Ordering::Relaxed);
        let tracks = self
            .handle
            .take()
            .map(|h| h.join().unwrap_or_default())
            .unwrap_or_default();
        summarize(&tracks, clock_ticks_per_second())
    }
}

impl Drop for TreeSampler {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// A role's share is the CPU of all its processes over the time any of them was observed (the
/// union of their lifetimes): processes that run one after the other (restarts) add their
/// lifetimes, processes side by side (a swap's candidate beside the running controller) share
/// theirs.
fn summarize(tracks: &BTreeMap<u32, Track>, hz: f64) -> Vec<RoleCpu> {
    #[derive(Default)]
    struct Role {
        pids: Vec<u32>,
        cpu_s: f64,
        lifetimes: Vec<(Instant, Instant)>,
    }
    let mut by_role: BTreeMap<String, Role> = BTreeMap::new();
    for (pid, t) in tracks {
        let e = by_role.entry(t.role.clone()).or_default();
        e.pids.push(*pid);
        e.cpu_s += (t.last_ticks - t.first_ticks.min(t.last_ticks)) as f64 / hz;
        e.lifetimes.push((t.first_at, t.last_at));
    }
    by_role
        .into_iter()
        .map(
            |(
                role,
                Role {
                    pids,
                    cpu_s,
                    lifetimes,
                },
            )| {
                let wall_s = union_seconds(lifetimes);
                RoleCpu {
                    role,
                    pids,
                    percent_of_core: if wall_s > 0.0 {
                        100.0 * cpu_s / wall_s
                    } else {
                        0.0
                    },
                }
            },
        )
        .collect()
}

/// Length of the union of the intervals, s.
fn union_seconds(mut spans: Vec<(Instant, Instant)>) -> f64 {
    spans.sort();
    let mut total = Duration::ZERO;
    let mut open: Option<(Instant, Instant)> = None;
    for (start, end) in spans {
        open = match open {
            Some((s, e)) if start <= e => Some((s, e.max(end))),
            Some((s, e)) => {
                total += e - s;
                Some((start, end))
            }
            None => Some((start, end)),
        };
    }
    if let Some((s, e)) = open {
        total += e - s;
    }
    total.as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_comm_with_spaces_and_parentheses() {
        let line = "4242 (my (odd) prog) S 17 4242 17 0 -1 4194304 99 0 0 0 250 30 0 0 20 0 1 0 48629 3133440 387";
        let st = parse_stat(line).unwrap();
        assert_eq!(st.pid, 4242);
        assert_eq!(st.ppid, 17);
        assert_eq!(st.comm, "my (odd) prog");
        assert_eq!(st.cpu_ticks, 280);
    }

    #[test]
    fn rejects_garbage() {
        assert!(parse_stat("no parentheses here").is_none());
        assert!(parse_stat("1 (x) S").is_none());
    }

    #[test]
    fn roles_come_from_the_node_subcommand() {
        let args: Vec<String> = ["hysteron", "node", "controller", "--group", "g"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(role_of(7, 1, &args, "hysteron"), "controller");
        assert_eq!(role_of(1, 1, &args, "hysteron"), "launcher");
        assert_eq!(role_of(7, 1, &[], "sleep"), "sleep");
    }

    #[test]
    fn a_restarted_role_is_judged_over_all_its_lifetimes_and_a_swap_over_their_union() {
        let t0 = Instant::now();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        let track = |role: &str, from: f64, to: f64, cpu_ticks: u64| Track {
            role: role.into(),
            resolved: true,
            first_ticks: 1000,
            first_at: at(from),
            last_ticks: 1000 + cpu_ticks,
            last_at: at(to),
        };
        let tracks: BTreeMap<u32, Track> = [
            // a controller restarted three times, each instance 1 s at half a core
            (1, track("controller", 0.0, 1.0, 50)),
            (2, track("controller", 1.0, 2.0, 50)),
            (3, track("controller", 2.5, 3.5, 50)),
            (4, track("controller", 3.5, 4.5, 50)),
            // two processes of one role side by side for a second, as a swap's candidate
            // beside the running node: 0.8 s of CPU over the 2 s of their union
            (5, track("estimator", 0.0, 2.0, 40)),
            (6, track("estimator", 1.0, 2.0, 40)),
        ]
        .into_iter()
        .collect();
        let roles = summarize(&tracks, 100.0);
        let share = |r: &str| roles.iter().find(|x| x.role == r).unwrap().percent_of_core;
        assert!((share("controller") - 50.0).abs() < 1e-9, "{roles:?}");
        assert!((share("estimator") - 40.0).abs() < 1e-9, "{roles:?}");
    }

    #[test]
    fn a_busy_child_is_seen_busy() {
        // A shell that spins for 0.4 s under `timeout` (a grandchild): the sampler must find it
        // through the tree and see it use CPU.
        let me = std::process::id();
        let sampler = TreeSampler::start(me, Duration::from_millis(20));
        let status = std::process::Command::new("timeout")
            .args(["0.4", "sh", "-c", "while :; do :; done"])
            .status()
            .unwrap();
        assert!(!status.success(), "timeout ends the spinning shell");
        let roles = sampler.finish();
        let sh = roles
            .iter()
            .find(|r| r.role == "sh")
            .expect("the shell was sampled");
        assert!(sh.percent_of_core > 5.0, "{roles:?}");
    }
}
