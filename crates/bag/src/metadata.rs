//! `metadata.yaml` of a rosbag2 bag folder.

use serde::{Deserialize, Serialize};

/// metadata.yaml version written (8: offered_qos_profiles as a YAML string, ros_distro present).
pub const METADATA_VERSION: u32 = 8;

/// The whole metadata.yaml document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetadataFile {
    /// The bag information.
    pub rosbag2_bagfile_information: BagMetadata,
}

/// rosbag2 bag information (the fields rosbag2 and `rosbags` read).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagMetadata {
    /// Format version (<= 9).
    pub version: u32,
    /// Storage plugin: `mcap`.
    pub storage_identifier: String,
    /// Storage files, relative to the bag folder.
    pub relative_file_paths: Vec<String>,
    /// Time from the first to the last message.
    pub duration: Nanoseconds,
    /// Log time of the first message.
    pub starting_time: NanosecondsSinceEpoch,
    /// Number of messages in the bag.
    pub message_count: u64,
    /// Topics with their message counts.
    pub topics_with_message_count: Vec<TopicWithCount>,
    /// Whole-file compression format (empty: none; slipmap compresses MCAP chunks instead).
    #[serde(default)]
    pub compression_format: String,
    /// Whole-file compression mode (empty: none).
    #[serde(default)]
    pub compression_mode: String,
    /// Per-file information.
    #[serde(default)]
    pub files: Vec<FileInfo>,
    /// Free-form user data (none).
    #[serde(default)]
    pub custom_data: Option<std::collections::BTreeMap<String, String>>,
    /// ROS distribution the message definitions come from.
    #[serde(default)]
    pub ros_distro: Option<String>,
}

/// A duration in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nanoseconds {
    /// Duration (ns).
    pub nanoseconds: u64,
}

/// A time in nanoseconds since the epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NanosecondsSinceEpoch {
    /// Time (ns since the epoch of the recording clock).
    pub nanoseconds_since_epoch: u64,
}

/// One topic entry of metadata.yaml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicWithCount {
    /// The topic.
    pub topic_metadata: TopicMetadata,
    /// Messages on the topic.
    pub message_count: u64,
}

/// Topic description in metadata.yaml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    /// Topic name, e.g. `/imu/data`.
    pub name: String,
    /// ROS 2 type name, e.g. `sensor_msgs/msg/Imu`.
    #[serde(rename = "type")]
    pub type_name: String,
    /// `cdr`.
    pub serialization_format: String,
    /// QoS YAML (a string in version 8; a list in version 9).
    #[serde(default)]
    pub offered_qos_profiles: serde_yaml::Value,
    /// RIHS01 type hash (empty: not computed).
    #[serde(default)]
    pub type_description_hash: String,
}

/// Per-file entry of metadata.yaml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileInfo {
    /// File path relative to the bag folder.
    pub path: String,
    /// Log time of the first message of the file.
    pub starting_time: NanosecondsSinceEpoch,
    /// Time from the first to the last message of the file.
    pub duration: Nanoseconds,
    /// Messages in the file.
    pub message_count: u64,
}
