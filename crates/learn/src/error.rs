//! Errors of slipmap-learn: rejected parameters, bad samples, degenerate fits, bad model files.

/// A rejected training parameter: names the field, the value and the rule it broke.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A numeric parameter outside its allowed range.
    #[error("parameter `{field}` = {value} is invalid: must be {rule}")]
    OutOfRange {
        /// Parameter name.
        field: &'static str,
        /// Offending value, printed.
        value: String,
        /// The rule it must satisfy.
        rule: &'static str,
    },
    /// Two parameters that cannot be used together.
    #[error("parameters conflict: {0}")]
    Conflict(String),
}

/// Every error slipmap-learn returns.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A training parameter was rejected by `check()`.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The training set has no samples.
    #[error("the training set is empty: collect samples before training")]
    EmptyDataset,
    /// Fewer samples than classes.
    #[error(
        "{n_samples} samples cannot train {n_classes} classes: need at least one sample per class"
    )]
    TooFewSamples {
        /// Number of training samples.
        n_samples: usize,
        /// Number of requested classes.
        n_classes: usize,
    },
    /// A feature vector of the wrong length.
    #[error("feature vector has {got} values, expected {expected}")]
    FeatureDim {
        /// Expected number of features.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// Column lengths of a data set disagree.
    #[error("data set columns disagree: {what}")]
    Shape {
        /// What disagrees.
        what: String,
    },
    /// A NaN or infinite input value.
    #[error("{what} of sample {index} is not finite")]
    NonFinite {
        /// Which field (`features`, `slope_deg`, `slip_pct`).
        what: &'static str,
        /// Sample index.
        index: usize,
    },
    /// The supervised scenario needs labels.
    #[error("the supervised scenario needs a label for every sample")]
    MissingLabels,
    /// A label outside 0..n_classes.
    #[error("label {label} of sample {index} is out of range for {n_classes} classes")]
    LabelOutOfRange {
        /// The label.
        label: usize,
        /// Sample index.
        index: usize,
        /// Number of classes.
        n_classes: usize,
    },
    /// A class covariance or slip system is singular.
    #[error("class {class} is degenerate (weight {weight:.3} samples): try fewer classes or a larger cov_reg")]
    DegenerateClass {
        /// Class index.
        class: usize,
        /// Sum of responsibilities of that class.
        weight: f64,
    },
    /// Every EM restart failed.
    #[error("all {restarts} EM restarts failed; first error: {first}")]
    AllRestartsFailed {
        /// Number of restarts tried.
        restarts: usize,
        /// First restart's error.
        first: String,
    },
    /// A warm-start model that does not fit the data or parameters.
    #[error("warm-start model does not match: {what}")]
    WarmStartMismatch {
        /// What differs.
        what: String,
    },
    /// The model JSON has an unsupported format version.
    #[error(
        "model format version {found} is not supported (this build reads version {supported})"
    )]
    ModelVersion {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The model JSON has inconsistent shapes or values.
    #[error("invalid model: {what}")]
    ModelShape {
        /// What is wrong.
        what: String,
    },
    /// The model text is not valid JSON for a model.
    #[error("model JSON")]
    Json(#[from] serde_json::Error),
}

/// Result alias of slipmap-learn.
pub type Result<T> = std::result::Result<T, LearnError>;
