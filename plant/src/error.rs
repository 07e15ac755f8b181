//! Parameter errors shared by the whole `plant` crate.
//!
//! A [`ParamError`] names the offending parameter by its dotted TOML key, the value it had and
//! what to do about it, so a person reading it can fix the config without opening the code.
//! Library `validate` functions report keys relative to their own table; the caller that knows
//! where the table sits in the file adds the prefix with [`ParamError::prefixed`].
//!
//! ```
//! use plant::ParamError;
//! let e = ParamError::new("reciprocal_slope", -1.0, "the reciprocal slope η must be > 0 (Table 2.1 has 4.0e8)")
//!     .prefixed("plant.actuator");
//! assert_eq!(e.key, "plant.actuator.reciprocal_slope");
//! assert!(e.to_string().contains("= -1"));
//! ```

use std::fmt;

/// An invalid parameter: the dotted key as it appears in the TOML config, its value, and the fix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParamError {
    pub key: String,
    pub value: String,
    pub fix: String,
}

impl ParamError {
    pub fn new(key: impl Into<String>, value: impl fmt::Display, fix: impl Into<String>) -> Self {
        ParamError {
            key: key.into(),
            value: value.to_string(),
            fix: fix.into(),
        }
    }

    /// Prepends the table the parameter sits in, e.g. `plant.actuator` + `density.kind`.
    pub fn prefixed(mut self, prefix: &str) -> Self {
        if !prefix.is_empty() {
            self.key = if self.key.is_empty() {
                prefix.to_string()
            } else {
                format!("{prefix}.{}", self.key)
            };
        }
        self
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid `{}` = {}: {}", self.key, self.value, self.fix)
    }
}

impl std::error::Error for ParamError {}
