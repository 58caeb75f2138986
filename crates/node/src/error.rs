//! Errors of the ROS 2 node crate.

/// What went wrong in the node: its command line, its parameters, DDS setup or I/O.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The ROS 2 command line (`--ros-args ...`) is malformed.
    #[error("ROS 2 command line: {0}")]
    RosArgs(String),
    /// A parameter file could not be parsed (what is wrong is the source).
    #[error("parameter file {path}")]
    ParamsFile {
        /// The file.
        path: String,
        /// What is wrong in it.
        #[source]
        source: crate::params_file::ParamsFileError,
    },
    /// A parameter has a wrong type or value.
    #[error("parameter `{name}`: {why}")]
    Param {
        /// Parameter name.
        name: String,
        /// The rule it breaks (and what to try).
        why: String,
    },
    /// The pipeline refused a parameter (its error is the source).
    #[error("parameter `{name}`")]
    PipelineParam {
        /// Parameter name (`params` for the whole set).
        name: String,
        /// The pipeline's error.
        #[source]
        source: slipmap_pipeline::PipelineError,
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
    /// A DDS call failed (the DDS error is the source).
    #[error(
        "DDS: {what} (on one host at most 12 participants share a domain; try another ROS_DOMAIN_ID)"
    )]
    DdsCall {
        /// What was being created.
        what: String,
        /// The DDS error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The SIGINT/SIGTERM handler could not be installed (e.g. installed twice).
    #[error("stop-signal handler")]
    Signal(#[source] ctrlc::Error),
    /// The slip-learning pipeline failed (its error is the source).
    #[error("pipeline")]
    Pipeline(#[from] slipmap_pipeline::PipelineError),
    /// A message could not be decoded.
    #[error("decoding {type_name}")]
    Decode {
        /// Its ROS 2 type.
        type_name: String,
        /// The CDR error.
        #[source]
        source: slipmap_msgs::MsgError,
    },
    /// A message type the node neither publishes nor subscribes to.
    #[error("type {type_name} is not one the node publishes or subscribes to")]
    UnsupportedType {
        /// The ROS 2 type.
        type_name: String,
    },
}

/// Result with [`NodeError`].
pub type Result<T> = std::result::Result<T, NodeError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pipeline_error_keeps_its_causes_in_the_node_error() {
        let io = std::io::Error::new(std::io::ErrorKind::PermissionDenied, "denied");
        let e = NodeError::from(slipmap_pipeline::PipelineError::File {
            path: "/data/samples".into(),
            source: io,
        });
        let inner = std::error::Error::source(&e).expect("the pipeline error is kept");
        assert!(std::error::Error::source(inner).is_some());
        assert_eq!(
            format!("{:#}", anyhow::Error::from(e)),
            "pipeline: /data/samples: denied"
        );
    }
}
