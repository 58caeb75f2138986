//! rosbag2-layout MCAP reader and writer (metadata.yaml included).
//!
//! Bags written here follow the layout measured in `docs/INTEROP.md`: header profile `ros2`,
//! schemas `pkg/msg/Type` encoded `ros2msg` (the full schema text from [`slipmap_msgs::RosMessage`]),
//! messages `cdr` with the 4-byte encapsulation header, channel metadata `offered_qos_profiles`
//! (rosbag2 YAML) and `topic_type_hash`, a Metadata record `rosbag2` carrying the serialized
//! metadata, and (for a bag folder) a `metadata.yaml` of version 8.
//!
//! ```no_run
//! use slipmap_bag::{BagReader, BagWriter, QosProfile, WriterOptions};
//! use slipmap_msgs::sensor_msgs::Imu;
//! let mut w = BagWriter::create("out/bag", WriterOptions::default())?;
//! w.add_topic::<Imu>("/imu/data", QosProfile::sensor_data())?;
//! w.write("/imu/data", 1_000_000_000, &Imu::default())?;
//! w.finish()?;
//! for msg in BagReader::open("out/bag")?.messages(Some(&["/imu/data"]))? {
//!     let msg = msg?;
//!     let imu: Imu = msg.decode()?;
//!     println!("{} {} {:?}", msg.topic, msg.log_time_ns, imu.linear_acceleration);
//! }
//! # Ok::<(), slipmap_bag::BagError>(())
//! ```

mod check;
mod error;
mod info;
mod metadata;
mod qos;
mod reader;
mod writer;

pub use error::{BagError, Result};
pub use info::{BagInfo, TopicStats};
pub use metadata::{BagMetadata, FileInfo, TopicMetadata, TopicWithCount, METADATA_VERSION};
pub use qos::{Durability, QosProfile, Reliability};
pub use reader::{BagReader, Messages, RawMessage};
pub use writer::{BagWriter, Compression, WriterOptions};
