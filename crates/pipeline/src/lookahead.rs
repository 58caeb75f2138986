//! Look-ahead appearance: ground-rectified features of every cell in view within `max_range_m`.
//!
//! The paper takes a cell's patch 1-2 m ahead, a second before the wheels reach it; a planner
//! needs the slip of every cell it may drive to. Here every cell with a plane fit is rectified
//! through that plane and the camera model (slipmap-geometry `rectify`) into a lattice whose
//! boxes, with the pixel's own blur, smooth the ground as one pixel at `max_range_m` does, so
//! its ground features
//! (slipmap-vision `ground`) are comparable at 1 m and at 6 m. A cell keeps the view nearest
//! `patch_best_range_m` so far and is refreshed as the robot approaches; the training sample still
//! takes the patch nearest `patch_best_range_m` within `patch_min_range_m..patch_max_range_m`
//! (the paper's rule), which is the same computation at that range.

use slipmap_geometry::grid::CellGrid;
use slipmap_geometry::rectify::{
    cell_range, rectify_cell, reference_footprint, CellRange, Lattice, RectifiedCell, RectifyParams,
};
use slipmap_geometry::slope::PlaneFit;
use slipmap_geometry::CellIdx;
use slipmap_vision::ground::{GroundPatch, IntegralImage, GROUND_N_SIDE};
use slipmap_vision::{Featurizer, PatchRef};

use crate::input::Picture;
use crate::state::FramePose;

/// A view is replaced when the new one is nearer `patch_best_range_m` by at least this (m).
pub(crate) const VIEW_REFRESH_M: f64 = 0.25;
/// Nearest range (m) at which a cell is rectified (closer cells are under the camera's blind zone).
const MIN_VIEW_RANGE_M: f64 = 0.5;

/// The best look-ahead view of a cell so far.
#[derive(Debug, Clone, PartialEq)]
pub struct CellView {
    /// Ground features of the rectified cell.
    pub features: Vec<f64>,
    /// Horizontal range (m) from base_link when seen.
    pub range_m: f64,
    /// Distance ahead of base_link (m) when seen.
    pub ahead_m: f64,
    /// Stamp of the image (ns).
    pub observed_stamp_ns: i64,
}

/// Per-frame rectification context: the frame's integral image (built on first use) and the
/// reference footprint of its camera.
pub(crate) struct ViewFrame<'a> {
    picture: &'a Picture,
    integral: Option<IntegralImage>,
    lattice: Lattice,
    pose: &'a FramePose,
    /// Cells rectified in this frame.
    pub n_rectified: u64,
}

impl<'a> ViewFrame<'a> {
    /// A context for one frame; `None` when the camera does not see the ground at `max_range_m`
    /// straight ahead (pointing at the sky, say).
    pub fn new(picture: &'a Picture, pose: &'a FramePose, max_range_m: f64) -> Option<Self> {
        let footprint = reference_footprint(&pose.camera, &pose.base_from_optical, max_range_m)
            .or_else(|| {
                // a camera pitched so far down that max_range_m is out of view: the farthest
                // range it sees straight ahead
                (1..=8).rev().find_map(|k| {
                    reference_footprint(
                        &pose.camera,
                        &pose.base_from_optical,
                        max_range_m * f64::from(k) / 9.0,
                    )
                })
            })?;
        Some(Self {
            picture,
            integral: None,
            lattice: Lattice {
                params: RectifyParams {
                    n_side: GROUND_N_SIDE,
                    ref_range_m: max_range_m,
                    min_range_m: MIN_VIEW_RANGE_M,
                    max_range_m,
                    min_inside_frac: 0.9,
                },
                footprint,
            },
            pose,
            n_rectified: 0,
        })
    }

    /// The lattice of `cell` on `plane` in this frame, without touching pixels.
    pub fn rectify(
        &self,
        grid: &CellGrid,
        cell: CellIdx,
        plane: &PlaneFit,
    ) -> Option<RectifiedCell> {
        rectify_cell(
            grid,
            cell,
            plane,
            &self.pose.odom_from_level_base,
            &self.pose.base_from_optical,
            &self.pose.camera,
            &self.lattice,
        )
    }

    /// Where `cell` on `plane` lies from base_link in this frame (as [`Self::rectify`] would give
    /// it), without building the lattice.
    pub fn range(&self, grid: &CellGrid, cell: CellIdx, plane: &PlaneFit) -> Option<CellRange> {
        cell_range(
            grid,
            cell,
            plane,
            &self.pose.odom_from_level_base,
            &self.lattice.params,
        )
    }

    /// Ground features of a rectified cell (`Err` when the featurizer or the lattice fails).
    pub fn features(
        &mut self,
        r: &RectifiedCell,
        featurizer: &Featurizer,
    ) -> Result<Vec<f64>, slipmap_vision::VisionError> {
        if self.integral.is_none() {
            self.integral = Some(IntegralImage::new(picture_ref(self.picture))?);
        }
        let ii = self
            .integral
            .as_ref()
            .ok_or(slipmap_vision::VisionError::EmptyTraining {
                what: "integral image",
            })?;
        self.n_rectified += 1;
        let patch = GroundPatch::from_boxes(ii, r.n_side, &r.boxes)?;
        let f = featurizer.transform_ground(&patch)?;
        if f.iter().all(|v| v.is_finite()) {
            Ok(f)
        } else {
            Err(slipmap_vision::VisionError::NonFinite { index: 0 })
        }
    }

    /// Stamp of the frame (ns).
    pub fn stamp_ns(&self) -> i64 {
        self.pose.stamp_ns
    }
}

/// True when a view at `range_m` should replace `old` (nearer `best_m` by [`VIEW_REFRESH_M`]).
pub(crate) fn improves(old: Option<&CellView>, range_m: f64, best_m: f64) -> bool {
    old.is_none_or(|o| (range_m - best_m).abs() + VIEW_REFRESH_M <= (o.range_m - best_m).abs())
}

/// A borrowed vision patch of a picture.
pub fn picture_ref(p: &Picture) -> PatchRef<'_> {
    match p {
        Picture::Rgb(i) => PatchRef::Rgb(i),
        Picture::Gray(i) => PatchRef::Gray(i),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(range_m: f64) -> CellView {
        CellView {
            features: vec![0.0],
            range_m,
            ahead_m: range_m,
            observed_stamp_ns: 0,
        }
    }

    #[test]
    fn views_refresh_as_the_robot_approaches() {
        assert!(improves(None, 5.9, 1.5));
        assert!(improves(Some(&view(5.9)), 5.6, 1.5));
        assert!(!improves(Some(&view(5.9)), 5.8, 1.5));
        assert!(!improves(Some(&view(1.5)), 1.2, 1.5));
        assert!(improves(Some(&view(0.9)), 1.3, 1.5));
    }
}
