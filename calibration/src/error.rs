//! The calibration toolkit's error type; every variant names the problem and the fix.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("unknown {what} `{name}`; known: {}", known.join(", "))]
    Unknown { what: String, name: String, known: Vec<String> },
    #[error("{0}")]
    Invalid(String),
    #[error("scaling is under-determined: {0}")]
    UnderDetermined(String),
    #[error("scaling is over-determined: {0}")]
    OverDetermined(String),
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Core(#[from] demcal_core::CoreError),
    #[error("the design matrix is rank deficient (rank {rank} of {cols} columns); {hint}")]
    RankDeficient { rank: usize, cols: usize, hint: String },
}

pub type Result<T, E = CalibError> = std::result::Result<T, E>;

impl CalibError {
    pub fn invalid(msg: impl Into<String>) -> Self {
        CalibError::Invalid(msg.into())
    }
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        CalibError::Io { context: context.into(), source }
    }
    pub fn file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        CalibError::File { path: path.into(), message: message.into() }
    }
    pub fn unknown(what: &str, name: &str, known: impl IntoIterator<Item = impl Into<String>>) -> Self {
        CalibError::Unknown { what: what.into(), name: name.into(), known: known.into_iter().map(Into::into).collect() }
    }
}
