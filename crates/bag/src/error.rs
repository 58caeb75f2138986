//! Errors of the bag reader and writer.

use std::path::PathBuf;

/// Errors of reading or writing a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// A file or folder could not be read or written.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The MCAP library reported an error (malformed, truncated or corrupted file).
    #[error("MCAP error in {path} after {messages_read} complete messages: {source}")]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// Messages successfully read from this file before the error.
        messages_read: u64,
        /// The underlying error.
        source: mcap::McapError,
    },
    /// A record or chunk claims more bytes than the file (or the chunk) can hold: a corrupted
    /// length, or a file cut in the middle of a record. Detected before anything is allocated.
    #[error(
        "corrupted or truncated MCAP file {path} after {messages_read} complete messages: \
         {what} needs {claimed} bytes but only {available} can be there"
    )]
    TooLong {
        /// The MCAP file.
        path: PathBuf,
        /// Messages successfully read from this file before the error.
        messages_read: u64,
        /// What claims the size.
        what: &'static str,
        /// The size claimed (bytes).
        claimed: u64,
        /// What the file or chunk can hold (bytes).
        available: u64,
    },
    /// The MCAP writer reported an error.
    #[error("MCAP write error in {path}: {source}")]
    McapWrite {
        /// The MCAP file.
        path: PathBuf,
        /// The underlying error.
        source: mcap::McapError,
    },
    /// `metadata.yaml` could not be parsed or written.
    #[error("bad rosbag2 metadata {path}: {message}")]
    Metadata {
        /// The metadata file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// `metadata.yaml` is not valid YAML of the rosbag2 layout (the parser error is the source).
    #[error("bad rosbag2 metadata {path}")]
    MetadataYaml {
        /// The metadata file.
        path: PathBuf,
        /// The YAML error.
        #[source]
        source: serde_yaml::Error,
    },
    /// The path is neither an `.mcap` file nor a bag folder with MCAP files.
    #[error("{path} is not an MCAP file or a rosbag2 folder with .mcap files (try the folder that holds metadata.yaml)")]
    NotABag {
        /// The path given.
        path: PathBuf,
    },
    /// The output bag folder already exists and is not empty.
    #[error("output {path} already exists and is not empty; remove it or choose another path")]
    OutputExists {
        /// The path given.
        path: PathBuf,
    },
    /// A message was written to a topic that was never added.
    #[error("topic {topic} was not added to the bag (call add_topic first)")]
    UnknownTopic {
        /// The topic name.
        topic: String,
    },
    /// A topic was added twice with different types, or written with the wrong type.
    #[error("topic {topic} has type {existing}, not {requested}")]
    TypeMismatch {
        /// The topic name.
        topic: String,
        /// The type the topic has in the bag.
        existing: String,
        /// The type asked for.
        requested: String,
    },
    /// A message record refers to a channel that was never declared (corrupted file).
    #[error("message on undeclared channel {channel_id} in {path} (corrupted file)")]
    UnknownChannel {
        /// The MCAP file.
        path: PathBuf,
        /// The channel id of the message.
        channel_id: u16,
    },
    /// A message payload could not be decoded.
    #[error("cannot decode message on {topic} at {log_time_ns} ns: {source}")]
    Decode {
        /// The topic of the message.
        topic: String,
        /// Log time of the message (ns).
        log_time_ns: u64,
        /// The CDR error.
        source: slipmap_msgs::MsgError,
    },
    /// A message could not be encoded.
    #[error("cannot encode message for {topic}: {source}")]
    Encode {
        /// The topic.
        topic: String,
        /// The CDR error.
        source: slipmap_msgs::MsgError,
    },
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, BagError>;

pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> BagError {
    let path = path.into();
    move |source| BagError::Io { path, source }
}
