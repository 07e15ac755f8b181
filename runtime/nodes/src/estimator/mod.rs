//! The estimator node: every sensor sample carries the field the plant applied over the
//! previous period and the actuator output it produced; the estimator library advances its
//! own model with them and, when it publishes a new coefficient version, this node sends it as
//! a [`ParameterUpdate`] effective `apply_delay` samples later (a named sample boundary, so a
//! lockstep run stays deterministic). In lockstep every sample is acknowledged, so the plant
//! can wait for the estimator before the next period.
//!
//! Runs at normal priority and unpinned by default: a slow estimator delays no command.
//!
//! A restarted instance (instance > 1) continues the version numbers after the version the
//! plant reports in use (`SensorSample::parameter_version`), so the controller does not take
//! its vectors for stale ones, and its model — which starts in the configured initial state,
//! not in the actuator's — is only driven for `warmup_samples` (default
//! [`RESTART_WARMUP_S`] of samples) before it may update or publish. Every update also
//! carries the cumulative Σe² and count of the prediction error, which the launcher records.

pub mod fault;
mod period;

pub use period::EstimatorPeriod;

use crate::ports::{listener, notifier, publisher, subscriber};
use crate::{NodeArgs, NodeError, PortResult, Shell};
use hysteron_base::rt::RtRequest;
use hysteron_base::samples::{ParameterUpdate, SensorSample};
use hysteron_base::transport::{events, Endpoint, Role, Svc, ESTIMATOR_SENSOR_BUFFER};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::RunConfig;
use iceoryx2::port::{listener::Listener, notifier::Notifier};
use iceoryx2::port::{publisher::Publisher, subscriber::Subscriber};
use serde::{Deserialize, Serialize};

/// Warm-up of a restarted estimator when the config gives none, s of plant time: the model
/// resynchronizes with the actuator once the field has swept each node's switching range
/// again (wiping out); the scenarios' slowest reference, r = cos t, needs one period, 2π s.
pub const RESTART_WARMUP_S: f64 = 7.0;

/// What the estimator node counted.
#[derive(Debug, Default, Clone, Serialize, Deserialize)]
pub struct EstimatorNodeCounters {
    /// Samples processed.
    pub samples: u64,
    /// Samples lost because the node fell behind (sequence gaps).
    pub samples_missed: u64,
    /// Coefficient versions published.
    pub updates_published: u64,
    /// Library counters (its `Debug` text).
    pub library: String,
    /// Last a-priori prediction error û − u.
    #[serde(deserialize_with = "crate::nan_from_null")]
    pub last_prediction_error: f64,
    /// RMS of the prediction error over this instance's samples.
    #[serde(deserialize_with = "crate::nan_from_null")]
    pub prediction_error_rms: f64,
    /// Samples the model was only driven with before it could update (after a restart).
    pub warmup_samples: u64,
    /// Version numbers continue after this one (0 at a first start).
    pub resumed_after_version: u64,
    /// Θ̂ at the end.
    pub coefficients_final: Vec<f64>,
    /// Updates an injected fault published ([`fault`]; 0 in any real run).
    #[serde(default)]
    pub updates_injected: u64,
}

/// The estimator process: its ports around its period.
pub(crate) struct EstimatorShell {
    period: EstimatorPeriod,
    sensor_sub: Subscriber<Svc, SensorSample, ()>,
    params_pub: Publisher<Svc, ParameterUpdate, ()>,
    sensor_ev: Listener<Svc>,
    params_ev: Notifier<Svc>,
}

impl Shell for EstimatorShell {
    const ROLE: Role = Role::Estimator;
    type Counters = EstimatorNodeCounters;

    fn open(ep: &Endpoint, cfg: &RunConfig, args: &NodeArgs) -> Result<Self, NodeError> {
        let qos = cfg.group.qos();
        Ok(EstimatorShell {
            period: EstimatorPeriod::new(cfg, args.instance)?
                .with_fault(fault::EstimatorFault::from_env()),
            sensor_sub: subscriber(ep, &qos, Some(ESTIMATOR_SENSOR_BUFFER), "sensor subscriber")?,
            params_pub: publisher(ep, &qos, "parameter publisher")?,
            sensor_ev: listener(ep, events::SENSOR, "sensor listener")?,
            params_ev: notifier(ep, events::PARAMETERS, "parameter notifier")?,
        })
    }

    /// Normal priority, unpinned unless the config names a core: a slow estimator delays no
    /// command.
    fn rt_request(cfg: &RunConfig) -> RtRequest {
        RtRequest {
            core: cfg.group.cores.estimator.core(),
            fifo_priority: 0,
            mlockall: false,
        }
    }

    fn run(&mut self) -> Result<Option<EstimatorNodeCounters>, NodeError> {
        while !self.period.done() {
            let sub = &self.sensor_sub;
            let w = wait_for(WakeStrategy::Event, &self.sensor_ev, None, u64::MAX, || {
                sub.has_samples().unwrap_or(false)
            });
            if w == Waited::Stopped {
                break;
            }
            while let Some(s) = self.sensor_sub.receive().port("sensor receive")? {
                if let Some(update) = self.period.on_sample(&s)? {
                    publish(&self.params_pub, &self.params_ev, update)?;
                }
                while let Some(update) = self.period.injected() {
                    publish(&self.params_pub, &self.params_ev, update)?;
                }
            }
        }
        Ok(Some(self.period.report()))
    }
}

fn publish(
    params_pub: &Publisher<Svc, ParameterUpdate, ()>,
    params_ev: &Notifier<Svc>,
    update: &ParameterUpdate,
) -> Result<(), NodeError> {
    params_pub
        .loan_uninit()
        .port("parameter loan")?
        .write_payload(*update)
        .send()
        .port("parameter send")?;
    let _ = params_ev.notify();
    Ok(())
}
