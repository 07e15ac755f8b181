//! `hysteron`: the launcher and the node processes in one binary.

use clap::{Parser, Subcommand};
use runtime::config::{self, Input};
use runtime::launcher::{self, Outcome, UpOptions};
use runtime::node::{self, NodeArgs};
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code of an invalid config.
const EXIT_CONFIG: u8 = 2;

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
    },
    /// Validate a config without starting anything (exit 2 when invalid).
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
    /// List running groups and their nodes.
    Status,
    /// Swap the controller process of a running group live (bumpless, with rollback).
    Swap(runtime::swap::cli::SwapArgs),
    /// Evaluate or invert the HEM actuator model on a CSV of fields or targets.
    Model(runtime::model_cmd::ModelArgs),
    /// Measure compute, timer, IPC and loop latency; write bench.json and bench.md.
    Bench(runtime::bench_cmd::BenchArgs),
    /// A node process (started by `up`).
    #[command(hide = true)]
    Node(NodeArgs),
    /// The second process of a bench measurement (started by `bench`).
    #[command(hide = true, name = "bench-peer")]
    BenchPeer(runtime::bench_cmd::BenchPeerArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Cmd::Up {
            config,
            duration,
            out,
            sets,
        } => {
            let opts = UpOptions {
                config,
                duration,
                out,
                sets,
            };
            let loaded = match launcher::resolve(&opts) {
                Ok(l) => l,
                Err(e) => {
                    eprintln!("hysteron: {e}");
                    return ExitCode::from(EXIT_CONFIG);
                }
            };
            match launcher::up(&loaded, &opts) {
                Ok(r) => match r.outcome {
                    Outcome::Complete => ExitCode::SUCCESS,
                    Outcome::Interrupted => ExitCode::from(130),
                    Outcome::Failed(why) => {
                        eprintln!("hysteron: run failed: {why}");
                        ExitCode::FAILURE
                    }
                },
                Err(e) => {
                    eprintln!("hysteron: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Check {
            config,
            design,
            sets,
        } => match config::load(&Input::File(config.clone()), &sets) {
            Ok(l) => {
                let c = &l.config;
                let mut nodes = vec!["plant", "controller"];
                if c.estimator_enabled() {
                    nodes.push("estimator");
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
                if design {
                    match controllers::design_check(&c.controller) {
                        Some(report) => println!("L1 design check: {report}"),
                        None => println!(
                            "design check: only the L1 controller has one (this is {})",
                            c.controller.kind.name()
                        ),
                    }
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("hysteron: {e}");
                ExitCode::from(EXIT_CONFIG)
            }
        },
        Cmd::Swap(args) => ExitCode::from(runtime::swap::cli::run(&args)),
        Cmd::Status => match launcher::status() {
            Ok(s) => {
                print!("{s}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("hysteron: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::Model(args) => match runtime::model_cmd::run(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("hysteron model: {e:#}");
                // An invalid parameter file is a config error, like `check`.
                if e.downcast_ref::<plant::ParamError>().is_some() {
                    ExitCode::from(EXIT_CONFIG)
                } else {
                    ExitCode::FAILURE
                }
            }
        },
        Cmd::Bench(args) => match runtime::bench_cmd::run(&args) {
            Ok(code) => ExitCode::from(code.clamp(0, 255) as u8),
            Err(e) => {
                eprintln!("hysteron bench: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::BenchPeer(args) => match runtime::bench_cmd::run_peer(&args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("hysteron bench-peer: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::Node(args) => match node::run(&args).map_err(anyhow::Error::from) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("hysteron node {:?}: {e:#}", args.kind);
                ExitCode::FAILURE
            }
        },
    }
}
