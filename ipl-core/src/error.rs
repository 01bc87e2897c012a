//! The one error type every ipl library crate returns.

use std::path::PathBuf;

/// Errors from configuration, data, numerics, checkpoints and tensor kernels.
///
/// Every variant names what was wrong and where, so that a message read in a log is enough to
/// find the bad field, file or tensor.
#[derive(Debug, thiserror::Error)]
pub enum IplError {
    /// A configuration field failed validation before any work started.
    #[error("invalid config: `{field}` {reason}")]
    InvalidConfig {
        /// Dotted path of the field, e.g. `ipl.expectile`.
        field: String,
        /// What is wrong and what was expected.
        reason: String,
    },
    /// Arrays handed to the library do not have the shapes they must have.
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape {
        /// Which array (e.g. `preference batch obs_2`).
        what: String,
        /// The expected shape, in words or as `[B, S, obs_dim]`.
        expected: String,
        /// The shape that was found.
        got: String,
    },
    /// A value that must be finite (or inside a range) is not.
    #[error("invalid value in {what} at index {index}: {reason}")]
    InvalidValue {
        /// Which array.
        what: String,
        /// Flat index of the first offending element.
        index: usize,
        /// What was found and what was expected.
        reason: String,
    },
    /// A data file could not be read or does not hold what its format requires.
    #[error("{}: field `{field}`: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The field (array name, key) inside the file; `-` for the file as a whole.
        field: String,
        /// What is wrong and what was expected.
        reason: String,
    },
    /// An I/O error on a named file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A checkpoint does not match the agent it is loaded into.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What did not match.
        reason: String,
    },
    /// Training produced a non-finite loss or metric.
    #[error("non-finite {metric} ({value}) at update {step}")]
    Diverged {
        /// The metric that became non-finite.
        metric: String,
        /// Its value.
        value: f64,
        /// The update counter when it happened.
        step: u64,
    },
    /// The tensor backend failed (allocation).
    #[error("tensor backend: {0}")]
    Backend(String),
    /// A learner was asked for something it does not do (rankings for a pair-only learner,
    /// preference logits from a learner without a preference model).
    #[error("{learner} does not support {what}")]
    Unsupported {
        /// The learner or model (e.g. `MR-IQL`, `BradleyTerry`).
        learner: String,
        /// What was asked of it.
        what: String,
    },
    /// An external simulator (MuJoCo, a Python environment) is missing or failed.
    #[error("simulator {env}: {reason}")]
    Simulator {
        /// The environment (e.g. `Hopper-v5`, `metaworld drawer-open`).
        env: String,
        /// What failed, with the simulator's own message (a Python traceback's last line).
        reason: String,
    },
}

/// Shorthand for results in ipl.
pub type Result<T, E = IplError> = std::result::Result<T, E>;

impl IplError {
    /// Builds an [`IplError::InvalidConfig`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Builds an [`IplError::Shape`].
    pub fn shape(
        what: impl Into<String>,
        expected: impl Into<String>,
        got: impl std::fmt::Debug,
    ) -> Self {
        Self::Shape {
            what: what.into(),
            expected: expected.into(),
            got: format!("{got:?}"),
        }
    }
}
