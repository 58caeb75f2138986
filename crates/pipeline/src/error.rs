//! Errors of the pipeline crate (one enum, data in every variant).

/// Everything that can go wrong in the pipeline; messages say what to try.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A parameter is outside its allowed range.
    #[error("parameter `{field}` = {value} is invalid: must be {rule}")]
    Param {
        /// Parameter name.
        field: &'static str,
        /// Offending value (text).
        value: String,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// A ROS 2 params file could not be parsed.
    #[error("bad params file: {reason} (expected `slipmap: ros__parameters: {{name: value}}`)")]
    ParamsFile {
        /// Parser message.
        reason: String,
    },
    /// `set` was given an unknown parameter name.
    #[error("unknown parameter `{name}` (see the parameter table in crates/pipeline/README.md)")]
    UnknownParam {
        /// The name given.
        name: String,
    },
    /// `set` was given a value of the wrong type.
    #[error("parameter `{name}`: cannot use value `{value}`: {reason}")]
    BadParamValue {
        /// Parameter name.
        name: String,
        /// The text given.
        value: String,
        /// Why it does not fit.
        reason: String,
    },
    /// A file or folder of the data directory could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The path involved.
        path: String,
        /// The OS or parser message.
        reason: String,
    },
    /// The sample log could not be read or written.
    #[error("sample log {path}: {reason}")]
    SampleLog {
        /// Log path.
        path: String,
        /// What failed.
        reason: String,
    },
    /// A model snapshot could not be parsed.
    #[error("model snapshot {path}: {reason}")]
    Model {
        /// Snapshot path.
        path: String,
        /// What failed.
        reason: String,
    },
    /// Training failed (too few samples, degenerate classes...).
    #[error("training failed: {reason}")]
    Training {
        /// Learner message.
        reason: String,
    },
    /// The background trainer thread stopped unexpectedly.
    #[error("the background trainer stopped: {reason}")]
    TrainerGone {
        /// What is known.
        reason: String,
    },
}

/// Result alias of the pipeline crate.
pub type Result<T> = std::result::Result<T, PipelineError>;
