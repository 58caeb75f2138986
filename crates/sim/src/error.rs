//! Errors of the simulator.

use std::path::PathBuf;

/// Everything that can go wrong while loading a world or running the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The world yaml could not be read from disk.
    #[error("cannot read world file {path}")]
    ReadWorld {
        /// Path of the world yaml.
        path: PathBuf,
        /// Underlying IO error.
        source: std::io::Error,
    },
    /// The world yaml is malformed (syntax, unknown field, wrong type).
    #[error("invalid world yaml {path}: {message}")]
    ParseWorld {
        /// Path of the world yaml (or `<string>`).
        path: PathBuf,
        /// What serde_yaml reported (line/column included).
        message: String,
    },
    /// A shared data file (texture, DEM) named by the world is missing or unreadable.
    #[error(
        "cannot load {what} {path}: {message} (paths in a world yaml are relative to the yaml; \
         the shared data lives in ../shared/data beside the repository)"
    )]
    LoadData {
        /// What the file is for, e.g. "texture of terrain sand".
        what: String,
        /// Resolved path.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A configuration value breaks a rule.
    #[error("invalid world/simulator parameter `{field}` = {value}: must be {rule}")]
    InvalidParam {
        /// Field name (dotted path).
        field: String,
        /// Offending value, formatted.
        value: String,
        /// The rule it breaks.
        rule: String,
    },
    /// The bag writer failed.
    #[error(transparent)]
    Bag(#[from] slipmap_bag::BagError),
    /// Converting or writing a message failed.
    #[error("message output failed on topic {topic}: {message}")]
    Output {
        /// Topic of the message.
        topic: String,
        /// What went wrong.
        message: String,
    },
}

/// Result alias of the simulator.
pub type Result<T> = std::result::Result<T, SimError>;

/// Builds an [`SimError::InvalidParam`].
pub(crate) fn invalid(field: &str, value: impl std::fmt::Display, rule: &str) -> SimError {
    SimError::InvalidParam {
        field: field.to_string(),
        value: value.to_string(),
        rule: rule.to_string(),
    }
}
