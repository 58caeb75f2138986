//! Patch region of a cell (DESIGN.md §4): the pixel box that the cell's ground square projects
//! to in the left image when its centre is 1-2 m ahead of base_link, and a selector that keeps
//! the observation nearest 1.5 m.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use crate::camera::PinholeCamera;
use crate::error::{check_param, Result};
use crate::grid::{CellGrid, CellIdx};

/// Parameters of patch extraction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PatchParams {
    /// Minimum distance ahead (m) of the cell centre along base_link x.
    pub min_ahead_m: f64,
    /// Maximum distance ahead (m).
    pub max_ahead_m: f64,
    /// Preferred distance ahead (m): the kept observation is the nearest to it.
    pub target_ahead_m: f64,
    /// Minimum fraction of the projected box that must lie inside the image.
    pub min_inside_frac: f64,
    /// Minimum side of the clipped box (px).
    pub min_side_px: u32,
}

impl Default for PatchParams {
    fn default() -> Self {
        Self {
            min_ahead_m: 1.0,
            max_ahead_m: 2.0,
            target_ahead_m: 1.5,
            min_inside_frac: 0.9,
            min_side_px: 8,
        }
    }
}

impl PatchParams {
    /// Checks every field, naming the offending one.
    pub fn check(&self) -> Result<()> {
        check_param(
            self.min_ahead_m.is_finite() && self.min_ahead_m > 0.0,
            "min_ahead_m",
            self.min_ahead_m,
            "finite and > 0",
        )?;
        check_param(
            self.max_ahead_m.is_finite() && self.max_ahead_m > self.min_ahead_m,
            "max_ahead_m",
            self.max_ahead_m,
            "> min_ahead_m",
        )?;
        check_param(
            self.target_ahead_m >= self.min_ahead_m && self.target_ahead_m <= self.max_ahead_m,
            "target_ahead_m",
            self.target_ahead_m,
            "in [min_ahead_m, max_ahead_m]",
        )?;
        check_param(
            (0.0..=1.0).contains(&self.min_inside_frac),
            "min_inside_frac",
            self.min_inside_frac,
            "in [0, 1]",
        )?;
        Ok(())
    }
}

/// A pixel rectangle `[u_min, u_max) x [v_min, v_max)` in the left image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PixelBox {
    /// First column (px).
    pub u_min: u32,
    /// First row (px).
    pub v_min: u32,
    /// One past the last column (px).
    pub u_max: u32,
    /// One past the last row (px).
    pub v_max: u32,
}

impl PixelBox {
    /// Width (px).
    pub fn width(&self) -> u32 {
        self.u_max - self.u_min
    }
    /// Height (px).
    pub fn height(&self) -> u32 {
        self.v_max - self.v_min
    }
}

/// A cell's patch seen from one robot pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PatchObservation {
    /// The observed cell.
    pub cell: CellIdx,
    /// Clipped pixel box in the left image.
    pub pixel_box: PixelBox,
    /// Distance (m) of the cell centre ahead of base_link.
    pub ahead_m: f64,
}

