//! Errors of the ROS 2 node crate.

/// What went wrong in the node: its command line, its parameters, DDS setup or I/O.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The ROS 2 command line (`--ros-args ...`) is malformed.
    #[error("ROS 2 command line: {0}")]
    RosArgs(String),
    /// A parameter file could not be parsed.
    #[error("parameter file {path}: {why}")]
    ParamsFile {
        /// The file.
        path: String,
        /// What is wrong in it.
        why: String,
    },
    /// A parameter has a wrong type or value.
    #[error("parameter `{name}`: {why}")]
    Param {
        /// Parameter name.
        name: String,
        /// The rule it breaks (and what to try).
        why: String,
    },
    /// An environment variable has a value ROS 2 does not accept.
    #[error("environment variable {name}={value}: {why}")]
    Env {
        /// Variable name.
        name: String,
        /// Its value.
        value: String,
        /// The rule it breaks.
        why: String,
    },
    /// Creating DDS entities (participant, topics, readers, writers, services) failed.
    #[error(
        "DDS: {0} (on one host at most 12 participants share a domain; try another ROS_DOMAIN_ID)"
    )]
    Dds(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The SIGINT/SIGTERM handler could not be installed (e.g. installed twice).
    #[error("stop-signal handler: {0}")]
    Signal(String),
    /// The slip-learning pipeline refused an input or a command.
    #[error("pipeline: {0}")]
    Pipeline(String),
}

/// Result with [`NodeError`].
pub type Result<T> = std::result::Result<T, NodeError>;
