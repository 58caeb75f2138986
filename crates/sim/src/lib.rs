//! slipmap-sim: a LAGR-like simulated world and rover for slipmap.
//!
//! A world (`config/worlds/*.yaml`, see [`config::WorldConfig`]) is a textured heightmap with
//! terrain patches, each with a MER-like slip-vs-slope curve. A differential-drive rover follows
//! a waypoint path; its true motion is the commanded motion reduced by the terrain's slip at the
//! current longitudinal slope. [`Simulator`] yields the sensor topics of DESIGN.md section 3
//! (rectified stereo rendered by ray casting, IMU, wheel odometry, visual odometry, tf, clock)
//! plus ground truth on `/sim/truth/*`, in stamp order, deterministically for a seed.
//! [`randomize::randomize_world`] draws a whole world and robot from a seed (held-out worlds:
//! seeds 0-999 use the tuning photos, 1000+ the held-out ones).
//!
//! ```no_run
//! use std::sync::Arc;
//! use slipmap_sim::{SimParams, Simulator, World};
//! let world = Arc::new(World::load("config/worlds/tiny.yaml")?);
//! let params = SimParams::from_world(&world, 5.0);
//! let mut sim = Simulator::new(world, params, 1)?;
//! while let Some(msg) = sim.next_message() {
//!     println!("{} {} {}", msg.stamp_ns, msg.topic, msg.payload.type_name());
//! }
//! # Ok::<(), slipmap_sim::SimError>(())
//! ```

pub mod bag;
pub mod config;
pub mod error;
pub mod randomize;
pub mod render;
pub mod rover;
pub mod sim;
pub mod terrain;
pub mod texture;
pub mod topics;
pub mod world;

pub use config::{Encoding, OdomFrameConfig, SensorsConfig, SlipCurve, WorldConfig};
pub use error::{Result, SimError};
pub use randomize::{randomize_world, PhotoSet};
pub use render::{Intrinsics, RenderedImage, Renderer};
pub use rover::RoverState;
pub use sim::{ChannelInfo, Payload, SimMessage, SimParams, Simulator};
pub use world::{TruthGrid, World, CELL_M};
