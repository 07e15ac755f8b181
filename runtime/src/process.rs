//! Node processes as the launcher and the swap supervisor start and watch them: one way to
//! spawn `hysteron node …`, to describe how a process ended, and to quote its log.
//!
//! A node runs in its own process group (a Ctrl-C at the terminal reaches the launcher only,
//! which then stops the nodes in order) and gets SIGTERM if the launcher dies
//! (`PR_SET_PDEATHSIG`). Its stdout and stderr go to `<out>/logs/<role>-<instance>.log`.

use anyhow::{Context, Result};
use std::fs::File;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

/// What to start: `hysteron node <role> --config <config> --out <out> --instance <instance>`.
#[derive(Debug, Clone, Copy)]
pub struct NodeSpawn<'a> {
    /// `plant`, `controller`, `estimator`.
    pub role: &'a str,
    /// Instance number (1, 2, … across restarts and swaps).
    pub instance: u32,
    /// The config the node reads.
    pub config: &'a Path,
    /// The run folder.
    pub out: &'a Path,
    /// Extra environment of the process.
    pub env: &'a [(&'a str, String)],
}

/// Start a node process; returns it and its log file.
pub fn spawn_node(s: &NodeSpawn) -> Result<(Child, PathBuf)> {
    spawn_command(&["node", s.role], s)
}

/// Start the group's Zenoh bridge (`hysteron bridge-node …`, role `bridge`), as a node is
/// started: own process group, SIGTERM when the launcher dies, output to its log.
pub fn spawn_bridge(s: &NodeSpawn) -> Result<(Child, PathBuf)> {
    spawn_command(&["bridge-node"], s)
}

/// `hysteron <subcommand…> --config … --out … --instance …` for `s`.
fn spawn_command(subcommand: &[&str], s: &NodeSpawn) -> Result<(Child, PathBuf)> {
    let exe = std::env::current_exe().context("cannot find the hysteron executable")?;
    let logs = s.out.join("logs");
    std::fs::create_dir_all(&logs)
        .with_context(|| format!("cannot create the log folder {}", logs.display()))?;
    let log = logs.join(format!("{}-{}.log", s.role, s.instance));
    let file =
        File::create(&log).with_context(|| format!("cannot create the log {}", log.display()))?;
    let mut cmd = Command::new(exe);
    cmd.args(subcommand)
        .arg("--config")
        .arg(s.config)
        .arg("--out")
        .arg(s.out)
        .arg("--instance")
        .arg(s.instance.to_string())
        .envs(s.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(file.try_clone()?)
        .stderr(file)
        .process_group(0);
    // The node gets SIGTERM when the thread that started it ends, which is the launcher's
    // main thread: a SIGKILLed launcher leaves no node behind. If the launcher died between
    // fork and prctl the signal will never come: then the child must not start at all.
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: prctl and getppid are async-signal-safe; the closure allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("cannot start the {} node", s.role))?;
    Ok((child, log))
}

/// Send `sig` to a child process by its pid.
pub fn signal(child: &Child, sig: i32) {
    // SAFETY: signalling our own child by pid.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// How a process ended, for messages and the restart record.
///
/// ```
/// use std::os::unix::process::ExitStatusExt;
/// use std::process::ExitStatus;
/// assert_eq!(runtime::process::describe(&ExitStatus::from_raw(3 << 8)), "exit code 3");
/// assert_eq!(runtime::process::describe(&ExitStatus::from_raw(9)), "killed by signal 9");
/// ```
pub fn describe(st: &ExitStatus) -> String {
    match (st.code(), st.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}

/// The last `lines` non-blank lines of a log (none when it cannot be read).
pub fn log_tail(path: &Path, lines: usize) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let from = all.len().saturating_sub(lines);
    all[from..].iter().map(|l| l.to_string()).collect()
}

/// [`log_tail`] as an indented block on lines of its own, or `(no output)`.
pub fn log_block(path: &Path, lines: usize) -> String {
    let tail = log_tail(path, lines);
    if tail.is_empty() {
        "(no output)".into()
    } else {
        format!("\n    {}", tail.join("\n    "))
    }
}

/// [`log_tail`] on one line, joined by ` | `, or `(no output)`.
pub fn log_line(path: &Path, lines: usize) -> String {
    let tail = log_tail(path, lines);
    if tail.is_empty() {
        "(no output)".into()
    } else {
        tail.join(" | ")
    }
}
