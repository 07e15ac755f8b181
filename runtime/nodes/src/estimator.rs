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

use crate::{write_report, NodeArgs};
use anyhow::{anyhow, bail, Result};
use hysteron_base::rt::{self, RtRequest};
use hysteron_base::samples::{
    parameter_flags, sensor_flags, ParameterUpdate, Sample, SensorSample, MAX_COEFFICIENTS,
};
use hysteron_base::transport::{events, Endpoint, Role, ESTIMATOR_SENSOR_BUFFER};
use hysteron_base::wake::{wait_for, Waited, WakeStrategy};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;
use serde::{Deserialize, Serialize};

/// Warm-up of a restarted estimator when the config gives none, s of plant time: the model
/// resynchronizes with the actuator once the field has swept each node's switching range
/// again (wiping out); the scenarios' slowest reference, r = cos t, needs one period, 2π s.
pub const RESTART_WARMUP_S: f64 = 7.0;

/// What the estimator node counted.
#[derive(Debug, Default, Serialize, Deserialize)]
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
    #[serde(deserialize_with = "crate::nan_if_null")]
    pub last_prediction_error: f64,
    /// RMS of the prediction error over this instance's samples.
    #[serde(deserialize_with = "crate::nan_if_null")]
    pub prediction_error_rms: f64,
    /// Samples the model was only driven with before it could update (after a restart).
    pub warmup_samples: u64,
    /// Version numbers continue after this one (0 at a first start).
    pub resumed_after_version: u64,
    /// Θ̂ at the end.
    pub coefficients_final: Vec<f64>,
}

/// Run the estimator node.
pub fn run(cfg: &RunConfig, args: &NodeArgs) -> Result<()> {
    let g = &cfg.group;
    let Some(ecfg) = cfg.estimator.as_ref().filter(|e| e.enabled) else {
        bail!("the config has no enabled [estimator]; the launcher should not have started one");
    };
    let fallback = cfg.controller.inverse.as_ref().map(|i| &i.model);
    let mut ecfg = ecfg.clone();
    if args.instance > 1 && ecfg.warmup_samples == 0 {
        ecfg.warmup_samples = (RESTART_WARMUP_S * g.rate_hz).ceil() as u64;
    }
    let mut est = estimator::Estimator::new(&ecfg, fallback)
        .map_err(|e| anyhow!("{}", e.prefixed("estimator")))?;
    if est.galerkin_len() > MAX_COEFFICIENTS {
        bail!(
            "the estimator's model has {} Galerkin coefficients; a ParameterUpdate carries at most {MAX_COEFFICIENTS}",
            est.galerkin_len()
        );
    }
    let lockstep = g.mode == Mode::Lockstep;
    let dt = g.period_s();
    let ep = Endpoint::new(&g.name, Role::Estimator, args.instance)?;
    let qos = g.qos();
    let sensor_sub = ep
        .pubsub::<SensorSample>(&qos, false)?
        .subscriber_builder()
        .buffer_size(ESTIMATOR_SENSOR_BUFFER)
        .create()
        .map_err(|e| anyhow!("sensor subscriber: {e:?}"))?;
    let params_pub = ep
        .pubsub::<ParameterUpdate>(&qos, false)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("parameter publisher: {e:?}"))?;
    let sensor_ev = ep
        .event(events::SENSOR, false)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("sensor listener: {e:?}"))?;
    let params_ev = ep
        .event(events::PARAMETERS, false)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("parameter notifier: {e:?}"))?;
    let ready = ep
        .event(events::READY, false)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("ready notifier: {e:?}"))?;
    let rt_outcome = rt::apply(
        "estimator",
        &RtRequest {
            core: g.cores.estimator.core(),
            fifo_priority: 0,
            mlockall: false,
        },
    );
    ready
        .notify_with_custom_event_id(iceoryx2::prelude::EventId::new(Role::Estimator.ready_id()))
        .map_err(|e| anyhow!("ready: {e:?}"))?;

    let mut counters = EstimatorNodeCounters::default();
    let mut next_seq: Option<u64> = None;
    let mut update = ParameterUpdate::new();
    update.estimator_instance = args.instance;
    let mut resumed_after = 0u64;
    let mut done = false;
    while !done {
        let w = wait_for(WakeStrategy::Event, &sensor_ev, None, u64::MAX, || {
            sensor_sub.has_samples().unwrap_or(false)
        });
        if w == Waited::Stopped {
            break;
        }
        while let Some(s) = sensor_sub
            .receive()
            .map_err(|e| anyhow!("sensor receive: {e:?}"))?
        {
            let s = *s;
            if !s.layout_ok() {
                bail!("sensor sample with a foreign layout: rebuild every node from one binary");
            }
            if let Some(n) = next_seq {
                counters.samples_missed += s.seq.saturating_sub(n);
            }
            next_seq = Some(s.seq + 1);
            counters.samples += 1;
            let last = s.flags & sensor_flags::LAST != 0;
            done |= last;
            if est.counters().publications == 0 && s.parameter_version > resumed_after {
                // Until this instance publishes, the versions in use may still grow (updates of
                // a killed instance that were pending in the controller).
                resumed_after = s.parameter_version;
                est.resume_versions_from(resumed_after);
            }
            // Sample 0 follows no period: there is no applied field to learn from yet.
            let published = s.seq > 0 && est.update(s.field_applied, s.u_measured, dt).is_some();
            if s.seq > 0 {
                let e = est.last_prediction_error();
                if e.is_finite() {
                    update.prediction_error_sq_sum += e * e;
                    update.prediction_error_samples += 1;
                }
            }
            match published.then(|| est.published()) {
                Some(c) => {
                    update.len = c.len() as u32;
                    update.coefficients[..c.len()].copy_from_slice(c);
                    update.flags = 0;
                    update.version = est.version();
                    counters.updates_published += 1;
                }
                // the last sample is always answered: the recorder gets the final sums
                None if lockstep || last => {
                    update.flags = parameter_flags::ACK_ONLY;
                    update.len = 0;
                }
                None => continue,
            }
            update.source_seq = s.seq;
            update.effective_seq = s.seq + est.apply_delay();
            params_pub
                .loan_uninit()
                .map_err(|e| anyhow!("parameter loan: {e:?}"))?
                .write_payload(update)
                .send()
                .map_err(|e| anyhow!("parameter send: {e:?}"))?;
            let _ = params_ev.notify();
        }
    }
    counters.library = format!("{:?}", est.counters());
    counters.last_prediction_error = est.last_prediction_error();
    counters.prediction_error_rms = if update.prediction_error_samples > 0 {
        (update.prediction_error_sq_sum / update.prediction_error_samples as f64).sqrt()
    } else {
        f64::NAN
    };
    counters.warmup_samples = ecfg.warmup_samples;
    counters.resumed_after_version = resumed_after;
    counters.coefficients_final = est.coefficients().to_vec();
    write_report(&args.out, "estimator", args.instance, rt_outcome, counters)
}
