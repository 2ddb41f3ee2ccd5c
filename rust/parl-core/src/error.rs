//! The error type of the planning core. Each variant is one kind of failure that the Python
//! binding maps onto its own exception class.

use thiserror::Error;

/// What went wrong, with a message that names the problem and what was expected.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// An action, goal or schema that does not fit the action schema (unknown word, wrong
    /// argument count, malformed schema JSON).
    #[error("{0}")]
    Schema(String),
    /// An argument of the wrong shape, dtype or value (an observation of the wrong shape, a
    /// beam width of 0, ...).
    #[error("{0}")]
    Input(String),
    /// A model bundle that is missing a file, is corrupt, or disagrees with its manifest.
    #[error("{0}")]
    Bundle(String),
    /// A model that failed while running or returned invalid values (NaN feasibility, wrong
    /// output size).
    #[error("{0}")]
    Model(String),
}

/// The result type of the planning core.
pub type Result<T> = std::result::Result<T, Error>;
