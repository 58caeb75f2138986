//! The online slip-learning pipeline of slipmap, independent of DDS (DESIGN.md sections 2-5):
//! message sync, the rolling 0.4 m cell map in `odom`, slip samples, the background trainer,
//! prediction, the costmap outputs and persistence.
//!
//! The ROS 2 node and `slipmap replay` both feed a [`Pipeline`] with decoded messages in stamp
//! order ([`Input`]) and publish what it returns ([`Output`]), so replay is the node without DDS.

pub mod calibration;
pub mod compressed;
pub mod error;
mod frames;
pub mod input;
mod lookahead;
mod noise;
pub mod output;
pub mod params;
mod patches;
pub mod persist;
pub mod pipeline;
mod prediction;
pub mod raster;
pub mod refit;
pub mod sample;
mod state;
pub mod sync;
mod terrain;
mod tf;
pub mod trainer;
mod training;
pub mod training_set;
mod traversal;
pub mod view_noise;

pub use error::{PipelineError, Result};
pub use input::{DropReason, Input};
pub use output::{Output, OutputMsg};
pub use params::Params;
pub use pipeline::{em_params, train_dataset, Pipeline, Status};
pub use sample::Sample;