/// Projects a cell's ground square (at height `ground_z_m` in odom) into the left image and returns
/// its clipped pixel box when the cell centre is between `min_ahead_m` and `max_ahead_m` ahead of
/// base_link and the box is mostly inside the image.
pub fn cell_patch(
    grid: &CellGrid,
    cell: CellIdx,
    ground_z_m: f64,
    odom_from_base: &Isometry3<f64>,
    base_from_optical: &Isometry3<f64>,
    camera: &PinholeCamera,
    params: &PatchParams,
) -> Option<PatchObservation> {
    let c = grid.centre(cell);
    let centre_in_odom = Point3::new(c.x, c.y, ground_z_m);
    let centre_in_base = odom_from_base.inverse_transform_point(&centre_in_odom);
    let ahead_m = centre_in_base.x;
    if !(ahead_m >= params.min_ahead_m && ahead_m <= params.max_ahead_m) {
        return None;
    }
    let optical_from_odom = (odom_from_base * base_from_optical).inverse();
    let (mut u0, mut v0, mut u1, mut v1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for corner in grid.corners(cell) {
        let p = optical_from_odom.transform_point(&Point3::new(corner.x, corner.y, ground_z_m));
        let px = camera.project(&p)?;
        u0 = u0.min(px.x);
        v0 = v0.min(px.y);
        u1 = u1.max(px.x);
        v1 = v1.max(px.y);
    }
    let area = (u1 - u0) * (v1 - v0);
    let w = f64::from(camera.width_px);
    let h = f64::from(camera.height_px);
    let (cu0, cv0, cu1, cv1) = (u0.max(0.0), v0.max(0.0), u1.min(w), v1.min(h));
    if !(cu1 > cu0 && cv1 > cv0 && area > 0.0) {
        return None;
    }
    if (cu1 - cu0) * (cv1 - cv0) < params.min_inside_frac * area {
        return None;
    }
    let pixel_box = PixelBox {
        u_min: cu0.floor() as u32,
        v_min: cv0.floor() as u32,
        u_max: cu1.ceil() as u32,
        v_max: cv1.ceil() as u32,
    };
    if pixel_box.width() < params.min_side_px || pixel_box.height() < params.min_side_px {
        return None;
    }
    Some(PatchObservation {
        cell,
        pixel_box,
        ahead_m,
    })
}

/// Keeps, for one cell, the observation (with its payload, e.g. the image crop) nearest the target distance.
#[derive(Debug, Clone)]
pub struct BestPatch<T> {
    target_ahead_m: f64,
    best: Option<(PatchObservation, T)>,
}

impl<T> BestPatch<T> {
    /// An empty selector aiming at `target_ahead_m` (m).
    pub fn new(target_ahead_m: f64) -> Self {
        Self {
            target_ahead_m,
            best: None,
        }
    }

    /// Offers an observation; keeps it if nearer the target than the current one (ties keep the first).
    /// Returns true when kept.
    pub fn offer(&mut self, obs: PatchObservation, payload: T) -> bool {
        let err = (obs.ahead_m - self.target_ahead_m).abs();
        let better = match &self.best {
            None => true,
            Some((b, _)) => err < (b.ahead_m - self.target_ahead_m).abs(),
        };
        if better {
            self.best = Some((obs, payload));
        }
        better
    }

    /// Would an observation at `ahead_m` be kept? (Lets callers skip cropping when not.)
    pub fn would_keep(&self, ahead_m: f64) -> bool {
        match &self.best {
            None => true,
            Some((b, _)) => {
                (ahead_m - self.target_ahead_m).abs() < (b.ahead_m - self.target_ahead_m).abs()
            }
        }
    }

    /// The kept observation and payload.
    pub fn best(&self) -> Option<&(PatchObservation, T)> {
        self.best.as_ref()
    }

    /// Takes the kept observation and payload out.
    pub fn take(&mut self) -> Option<(PatchObservation, T)> {
        self.best.take()
    }
}

/// base_from_optical for a camera at `position_in_base` (m) looking along base x, pitched down by `pitch_down_rad`.
pub fn base_from_optical_looking_forward(
    position_in_base: nalgebra::Vector3<f64>,
    pitch_down_rad: f64,
) -> Isometry3<f64> {
    use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector3};
    // Optical axes in base for a level camera: z_opt = x_base, x_opt = -y_base, y_opt = -z_base.
    let level = Rotation3::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    let pitch = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch_down_rad);
    Isometry3::from_parts(
        Translation3::from(position_in_base),
        UnitQuaternion::from_rotation_matrix(&(pitch * level)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn setup() -> (CellGrid, PinholeCamera, Isometry3<f64>) {
        let cam = PinholeCamera::new(400.0, 400.0, 320.0, 240.0, 640, 480).unwrap();
        let base_from_optical = base_from_optical_looking_forward(Vector3::new(0.2, 0.0, 1.0), 0.5);
        (CellGrid::default(), cam, base_from_optical)
    }

    #[test]
    fn optical_axes_follow_rep103() {
        let b = base_from_optical_looking_forward(Vector3::zeros(), 0.0);
        assert!((b * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((b * Vector3::x() + Vector3::y()).norm() < 1e-12);
        assert!((b * Vector3::y() + Vector3::z()).norm() < 1e-12);
        let down = base_from_optical_looking_forward(Vector3::zeros(), 0.5) * Vector3::z();
        assert!(down.z < -0.4, "pitched camera looks down: {down:?}");
    }

    #[test]
    fn patch_box_for_cell_ahead_and_none_outside_range() {
        let (grid, cam, base_from_optical) = setup();
        let yaw = 0.4;
        let odom_from_base = Isometry3::from_parts(
            Translation3::new(3.0, -1.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        // Cell 1.5 m straight ahead.
        let ahead = odom_from_base.transform_point(&Point3::new(1.5, 0.0, 0.0));
        let cell = grid.cell_of_point(&ahead).unwrap();
        let obs = cell_patch(
            &grid,
            cell,
            0.0,
            &odom_from_base,
            &base_from_optical,
            &cam,
            &PatchParams::default(),
        )
        .unwrap();
        assert!((obs.ahead_m - 1.5).abs() < 0.3);
        let b = obs.pixel_box;
        assert!(
            b.width() > 40 && b.height() > 20 && b.u_max <= 640 && b.v_max <= 480,
            "{b:?}"
        );
        let cu = f64::from(b.u_min + b.u_max) / 2.0;
        assert!((cu - 320.0).abs() < 60.0, "centre column {cu}");
        // A cell 4 m ahead or behind gives nothing.
        let far = grid
            .cell_of_point(&odom_from_base.transform_point(&Point3::new(4.0, 0.0, 0.0)))
            .unwrap();
        assert!(cell_patch(
            &grid,
            far,
            0.0,
            &odom_from_base,
            &base_from_optical,
            &cam,
            &PatchParams::default()
        )
        .is_none());
        let behind = grid
            .cell_of_point(&odom_from_base.transform_point(&Point3::new(-1.5, 0.0, 0.0)))
            .unwrap();
        assert!(cell_patch(
            &grid,
            behind,
            0.0,
            &odom_from_base,
            &base_from_optical,
            &cam,
            &PatchParams::default()
        )
        .is_none());
    }

    #[test]
    fn best_patch_keeps_nearest_to_target() {
        let obs = |a: f64| PatchObservation {
            cell: CellIdx::new(0, 0),
            pixel_box: PixelBox {
                u_min: 0,
                v_min: 0,
                u_max: 1,
                v_max: 1,
            },
            ahead_m: a,
        };
        let mut b = BestPatch::new(1.5);
        assert!(b.offer(obs(1.9), "a"));
        assert!(b.offer(obs(1.3), "b"));
        assert!(!b.offer(obs(1.75), "c"));
        assert!(b.would_keep(1.45));
        assert!(b.offer(obs(1.45), "d"));
        assert_eq!(b.best().unwrap().1, "d");
        assert!(PatchParams {
            target_ahead_m: 3.0,
            ..Default::default()
        }
        .check()
        .is_err());
        assert!(PatchParams {
            max_ahead_m: 0.5,
            ..Default::default()
        }
        .check()
        .is_err());
    }
}
