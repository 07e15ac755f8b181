//! The group's loop in one thread: the same period state machines the node processes run,
//! wired in the order a lockstep group runs them. Per period k:
//!
//! 1. the plant begins k and publishes sensor sample k;
//! 2. the controller takes it, queues the estimator update that came since its last sample
//!    (in lockstep the plant waits for the estimator's answer to k − 1 before it publishes k,
//!    so that update is always there), applies the due ones and answers;
//! 3. the estimator takes sample k and answers with an update or an acknowledgement;
//! 4. the plant applies the command and integrates period k: trace row k.
//!
//! No swap runs in process ([`NoSwap`]); a [`Wire`] may change what travels between them (a
//! test's own plant drives the simulator through it).

use crate::controller::{ControllerPeriod, NoSwap};
use crate::estimator::EstimatorPeriod;
use crate::plant::PlantPeriod;
use crate::NodeError;
use controllers::ControlLaw;
use hysteron_base::samples::{ActuatorCommand, ParameterUpdate, SensorSample, TraceRow};
use hysteron_config::RunConfig;
use std::ops::DerefMut;

/// What went over the wires in one period.
#[derive(Debug, Clone, Copy)]
pub struct Exchange {
    /// Sensor sample k, as the controller and the estimator got it.
    pub sample: SensorSample,
    /// The controller's command, as it sent it.
    pub command: Option<ActuatorCommand>,
    /// The estimator's update or acknowledgement.
    pub update: Option<ParameterUpdate>,
    /// Trace row k.
    pub row: TraceRow,
}

/// Between the nodes: change a sample on its way to the controller and the estimator, or a
/// command on its way to the plant.
pub trait Wire {
    /// Sample k before the controller and the estimator take it.
    fn sample(&mut self, _s: &mut SensorSample) {}
    /// The command answering `s` before the plant takes it.
    fn command(&mut self, _s: &SensorSample, _c: &mut ActuatorCommand) {}
}

/// Nothing changes on the way.
pub struct Direct;

impl Wire for Direct {}

/// The loop: a plant, a controller around law `L`, optionally an estimator.
pub struct Lockstep<L> {
    /// The plant's period.
    pub plant: PlantPeriod,
    /// The controller's period.
    pub controller: ControllerPeriod<L>,
    /// The estimator's period (None: none runs, or it was stopped).
    pub estimator: Option<EstimatorPeriod>,
    k: u64,
    in_flight: Option<ParameterUpdate>,
}

impl Lockstep<Box<dyn ControlLaw>> {
    /// The group of `cfg` as the launcher would start it (instance 1 of each node).
    pub fn from_config(cfg: &RunConfig) -> Result<Self, NodeError> {
        let g = &cfg.group;
        let law = controllers::build(&cfg.controller, g.period_s(), &cfg.reference)?;
        let estimator = if cfg.estimator_enabled() {
            Some(EstimatorPeriod::new(cfg, 1)?)
        } else {
            None
        };
        Ok(Lockstep::new(
            PlantPeriod::new(cfg)?,
            ControllerPeriod::new(law, 1),
            estimator,
        ))
    }
}

impl<L> Lockstep<L>
where
    L: DerefMut,
    L::Target: ControlLaw,
{
    /// From the three periods.
    pub fn new(
        plant: PlantPeriod,
        controller: ControllerPeriod<L>,
        estimator: Option<EstimatorPeriod>,
    ) -> Self {
        Lockstep {
            plant,
            controller,
            estimator,
            k: 0,
            in_flight: None,
        }
    }

    /// Every period of the run is done.
    pub fn done(&self) -> bool {
        self.k >= self.plant.cycles()
    }

    /// Run the next period.
    pub fn period(&mut self) -> Result<Exchange, NodeError> {
        self.period_via(&mut Direct)
    }

    /// Run the next period through `wire`.
    pub fn period_via(&mut self, wire: &mut impl Wire) -> Result<Exchange, NodeError> {
        let k = self.k;
        self.plant.begin(k, 0, 0);
        let mut sample = self.plant.sample(0);
        wire.sample(&mut sample);
        self.controller.begin(&sample, 1, 0, &mut NoSwap)?;
        if let Some(p) = self.in_flight.take() {
            self.controller.offer_update(&p);
        }
        let command = self.controller.step(&mut NoSwap);
        let update = match self.estimator.as_mut() {
            Some(e) => e.on_sample(&sample)?.copied(),
            None => None,
        };
        self.in_flight = update;
        if let Some(mut c) = command {
            wire.command(&sample, &mut c);
            self.plant.arbiter().offer(&c, 0);
        }
        self.plant.resolve();
        let row = self.plant.finish(false);
        self.k += 1;
        Ok(Exchange {
            sample,
            command,
            update,
            row,
        })
    }

    /// Run the remaining periods; their trace rows.
    pub fn run(&mut self) -> Result<Vec<TraceRow>, NodeError> {
        let mut rows = Vec::with_capacity((self.plant.cycles() - self.k) as usize);
        while !self.done() {
            rows.push(self.period()?.row);
        }
        Ok(rows)
    }
}
