//! The node processes: `hysteron node plant|controller|estimator --config FILE …`, started by
//! the launcher. Each is a thin shell over its library: ports in, library call, ports out.
//!
//! ```no_run
//! use hysteron_nodes::{NodeArgs, NodeKind};
//! let args = NodeArgs { kind: NodeKind::Plant, config: "runs/x/config.toml".into(), out: "runs/x".into(), instance: 1 };
//! hysteron_nodes::run(&args).unwrap();
//! ```

pub mod controller;
pub mod estimator;
pub mod pending;
pub mod plant;
pub mod swap;

use anyhow::{Context, Result};
use hysteron_base::rt::RtOutcome;
use hysteron_config::{self as config, Input, RunConfig};
use serde::{Deserialize, Deserializer, Serialize};
use std::path::{Path, PathBuf};

/// Which node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum NodeKind {
    /// The plant simulator (the clock).
    Plant,
    /// Inverse filter + control law.
    Controller,
    /// Online Galerkin-coefficient estimator.
    Estimator,
}

/// Arguments of the hidden `node` subcommand.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Which node to run.
    #[arg(value_enum)]
    pub kind: NodeKind,
    /// The resolved config the launcher wrote.
    #[arg(long)]
    pub config: PathBuf,
    /// The run folder (node reports go to `<out>/nodes/`).
    #[arg(long)]
    pub out: PathBuf,
    /// Instance number (1, 2, … across restarts); the controller's id in its commands.
    #[arg(long, default_value_t = 1)]
    pub instance: u32,
}

/// Run a node to completion.
pub fn run(args: &NodeArgs) -> Result<()> {
    hysteron_base::signals::install();
    hysteron_base::transport::quiet_iceoryx();
    let loaded =
        config::load(&Input::File(args.config.clone()), &[]).map_err(|e| anyhow::anyhow!("{e}"))?;
    match args.kind {
        NodeKind::Plant => plant::run(&loaded.config, args),
        NodeKind::Controller => controller::run(&loaded.config, args),
        NodeKind::Estimator => estimator::run(&loaded.config, args),
    }
}

/// Path of a node's report.
pub fn report_path(out: &Path, role: &str, instance: u32) -> PathBuf {
    out.join("nodes").join(format!("{role}-{instance}.json"))
}

/// Written by every node when it ends (normally or by SIGTERM); the launcher reads it back as
/// the same type.
#[derive(Debug, Serialize, Deserialize)]
pub struct NodeReport<T: Serialize> {
    /// `plant`, `controller`, `estimator`.
    pub role: String,
    /// Instance number.
    pub instance: u32,
    /// Process id.
    pub pid: u32,
    /// What the real-time set-up achieved.
    pub rt: RtOutcome,
    /// Node-specific counters.
    pub counters: T,
}

/// Write a node report (after the loop; allocation is fine here).
pub fn write_report<T: Serialize>(
    out: &Path,
    role: &'static str,
    instance: u32,
    rt: RtOutcome,
    counters: T,
) -> Result<()> {
    let path = report_path(out, role, instance);
    std::fs::create_dir_all(path.parent().expect("has parent"))?;
    let r = NodeReport {
        role: role.to_string(),
        instance,
        pid: std::process::id(),
        rt,
        counters,
    };
    std::fs::write(&path, serde_json::to_string_pretty(&r)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Reads a counter that is NaN when undefined: serde_json writes NaN as `null`, which
/// `f64` alone would refuse.
pub fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The period in ns of a config.
pub fn period_ns(cfg: &RunConfig) -> u64 {
    cfg.group.period_ns()
}
