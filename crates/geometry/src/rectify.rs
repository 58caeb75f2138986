//! Ground-plane rectification of a cell for look-ahead appearance.
//!
//! A cell's 0.4 m square, on its fitted plane, is sampled on an `n x n` lattice aligned with the
//! viewing direction (rows run away from the camera, columns across). Each lattice sample is the
//! image box that a ground footprint projects to; the footprint is the larger of the lattice
//! spacing and the ground footprint of one pixel at a fixed reference range
//! ([`reference_footprint`]). A cell seen at 1.5 m and at 6 m is therefore averaged over the same
//! ground area and yields the same band-limited samples: one featurizer serves every range.
//! The boxes are plain pixel rectangles (`[u0, v0, u1, v1]`, fractional) so that an image crate
//! can average them with an integral image; this module never touches pixels.

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::PinholeCamera;
use crate::error::{check_param, Result};
use crate::grid::{CellGrid, CellIdx};
use crate::slope::PlaneFit;

/// Parameters of ground-plane rectification.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RectifyParams {
    /// Lattice samples per side of the cell (the rectified patch is `n_side x n_side`).
    pub n_side: usize,
    /// Range (m, horizontal) whose pixel footprint every sample is averaged over at least.
    pub ref_range_m: f64,
    /// Nearest horizontal range (m) from base_link at which a cell is rectified.
    pub min_range_m: f64,
    /// Farthest horizontal range (m) from base_link at which a cell is rectified.
    pub max_range_m: f64,
    /// Least fraction of lattice samples whose box lies inside the image.
    pub min_inside_frac: f64,
}

impl Default for RectifyParams {
    fn default() -> Self {
        Self {
            n_side: 32,
            ref_range_m: 6.0,
            min_range_m: 0.8,
            max_range_m: 6.0,
            min_inside_frac: 0.9,
        }
    }
}

impl RectifyParams {
    /// Checks every field, naming the offending one.
    pub fn check(&self) -> Result<()> {
        check_param(
            (4..=64).contains(&self.n_side),
            "n_side",
            self.n_side as f64,
            "in 4..=64",
        )?;
        check_param(
            self.ref_range_m.is_finite() && self.ref_range_m > 0.0,
            "ref_range_m",
            self.ref_range_m,
            "finite and > 0",
        )?;
        check_param(
            self.min_range_m.is_finite() && self.min_range_m >= 0.0,
            "min_range_m",
            self.min_range_m,
            "finite and >= 0",
        )?;
        check_param(
            self.max_range_m.is_finite() && self.max_range_m > self.min_range_m,
            "max_range_m",
            self.max_range_m,
            "> min_range_m",
        )?;
        check_param(
            (0.0..=1.0).contains(&self.min_inside_frac),
            "min_inside_frac",
            self.min_inside_frac,
            "in [0, 1]",
        )
    }
}

/// Ground footprint (m) of one image pixel straight ahead at the reference range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroundFootprint {
    /// Across the viewing direction (m).
    pub lateral_m: f64,
    /// Along the viewing direction (m): longer than lateral because the ground is seen obliquely.
    pub longitudinal_m: f64,
}

/// The footprint of one pixel on flat ground `ref_range_m` straight ahead of base_link (whose
/// origin is on the ground, REP-103), for a camera mounted at `base_from_optical`. `None` when
/// that ground point is not in front of the camera or not in the image.
pub fn reference_footprint(
    camera: &PinholeCamera,
    base_from_optical: &Isometry3<f64>,
    ref_range_m: f64,
) -> Option<GroundFootprint> {
    let optical_from_base = base_from_optical.inverse();
    let cam = base_from_optical.translation.vector;
    // Straight ahead of the camera's own position, so a camera mounted off-centre still looks at it.
    let p = Point3::new(cam.x + ref_range_m, cam.y, 0.0);
    let px = |q: Point3<f64>| camera.project(&optical_from_base.transform_point(&q));
    let c = px(p)?;
    if !camera.contains(&c) {
        return None;
    }
    let step = 0.01;
    let lon = px(p + Vector3::new(step, 0.0, 0.0))?;
    let lat = px(p + Vector3::new(0.0, step, 0.0))?;
    let lon_px_per_m = (lon - c).norm() / step;
    let lat_px_per_m = (lat - c).norm() / step;
    (lon_px_per_m > 1e-9 && lat_px_per_m > 1e-9).then(|| GroundFootprint {
        lateral_m: 1.0 / lat_px_per_m,
        longitudinal_m: 1.0 / lon_px_per_m,
    })
}

