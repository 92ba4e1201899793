//! The engine's error type. Every variant names the problem and, where there is one, the fix.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    #[error("unknown {kind} `{name}`; registered {kind}s: {}", known.join(", "))]
    UnknownName { kind: String, name: String, known: Vec<String> },

    #[error("{owner}: missing parameter `{param}` ({spec}); add `{param} = ...` to its table")]
    MissingParameter { owner: String, param: String, spec: String },

    #[error("{owner}: parameter `{param}` = {value} is out of range; expected {spec}")]
    OutOfRange { owner: String, param: String, value: String, spec: String },

    #[error("{owner}: unknown parameter `{param}`; its parameters are: {}", known.join(", "))]
    UnknownParameter { owner: String, param: String, known: Vec<String> },

    #[error("{owner}: parameter `{param}` has the wrong type: {detail}")]
    WrongType { owner: String, param: String, detail: String },

    #[error("duplicate registration of {kind} `{name}` ({first} and {second}); give one of them another name")]
    DuplicateName { kind: String, name: String, first: String, second: String },

    #[error("simulation blew up at step {step} (t = {time:.6e} s): particle {particle}: {reason}. Likely cause: the time step is too large for the stiffest contact (use dt = \"auto\" or a smaller dt_fraction), or a load the particles' stiffness cannot carry (a steady overlap: raise the modulus, or the overlap limit){}", checkpoint.as_ref().map(|p| format!("; last good state kept in {}", p.display())).unwrap_or_default())]
    BlowUp { step: u64, time: f64, particle: usize, reason: String, checkpoint: Option<PathBuf> },

    #[error("invalid configuration: {0}")]
    Config(String),

    #[error("incompatible contact parts: {0}")]
    Incompatible(String),

    #[error("checkpoint: {0}")]
    Checkpoint(String),

    #[error("plugin library {path}: {reason}")]
    Plugin { path: PathBuf, reason: String },

    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },

    #[error("rig `{rig}`: {message}")]
    Rig { rig: String, message: String },

    /// An error about one key of a config table, by its dotted name (`particles.restitution`),
    /// so that whoever holds the config's text can name the key's line.
    #[error("{source}")]
    AtKey { key: String, source: Box<CoreError> },
}

pub type Result<T, E = CoreError> = std::result::Result<T, E>;

impl CoreError {
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        CoreError::Io { context: context.into(), source }
    }
    pub fn config(msg: impl Into<String>) -> Self {
        CoreError::Config(msg.into())
    }
    /// This error, about the config key `key` (dotted); an error already about a key keeps its own.
    pub fn at_key(self, key: &str) -> Self {
        match self {
            e @ CoreError::AtKey { .. } => e,
            e => CoreError::AtKey { key: key.to_string(), source: Box::new(e) },
        }
    }
    /// The dotted config key this error is about, if any.
    pub fn key(&self) -> Option<&str> {
        match self {
            CoreError::AtKey { key, .. } => Some(key),
            _ => None,
        }
    }
}
