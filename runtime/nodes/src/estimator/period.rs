//! The estimator's period as a pure state machine: the estimator library, the update it
//! builds, the version resume of a restarted instance and its warm-up. No I/O, no clock read,
//! no allocation after construction. Per sensor sample: [`EstimatorPeriod::on_sample`]
//! returns the [`ParameterUpdate`] to publish, if any, then [`EstimatorPeriod::injected`]
//! the updates of an injected fault ([`super::fault`]), until it returns none.
//!
//! Heartbeat: in realtime an update (a new version, or else an `ACK_ONLY`) goes out at least
//! every publishing interval (`publish_every·every_n` samples), also while a restarted
//! instance warms up and publishes nothing of its own, so the launcher's watchdog sees a hung
//! estimator within its bound (`watchdog_periods` + the interval) whatever its state. In
//! lockstep every sample is acknowledged anyway.

use super::fault::EstimatorFault;
use super::{EstimatorNodeCounters, RESTART_WARMUP_S};
use crate::NodeError;
use estimator::Estimator;
use hysteron_base::samples::{
    parameter_flags, sensor_flags, ParameterUpdate, Sample, SensorSample, MAX_COEFFICIENTS,
};
use hysteron_config::group::Mode;
use hysteron_config::RunConfig;

/// The estimator's period.
pub struct EstimatorPeriod {
    est: Estimator,
    warmup_samples: u64,
    dt: f64,
    lockstep: bool,
    update: ParameterUpdate,
    counters: EstimatorNodeCounters,
    next_seq: Option<u64>,
    resumed_after: u64,
    done: bool,
    /// Realtime: samples between two updates at most (0: no heartbeat).
    heartbeat_every: u64,
    /// Sequence of the last update that went out.
    last_sent: Option<u64>,
    fault: Option<EstimatorFault>,
    /// Injected updates still to go out for this sample, and how many went out in all.
    inject_left: usize,
    injected: u64,
    extra: ParameterUpdate,
}

impl EstimatorPeriod {
    /// The estimator of `cfg` as instance `instance` (1 at a first start; a restarted one
    /// warms up for [`RESTART_WARMUP_S`] when the config gives no warm-up).
    pub fn new(cfg: &RunConfig, instance: u32) -> Result<Self, NodeError> {
        let g = &cfg.group;
        let Some(ecfg) = cfg.estimator.as_ref().filter(|e| e.enabled) else {
            return Err(NodeError::NoEstimator);
        };
        let fallback = cfg.controller.inverse.as_ref().map(|i| &i.model);
        let mut ecfg = ecfg.clone();
        if instance > 1 && ecfg.warmup_samples == 0 {
            ecfg.warmup_samples = (RESTART_WARMUP_S * g.rate_hz).ceil() as u64;
        }
        let est = Estimator::new(&ecfg, fallback).map_err(|e| e.prefixed("estimator"))?;
        if est.galerkin_len() > MAX_COEFFICIENTS {
            return Err(NodeError::TooManyCoefficients {
                len: est.galerkin_len(),
                max: MAX_COEFFICIENTS,
            });
        }
        let mut period = Self::from_parts(
            est,
            ecfg.warmup_samples,
            g.period_s(),
            g.mode == Mode::Lockstep,
            instance,
        );
        period.heartbeat_every = ecfg.publish_every as u64 * ecfg.every_n as u64;
        Ok(period)
    }

    /// Send an update (an `ACK_ONLY` when there is no new version) at least every `n`
    /// samples in realtime (0: only new versions). [`Self::new`] takes the publishing interval.
    pub fn with_heartbeat(mut self, n: u64) -> Self {
        self.heartbeat_every = n;
        self
    }

    /// Inject `fault` (a test aid).
    pub fn with_fault(mut self, fault: Option<EstimatorFault>) -> Self {
        self.fault = fault;
        self
    }

