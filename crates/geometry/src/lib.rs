//! slipmap-geometry: stereo disparity, reprojection, the 0.4 m cell grid, slope with gravity
//! levelling, differential-drive kinematics, slip measurement and patch regions (DESIGN.md §4).
//!
//! Pure: nalgebra, rayon, image and serde only; no ROS types, no file IO, no wall clock (stamps
//! are `stamp_ns: i64` arguments). Frames follow REP-103/105 and are named `a_from_b`.

pub mod camera;
pub mod error;
pub mod grid;
pub mod kinematics;
pub mod patch;
pub mod rectify;
pub mod slip;
pub mod slope;
pub mod stereo;

pub use camera::{transform_points, PinholeCamera, StereoCalib, StereoRig};
pub use error::{GeometryError, Result};
pub use grid::{CellGrid, CellIdx, CellMap, DEFAULT_CELL_M};
pub use kinematics::DiffDrive;
pub use patch::{cell_patch, BestPatch, PatchObservation, PatchParams, PixelBox};
pub use rectify::{
    rectify_cell, reference_footprint, GroundFootprint, Lattice, RectifiedCell, RectifyParams,
};
pub use slip::{slip_pct, CellSlip, DropCounts, SlipMeter, SlipParams};
pub use slope::{
    fit_plane_robust, level_from_body, CellPoints, CellSlope, PlaneFit, PlaneFitParams,
};
pub use stereo::{gray_from_bytes, DisparityMap, PixelEncoding, SgmMatcher, SgmParams};
