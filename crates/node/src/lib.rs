//! slipmap-node: the ROS 2 node on ros2-client (no ROS install needed): the ROS 2 command line,
//! parameters, topics with REP-2003 QoS, services, diagnostics and rosout, driving the same
//! `slipmap_pipeline::Pipeline` as `slipmap replay`; plus the live mock publisher used by
//! `slipmap sim --publish` and `slipmap play`.

pub mod anymsg;
pub mod bench;
pub mod dds;
pub mod error;
pub mod params_file;
pub mod play;
pub mod ros_args;
pub mod rss;

pub use error::{NodeError, Result};
