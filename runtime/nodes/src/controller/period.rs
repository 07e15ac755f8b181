//! The controller's period as a pure state machine: the control law (inverse filter
//! included), the estimator updates it has received but not applied ([`PendingUpdates`]), and
//! the swap gate. No I/O, no clock read, no allocation after construction. Per sensor sample,
//! in this order:
//!
//! 1. [`ControllerPeriod::begin`]`(sample, drained, received)`: counts the samples a stall
//!    skipped, checks the layout, and asks the swap gate whether to answer (a candidate
//!    imports the running controller's state here, before the updates due at this sample,
//!    which the exporter has not applied yet).
//! 2. [`ControllerPeriod::offer_update`] for every estimator update received.
//! 3. [`ControllerPeriod::step`]: apply the updates due at this sample boundary in order, step
//!    the law; returns the command to publish (`sent_ns` still to stamp), or none when the
//!    gate said skip.

use crate::pending::PendingUpdates;
use crate::NodeError;
use controllers::{Command, ControlLaw, Observation};
use hysteron_base::samples::{ActuatorCommand, ParameterUpdate, Sample, SensorSample};
use hysteron_base::wake::auto::WakeReport;
use serde::{Deserialize, Serialize};
use std::ops::DerefMut;

/// What the controller counted.
#[derive(Debug, Default, Clone, Copy, Serialize, Deserialize)]
pub struct ControllerNodeCounters {
    /// Sensor samples answered.
    pub commands_sent: u64,
    /// Samples skipped because a newer one was already there (realtime, after a stall).
    pub samples_skipped: u64,
    /// Estimator updates applied.
    pub parameter_updates_applied: u64,
    /// Estimator updates the law rejected (wrong length, invalid values).
    pub parameter_updates_rejected: u64,
    /// Estimator updates dropped because the pending queue was full.
    pub parameter_updates_dropped: u64,
    /// Version of the coefficients in use at the end.
    pub parameter_version: u64,
    /// The hybrid wake-up: the lead and spin it was sized to, the arrivals it measured and
    /// where the samples were found (`None`: another strategy, or no process around the
    /// period).
    #[serde(default)]
    pub wake: Option<WakeReport>,
    /// `kind = "external"`: what the node's side of the external law counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external: Option<super::external::ExternalCounters>,
}

/// What the controller period does with a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// Answer it (step the law, publish the command). `parameter_version`: the estimator
    /// version that came with an imported state.
    Answer {
        /// Set after an import.
        parameter_version: Option<u64>,
    },
    /// Do not answer (candidate before its first sample).
    Skip,
}

/// The controller's side of a live swap, as the period calls it
/// ([`crate::swap::controller::ControllerSwap`] in a process, [`NoSwap`] without one).
pub trait SwapGate {
    /// Before the law steps on `s` and before the estimator updates received for it are
    /// queued: decide whether to answer (a candidate may import a state and the exporter's
    /// pending updates into `pending`).
    fn gate<L: ControlLaw + ?Sized>(
        &mut self,
        law: &mut L,
        s: &SensorSample,
        pending: &mut PendingUpdates,
    ) -> Gate;
    /// Right before the law steps on `obs` (after the updates due at this sample).
    fn before_step<L: ControlLaw + ?Sized>(&mut self, law: &L, obs: &Observation);
    /// After the law stepped on `s`, before its command is published.
    fn after_step<L: ControlLaw + ?Sized>(
        &mut self,
        law: &L,
        s: &SensorSample,
        cmd: &mut Command,
        parameter_version: u64,
        pending: &PendingUpdates,
    );
}

/// No swap: every sample is answered.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoSwap;

impl SwapGate for NoSwap {
    fn gate<L: ControlLaw + ?Sized>(
        &mut self,
        _: &mut L,
        _: &SensorSample,
        _: &mut PendingUpdates,
    ) -> Gate {
        Gate::Answer {
            parameter_version: None,
        }
    }
    fn before_step<L: ControlLaw + ?Sized>(&mut self, _: &L, _: &Observation) {}
    fn after_step<L: ControlLaw + ?Sized>(
        &mut self,
        _: &L,
        _: &SensorSample,
        _: &mut Command,
        _: u64,
        _: &PendingUpdates,
    ) {
    }
}

