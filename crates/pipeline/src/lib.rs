//! The online slip-learning pipeline of slipmap, independent of DDS (DESIGN.md sections 2-5):
//! message sync, the rolling 0.4 m cell map in `odom`, slip samples, the background trainer,
//! prediction, the costmap outputs and persistence.
//!
//! The ROS 2 node and `slipmap replay` both feed a [`Pipeline`] with decoded messages in stamp
//! order ([`Input`]) and publish what it returns ([`Output`]), so replay is the node without DDS.

pub mod error;
pub mod input;
pub mod output;
pub mod params;
pub mod persist;
pub mod pipeline;
pub mod raster;
pub mod sync;
pub mod trainer;

pub use error::{PipelineError, Result};
pub use input::{DropReason, Input};
pub use output::{Output, OutputMsg};
pub use params::Params;
pub use pipeline::{em_params, Pipeline, Status};
