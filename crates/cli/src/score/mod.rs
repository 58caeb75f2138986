//! Costmap scoring against the simulator's ground truth: pure math on domain types (no MCAP, no
//! messages; `cmd::score` reads the bags and builds these types).
//!
//! The definitions are [`DEFINITIONS`] (what `slipmap score --help` prints).

pub mod breakdown;
pub mod cells;
pub mod grid;
pub mod interval;
pub mod metrics;
pub mod register;
pub mod report;
pub mod scorer;
pub mod supervised;
pub mod truth;
pub mod view;
pub mod wedge;

#[cfg(test)]
mod tests;

pub use report::CostmapScore;
pub use scorer::{CostmapFrame, Scorer};
pub use truth::{Curve, PoseTrack, Truth, TruthCurves, TruthGrid};
pub use view::CameraView;
pub use wedge::Wedge;

/// Farthest a true pose may be from a costmap or image stamp (ns).
pub const MAX_POSE_GAP_NS: i64 = 500_000_000;

/// Farthest horizontal range (m) at which a cell counts as seen (the pipeline's `max_range_m`).
pub const VIEW_MAX_RANGE_M: f64 = 6.0;

/// What is scored and how (the long help of `slipmap score`).
pub const DEFINITIONS: &str = "\
Scores the predicted-slip costmaps of a replay against the simulator's ground truth.

OUTPUTS is the outputs.mcap that `slipmap replay BAG --out DIR` writes (DIR is accepted too);
BAG is the simulator bag with /sim/truth/pose, /sim/truth/curves and /sim/truth/grid.
`slipmap replay` runs the same scorer and writes the result to report.json under `costmap`.

Definitions:
- Prediction: the /slipmap/costmap occupancy value (slip %, 0..100) of every known cell (not -1),
  what Nav2 reads: the pipeline writes the mixture-of-experts slip mean there (the grid map's
  slip_mean_pct, rounded and clamped to 0..100).
- True slip of a cell: the noise-free curve (/sim/truth/curves, linear in slope, end values
  beyond its range), clamped to the costmap's 0..100 % (a downhill negative slip costs
  nothing; the terrain-blind baseline is clamped the same way), of the cell's truth-grid
  terrain_class, at the true slope along the rover's
  true heading h at the costmap stamp (nearest /sim/truth/pose, at most 0.5 s away):
  atan(dzdx cos h + dzdy sin h) in degrees, uphill positive. The truth grid may be rotated (yaw)
  and offset: dzdx/dzdy are along the grid's axes and are turned into odom.
- Error = predicted - true (points): MAE, bias (mean) and RMSE over all known cells of all
  costmaps, and over the cells AHEAD: centre 1-6 m (horizontal) from the true base_link and
  within +-45 deg of the true heading.
- Coverage ahead = known cells ahead / cells ahead that have been in view, summed over the
  costmaps (cells: odom floor(x/cell_m), floor(y/cell_m)). A cell has been in view when, at
  some left-image stamp up to the costmap's, its centre at its truth elevation, projected with
  K of the left camera_info, base_link -> left optical frame of /tf_static and the true pose
  nearest the image stamp, fell inside the image (0 <= u < width, 0 <= v < height) at most 6 m
  (horizontal) from base_link. Known cells ahead never in view are counted
  (`ahead.known_cells_never_seen`). Seen cells ahead left unknown are counted by what the grid
  map of the same stamp says (`ahead.unknown_seen`, and by 1 m range band): no slope, a slope
  but no predicted slip, a predicted slip the costmap masks, or no grid map.
- Per terrain class (truth): MAE, bias, cells and coverage ahead.
- Baselines on the same known cells: terrain-blind (mean over terrains of the curves at the
  true slope) and constant 0.
- Slip interval ahead (`interval`): for each known cell ahead with the grid map's
  slip_lo_pct..slip_hi_pct, the probability that the slip the rover would measure there falls
  inside: the fraction of the run's samples whose residual (measured slip minus their
  terrain's unclamped true curve at the true slope along the true heading when the sample was
  made) added to the cell's unclamped true curve value lands in the interval (the world's slip
  noise, outlier events and VO error at their real rates). Mean over cells (`coverage_pct`),
  mean width (`mean_width_pct`), per true terrain.
Costmaps outside the true pose range, NaN predictions and cells outside the truth grid are
skipped and counted (`costmaps`, `cells_skipped` in the JSON).";
