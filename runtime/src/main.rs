//! `hysteron`: the launcher and the node processes in one binary.

use clap::{Parser, Subcommand};
use runtime::config::{self, Input};
use runtime::error::CliError;
use runtime::launcher::{self, Outcome, UpOptions};
use runtime::node::{self, NodeArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Exit code of a run stopped by SIGINT/SIGTERM (128 + SIGINT, as a shell reports it).
const EXIT_INTERRUPTED: u8 = 130;

#[derive(Parser)]
#[command(
    name = "hysteron",
    version,
    about = "Adaptive control of hysteretic smart-material actuators, as separate processes over iceoryx2 shared memory"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a group: plant, controller and estimator processes at a fixed rate, recorded.
    Up {
        /// Config file (default: the embedded configs/default.toml).
        config: Option<PathBuf>,
        /// Override group.duration_s (seconds).
        #[arg(long)]
        duration: Option<f64>,
        /// Run folder (default: runs/<group>-<UTC timestamp>/).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override any key by its dotted path, e.g. --set group.mode=lockstep.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Serve the run live over the Foxglove WebSocket protocol on ADDR (HOST:PORT; port 0:
        /// any free port, printed).
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = hysteron_telemetry::DEFAULT_LIVE_ADDR)]
        live: Option<String>,
    },
    /// Validate a config without starting anything (exit 2 when invalid); report the real-time
    /// rights of the current user and where its groups live.
    Check {
        /// Config file.
        config: PathBuf,
        /// Also print the L1 design check of the controller.
        #[arg(long)]
        design: bool,
        /// Override any key by its dotted path.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// List your running groups and their nodes (each user sees only its own), or with
    /// --remote those whose Zenoh bridges answer at an endpoint.
    Status {
        #[command(flatten)]
        remote: runtime::remote_cmd::RemoteArgs,
        /// Only this group (with --remote).
        #[arg(long)]
        group: Option<String>,
        /// Print the bridges' status JSON (with --remote).
        #[arg(long)]
        json: bool,
    },
    /// Stop a running group as Ctrl-C in its terminal does (SIGINT to its launcher), here or
    /// with --remote through its Zenoh bridge.
    Stop {
        /// The group (its group.name).
        #[arg(long, default_value = "default")]
        group: String,
        #[command(flatten)]
        remote: runtime::remote_cmd::RemoteArgs,
    },
    /// Swap the controller process of a running group live (bumpless, with rollback).
    Swap(runtime::swap::cli::SwapArgs),
    /// Evaluate or invert the HEM actuator model on a CSV of fields or targets.
    Model(runtime::model_cmd::ModelArgs),
    /// Identify the HEM from measured loops (§2.2); write the actuator table and a report.
    Fit(runtime::fit_cmd::FitArgs),
    /// Measure compute, timer, IPC and loop latency; write bench.json and bench.md.
    Bench(runtime::bench_cmd::BenchArgs),
    /// Run a group in realtime and inject faults one after another; write chaos.json and chaos.md.
    Chaos(runtime::chaos::ChaosArgs),
    /// Serve a finished run (its trace.mcap, exported first if it has none) to a Foxglove viewer.
    Replay(runtime::telemetry_cmd::ReplayArgs),
    /// Write a run folder's record in another format (trace.mcap for runs recorded without one).
    Export(runtime::telemetry_cmd::ExportArgs),
    /// Write the samples as a Python module (ctypes structures for iceoryx2's Python package).
    Schema(runtime::schema_cmd::SchemaArgs),
    /// Check every quantitative claim of the seed in lockstep; write reproduce.md and reproduce.json.
    Reproduce(runtime::reproduce::ReproduceArgs),
    /// A node process (started by `up`).
    #[command(hide = true)]
    Node(NodeArgs),
    /// The group's Zenoh bridge process (started by `up` when the config has `[bridge]`).
    #[command(hide = true, name = "bridge-node")]
    BridgeNode {
        /// The resolved config the launcher wrote.
        #[arg(long)]
        config: PathBuf,
        /// The run folder.
        #[arg(long)]
        out: PathBuf,
        /// Instance number (1, 2, … across restarts).
        #[arg(long, default_value_t = 1)]
        instance: u32,
    },
    /// The second process of a bench measurement (started by `bench`).
    #[command(hide = true, name = "bench-peer")]
    BenchPeer(runtime::bench_cmd::BenchPeerArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (who, result) = match cli.command {
        Cmd::Up {
            config,
            duration,
            out,
            sets,
            live,
        } => (
            "hysteron".to_string(),
            up(UpOptions {
                config,
                duration,
                out,
                sets,
                live,
            }),
        ),
        Cmd::Check {
            config,
            design,
            sets,
        } => ("hysteron".into(), check(&config, design, &sets)),
        Cmd::Swap(args) => (
            "hysteron swap".into(),
            Ok(ExitCode::from(runtime::swap::cli::run(&args))),
        ),
        Cmd::Status {
            remote,
            group,
            json,
        } => (
            "hysteron".into(),
            if remote.remote.is_some() {
                runtime::remote_cmd::status(&remote, group.as_deref(), json)
            } else {
                launcher::status()
            }
            .map(|s| {
                print!("{s}");
                ExitCode::SUCCESS
            })
            .map_err(CliError::from),
        ),
        Cmd::Stop { group, remote } => (
            "hysteron stop".into(),
            Ok(ExitCode::from(if remote.remote.is_some() {
                runtime::remote_cmd::stop(&remote, &group)
            } else {
                launcher::stop_local(&group)
            })),
        ),
        Cmd::BridgeNode {
            config,
            out,
            instance,
        } => (
            "hysteron bridge".into(),
            hysteron_bridge::bridge::run(&hysteron_bridge::bridge::Options {
                config,
                out,
                instance,
            })
            .map(|()| ExitCode::SUCCESS)
            .map_err(|e| CliError::from(anyhow::Error::from(e))),
        ),
        Cmd::Model(args) => (
            "hysteron model".into(),
            runtime::model_cmd::run(&args).map(|()| ExitCode::SUCCESS),
        ),
        Cmd::Fit(args) => (
            "hysteron fit".into(),
            runtime::fit_cmd::run(&args).map(|()| ExitCode::SUCCESS),
        ),
        Cmd::Bench(args) => (
            "hysteron bench".into(),
            runtime::bench_cmd::run(&args)
                .map(|code| ExitCode::from(code.clamp(0, 255) as u8))
                .map_err(CliError::from),
        ),
        Cmd::Chaos(args) => (
            "hysteron chaos".into(),
            runtime::chaos::run(&args).map(|code| ExitCode::from(code.clamp(0, 255) as u8)),
        ),
        Cmd::Replay(args) => (
            "hysteron replay".into(),
            runtime::telemetry_cmd::replay(&args).map(|()| ExitCode::SUCCESS),
        ),
        Cmd::Export(args) => (
            "hysteron export".into(),
            runtime::telemetry_cmd::export(&args).map(|()| ExitCode::SUCCESS),
        ),
        Cmd::Schema(args) => (
            "hysteron schema".into(),
            runtime::schema_cmd::run(&args)
                .map(|()| ExitCode::SUCCESS)
                .map_err(CliError::from),
        ),
        Cmd::Reproduce(args) => (
            "hysteron reproduce".into(),
            runtime::reproduce::run(&args).map(ExitCode::from),
        ),
        Cmd::BenchPeer(args) => (
            "hysteron bench-peer".into(),
            runtime::bench_cmd::run_peer(&args)
                .map(|()| ExitCode::SUCCESS)
                .map_err(CliError::from),
        ),
        Cmd::Node(args) => (
            format!("hysteron node {:?}", args.kind),
            node::run(&args)
                .map(|()| ExitCode::SUCCESS)
                .map_err(|e| CliError::from(anyhow::Error::from(e))),
        ),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("{who}: {e:#}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// `hysteron up`: an invalid config is exit 2, a failed run 1, an interrupted one 130.
fn up(opts: UpOptions) -> Result<ExitCode, CliError> {
    let loaded = launcher::resolve(&opts)?;
    match launcher::up(&loaded, &opts)?.outcome {
        Outcome::Complete => Ok(ExitCode::SUCCESS),
        Outcome::Interrupted => Ok(ExitCode::from(EXIT_INTERRUPTED)),
        Outcome::Failed(why) => Err(anyhow::anyhow!("run failed: {why}").into()),
    }
}

/// `hysteron check`: validate a config, print what would run, what real time the caller gets
/// (with the fix for each refused right) and where its groups live (exit 2 when invalid).
fn check(config: &Path, design: bool, sets: &[String]) -> Result<ExitCode, CliError> {
    let l = config::load(&Input::File(config.to_path_buf()), sets)?;
    let c = &l.config;
    let mut nodes = vec!["plant", "controller"];
    if c.estimator_enabled() {
        nodes.push("estimator");
    }
    if c.bridge().is_some() {
        nodes.push("bridge");
    }
    println!(
        "ok: {}: group {}, {} controller, {} mode, {} Hz for {} s ({} periods), nodes: {}",
        config.display(),
        c.group.name,
        c.controller.kind.name(),
        c.group.mode.name(),
        c.group.rate_hz,
        c.group.duration_s,
        c.group.cycles(),
        nodes.join(", ")
    );
    if let Some(b) = c.bridge() {
        println!(
            "bridge: Zenoh {} listening on {:?}, connecting to {:?}; swap/stop queries {}; {}",
            b.zenoh.mode,
            b.zenoh.listen,
            b.zenoh.connect,
            if b.commands_allowed() { "on" } else { "off" },
            if b.auth.is_some() {
                "user/password authentication"
            } else {
                "no authentication"
            }
        );
    }
    // What this user gets for real time, and where its groups live: not errors (the run
    // starts without them, with warnings), so the exit code stays 0.
    let g = &c.group;
    let mut cores = vec![("plant", g.cores.plant), ("controller", g.cores.controller)];
    if c.estimator_enabled() {
        cores.push(("estimator", g.cores.estimator));
    }
    let rights = hysteron_base::rights::probe(&hysteron_base::rights::Wanted {
        fifo_priority: g.scheduling.fifo_priority,
        mlockall: g.scheduling.mlockall,
        cores: cores
            .into_iter()
            .filter_map(|(n, p)| p.core().map(|k| (n.to_string(), k)))
            .collect(),
        idle_latency_us: match g.mode {
            runtime::config::group::Mode::Realtime => g.scheduling.cpu_dma_latency_us.bound_us(),
            runtime::config::group::Mode::Lockstep => None,
        },
    });
    print!("{}", rights.report());
    let ipc = runtime::transport::root::location();
    println!(
        "ipc: your groups live under {} (shared-memory prefix {} in /dev/shm); move them with {}=DIR",
        ipc.root.display(),
        ipc.prefix,
        runtime::transport::root::ROOT_ENV
    );
    if design {
        match controllers::design_check(&c.controller) {
            Some(report) => println!("L1 design check: {report}"),
            None => println!(
                "design check: only the L1 controller has one (this is {})",
                c.controller.kind.name()
            ),
        }
    }
    Ok(ExitCode::SUCCESS)
}