/// The controller's period around a law `L` (`Box<dyn ControlLaw>` in the node, `&mut` a
/// concrete law in a test that watches it).
pub struct ControllerPeriod<L> {
    law: L,
    pending: PendingUpdates,
    parameter_version: u64,
    instance: u32,
    counters: ControllerNodeCounters,
    sample: SensorSample,
    received_ns: u64,
    gate: Gate,
}

impl<L> ControllerPeriod<L>
where
    L: DerefMut,
    L::Target: ControlLaw,
{
    /// Around `law`; `instance` is the controller id its commands carry.
    pub fn new(law: L, instance: u32) -> Self {
        ControllerPeriod {
            law,
            pending: PendingUpdates::new(),
            parameter_version: 0,
            instance,
            counters: ControllerNodeCounters::default(),
            sample: SensorSample::new(),
            received_ns: 0,
            gate: Gate::Skip,
        }
    }

    /// The law.
    pub fn law(&self) -> &L::Target {
        &self.law
    }

    /// The estimator updates received, not applied yet.
    pub fn pending(&self) -> &PendingUpdates {
        &self.pending
    }

    /// Version of the coefficients in use.
    pub fn parameter_version(&self) -> u64 {
        self.parameter_version
    }

    /// Sample `s` was taken at `received_ns`, the newest of `drained` received at once (the
    /// others are skipped).
    pub fn begin(
        &mut self,
        s: &SensorSample,
        drained: u64,
        received_ns: u64,
        swap: &mut impl SwapGate,
    ) -> Result<(), NodeError> {
        self.counters.samples_skipped += drained.saturating_sub(1);
        if !s.layout_ok() {
            return Err(NodeError::ForeignLayout {
                what: "sensor sample",
                found: s.layout,
                expected: SensorSample::LAYOUT_HASH,
            });
        }
        self.sample = *s;
        self.received_ns = received_ns;
        self.gate = swap.gate(&mut *self.law, s, &mut self.pending);
        if let Gate::Answer {
            parameter_version: Some(v),
        } = self.gate
        {
            self.parameter_version = v;
        }
        Ok(())
    }

    /// An estimator update received with this sample: queued for its `effective_seq`.
    pub fn offer_update(&mut self, p: &ParameterUpdate) {
        let law = &mut *self.law;
        let mut apply = |c: &[f64]| law.apply_parameters(c).is_ok();
        self.pending
            .receive(p, self.sample.seq, &mut self.parameter_version, &mut apply);
    }

    /// Do not answer this sample (an injected stall): [`Self::step`] still applies the
    /// updates due, but neither steps the law nor returns a command.
    pub fn withhold(&mut self) {
        self.gate = Gate::Skip;
    }

    /// Apply the updates due at this sample boundary, then, unless the gate said skip, step
    /// the law. Returns the command (its `sent_ns` for the caller to stamp).
    pub fn step(&mut self, swap: &mut impl SwapGate) -> Option<ActuatorCommand> {
        let s = self.sample;
        let law = &mut *self.law;
        let mut apply = |c: &[f64]| law.apply_parameters(c).is_ok();
        self.pending
            .apply_due(s.seq, &mut self.parameter_version, &mut apply);
        if self.gate == Gate::Skip {
            return None;
        }
        let obs = Observation {
            seq: s.seq,
            t: s.t,
            r: s.r,
            y: s.y,
            ydot: s.ydot,
            u_measured: s.u_measured,
        };
        // a shadow candidate keeps the state to re-run this period on the applied command
        swap.before_step(&*self.law, &obs);
        let mut c = self.law.step(&obs);
        if !self.law.answered() {
            return None;
        }
        swap.after_step(
            &*self.law,
            &s,
            &mut c,
            self.parameter_version,
            &self.pending,
        );
        self.counters.commands_sent += 1;
        Some(ActuatorCommand {
            seq: s.seq,
            v: c.v,
            u_d: c.u_d,
            ym: c.ym,
            sigma: c.sigma,
            received_ns: self.received_ns,
            sent_ns: 0,
            parameter_version: self.parameter_version,
            controller_id: self.instance,
            flags: 0,
            ..ActuatorCommand::new()
        })
    }

    /// The report's counters.
    pub fn report(&self) -> ControllerNodeCounters {
        ControllerNodeCounters {
            parameter_version: self.parameter_version,
            parameter_updates_applied: self.pending.applied,
            parameter_updates_rejected: self.pending.rejected,
            parameter_updates_dropped: self.pending.dropped,
            ..self.counters
        }
    }
}
