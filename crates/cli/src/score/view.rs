//! Which odom cells have been in the left camera's view: a cell is seen at an image when its
//! centre, at its truth elevation, projects inside the image (the true pose at the image stamp,
//! base_link -> left optical frame from /tf_static, K of the left camera_info) and lies at most
//! `max_range_m` (horizontal) from base_link. Inside the image is `PinholeCamera::contains`
//! (0 <= u < width, 0 <= v < height), the pipeline's own test.

use std::collections::HashSet;

use nalgebra::{Isometry3, Point3};
use slipmap_geometry::camera::PinholeCamera;

use super::truth::TruthGrid;

/// The left camera on the rover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    /// Intrinsics and image size.
    pub camera: PinholeCamera,
    /// Pose of the left optical frame in base_link.
    pub base_from_optical: Isometry3<f64>,
    /// Farthest horizontal distance (m) from base_link at which a cell counts as seen.
    pub max_range_m: f64,
}

/// The set of odom cells seen so far.
#[derive(Debug, Clone)]
pub struct SeenCells {
    cell_m: f64,
    seen: HashSet<(i32, i32)>,
}

impl SeenCells {
    /// An empty set of cells of side `cell_m`.
    pub fn new(cell_m: f64) -> Self {
        Self {
            cell_m,
            seen: HashSet::new(),
        }
    }

    /// Odom cell index of a point.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> (i32, i32) {
        (
            (x_m / self.cell_m).floor() as i32,
            (y_m / self.cell_m).floor() as i32,
        )
    }

    /// True when the cell has been seen.
    pub fn contains(&self, idx: (i32, i32)) -> bool {
        self.seen.contains(&idx)
    }

    /// Number of cells seen.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.seen.len()
    }

    /// Marks every cell in view of one image taken at pose `odom_from_base`; returns how many
    /// cells were in view (seen before or not).
    pub fn observe(
        &mut self,
        view: &CameraView,
        odom_from_base: &Isometry3<f64>,
        grid: &TruthGrid,
    ) -> usize {
        let optical_from_odom = (odom_from_base * view.base_from_optical).inverse();
        let (bx, by) = (odom_from_base.translation.x, odom_from_base.translation.y);
        let r = view.max_range_m;
        let c = self.cell_m;
        let lo = |v: f64| ((v - r) / c).floor() as i32;
        let hi = |v: f64| ((v + r) / c).floor() as i32;
        let mut n = 0;
        for iy in lo(by)..=hi(by) {
            for ix in lo(bx)..=hi(bx) {
                let (x, y) = ((f64::from(ix) + 0.5) * c, (f64::from(iy) + 0.5) * c);
                if (x - bx).hypot(y - by) > r {
                    continue;
                }
                let Some(z) = grid.elevation_at(x, y) else {
                    continue;
                };
                let p = optical_from_odom * Point3::new(x, y, z);
                if view
                    .camera
                    .project(&p)
                    .is_some_and(|px| view.camera.contains(&px))
                {
                    self.seen.insert((ix, iy));
                    n += 1;
                }
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::grid::GridFrame;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// base_link -> optical for a camera `h` m up looking straight ahead (no pitch): optical z
    /// = base x, optical x = -base y, optical y = -base z.
    pub(crate) fn forward_camera(h: f64) -> Isometry3<f64> {
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]);
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, h),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    fn flat_grid() -> TruthGrid {
        let frame = GridFrame::new(0.0, 0.0, 0.0, 0.4, 60, 60).unwrap();
        let n = frame.n_cells();
        TruthGrid::new(
            frame,
            0.0,
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
        )
        .unwrap()
    }

    #[test]
    fn cells_in_the_frustum_and_range_are_seen() {
        // 90 deg horizontal FOV: fx = cx = 50 for a 100 px wide image; 100 px high, fy = 50.
        let camera = PinholeCamera::new(50.0, 50.0, 50.0, 50.0, 100, 100).unwrap();
        let view = CameraView {
            camera,
            base_from_optical: forward_camera(1.0),
            max_range_m: 6.0,
        };
        let mut seen = SeenCells::new(0.4);
        let base = Isometry3::translation(0.2, 0.2, 0.0);
        let n = seen.observe(&view, &base, &flat_grid());
        assert_eq!(n, seen.len());
        // Ground 1 m below a level camera with a 45 deg half-angle is visible from 1 m ahead.
        assert!(seen.contains(seen.cell_of(3.0, 0.2)));
        assert!(seen.contains(seen.cell_of(5.8, 0.2)));
        assert!(
            !seen.contains(seen.cell_of(0.6, 0.2)),
            "too close: below the image"
        );
        assert!(!seen.contains(seen.cell_of(6.6, 0.2)), "beyond 6 m");
        assert!(!seen.contains(seen.cell_of(-3.0, 0.2)), "behind");
        assert!(
            seen.contains(seen.cell_of(3.0, 2.6)),
            "inside the 45 deg half-angle"
        );
        assert!(
            !seen.contains(seen.cell_of(3.0, 3.8)),
            "outside the horizontal FOV"
        );
        // Turning the rover 180 deg sees behind.
        let back = Isometry3::from_parts(
            Translation3::new(0.2, 0.2, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI),
        );
        seen.observe(&view, &back, &flat_grid());
        assert!(seen.contains(seen.cell_of(-3.0, 0.2)));
    }
}
