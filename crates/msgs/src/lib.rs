//! ROS 2 message types generated from the workspace `msgs/` folder, CDR encode/decode and the
//! ros2msg schema text for MCAP.
//!
//! Every type lives at `slipmap_msgs::<package>::<Type>` (e.g. [`sensor_msgs::Image`]), has its
//! fields in `.msg` order (so serde + CDR produce the ROS 2 wire format) and implements
//! [`RosMessage`], which gives its ROS 2 type name and the full schema text that rosbag2 writes into
//! MCAP files. With the cargo feature `ros2` every type also implements `ros2_client::Message`.
//!
//! ```
//! use slipmap_msgs::{decode_cdr, encode_cdr, sensor_msgs::Imu, RosMessage};
//! let imu = Imu { linear_acceleration: slipmap_msgs::geometry_msgs::Vector3 { x: 0.0, y: 0.0, z: 9.81 }, ..Default::default() };
//! let bytes = encode_cdr(&imu).unwrap();
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
//! assert_eq!(decode_cdr::<Imu>(&bytes).unwrap(), imu);
//! assert_eq!(Imu::TYPE_NAME, "sensor_msgs/msg/Imu");
//! ```

mod generated;
mod time;

pub use generated::*;

use serde::de::DeserializeOwned;
use serde::Serialize;

/// Errors of CDR encoding and decoding.
#[derive(Debug, thiserror::Error)]
pub enum MsgError {
    /// The buffer is shorter than the 4-byte CDR encapsulation header.
    #[error("CDR buffer of {len} bytes is shorter than the 4-byte encapsulation header")]
    TooShort {
        /// Length of the buffer (bytes).
        len: usize,
    },
    /// The encapsulation header is not plain CDR (00 00 big endian or 00 01 little endian).
    #[error(
        "unsupported CDR encapsulation header {header:02x?} (expected 00 01 00 00 or 00 00 00 00)"
    )]
    BadEncapsulation {
        /// The first 4 bytes of the buffer.
        header: [u8; 4],
    },
    /// The payload does not decode as the requested type.
    #[error("cannot decode {type_name} from {len} bytes of CDR: {source}")]
    Decode {
        /// Requested Rust type.
        type_name: &'static str,
        /// Length of the buffer (bytes).
        len: usize,
        /// Decoder error.
        source: cdr_encoding::Error,
    },
    /// The value could not be encoded (e.g. a sequence longer than 2^32 elements).
    #[error("cannot encode {type_name} as CDR: {source}")]
    Encode {
        /// Rust type being encoded.
        type_name: &'static str,
        /// Encoder error.
        source: cdr_encoding::Error,
    },
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, MsgError>;

/// A ROS 2 message type: its type name and ros2msg schema text.
pub trait RosMessage:
    Serialize + DeserializeOwned + Clone + std::fmt::Debug + PartialEq + Default + Send + Sync + 'static
{
    /// ROS 2 type name, e.g. `"sensor_msgs/msg/Image"`.
    const TYPE_NAME: &'static str;
    /// Full ros2msg schema text: the type's `.msg` text, then each dependency once (depth first),
    /// each preceded by a line of 80 `=` and `MSG: pkg/Type`.
    const SCHEMA_TEXT: &'static str;
    /// RIHS01 type hash (REP 2011), e.g. `"RIHS01_df66..."` for `std_msgs/msg/String`; written to
    /// rosbag2 `topic_type_hash`.
    const TYPE_HASH: &'static str;

    /// Full ros2msg schema text (see [`RosMessage::SCHEMA_TEXT`]).
    fn schema_text() -> &'static str {
        Self::SCHEMA_TEXT
    }
}

/// CDR encapsulation header for little-endian plain CDR (what ROS 2 and rosbag2 write).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Encodes a message as CDR: the 4-byte encapsulation header `00 01 00 00`, then little-endian CDR
/// with alignment counted from the byte after the header.
pub fn encode_cdr<T: Serialize>(msg: &T) -> Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(256);
    buf.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<T, byteorder::LittleEndian, _>(&mut buf, msg).map_err(|source| {
        MsgError::Encode {
            type_name: std::any::type_name::<T>(),
            source,
        }
    })?;
    Ok(buf)
}

/// Decodes a message from CDR with its 4-byte encapsulation header (little or big endian plain
/// CDR). Malformed bytes give an error, never a panic. Trailing bytes (padding) are ignored.
pub fn decode_cdr<T: DeserializeOwned>(bytes: &[u8]) -> Result<T> {
    if bytes.len() < 4 {
        return Err(MsgError::TooShort { len: bytes.len() });
    }
    let header = [bytes[0], bytes[1], bytes[2], bytes[3]];
    let payload = &bytes[4..];
    let decoded = match (header[0], header[1]) {
        (0x00, 0x01) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(payload),
        (0x00, 0x00) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(payload),
        _ => return Err(MsgError::BadEncapsulation { header }),
    };
    decoded
        .map(|(value, _consumed)| value)
        .map_err(|source| MsgError::Decode {
            type_name: std::any::type_name::<T>(),
            len: bytes.len(),
            source,
        })
}

/// Schema text of a generated type given its ROS 2 type name (`"nav_msgs/msg/Odometry"`).
pub fn schema_text_for(type_name: &str) -> Option<&'static str> {
    ALL_TYPES
        .iter()
        .find(|(name, _)| *name == type_name)
        .map(|(_, text)| *text)
}

/// RIHS01 type hash of a generated type given its ROS 2 type name.
pub fn type_hash_for(type_name: &str) -> Option<&'static str> {
    let mut found = None;
    macro_rules! find {
        ($t:ty) => {
            if <$t as RosMessage>::TYPE_NAME == type_name {
                found = Some(<$t as RosMessage>::TYPE_HASH);
            }
        };
    }
    crate::for_each_message_type!(find);
    found
}