/// How cells are rectified: the lattice parameters and the ground footprint every sample is
/// averaged over.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lattice {
    /// Lattice size and ranges.
    pub params: RectifyParams,
    /// Reference ground footprint (usually [`reference_footprint`] at `ref_range_m`): every
    /// sample is smoothed as one pixel of this footprint, box and pixel together.
    pub footprint: GroundFootprint,
}

/// The lattice boxes of one rectified cell.
#[derive(Debug, Clone, PartialEq)]
pub struct RectifiedCell {
    /// The cell.
    pub cell: CellIdx,
    /// Lattice samples per side.
    pub n_side: usize,
    /// Image box `[u0, v0, u1, v1]` (px, fractional) of each sample, row-major (row 0 nearest the
    /// camera, column 0 on its left); `None` where the box leaves the image.
    pub boxes: Vec<Option<[f32; 4]>>,
    /// Horizontal distance (m) from base_link to the cell centre.
    pub range_m: f64,
    /// Distance (m) of the cell centre ahead of base_link (along its x axis).
    pub ahead_m: f64,
}

impl RectifiedCell {
    /// Fraction of lattice samples inside the image.
    pub fn inside_frac(&self) -> f64 {
        let n = self.boxes.iter().filter(|b| b.is_some()).count();
        n as f64 / self.boxes.len().max(1) as f64
    }
}

/// Box length (lattice steps) along one lattice axis, for a reference footprint of `k_ref`
/// steps where one step spans `px_per_step` image pixels. A pixel already averages the ground
/// over its own footprint, so a sample's total smoothing is its box plus the pixel: as variances
/// of box filters, `box^2 + pixel^2`. The box is sized so that the total is the same at every
/// range, the one of a one-pixel box at the reference range (`2 k_ref^2`): about 1.4 `k_ref` near
/// the camera, `k_ref` at the reference range; at least one lattice step (also when a step
/// spans no pixel: the pixel is then infinitely long in steps).
fn box_steps(k_ref: f64, px_per_step: f64) -> f64 {
    let pixel_steps = px_per_step.recip();
    (2.0 * k_ref * k_ref - pixel_steps * pixel_steps)
        .max(0.0)
        .sqrt()
        .max(1.0)
}

