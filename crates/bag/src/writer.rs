//! Writing bags: one MCAP file, optionally inside a rosbag2 bag folder with metadata.yaml.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use slipmap_msgs::RosMessage;

use crate::error::{io_err, BagError, Result};
use crate::metadata::{
    BagMetadata, FileInfo, MetadataFile, Nanoseconds, NanosecondsSinceEpoch, TopicMetadata,
    TopicWithCount, METADATA_VERSION,
};
use crate::qos::QosProfile;

/// Chunk compression of the MCAP file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// No compression (fastest to write and read).
    None,
    /// LZ4 frames (fast, moderate ratio).
    Lz4,
    /// Zstandard (best ratio; rosbag2's default).
    #[default]
    Zstd,
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "none" | "" => Ok(Self::None),
            "lz4" => Ok(Self::Lz4),
            "zstd" => Ok(Self::Zstd),
            other => Err(format!(
                "unknown compression {other:?} (use none, lz4 or zstd)"
            )),
        }
    }
}

/// Options of [`BagWriter`]. Every MCAP writer option is set explicitly (INTEROP.md).
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// Chunk compression (default zstd).
    pub compression: Compression,
    /// Target uncompressed chunk size (bytes; default 4 MiB).
    pub chunk_size_bytes: u64,
    /// Compression level (0 = library default).
    pub compression_level: u32,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            chunk_size_bytes: 4 << 20,
            compression_level: 0,
        }
    }
}

impl WriterOptions {
    /// Sets the chunk compression.
    pub fn compression(mut self, compression: Compression) -> Self {
        self.compression = compression;
        self
    }
    /// Sets the target uncompressed chunk size (bytes).
    pub fn chunk_size_bytes(mut self, chunk_size_bytes: u64) -> Self {
        self.chunk_size_bytes = chunk_size_bytes;
        self
    }
}

struct TopicState {
    channel_id: u16,
    type_name: String,
    qos: QosProfile,
    count: u64,
}

/// Writes a bag in the rosbag2 MCAP layout. Output is deterministic: the same calls give the same
/// bytes (no wall-clock time is written).
pub struct BagWriter {
    folder: Option<PathBuf>,
    file_path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    topics: BTreeMap<String, TopicState>,
    topic_order: Vec<String>,
    schemas: BTreeMap<String, u16>,
    sequence: u32,
    bounds_ns: Option<(u64, u64)>,
}

/// Channel metadata key for the QoS YAML.
const QOS_KEY: &str = "offered_qos_profiles";
/// Channel metadata key for the RIHS01 type hash (empty for types slipmap-msgs does not know).
const HASH_KEY: &str = "topic_type_hash";
/// ROS distribution whose message definitions msgs/ holds.
const ROS_DISTRO: &str = "jazzy";

/// RIHS01 hash recorded for a topic type: known message types only. Service request/response
/// types get none (ROS 2 never records them as topics, and `rosbags` rejects a hash it cannot
/// recompute for them).
fn topic_type_hash(type_name: &str) -> &'static str {
    if !type_name.contains("/msg/") {
        return "";
    }
    slipmap_msgs::type_hash_for(type_name).unwrap_or_default()
}

