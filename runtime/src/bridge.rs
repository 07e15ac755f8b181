//! The launcher's side of the group's Zenoh bridge (`[bridge]`, crate `hysteron_bridge`):
//! started once the group's services exist, restarted after [`BACKOFF`] whenever it ends,
//! stopped after the run's outputs are written (so it can publish the summary). The bridge
//! never fails a run: the loop does not depend on it, and a bridge that keeps dying is only
//! said on stderr and in its logs (`logs/bridge-<n>.log`).

use crate::config::RunConfig;
use crate::process::{describe, log_line, signal, spawn_bridge, NodeSpawn};
use anyhow::Result;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

/// Wait between a bridge's end and its successor's start.
pub const BACKOFF: Duration = Duration::from_secs(1);

/// The bridge process of a run.
pub struct BridgeProc {
    child: Option<Child>,
    instance: u32,
    log: PathBuf,
    config: PathBuf,
    out: PathBuf,
    restart_at: Option<Instant>,
    /// Restarts so far.
    pub restarts: u32,
}

fn spawn(instance: u32, config: &Path, out: &Path) -> Result<(Child, PathBuf)> {
    spawn_bridge(&NodeSpawn {
        role: hysteron_bridge::bridge::ROLE,
        instance,
        config,
        out,
        env: &[],
    })
}

impl BridgeProc {
    /// Start instance 1 when the config has a bridge.
    pub fn start(cfg: &RunConfig, config: &Path, out: &Path) -> Result<Option<BridgeProc>> {
        if cfg.bridge().is_none() {
            return Ok(None);
        }
        let (child, log) = spawn(1, config, out)?;
        Ok(Some(BridgeProc {
            child: Some(child),
            instance: 1,
            log,
            config: config.to_path_buf(),
            out: out.to_path_buf(),
            restart_at: None,
            restarts: 0,
        }))
    }

    /// Never blocks: an ended bridge gets its restart scheduled, a due restart is started.
    pub fn poll(&mut self) {
        if let Some(c) = &mut self.child {
            if let Ok(Some(st)) = c.try_wait() {
                eprintln!(
                    "hysteron: the bridge (instance {}) ended with {}; restarting it in {} s (log {}: {})",
                    self.instance,
                    describe(&st),
                    BACKOFF.as_secs_f64(),
                    self.log.display(),
                    log_line(&self.log, 3)
                );
                self.child = None;
                self.restart_at = Some(Instant::now() + BACKOFF);
            }
            return;
        }
        if self.restart_at.is_some_and(|t| Instant::now() >= t) {
            match spawn(self.instance + 1, &self.config, &self.out) {
                Ok((child, log)) => {
                    self.instance += 1;
                    self.restarts += 1;
                    self.child = Some(child);
                    self.log = log;
                    self.restart_at = None;
                }
                Err(e) => {
                    eprintln!("hysteron: cannot restart the bridge: {e:#}; trying again");
                    self.restart_at = Some(Instant::now() + BACKOFF);
                }
            }
        }
    }

    /// SIGTERM, then SIGKILL after 3 s; reaped.
    pub fn stop(&mut self) {
        self.restart_at = None;
        let Some(mut c) = self.child.take() else {
            return;
        };
        if let Ok(None) = c.try_wait() {
            signal(&c, libc::SIGTERM);
            let until = Instant::now() + Duration::from_secs(3);
            while Instant::now() < until {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            signal(&c, libc::SIGKILL);
        }
        let _ = c.wait();
    }
}

impl Drop for BridgeProc {
    fn drop(&mut self) {
        self.stop();
    }
}
