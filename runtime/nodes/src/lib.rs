//! The node processes: `hysteron node plant|controller|estimator --config FILE …`, started by
//! the launcher.
//!
//! Each role's period is a pure state machine — fed the samples that arrived and the time,
//! returning what to publish and what to count, with no I/O, clock read or allocation:
//! [`plant::PlantPeriod`] (with its [`plant::CommandArbiter`]), [`controller::ControllerPeriod`]
//! and [`estimator::EstimatorPeriod`]. The processes are thin shells around them that share one
//! lifecycle (`Shell`): open the ports → tell the launcher they are ready → run the period
//! loop (receive → state machine → publish) → write the report. [`inprocess`] runs the same
//! state machines in one thread, in lockstep order, for tests.
//!
//! ```no_run
//! use hysteron_nodes::{NodeArgs, NodeKind};
//! let args = NodeArgs { kind: NodeKind::Plant, config: "runs/x/config.toml".into(), out: "runs/x".into(), instance: 1 };
//! hysteron_nodes::run(&args).unwrap();
//! ```

pub mod controller;
pub mod estimator;
pub mod inprocess;
pub mod pending;
pub mod plant;
pub mod swap;

use hysteron_base::rt::{self, RtOutcome, RtRequest};
use hysteron_base::transport::{events, Endpoint, Role};
use hysteron_config::source::ConfigError;
use hysteron_config::{self as config, Input, RunConfig};
use serde::{Deserialize, Serialize};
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

/// A boxed error of a lower layer (iceoryx2, the transport), kept as the source.
pub type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a node process failed.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The resolved config does not load.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A library refused its parameters (plant, controller or estimator).
    #[error(transparent)]
    Params(#[from] ::plant::ParamError),
    /// The group's services could not be opened (not running, layout mismatch, …).
    #[error(transparent)]
    Transport(Source),
    /// An iceoryx2 port could not be created or used (what iceoryx2 said is the source: print
    /// the chain, e.g. with anyhow's `{:#}`).
    #[error("{what}")]
    Port {
        /// Which port and operation (`"sensor publisher"`, `"command receive"`, …).
        what: &'static str,
        /// What iceoryx2 said.
        #[source]
        source: Source,
    },
    /// A sample whose layout hash is not this build's: the nodes come from different builds.
    #[error(
        "{what} with a foreign layout (hash {found:016x}, expected {expected:016x}): the \
         sender was built from another hysteron version; rebuild every node from one binary \
         and restart the group"
    )]
    ForeignLayout {
        /// Which sample.
        what: &'static str,
        /// The hash it carried.
        found: u64,
        /// This build's hash.
        expected: u64,
    },
    /// The launcher started an estimator for a config without an enabled `[estimator]`.
    #[error("the config has no enabled [estimator]; the launcher should not have started one")]
    NoEstimator,
    /// The estimator's model does not fit a [`hysteron_base::samples::ParameterUpdate`].
    #[error(
        "the estimator's model has {len} Galerkin coefficients; a ParameterUpdate carries at \
         most {max}"
    )]
    TooManyCoefficients {
        /// Coefficients of the model.
        len: usize,
        /// What a `ParameterUpdate` carries.
        max: usize,
    },
    /// The program of an external controller (`controller.command`) failed to start or to
    /// connect.
    #[error("external controller `{command}`: {detail}")]
    External {
        /// The command line.
        command: String,
        /// What went wrong, and the fix.
        detail: String,
    },
    /// The node report could not be written.
    #[error("cannot write {}", path.display())]
    Report {
        /// The report's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl NodeError {
    /// A transport failure (opening the endpoint or a service).
    pub fn transport(e: impl Into<Source>) -> Self {
        NodeError::Transport(e.into())
    }
}

/// `.port("what")?` on an iceoryx2 result: the error becomes [`NodeError::Port`].
pub(crate) trait PortResult<T> {
    fn port(self, what: &'static str) -> Result<T, NodeError>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> PortResult<T> for Result<T, E> {
    #[inline]
    fn port(self, what: &'static str) -> Result<T, NodeError> {
        self.map_err(|e| NodeError::Port {
            what,
            source: Box::new(e),
        })
    }
}

/// `.transport()?` on a result of the base layer's transport.
pub(crate) trait TransportResult<T> {
    fn transport(self) -> Result<T, NodeError>;
}

impl<T, E: Into<Source>> TransportResult<T> for Result<T, E> {
    fn transport(self) -> Result<T, NodeError> {
        self.map_err(NodeError::transport)
    }
}

/// Opening a node's ports: each opens its service (created by the launcher) and creates one
/// port on it, failures typed.
pub(crate) mod ports {
    use super::{NodeError, PortResult, TransportResult};
    use hysteron_base::samples::Sample;
    use hysteron_base::transport::{Endpoint, Qos, Svc};
    use iceoryx2::port::{listener::Listener, notifier::Notifier};
    use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};