impl BagWriter {
    /// Creates a bag. A path ending in `.mcap` gives a single MCAP file; any other path is a
    /// rosbag2 bag folder (created; must not exist or be empty) holding `<name>_0.mcap` and, after
    /// [`BagWriter::finish`], `metadata.yaml`.
    pub fn create(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        let path = path.as_ref();
        let (folder, file_path) = if path.extension().is_some_and(|e| e == "mcap") {
            if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
                std::fs::create_dir_all(parent).map_err(io_err(parent))?;
            }
            (None, path.to_path_buf())
        } else {
            if path.exists() {
                let mut entries = std::fs::read_dir(path).map_err(io_err(path))?;
                if entries.next().is_some() {
                    return Err(BagError::OutputExists {
                        path: path.to_path_buf(),
                    });
                }
            }
            std::fs::create_dir_all(path).map_err(io_err(path))?;
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_else(|| "bag".to_string());
            (
                Some(path.to_path_buf()),
                path.join(format!("{name}_0.mcap")),
            )
        };
        let file = File::create(&file_path).map_err(io_err(&file_path))?;
        let compression = match options.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let mcap_err = |source| BagError::McapWrite {
            path: file_path.clone(),
            source,
        };
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("slipmap-bag ", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .compression_level(options.compression_level)
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size_bytes.max(1)))
            .use_chunks(true)
            .calculate_chunk_crcs(true)
            .calculate_data_section_crc(true)
            .calculate_summary_section_crc(true)
            .emit_statistics(true)
            .emit_summary_offsets(true)
            .emit_message_indexes(true)
            .emit_chunk_indexes(true)
            .emit_metadata_indexes(true)
            .repeat_channels(true)
            .repeat_schemas(true)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err)?;
        Ok(Self {
            folder,
            file_path,
            writer,
            topics: BTreeMap::new(),
            topic_order: Vec::new(),
            schemas: BTreeMap::new(),
            sequence: 0,
            bounds_ns: None,
        })
    }

    fn mcap_err(&self) -> impl FnOnce(mcap::McapError) -> BagError {
        let path = self.file_path.clone();
        move |source| BagError::McapWrite { path, source }
    }

    /// Adds a topic of message type `T` with the QoS it is offered with. Adding the same topic
    /// again with the same type is a no-op.
    pub fn add_topic<T: RosMessage>(&mut self, topic: &str, qos: QosProfile) -> Result<()> {
        self.add_topic_raw(topic, T::TYPE_NAME, T::SCHEMA_TEXT, qos)
    }

    /// Adds a topic given its ROS 2 type name (`pkg/msg/Type`) and full ros2msg schema text.
    pub fn add_topic_raw(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_text: &str,
        qos: QosProfile,
    ) -> Result<()> {
        if let Some(t) = self.topics.get(topic) {
            if t.type_name == type_name {
                return Ok(());
            }
            return Err(BagError::TypeMismatch {
                topic: topic.to_string(),
                existing: t.type_name.clone(),
                requested: type_name.to_string(),
            });
        }
        let schema_id = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let id = self
                    .writer
                    .add_schema(type_name, "ros2msg", schema_text.as_bytes())
                    .map_err(self.mcap_err())?;
                self.schemas.insert(type_name.to_string(), id);
                id
            }
        };
        let mut metadata = BTreeMap::new();
        metadata.insert(QOS_KEY.to_string(), qos.to_rosbag2_yaml());
        metadata.insert(HASH_KEY.to_string(), topic_type_hash(type_name).to_string());
        let channel_id = self
            .writer
            .add_channel(schema_id, topic, "cdr", &metadata)
            .map_err(self.mcap_err())?;
        self.topics.insert(
            topic.to_string(),
            TopicState {
                channel_id,
                type_name: type_name.to_string(),
                qos,
                count: 0,
            },
        );
        self.topic_order.push(topic.to_string());
        Ok(())
    }

    /// Writes one message with log time `log_time_ns` (also used as publish time). The topic is
    /// added with the default QoS if it was not added before.
    pub fn write<T: RosMessage>(&mut self, topic: &str, log_time_ns: u64, msg: &T) -> Result<()> {
        match self.topics.get(topic) {
            None => self.add_topic::<T>(topic, QosProfile::default())?,
            Some(t) if t.type_name != T::TYPE_NAME => {
                return Err(BagError::TypeMismatch {
                    topic: topic.to_string(),
                    existing: t.type_name.clone(),
                    requested: T::TYPE_NAME.to_string(),
                })
            }
            Some(_) => {}
        }
        let bytes = slipmap_msgs::encode_cdr(msg).map_err(|source| BagError::Encode {
            topic: topic.to_string(),
            source,
        })?;
        self.write_raw(topic, log_time_ns, &bytes)
    }

    /// Writes already-encoded CDR bytes (with the encapsulation header) to an added topic.
    pub fn write_raw(&mut self, topic: &str, log_time_ns: u64, cdr: &[u8]) -> Result<()> {
        let state = self
            .topics
            .get_mut(topic)
            .ok_or_else(|| BagError::UnknownTopic {
                topic: topic.to_string(),
            })?;
        state.count += 1;
        let header = mcap::records::MessageHeader {
            channel_id: state.channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.bounds_ns = Some(match self.bounds_ns {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        let path = self.file_path.clone();
        self.writer
            .write_to_known_channel(&header, cdr)
            .map_err(|source| BagError::McapWrite { path, source })
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.topics.values().map(|t| t.count).sum()
    }

    fn metadata(&self) -> BagMetadata {
        let (start, end) = self.bounds_ns.unwrap_or((0, 0));
        let count = self.message_count();
        let file_name = self
            .file_path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".to_string(),
            relative_file_paths: vec![file_name.clone()],
            duration: Nanoseconds {
                nanoseconds: end - start,
            },
            starting_time: NanosecondsSinceEpoch {
                nanoseconds_since_epoch: start,
            },
            message_count: count,
            topics_with_message_count: self
                .topic_order
                .iter()
                .filter_map(|name| self.topics.get(name).map(|t| (name, t)))
                .map(|(name, t)| TopicWithCount {
                    topic_metadata: TopicMetadata {
                        name: name.clone(),
                        type_name: t.type_name.clone(),
                        serialization_format: "cdr".to_string(),
                        offered_qos_profiles: serde_yaml::Value::String(t.qos.to_rosbag2_yaml()),
                        type_description_hash: topic_type_hash(&t.type_name).to_string(),
                    },
                    message_count: t.count,
                })
                .collect(),
            compression_format: String::new(),
            compression_mode: String::new(),
            files: vec![FileInfo {
                path: file_name,
                starting_time: NanosecondsSinceEpoch {
                    nanoseconds_since_epoch: start,
                },
                duration: Nanoseconds {
                    nanoseconds: end - start,
                },
                message_count: count,
            }],
            custom_data: None,
            ros_distro: Some(ROS_DISTRO.to_string()),
        }
    }

    /// Finishes the bag: writes the `rosbag2` Metadata record and the MCAP summary, then (for a
    /// bag folder) `metadata.yaml` (write to temp, then rename). Returns the bag metadata.
    pub fn finish(mut self) -> Result<BagMetadata> {
        let meta = self.metadata();
        let yaml_err = |path: &Path| {
            let path = path.to_path_buf();
            move |source: serde_yaml::Error| BagError::MetadataYaml { path, source }
        };
        let inner = serde_yaml::to_string(&meta).map_err(yaml_err(&self.file_path))?;
        let mut record = BTreeMap::new();
        record.insert(
            "serialized_metadata".to_string(),
            inner.trim_end().to_string(),
        );
        record.insert("ROS_DISTRO".to_string(), ROS_DISTRO.to_string());
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "rosbag2".to_string(),
                metadata: record,
            })
            .map_err(self.mcap_err())?;
        self.writer.finish().map_err(self.mcap_err())?;
        let file_path = self.file_path.clone();
        let mut buf = self.writer.into_inner();
        std::io::Write::flush(&mut buf).map_err(io_err(&file_path))?;
        let file = buf.into_inner().map_err(|e| BagError::Io {
            path: file_path.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(io_err(&file_path))?;
        if let Some(folder) = &self.folder {
            let doc = MetadataFile {
                rosbag2_bagfile_information: meta.clone(),
            };
            let path = folder.join("metadata.yaml");
            let text = serde_yaml::to_string(&doc).map_err(yaml_err(&path))?;
            let tmp = folder.join("metadata.yaml.tmp");
            std::fs::write(&tmp, text).map_err(io_err(&tmp))?;
            std::fs::rename(&tmp, &path).map_err(io_err(&path))?;
        }
        Ok(meta)
    }

    /// Path of the MCAP file being written.
    pub fn file_path(&self) -> &Path {
        &self.file_path
    }
}
