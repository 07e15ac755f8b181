//! Physics of the hysteretic actuator and its stage (see ARCHITECTURE.md).
//!
//! - [`hem`]: the homogenized energy model of ch. 2 and its inverses;
//! - [`actuator`]: the model with its output map u = g(P) (polarization or force (3.6));
//! - [`error`]: [`ParamError`], shared by every `validate` of the crate.

pub mod actuator;
pub mod dynamics;
pub mod error;
pub mod hem;
pub mod signal;
pub mod simulator;

pub use actuator::{ActuatorInversion, HysteresisActuator};
pub use error::ParamError;
pub use hem::{
    ActuatorParams, Hem, HemError, InitialState, InverseMethod, Inversion, KernelKind, OutputMap,
};