    /// A publisher of `T`.
    pub fn publisher<T: Sample>(
        ep: &Endpoint,
        qos: &Qos,
        what: &'static str,
    ) -> Result<Publisher<Svc, T, ()>, NodeError> {
        let svc = ep.pubsub::<T>(qos, false).transport()?;
        svc.publisher_builder().create().port(what)
    }

    /// A subscriber of `T` with room for `buffer` samples (`None`: the service's default).
    pub fn subscriber<T: Sample>(
        ep: &Endpoint,
        qos: &Qos,
        buffer: Option<usize>,
        what: &'static str,
    ) -> Result<Subscriber<Svc, T, ()>, NodeError> {
        let svc = ep.pubsub::<T>(qos, false).transport()?;
        match buffer {
            Some(n) => svc.subscriber_builder().buffer_size(n).create(),
            None => svc.subscriber_builder().create(),
        }
        .port(what)
    }

    /// A notifier of the event `suffix`.
    pub fn notifier(
        ep: &Endpoint,
        suffix: &str,
        what: &'static str,
    ) -> Result<Notifier<Svc>, NodeError> {
        let ev = ep.event(suffix, false).transport()?;
        ev.notifier_builder().create().port(what)
    }

    /// A listener of the event `suffix`.
    pub fn listener(
        ep: &Endpoint,
        suffix: &str,
        what: &'static str,
    ) -> Result<Listener<Svc>, NodeError> {
        let ev = ep.event(suffix, false).transport()?;
        ev.listener_builder().create().port(what)
    }
}

/// Run a node to completion.
pub fn run(args: &NodeArgs) -> Result<(), NodeError> {
    hysteron_base::signals::install();
    hysteron_base::transport::quiet_iceoryx();
    let loaded = config::load(&Input::File(args.config.clone()), &[])?;
    match args.kind {
        NodeKind::Plant => lifecycle::<plant::PlantShell>(&loaded.config, args),
        NodeKind::Controller => lifecycle::<controller::ControllerShell>(&loaded.config, args),
        NodeKind::Estimator => lifecycle::<estimator::EstimatorShell>(&loaded.config, args),
    }
}

/// One node process: its ports around its period's state machine. [`lifecycle`] drives every
/// role through the same steps.
pub(crate) trait Shell: Sized {
    /// Which role.
    const ROLE: Role;
    /// What the report carries.
    type Counters: Serialize;
    /// Build the state machine and open every port of the role (before the real-time
    /// set-up: creating ports allocates).
    fn open(ep: &Endpoint, cfg: &RunConfig, args: &NodeArgs) -> Result<Self, NodeError>;
    /// Core, priority and memory locking of the role.
    fn rt_request(cfg: &RunConfig) -> RtRequest;
    /// The period loop, after the launcher was told the node is ready. `None`: stopped before
    /// the first period (no report).
    fn run(&mut self) -> Result<Option<Self::Counters>, NodeError>;
    /// After the report is written.
    fn after_report(&mut self) {}
}

/// open → ready → period loop → report, the same for every role.
pub(crate) fn lifecycle<S: Shell>(cfg: &RunConfig, args: &NodeArgs) -> Result<(), NodeError> {
    let ep = Endpoint::new(&cfg.group.name, S::ROLE, args.instance).transport()?;
    let mut shell = S::open(&ep, cfg, args)?;
    let ready = ports::notifier(&ep, events::READY, "ready notifier")?;
    let rt_outcome = rt::apply(S::ROLE.as_str(), &S::rt_request(cfg));
    ready
        .notify_with_custom_event_id(iceoryx2::prelude::EventId::new(S::ROLE.ready_id()))
        .port("ready")?;
    let Some(counters) = shell.run()? else {
        return Ok(());
    };
    write_report(
        &args.out,
        S::ROLE.as_str(),
        args.instance,
        rt_outcome,
        counters,
    )?;
    shell.after_report();
    Ok(())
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
) -> Result<(), NodeError> {
    let path = report_path(out, role, instance);
    let r = NodeReport {
        role: role.to_string(),
        instance,
        pid: std::process::id(),
        rt,
        counters,
    };
    let text = serde_json::to_string_pretty(&r).expect("a node report serializes");
    std::fs::create_dir_all(path.parent().expect("has parent"))
        .and_then(|()| std::fs::write(&path, text))
        .map_err(|source| NodeError::Report { path, source })
}

/// serde: a JSON `null` (how `serde_json` writes NaN) reads back as NaN.
pub(crate) fn nan_from_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}