    /// From its parts: `est` (built with `warmup_samples`), samples `dt` apart; `lockstep`:
    /// every sample is acknowledged.
    pub fn from_parts(
        est: Estimator,
        warmup_samples: u64,
        dt: f64,
        lockstep: bool,
        instance: u32,
    ) -> Self {
        let mut update = ParameterUpdate::new();
        update.estimator_instance = instance;
        EstimatorPeriod {
            est,
            warmup_samples,
            dt,
            lockstep,
            update,
            counters: EstimatorNodeCounters::default(),
            next_seq: None,
            resumed_after: 0,
            done: false,
            heartbeat_every: 0,
            last_sent: None,
            fault: None,
            inject_left: 0,
            injected: 0,
            extra: update,
        }
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator {
        &self.est
    }

    /// The last sample (`LAST`) has been processed.
    pub fn done(&self) -> bool {
        self.done
    }

    /// Advance the model with sample `s` (the field applied over the previous period and the
    /// output it produced). Returns the update to publish: a new coefficient version, or (in
    /// lockstep, as a realtime heartbeat, and always for the last sample) an acknowledgement.
    pub fn on_sample(&mut self, s: &SensorSample) -> Result<Option<&ParameterUpdate>, NodeError> {
        if !s.layout_ok() {
            return Err(NodeError::ForeignLayout {
                what: "sensor sample",
                found: s.layout,
                expected: SensorSample::LAYOUT_HASH,
            });
        }
        if let Some(n) = self.next_seq {
            self.counters.samples_missed += s.seq.saturating_sub(n);
        }
        self.next_seq = Some(s.seq + 1);
        self.counters.samples += 1;
        let last = s.flags & sensor_flags::LAST != 0;
        self.done |= last;
        let est = &mut self.est;
        if est.counters().publications == 0 && s.parameter_version > self.resumed_after {
            // Until this instance publishes, the versions in use may still grow (updates of
            // a killed instance that were pending in the controller).
            self.resumed_after = s.parameter_version;
            est.resume_versions_from(self.resumed_after);
        }
        // Sample 0 follows no period: there is no applied field to learn from yet.
        let published = s.seq > 0 && est.update(s.field_applied, s.u_measured, self.dt).is_some();
        self.inject_left = self.fault.as_ref().map_or(0, |f| f.extra_updates(s.seq));
        let heartbeat = self.heartbeat_every > 0
            && self
                .last_sent
                .is_none_or(|q| s.seq >= q + self.heartbeat_every);
        let update = &mut self.update;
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
                self.counters.updates_published += 1;
            }
            // the last sample is always answered: the recorder gets the final sums
            None if self.lockstep || last || heartbeat => {
                update.flags = parameter_flags::ACK_ONLY;
                update.len = 0;
            }
            None => {
                // the injected ones still carry this sample's sums
                update.source_seq = s.seq;
                return Ok(None);
            }
        }
        update.source_seq = s.seq;
        update.effective_seq = s.seq + est.apply_delay();
        self.last_sent = Some(s.seq);
        Ok(Some(&self.update))
    }

    /// The next update an injected fault publishes after this sample's own (none without a
    /// fault, outside its windows, or once they are out). Each is a new version — the
    /// estimator's own numbering continues after it, so its next vector is not taken for a
    /// stale one — effective when the sample's own would be.
    pub fn injected(&mut self) -> Option<&ParameterUpdate> {
        if self.inject_left == 0 {
            return None;
        }
        self.inject_left -= 1;
        let bad = self
            .fault
            .as_ref()
            .and_then(|f| f.at(self.update.source_seq))
            == Some(super::fault::FaultWindow::BadCoefficients);
        let est = &mut self.est;
        let c = est.published();
        let x = &mut self.extra;
        *x = self.update;
        x.flags = 0;
        x.len = c.len() as u32;
        x.coefficients[..c.len()].copy_from_slice(c);
        if bad {
            EstimatorFault::spoil(self.injected, &mut x.coefficients[..c.len()]);
        }
        x.version = est.version() + 1;
        x.effective_seq = x.source_seq + est.apply_delay();
        est.resume_versions_from(x.version);
        // the versions in use may grow up to this one: no resume below it
        self.resumed_after = self.resumed_after.max(x.version);
        self.injected += 1;
        self.last_sent = Some(x.source_seq);
        Some(&self.extra)
    }

    /// The report's counters (allocates: after the loop).
    pub fn report(&self) -> EstimatorNodeCounters {
        let u = &self.update;
        EstimatorNodeCounters {
            library: format!("{:?}", self.est.counters()),
            last_prediction_error: self.est.last_prediction_error(),
            prediction_error_rms: if u.prediction_error_samples > 0 {
                (u.prediction_error_sq_sum / u.prediction_error_samples as f64).sqrt()
            } else {
                f64::NAN
            },
            warmup_samples: self.warmup_samples,
            resumed_after_version: self.resumed_after,
            coefficients_final: self.est.coefficients().to_vec(),
            updates_injected: self.injected,
            ..self.counters.clone()
        }
    }
}
