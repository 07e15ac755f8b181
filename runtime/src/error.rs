//! The one error every command returns, and the exit code it decides.
//!
//! Exit codes: 2 for any invalid input (a config, a parameter file, a CSV, an argument), 1 for
//! a failure while running. A command decides which one an error is where it arises — by
//! returning [`CliError::Config`] or marking it with [`Invalid::invalid`] — so the decision
//! never depends on message text or on a type that was flattened to a string on its way up.
//!
//! ```
//! use runtime::error::{CliError, Invalid};
//! let bad: Result<(), std::io::Error> = Err(std::io::Error::other("no such file"));
//! assert_eq!(bad.invalid().unwrap_err().exit_code(), 2);
//! assert_eq!(CliError::from(anyhow::anyhow!("disk full")).exit_code(), 1);
//! ```

use crate::config::source::ConfigError;

/// Exit code of an invalid input.
pub const EXIT_INVALID: u8 = 2;
/// Exit code of a failure while running.
pub const EXIT_FAILED: u8 = 1;

/// What went wrong in a command; [`CliError::exit_code`] is the process's exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The run config (file or `--set`) is invalid: exit 2.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// Any other invalid input (parameter file, CSV, argument): exit 2.
    #[error(transparent)]
    Invalid(anyhow::Error),
    /// A failure while running: exit 1.
    #[error(transparent)]
    Failed(#[from] anyhow::Error),
}

impl CliError {
    /// An invalid input described by `msg`.
    pub fn invalid(msg: impl std::fmt::Display) -> Self {
        CliError::Invalid(anyhow::Error::msg(msg.to_string()))
    }

    /// The process exit code this error decides.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Config(_) | CliError::Invalid(_) => EXIT_INVALID,
            CliError::Failed(_) => EXIT_FAILED,
        }
    }
}

/// Marks the error of a result as invalid input (exit 2).
pub trait Invalid<T> {
    /// `Err(e)` becomes [`CliError::Invalid`].
    fn invalid(self) -> Result<T, CliError>;
}

impl<T, E: Into<anyhow::Error>> Invalid<T> for Result<T, E> {
    fn invalid(self) -> Result<T, CliError> {
        self.map_err(|e| CliError::Invalid(e.into()))
    }
}

/// `return Err(CliError::invalid(format!(…)))`: an invalid input, exit 2.
#[macro_export]
macro_rules! invalid {
    ($($arg:tt)*) => {
        return Err($crate::error::CliError::invalid(format!($($arg)*)))
    };
}
