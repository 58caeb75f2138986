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
    /// A file or folder of the data directory could not be read or written (a message only;
    /// see [`PipelineError::File`] for an OS error kept as the source).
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
    /// A file or folder of the data directory could not be read or written (the OS error is
    /// the source).
    #[error("{path}")]
    File {
        /// The path involved.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The sample log could not be read or written (the cause is the source).
    #[error("sample log {path}")]
    Log {
        /// Log path.
        path: String,
        /// What failed.
        #[source]
        source: BoxError,
    },
    /// A model snapshot could not be parsed (the cause is the source).
    #[error("model snapshot {path}")]
    Snapshot {
        /// Snapshot path.
        path: String,
        /// What failed.
        #[source]
        source: BoxError,
    },
    /// The look-ahead view-noise sums could not be written or read back (the cause is the source).
    #[error("view noise {path}")]
    ViewNoise {
        /// The file involved.
        path: String,
        /// What failed.
        #[source]
        source: BoxError,
    },
    /// A parameter gives an invalid cell grid or slip meter (the geometry error is the source).
    #[error("parameter `{field}` is invalid: must give {rule}")]
    Geometry {
        /// Parameter name.
        field: &'static str,
        /// What it must give.
        rule: &'static str,
        /// The geometry error.
        #[source]
        source: slipmap_geometry::GeometryError,
    },
    /// Training failed in the learner (the learner error is the source).
    #[error("training failed: {step}")]
    Learn {
        /// The step that failed.
        step: &'static str,
        /// The learner error.
        #[source]
        source: slipmap_learn::LearnError,
    },
    /// A model snapshot could not be written as JSON.
    #[error("model snapshot: {step}")]
    Json {
        /// The step that failed.
        step: &'static str,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// The background trainer could not be started (the OS or thread-pool error is the source).
    #[error("cannot start the background trainer: {step}")]
    TrainerStart {
        /// The step that failed.
        step: &'static str,
        /// The cause.
        #[source]
        source: BoxError,
    },
}

/// A boxed error kept as the source of a [`PipelineError`].
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Result alias of the pipeline crate.
pub type Result<T> = std::result::Result<T, PipelineError>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error;

    /// The messages of `e` and its sources, outermost first.
    fn chain(e: &dyn Error) -> Vec<String> {
        let mut out = vec![e.to_string()];
        let mut cur = e.source();
        while let Some(c) = cur {
            out.push(c.to_string());
            cur = c.source();
        }
        out
    }

    #[test]
    fn a_training_failure_keeps_the_learner_error() {
        // Features that do not match the sample count: the learner says why, and that is kept.
        let params = crate::Params::default();
        let e = crate::training::train_model(
            &params,
            2,
            vec![0.1, 0.2, 0.3],
            vec![0.0, 1.0],
            vec![5.0, 6.0],
            None,
        )
        .unwrap_err();
        assert!(matches!(e, PipelineError::Learn { .. }), "{e:?}");
        let inner = e.source().expect("the learner error is kept");
        assert!(inner.downcast_ref::<slipmap_learn::LearnError>().is_some());
        let c = chain(&e);
        assert!(c.len() >= 2, "{c:?}");
        assert!(c[0].starts_with("training failed: "), "{c:?}");
    }

    #[test]
    fn a_data_dir_that_cannot_be_created_keeps_the_os_error() {
        let dir = tempfile::tempdir().expect("tmp");
        let file = dir.path().join("a-file");
        std::fs::write(&file, "x").expect("write");
        let e = crate::Pipeline::new(crate::Params::default(), &file.join("data"))
            .err()
            .expect("a data dir under a file is refused");
        let inner = e.source().expect("the OS error is kept");
        assert!(inner.downcast_ref::<std::io::Error>().is_some(), "{e:?}");
        let c = chain(&e);
        assert!(c[0].contains("a-file"), "{c:?}");
        assert_eq!(c.len(), 2, "{c:?}");
    }

    #[test]
    fn a_corrupt_snapshot_keeps_the_parse_error() {
        let dir = tempfile::tempdir().expect("tmp");
        crate::persist::write_model_snapshot(dir.path(), 1, "{\"model\": [1, 2").expect("write");
        let mut t = crate::training::Training::new(&crate::Params::default()).expect("training");
        let e = t.load(dir.path(), 0, None).unwrap_err();
        assert!(matches!(e, PipelineError::Snapshot { .. }), "{e:?}");
        let inner = e.source().expect("the parse error is kept");
        assert!(inner.downcast_ref::<serde_json::Error>().is_some(), "{e:?}");
    }
}
