//! slipmap-drive: the closed-loop experiment of issue 16. A simulated rover drives to a
//! sequence of goals with an A* planner over the 0.4 m cells (cost = length x (1 + weight x
//! slip), a slope limit) that replans at >= 1 Hz, under a speed limit like Nav2's SpeedFilter
//! on slipmap's speed mask. Three planners on the same world, goals and seed differ only in
//! their slip layer: terrain-blind (none), slipmap (the live pipeline learning from scratch on
//! this drive), oracle (the true slip). [`metrics`] says what they are judged by.
//!
//! ```no_run
//! use std::sync::Arc;
//! use slipmap_drive::{draw_goals, drive, DriveParams, PlanGrid, SlipSource};
//! use slipmap_sim::{SimParams, World};
//! let world = Arc::new(World::load("config/worlds/park.yaml")?);
//! let params = DriveParams::default();
//! let grid = PlanGrid::of_world(&world);
//! let start = world.config.rover.waypoints_m[0];
//! let goals = draw_goals(&grid, &params.planner, start, 3, 15.0, 1)?;
//! let sim = SimParams::from_world(&world, 400.0);
//! let run = drive(world, sim, 1, &goals, SlipSource::Truth, &params, None)?;
//! println!("slip integral {:.0} %m", run.metrics.slip_integral_pct_m);
//! # Ok::<(), slipmap_drive::DriveError>(())
//! ```

pub mod costs;
pub mod error;
pub mod goals;
pub mod grid;
pub mod metrics;
pub mod planner;
pub mod run;

pub use error::{DriveError, Result};
pub use goals::draw_goals;
pub use grid::{PlanGrid, SlipLayer};
pub use metrics::{gap_closed_pct, DriveMetrics};
pub use planner::{plan, Plan, PlannerParams};
pub use run::{drive, DriveParams, DriveRun, SlipSource};
