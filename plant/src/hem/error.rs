//! Runtime errors of the model (bad inputs to `forward`/`inverse`, bad states and coefficients).
//! All variants are `Copy`: raising one never allocates, so the periodic path stays
//! allocation-free even when it fails. On every error the model state is unchanged.

/// What went wrong in a call on a constructed [`crate::Hem`].
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum HemError {
    #[error("{what} = {value} is not a finite number; the model state is unchanged")]
    NonFinite { what: &'static str, value: f64 },
    #[error("time step dt = {dt} s must be finite and > 0 for the thermal kernel")]
    InvalidTimeStep { dt: f64 },
    #[error("field step {value} V/m of the step inverse must be finite and > 0")]
    InvalidFieldStep { value: f64 },
    #[error("state has {got} values, this model needs {expected} (see Hem::state_len)")]
    StateLength { expected: usize, got: usize },
    #[error("state value [{index}] = {value} rejected: {reason}")]
    InvalidState {
        index: usize,
        value: f64,
        reason: &'static str,
    },
    #[error(
        "inverse method `{method}` is not available for the {kernel} kernel; use `{use_instead}`"
    )]
    UnsupportedMethod {
        method: &'static str,
        kernel: &'static str,
        use_instead: &'static str,
    },
    #[error("the density is not a Galerkin expansion, it has no coefficients to set")]
    NotGalerkin,
    #[error("{got} Galerkin coefficients given, the expansion has {expected}")]
    CoefficientCount { expected: usize, got: usize },
    #[error("Galerkin coefficient [{index}] = {value} must be finite and >= 0")]
    InvalidCoefficient { index: usize, value: f64 },
}