/// Rectifies `cell` on its fitted `plane` (levelled odom) as seen by the left camera with
/// `odom_from_level_base` and `base_from_optical`; every sample is averaged over a box that,
/// with the pixel's own footprint, smooths the ground as a one-pixel box at the lattice's
/// reference footprint does (box and pixel blur as box-filter variances that add). `None`
/// when the cell centre is outside `[min_range_m, max_range_m]`, behind the camera, or too
/// little of it is in the image.
pub fn rectify_cell(
    grid: &CellGrid,
    cell: CellIdx,
    plane: &PlaneFit,
    odom_from_level_base: &Isometry3<f64>,
    base_from_optical: &Isometry3<f64>,
    camera: &PinholeCamera,
    lattice: &Lattice,
) -> Option<RectifiedCell> {
    let (footprint, params) = (&lattice.footprint, &lattice.params);
    let CellRange { range_m, ahead_m } =
        cell_range(grid, cell, plane, odom_from_level_base, params)?;
    let c = grid.centre(cell);
    let g = plane.gradient();
    let z_at = |x: f64, y: f64| plane_z_m(plane, &g, x, y);
    let odom_from_optical = odom_from_level_base * base_from_optical;
    let cam = odom_from_optical.translation.vector;
    // Viewing direction on the odom plane: from the camera to the cell centre.
    let view = Point2::new(c.x - cam.x, c.y - cam.y);
    let norm = view.coords.norm();
    if norm < 1e-6 {
        return None;
    }
    let fwd = view.coords / norm;
    let left = nalgebra::Vector2::new(-fwd.y, fwd.x);
    let optical_from_odom = odom_from_optical.inverse();
    let (w, h) = (f64::from(camera.width_px), f64::from(camera.height_px));
    // The samples pair up symmetrically about the centre, and the points of the plane that
    // project into the image form a convex set (half-planes of the plane): when the centre is
    // outside it, at most half of the samples are inside, too few for `min_inside_frac` > 0.5.
    if params.min_inside_frac > 0.5 {
        let centre = Point3::new(c.x, c.y, z_at(c.x, c.y));
        let in_view = camera
            .project(&optical_from_odom.transform_point(&centre))
            .is_some_and(|p| p.x >= 0.0 && p.x <= w && p.y >= 0.0 && p.y <= h);
        if !in_view {
            return None;
        }
    }
    let n = params.n_side;
    let s = grid.cell_m() / n as f64;
    // Footprint in lattice steps along each axis.
    let k_lat = footprint.lateral_m / s;
    let k_lon = footprint.longitudinal_m / s;
    // Sample centres: row 0 nearest the camera, column 0 on the camera's left.
    let mut centres: Vec<Option<Point2<f64>>> = Vec::with_capacity(n * n);
    for row in 0..n {
        let a = (row as f64 + 0.5) * s - 0.5 * grid.cell_m();
        for col in 0..n {
            let b = 0.5 * grid.cell_m() - (col as f64 + 0.5) * s;
            let p = c.coords + fwd * a + left * b;
            let q = Point3::new(p.x, p.y, z_at(p.x, p.y));
            centres.push(camera.project(&optical_from_odom.transform_point(&q)));
        }
    }
    // Image step of one lattice step along an axis, by central (or one-sided) differences.
    let step = |row: usize, col: usize, along_rows: bool| -> Option<nalgebra::Vector2<f64>> {
        let at = |r: usize, c: usize| centres[r * n + c];
        let (lo, hi, span) = if along_rows {
            let (r0, r1) = (row.saturating_sub(1), (row + 1).min(n - 1));
            (at(r0, col)?, at(r1, col)?, (r1 - r0) as f64)
        } else {
            let (c0, c1) = (col.saturating_sub(1), (col + 1).min(n - 1));
            (at(row, c0)?, at(row, c1)?, (c1 - c0) as f64)
        };
        Some((hi - lo) / span)
    };
    let mut boxes = Vec::with_capacity(n * n);
    for row in 0..n {
        for col in 0..n {
            let bx = (|| {
                let p = centres[row * n + col]?;
                let (s_lon, s_lat) = (step(row, col, true)?, step(row, col, false)?);
                let d_lon = s_lon * box_steps(k_lon, s_lon.norm());
                let d_lat = s_lat * box_steps(k_lat, s_lat.norm());
                // half extents of the footprint parallelogram's bounding box, at least 1/2 px
                let hu = (0.5 * (d_lon.x.abs() + d_lat.x.abs())).max(0.5);
                let hv = (0.5 * (d_lon.y.abs() + d_lat.y.abs())).max(0.5);
                let b = [p.x - hu, p.y - hv, p.x + hu, p.y + hv];
                (b[0] >= 0.0 && b[1] >= 0.0 && b[2] <= w && b[3] <= h).then(|| b.map(|v| v as f32))
            })();
            boxes.push(bx);
        }
    }
    let r = RectifiedCell {
        cell,
        n_side: n,
        boxes,
        range_m,
        ahead_m,
    };
    (r.inside_frac() >= params.min_inside_frac).then_some(r)
}

