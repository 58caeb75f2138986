//! The pipeline's training sample (DESIGN.md section 4): one traversed cell's appearance, slope
//! and measured slip. The pipeline keeps and trains on these; they become
//! `slipmap_msgs/SlipSample` messages only at the edges ([`crate::output::sample_msg`] for the
//! samples topic and the sample log, [`crate::persist::SampleLog::open`] when the log is read back).

use nalgebra::Point2;
use slipmap_geometry::grid::CellIdx;

/// One training sample: a cell's appearance (seen ahead) paired with the slip measured while
/// base_link was inside it, at the cell's slope along the traverse heading.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Sample number (0, 1, ... over the sample log, reloaded samples first).
    pub id: u64,
    /// Stamp at which the sample was made (ns): the VO message that closed the traverse.
    pub stamp_ns: i64,
    /// The traversed cell.
    pub cell: CellIdx,
    /// Centre of the cell in odom (m).
    pub cell_centre_m: Point2<f64>,
    /// Side of the cell (m).
    pub cell_m: f64,
    /// Appearance feature kind (`rg` or `texton`).
    pub feature_kind: String,
    /// Appearance features of the cell's best patch.
    pub features: Vec<f64>,
    /// Slope along the traverse heading (deg, uphill positive).
    pub slope_deg: f64,
    /// Slope across the traverse heading (deg, positive when the ground rises to the left).
    pub lateral_slope_deg: f64,
    /// Measured slip over the traverse (%).
    pub slip_pct: f64,
    /// Standard deviation of the instantaneous (per VO message) slips inside the cell (%).
    pub slip_std_pct: f64,
    /// Slip measurements (accepted odometry intervals) inside the cell.
    pub n_slip_measurements: u32,
    /// Stamp of the image the patch came from (ns).
    pub observed_stamp_ns: i64,
    /// Distance ahead of base_link at which the patch was seen (m, the patch's `ahead_m`).
    pub patch_range_m: f64,
    /// Stamp at which base_link entered the cell (ns).
    pub traverse_start_ns: i64,
    /// Stamp at which base_link left the cell (ns).
    pub traverse_end_ns: i64,
}