/// Where a cell's centre (on its fitted plane) lies from base_link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellRange {
    /// Horizontal distance (m) from base_link to the cell centre.
    pub range_m: f64,
    /// Distance (m) of the cell centre ahead of base_link (along its x axis).
    pub ahead_m: f64,
}

/// The range and distance ahead that [`rectify_cell`] would give `cell`, without building its
/// lattice: `None` when the centre is not finite or outside `[min_range_m, max_range_m]`. Lets a
/// caller skip the lattice of a cell it would not use.
pub fn cell_range(
    grid: &CellGrid,
    cell: CellIdx,
    plane: &PlaneFit,
    odom_from_level_base: &Isometry3<f64>,
    params: &RectifyParams,
) -> Option<CellRange> {
    let c = grid.centre(cell);
    let z = plane_z_m(plane, &plane.gradient(), c.x, c.y);
    if !z.is_finite() {
        return None;
    }
    let in_base = odom_from_level_base.inverse_transform_point(&Point3::new(c.x, c.y, z));
    let range_m = in_base.x.hypot(in_base.y);
    (range_m >= params.min_range_m && range_m <= params.max_range_m).then_some(CellRange {
        range_m,
        ahead_m: in_base.x,
    })
}

/// Height (m, levelled odom) of `plane` at `(x, y)`, given its gradient `g`
/// ([`PlaneFit::gradient`], computed once by the caller for a whole lattice).
fn plane_z_m(plane: &PlaneFit, g: &nalgebra::Vector2<f64>, x: f64, y: f64) -> f64 {
    plane.centroid.z + g.x * (x - plane.centroid.x) + g.y * (y - plane.centroid.y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patch::base_from_optical_looking_forward;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn flat() -> PlaneFit {
        PlaneFit {
            centroid: Point3::origin(),
            normal: Vector3::z(),
            rms_residual_m: 0.0,
            n_points: 100,
            n_inliers: 100,
        }
    }

    fn rig() -> (PinholeCamera, Isometry3<f64>) {
        let cam = PinholeCamera::new(400.0, 400.0, 319.5, 239.5, 640, 480).unwrap();
        (
            cam,
            base_from_optical_looking_forward(Vector3::new(0.0, 0.0, 1.0), 20f64.to_radians()),
        )
    }

    #[test]
    fn footprint_grows_with_range_and_is_longer_along_the_view() {
        let (cam, bfo) = rig();
        let near = reference_footprint(&cam, &bfo, 2.0).unwrap();
        let far = reference_footprint(&cam, &bfo, 6.0).unwrap();
        assert!(far.lateral_m > 2.5 * near.lateral_m, "{near:?} {far:?}");
        assert!(far.longitudinal_m > far.lateral_m * 4.0, "{far:?}");
        // lateral footprint ~ slant range / fx
        let slant = (6.0f64.powi(2) + 1.0).sqrt();
        assert!(
            (far.lateral_m - slant / 400.0).abs() < 0.2 * slant / 400.0,
            "{far:?}"
        );
    }

    #[test]
    fn boxes_shrink_with_range_but_cover_the_same_ground() {
        let (cam, bfo) = rig();
        let grid = CellGrid::new(0.4).unwrap();
        let fp = reference_footprint(&cam, &bfo, 6.0).unwrap();
        let p = RectifyParams::default();
        let lat = Lattice {
            params: p,
            footprint: fp,
        };
        let pose = |x: f64| {
            Isometry3::from_parts(Translation3::new(x, 0.2, 0.0), UnitQuaternion::identity())
        };
        let cell = CellIdx::new(10, 0); // centre x = 4.2 m
        let near = rectify_cell(&grid, cell, &flat(), &pose(2.7), &bfo, &cam, &lat).unwrap();
        let far = rectify_cell(&grid, cell, &flat(), &pose(-0.8), &bfo, &cam, &lat).unwrap();
        assert!((near.range_m - 1.5).abs() < 0.05 && (far.range_m - 5.0).abs() < 0.05);
        assert_eq!(near.boxes.len(), p.n_side * p.n_side);
        let n = p.n_side;
        let area = |r: &RectifiedCell| {
            let b = r.boxes[(n / 2) * n + n / 2].unwrap();
            (b[2] - b[0]) * (b[3] - b[1])
        };
        assert!(
            area(&near) > 4.0 * area(&far),
            "{} {}",
            area(&near),
            area(&far)
        );
        // rows run away from the camera: the last row is higher in the image
        let v = |r: &RectifiedCell, row: usize| r.boxes[row * n + n / 2].unwrap()[1];
        assert!(v(&near, n - 1) < v(&near, 0));
        // columns run from the camera's left to its right
        let u = |r: &RectifiedCell, col: usize| r.boxes[(n / 2) * n + col].unwrap()[0];
        assert!(u(&near, n - 1) > u(&near, 0));
    }

    #[test]
    fn the_centre_out_of_view_shortcut_refuses_only_cells_the_lattice_refuses() {
        // min_inside_frac 0.5 builds every lattice; filtering those at 0.9 must give exactly the
        // cells (and boxes) the shortcut keeps, on a tilted plane under a rotated, offset pose
        let (cam, bfo) = rig();
        let grid = CellGrid::new(0.4).unwrap();
        let fp = reference_footprint(&cam, &bfo, 6.0).unwrap();
        let strict = Lattice {
            params: RectifyParams::default(),
            footprint: fp,
        };
        let loose = Lattice {
            params: RectifyParams {
                min_inside_frac: 0.5,
                ..strict.params
            },
            footprint: fp,
        };
        let plane = PlaneFit {
            normal: Vector3::new(0.12, -0.05, 1.0).normalize(),
            ..flat()
        };
        let pose = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.1),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        );
        let (mut kept, mut edge) = (0, 0);
        for ix in -20..=20 {
            for iy in -20..=20 {
                let c = CellIdx::new(ix, iy);
                let a = rectify_cell(&grid, c, &plane, &pose, &bfo, &cam, &strict);
                let b = rectify_cell(&grid, c, &plane, &pose, &bfo, &cam, &loose);
                if b.is_some() && a.is_none() {
                    edge += 1; // partly in view: refused at 0.9
                }
                let b = b.filter(|r| r.inside_frac() >= strict.params.min_inside_frac);
                assert_eq!(a, b, "cell {ix},{iy}");
                kept += usize::from(a.is_some());
            }
        }
        assert!(kept > 50 && edge > 10, "kept {kept}, at the edge {edge}");
    }

    #[test]
    fn out_of_range_and_out_of_view_cells_are_refused() {
        let (cam, bfo) = rig();
        let grid = CellGrid::new(0.4).unwrap();
        let fp = reference_footprint(&cam, &bfo, 6.0).unwrap();
        let p = RectifyParams::default();
        let lat = Lattice {
            params: p,
            footprint: fp,
        };
        let id = Isometry3::identity();
        // 8.2 m ahead: beyond max_range_m
        assert!(rectify_cell(&grid, CellIdx::new(20, 0), &flat(), &id, &bfo, &cam, &lat).is_none());
        // behind the robot
        assert!(rectify_cell(&grid, CellIdx::new(-8, 0), &flat(), &id, &bfo, &cam, &lat).is_none());
        // far to the side at short range: outside the field of view
        assert!(rectify_cell(&grid, CellIdx::new(2, 8), &flat(), &id, &bfo, &cam, &lat).is_none());
        assert!(RectifyParams { n_side: 2, ..p }.check().is_err());
    }
}
