//! Terrain geometry of a stereo frame: the gravity-levelled pose of base_link (with the
//! tilt-integrated height), disparity (internal SGM or a DisparityImage), stereo points
//! reprojected into the levelled odom frame, binned into the cell window, and the robust plane
//! of each cell over the cell and its 8 neighbours.

use std::collections::BTreeSet;

use nalgebra::{Isometry3, Point2, Point3, UnitQuaternion, Vector2, Vector3};
use slipmap_geometry::grid::{CellGrid, CellIdx, CellMap};
use slipmap_geometry::slope::{
    fit_plane_robust, heading_rad, level_from_body, CellPoints, PlaneFitParams,
};
use slipmap_geometry::stereo::{DisparityMap, SgmMatcher, SgmParams};
use slipmap_geometry::StereoRig;

use crate::error::{PipelineError, Result};
use crate::frames::SyncedFrame;
use crate::input::DropReason;
use crate::noise::PointNoise;
use crate::params::Params;
use crate::state::{CellInfo, FramePose};

/// Largest number of stereo points kept per cell (ring buffer).
const MAX_POINTS_PER_CELL: usize = 120;
/// Most points one frame adds to a cell (evenly spread over its points in that frame), so that
/// a cell holds the points of its last six views: averaging their independent stereo noise
/// (a near cell gets about a thousand points per frame, and the ring used to hold only the
/// nearest rows of the last view: 2.0 deg RMS against 0.22 deg on a 320x240 rig seeing the
/// ground from 1.8 m, truth poses).
const MAX_POINTS_PER_FRAME_PER_CELL: usize = MAX_POINTS_PER_CELL / 6;
/// Longest horizontal step (m) between frames integrated on the tilt plane (`height_from_tilt`).
const MAX_TILT_STEP_M: f64 = 1.0;
/// Pixel stride of the reprojection (every n-th row and column, full-resolution pixels).
const POINT_STRIDE_PX: usize = 2;
/// Smallest disparity reprojected (full-resolution px).
const MIN_DISPARITY_PX: f64 = 0.5;
/// A cell's plane is refit at most every this many frames once known.
const PLANE_REFIT_FRAMES: u64 = 3;
/// Planes tilted more than this (deg) from level are not ground (a fit to mismatches).
const MAX_PLANE_TILT_DEG: f64 = 40.0;
/// Least points in each of the nine cells of a neighbourhood for its final plane (the one fit
/// when the neighbourhood leaves the view): a plane over a partly seen neighbourhood (the
/// start, beside a turn) is an extrapolation (on four randomized worlds, truth poses: 2-5 deg
/// RMS on the 2 % of driven cells with a neighbour short of points, against 0.6-1.1 deg on the
/// others).
const MIN_NEIGHBOUR_POINTS: usize = 10;
/// Automatic search range (`max_disparity_px: 0`): the disparity of the nearest flat ground the
/// camera sees times this (ground rising ahead of the robot, roughness, body pitch on a bump).
const AUTO_DISPARITY_MARGIN: f64 = 1.25;
/// The automatic range is rounded up to a multiple of this many disparities (matched scale).
const AUTO_DISPARITY_STEP: usize = 16;
/// Full-resolution search range (px) when the camera sees no ground plane (odd tf).
const FALLBACK_DISPARITY_PX: f64 = 64.0;
/// Most disparities the matcher searches (matched scale).
const MAX_MATCH_DISPARITIES: usize = 256;
/// Matching cost (matched pixels x disparities) up to which automatic downsampling keeps the
/// finest factor; above it the factor is doubled (up to 4). A 320x240 pair with 64 disparities.
const MATCH_COST_BUDGET: usize = 320 * 240 * 64;
/// Uniqueness margin (%) of the ground matcher: a winner within 15 % of a non-adjacent
/// disparity's cost is left unmatched (the matcher's default is 5 %). Repetitive ground (bricks,
/// regular paving) matched at a neighbouring period tilts a cell's plane: tuning seed 35
/// (800x600, 1.43 m up) slope RMS on driven cells 1.62 -> 1.06 deg (its brick and one paving
/// photo: 2.6 and 3.1 -> 1.3 and 1.9 deg without sensor noise); tuning seeds 1, 3-8 unchanged
/// (0.525 -> 0.523 deg, MAE ahead 2.75 -> 2.77, coverage 73.4 -> 73.8 %). 25 % gave better
/// slopes still but a higher MAE ahead (2.88). crates/geometry tests/stereo.rs has the
/// synthetic brick case.
const GROUND_UNIQUENESS_PCT: u32 = 15;

/// How the internal matcher runs on one rig: the downsampling factor and the disparity range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct StereoPlan {
    /// Images are box-averaged this many times smaller before matching.
    pub factor: u32,
    /// Disparities searched at the matched scale: `[0, num_disparities)`.
    pub num_disparities: usize,
}

impl StereoPlan {
    /// The plan for `rig` (full-resolution intrinsics) mounted at `base_from_optical`.
    ///
    /// The full-resolution range is `max_disparity_px`, or with 0 (auto) the disparity of the
    /// nearest ground the camera sees (the plane z = 0 of base_link, at an image corner) times
    /// [`AUTO_DISPARITY_MARGIN`], rounded up to [`AUTO_DISPARITY_STEP`] at the matched scale.
    /// The factor is `stereo_downsample`, or with 0 (auto) the width rule of
    /// [`Params::stereo_factor`], doubled (up to 4) while the matching cost is over
    /// [`MATCH_COST_BUDGET`].
    pub fn new(params: &Params, rig: &StereoRig, base_from_optical: &Isometry3<f64>) -> Self {
        let (w, h) = (rig.left.width_px, rig.left.height_px);
        let auto_range = params.max_disparity_px == 0;
        let full_px = if auto_range {
            rig.max_plane_disparity_px(base_from_optical)
                .map_or(FALLBACK_DISPARITY_PX, |d| d * AUTO_DISPARITY_MARGIN)
        } else {
            params.max_disparity_px as f64
        };
        let range_at = |f: u32| -> usize {
            // One more than the range so that the top disparity (dropped) is beyond it.
            let n = (full_px / f64::from(f)).ceil().max(1.0) as usize + 1;
            let n = if auto_range {
                n.div_ceil(AUTO_DISPARITY_STEP) * AUTO_DISPARITY_STEP
            } else {
                n
            };
            n.min(MAX_MATCH_DISPARITIES)
        };
        let cost = |f: u32| (w / f) as usize * (h / f) as usize * range_at(f);
        let mut factor = params.stereo_factor(w);
        if params.stereo_downsample == 0 {
            while factor < 4 && cost(factor) > MATCH_COST_BUDGET {
                factor *= 2;
            }
            factor = factor.min(4);
        }
        Self {
            factor,
            num_disparities: range_at(factor),
        }
    }

    /// Largest disparity (full-resolution px) the plan can measure: pixels whose flat-ground
    /// disparity is above it (times [`AUTO_DISPARITY_MARGIN`]) lie nearer than the search range
    /// reaches, and their matches are dropped.
    fn reach_px(&self) -> f64 {
        (self.num_disparities as f64 - 1.0) * f64::from(self.factor)
    }
}

/// State of the tilt-integrated base_link height (`height_from_tilt`).
#[derive(Debug, Clone, Copy)]
struct TiltHeight {
    /// Odometry position on the odom plane at the previous frame (m).
    xy: Vector2<f64>,
    /// Odometry height at the previous frame (m).
    odom_z_m: f64,
    /// Ground normal (levelled odom) at the previous frame.
    normal: Vector3<f64>,
    /// Integrated height (m).
    z_m: f64,
}

impl TiltHeight {
    /// Height of base_link (m) after a move to `odom_t`: the horizontal displacement since the
    /// previous frame integrated on the ground plane under the robot (its normal from the IMU
    /// tilt, `odom_from_body` levelled, averaged over both ends of the step). Steps longer than
    /// [`MAX_TILT_STEP_M`] (a relocalisation) or on a near-vertical plane take the odometry's own
    /// height change; the first call starts at the odometry's height.
    fn step(
        state: &mut Option<Self>,
        odom_t: &Vector3<f64>,
        odom_from_body: &UnitQuaternion<f64>,
    ) -> f64 {
        let normal = odom_from_body * Vector3::z();
        let xy = Vector2::new(odom_t.x, odom_t.y);
        let Some(h) = state.as_mut() else {
            *state = Some(Self {
                xy,
                odom_z_m: odom_t.z,
                normal,
                z_m: odom_t.z,
            });
            return odom_t.z;
        };
        let d = xy - h.xy;
        let n = 0.5 * (normal + h.normal);
        let tilt_dz = -(n.x * d.x + n.y * d.y) / n.z;
        h.z_m += if d.norm() > MAX_TILT_STEP_M || n.z < 0.5 || !tilt_dz.is_finite() {
            odom_t.z - h.odom_z_m
        } else {
            tilt_dz
        };
        h.xy = xy;
        h.odom_z_m = odom_t.z;
        h.normal = normal;
        h.z_m
    }
}

/// The stereo point store, the matcher and the tilt-integrated height.
pub(crate) struct Terrain {
    /// Levelled ground points per cell, kept one cell beyond the window.
    pub points: CellPoints,
    /// The internal matcher and the plan it was built for.
    matcher: Option<(StereoPlan, SgmMatcher)>,
    tilt_height: Option<TiltHeight>,
    /// Cells whose neighbourhood got points at the previous frame.
    changed: BTreeSet<CellIdx>,
}

impl Terrain {
    /// An empty point store for `grid` and the window of `params`.
    pub fn new(grid: CellGrid, params: &Params) -> Result<Self> {
        let grid_err = |source| PipelineError::Geometry {
            field: "cell_m",
            rule: "valid grid parameters",
            source,
        };
        // Points are kept one cell beyond the window so that border cells have neighbours.
        let pmap = CellMap::new(grid, params.window_m + 2.0 * params.cell_m).map_err(grid_err)?;
        let points = CellPoints::new(pmap, MAX_POINTS_PER_CELL).map_err(grid_err)?;
        Ok(Self {
            points,
            matcher: None,
            tilt_height: None,
            changed: BTreeSet::new(),
        })
    }

    /// Forgets the points and the integrated height (a map reset); the matcher is kept.
    pub fn clear(&mut self) {
        self.points.map.clear();
        self.tilt_height = None;
        self.changed.clear();
    }

    /// base_link in the gravity-levelled odom frame: VO's heading and position, the body's
    /// roll and pitch from `attitude`, and (with `height_from_tilt`) the tilt-integrated height.
    pub fn level_base(
        &mut self,
        odom_from_base: &Isometry3<f64>,
        attitude: &UnitQuaternion<f64>,
        height_from_tilt: bool,
    ) -> Isometry3<f64> {
        let yaw = heading_rad(&odom_from_base.rotation);
        let odom_from_body_levelled =
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * level_from_body(attitude);
        let mut t = odom_from_base.translation;
        if height_from_tilt {
            t.vector.z =
                TiltHeight::step(&mut self.tilt_height, &t.vector, &odom_from_body_levelled);
        }
        Isometry3::from_parts(t, odom_from_body_levelled)
    }

    /// The frame's stereo points in the levelled odom frame within `max_range_m` (horizontal)
    /// of base_link: from its disparity image (rescaled to our focal length) or from the
    /// internal matcher on the pair shrunk `stereo_factor` times, every [`POINT_STRIDE_PX`]-th
    /// full-resolution pixel; with the off-plane noise expected of them (the rig, matching scale
    /// and camera height).
    pub fn points_in_odom(
        &mut self,
        frame: &SyncedFrame,
        pose: &FramePose,
        baseline_m: f64,
        params: &Params,
    ) -> std::result::Result<(Vec<Point3<f64>>, PointNoise), DropReason> {
        let camera = &pose.camera;
        let (w, h) = frame.left.picture.size_px();
        // Disparity, on a grid `ds` times coarser than the image (1 = full resolution).
        let (disparity, b_m, ds) = match &frame.disparity {
            Some(d) => {
                if d.width_px != w || d.height_px != h {
                    return Err(DropReason::BadImageSize);
                }
                // Disparity in pixels of a camera with focal d.focal_px; rescale to ours.
                let b = if camera.fx_px > 0.0 {
                    d.focal_px * d.baseline_m / camera.fx_px
                } else {
                    0.0
                };
                let map = DisparityMap::from_vec(w as usize, h as usize, d.disparity_px.to_vec())
                    .map_err(|_| DropReason::BadImageSize)?;
                (map, b, 1)
            }
            None => {
                let right = frame.right.as_ref().ok_or(DropReason::UnpairedImage)?;
                if right.picture.size_px() != (w, h) {
                    return Err(DropReason::BadImageSize);
                }
                if !(baseline_m.is_finite() && baseline_m > 0.0) {
                    return Err(DropReason::BadCameraInfo);
                }
                let rig = StereoRig::new(*camera, baseline_m, 0.0)
                    .map_err(|_| DropReason::BadCameraInfo)?;
                let plan = StereoPlan::new(params, &rig, &pose.base_from_optical);
                let ds = plan.factor;
                let lg = frame.left.picture.try_to_gray_downsampled(ds)?;
                let rg = right.picture.try_to_gray_downsampled(ds)?;
                let mut map = self.stereo(&lg, &rg, plan)?;
                drop_out_of_reach(&mut map, &rig, &pose.base_from_optical, &plan);
                (map, baseline_m, ds as usize)
            }
        };
        let rig = StereoRig::new(*camera, b_m, 0.0).map_err(|_| DropReason::BadCameraInfo)?;
        let noise = PointNoise::new(
            camera.fx_px,
            b_m,
            ds,
            pose.base_from_optical.translation.vector.z,
        );
        let points = points_in_odom(&rig, &disparity, ds, pose, params.max_range_m);
        Ok((points, noise))
    }

    /// Matches a pair already shrunk `plan.factor` times; the matcher is rebuilt when the plan
    /// changes.
    fn stereo(
        &mut self,
        left: &image::GrayImage,
        right: &image::GrayImage,
        plan: StereoPlan,
    ) -> std::result::Result<DisparityMap, DropReason> {
        if self.matcher.as_ref().is_none_or(|(p, _)| *p != plan) {
            let p = SgmParams::default()
                .num_disparities(plan.num_disparities)
                .uniqueness_pct(GROUND_UNIQUENESS_PCT);
            let m = SgmMatcher::new(p).map_err(|_| DropReason::StereoFailed)?;
            self.matcher = Some((plan, m));
        }
        let (_, m) = self.matcher.as_mut().ok_or(DropReason::StereoFailed)?;
        m.compute(left, right).map_err(|_| DropReason::StereoFailed)
    }

    /// Moves the point store and the cell window with the robot, adds the frame's points and
    /// refits the planes of the cells whose neighbourhood (the cell and its 8 neighbours, what
    /// the plane is fit to) got points; cells are created here when they get points. Each cell
    /// with a plane is refit at most every [`PLANE_REFIT_FRAMES`] frames (staggered by index,
    /// phase from `n_frames`): bounded cost per frame; and once more, whatever the phase, at the
    /// first frame its neighbourhood gets no points, so that its plane holds the final points
    /// of all nine cells (the cells ahead are seen last, from nearest: without that refit a
    /// cell kept the plane of its own last view, with the far, noisy view of the cells ahead,
    /// which tilted driven cells downhill by about 1 deg on narrow-baseline rigs).
    pub fn add_points(
        &mut self,
        points_in_odom: &[Point3<f64>],
        noise: PointNoise,
        robot_xy: &Point2<f64>,
        cells: &mut CellMap<CellInfo>,
        n_frames: u64,
        params: &Params,
    ) {
        self.points.recentre(robot_xy);
        let _ = cells.recentre(robot_xy);
        let grid = *cells.grid();
        self.points
            .add_spread(points_in_odom, MAX_POINTS_PER_FRAME_PER_CELL);
        let mut got = BTreeSet::new();
        for p in points_in_odom {
            if let Some(c) = grid.cell_of_point(p) {
                got.insert(c);
            }
        }
        let changed: BTreeSet<CellIdx> = got.iter().flat_map(|c| c.with_neighbours()).collect();
        let phase = n_frames % PLANE_REFIT_FRAMES;
        let mut refit: Vec<CellIdx> = changed
            .iter()
            .copied()
            .filter(|c| {
                let has = cells.get(*c).is_some_and(|i| i.plane.is_some());
                !has || (i64::from(c.ix) + i64::from(c.iy)).rem_euclid(PLANE_REFIT_FRAMES as i64)
                    as u64
                    == phase
            })
            .collect();
        // Final refits: neighbourhoods that changed at the previous frame and not at this one.
        let last: BTreeSet<CellIdx> = self.changed.difference(&changed).copied().collect();
        refit.extend(last.iter().copied());
        self.changed = changed;
        let plane_params = PlaneFitParams {
            min_points: params.min_cell_points as usize,
            iterations: 5,
            ..PlaneFitParams::default()
        };
        let target = params.patch_best_range_m;
        for c in refit {
            if !cells.in_window(c) {
                continue;
            }
            let own = self.points.map.get(c).map(|v| v.len()).unwrap_or(0);
            if own == 0 {
                continue;
            }
            // A neighbourhood still in view may be partly seen (a plane for the costmap ahead);
            // its final plane, the one a driven cell's sample takes, must be fully seen.
            let seen = !last.contains(&c)
                || c.with_neighbours().iter().all(|n| {
                    self.points.map.get(*n).map_or(0, |v| v.len()) >= MIN_NEIGHBOUR_POINTS
                });
            let nb = self.points.neighbourhood(c);
            let range_m = (grid.centre(c) - robot_xy).norm();
            let max_rms_m = noise.rms_limit_m(plane_params.max_rms_m, range_m);
            let fit = seen
                .then(|| fit_plane_robust(&nb, &plane_params).ok())
                .flatten()
                .filter(|f| {
                    f.rms_residual_m <= max_rms_m
                        && (f.n_inliers as f64) >= plane_params.min_inlier_frac * f.n_points as f64
                        && f.tilt_deg() <= MAX_PLANE_TILT_DEG
                });
            // Cells are created when they get points; a neighbour's refit only updates it.
            if !got.contains(&c) && cells.get(c).is_none() {
                continue;
            }
            if let Some(info) = cells.get_or_insert_with(c, || CellInfo::new(target)) {
                // A failed final fit keeps the plane seen while in view: clearing it cost
                // coverage ahead (randomized seed 1001 at 320x240: 48.7 -> 39.4 %) and slip MAE
                // (3.29 -> 3.92), with the driven cells' slope unchanged.
                if fit.is_some() {
                    info.plane = fit;
                }
            }
        }
    }
}

/// Invalidates the matches the plan cannot trust: disparities at the top of the search range
/// (the winner was clipped there), and every pixel whose flat-ground disparity (times
/// [`AUTO_DISPARITY_MARGIN`]) is beyond the plan's reach, where the true match lies outside
/// the searched range and whatever won is wrong (this only bites with a fixed
/// `max_disparity_px` or a range capped at [`MAX_MATCH_DISPARITIES`]).
fn drop_out_of_reach(
    map: &mut DisparityMap,
    rig: &StereoRig,
    base_from_optical: &Isometry3<f64>,
    plan: &StereoPlan,
) {
    let top = plan.num_disparities as f32 - 1.0;
    let reach = plan.reach_px();
    let f = f64::from(plan.factor);
    let half = (f - 1.0) / 2.0;
    let (w, h) = (map.width(), map.height());
    let u_last = ((w.max(1) - 1) as f64) * f + half;
    let data = map.as_mut_slice();
    for v in 0..h {
        let v_px = v as f64 * f + half;
        // Affine in the pixel: the row's largest flat-ground disparity is at one of its ends.
        let near = [0.0, u_last]
            .iter()
            .filter_map(|u| rig.plane_disparity_px(base_from_optical, *u, v_px))
            .fold(f64::NEG_INFINITY, f64::max);
        let row = &mut data[v * w..(v + 1) * w];
        if near * AUTO_DISPARITY_MARGIN > reach {
            row.fill(f32::NAN);
        } else {
            for d in row.iter_mut().filter(|d| **d >= top) {
                *d = f32::NAN;
            }
        }
    }
}

/// Reprojects a disparity map matched `ds` times coarser than the image (every
/// [`POINT_STRIDE_PX`]-th full-resolution pixel) into the levelled odom frame, keeping points
/// within `max_range_m` (horizontal) of base_link.
fn points_in_odom(
    rig: &StereoRig,
    disparity: &DisparityMap,
    ds: usize,
    pose: &FramePose,
    max_range_m: f64,
) -> Vec<Point3<f64>> {
    let step = (POINT_STRIDE_PX / ds).max(1);
    let in_optical = rig.reproject_downsampled_map(disparity, ds, step, MIN_DISPARITY_PX);
    let odom_from_optical = pose.odom_from_optical();
    let robot = pose.odom_from_base.translation.vector;
    let max_r2 = max_range_m * max_range_m;
    in_optical
        .into_iter()
        .map(|p| odom_from_optical.transform_point(&p))
        .filter(|q| {
            let (dx, dy) = (q.x - robot.x, q.y - robot.y);
            dx * dx + dy * dy <= max_r2
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Body attitude on a ramp rising `slope_deg` along heading `yaw_rad` (nose up).
    fn on_ramp(slope_deg: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad)
            * UnitQuaternion::from_euler_angles(0.0, -slope_deg.to_radians(), 0.0)
    }

    #[test]
    fn tilt_height_follows_the_ramp_and_ignores_odometry_z_drift() {
        // 10 m up a 10 deg ramp heading +y, 0.07 m steps; the odometry's z drifts by 5 cm/m.
        let (slope, yaw) = (10.0f64, std::f64::consts::FRAC_PI_2);
        let q = on_ramp(slope, yaw);
        let mut st = None;
        let mut z = 0.0;
        for k in 0..=143 {
            let s = 0.07 * k as f64;
            let true_z = 0.3 + s * slope.to_radians().tan();
            let odom = Vector3::new(2.0, 1.0 + s, true_z + 0.05 * s);
            z = TiltHeight::step(&mut st, &odom, &q);
            assert!((z - true_z).abs() < 1e-9, "step {k}: {z} vs {true_z}");
        }
        assert!((z - (0.3 + 10.01 * slope.to_radians().tan())).abs() < 1e-9);
        // Backwards down the same ramp (heading unchanged) goes down again.
        let odom = Vector3::new(2.0, 1.0 + 10.01 - 0.5, 0.0);
        let z2 = TiltHeight::step(&mut st, &odom, &q);
        assert!((z - z2 - 0.5 * slope.to_radians().tan()).abs() < 1e-9);
        // A jump over MAX_TILT_STEP_M takes the odometry's height change.
        let far = Vector3::new(2.0, 20.0, 5.0);
        let z3 = TiltHeight::step(&mut st, &far, &q);
        assert!((z3 - (z2 + 5.0)).abs() < 1e-9, "{z3} vs {}", z2 + 5.0);
    }

    #[test]
    fn tilt_height_is_flat_across_a_side_slope() {
        // Driving along +x on a hillside that rises to the left (+y): no height change.
        let q = UnitQuaternion::from_euler_angles(-8f64.to_radians(), 0.0, 0.0);
        let mut st = None;
        let mut z = 0.0;
        for k in 0..50 {
            z = TiltHeight::step(
                &mut st,
                &Vector3::new(0.1 * k as f64, 0.0, 0.02 * k as f64),
                &q,
            );
        }
        assert!(z.abs() < 1e-9, "{z}");
    }

    /// The reprojection loop `process_frame` had before it used
    /// `StereoRig::reproject_downsampled_map`, kept verbatim as the reference.
    #[allow(clippy::too_many_arguments)]
    fn former_loop(
        disp_px: &[f32],
        w: u32,
        h: u32,
        ds: usize,
        camera: &slipmap_geometry::PinholeCamera,
        b_m: f64,
        pose: &FramePose,
        max_range_m: f64,
    ) -> Vec<Point3<f64>> {
        let odom_from_optical = pose.odom_from_level_base * pose.base_from_optical;
        let robot = pose.odom_from_base.translation.vector;
        let max_r2 = max_range_m * max_range_m;
        let (dw, dh) = (w as usize / ds, h as usize / ds);
        let fb = camera.fx_px * b_m;
        let step = (POINT_STRIDE_PX / ds).max(1);
        let half = (ds as f64 - 1.0) / 2.0;
        let mut pts = Vec::with_capacity((dw / step + 1) * (dh / step + 1));
        for vd in (0..dh).step_by(step) {
            for ud in (0..dw).step_by(step) {
                let d = f64::from(disp_px[vd * dw + ud]) * ds as f64;
                if !(d.is_finite() && d > 0.5) {
                    continue;
                }
                let (u, v) = ((ud * ds) as f64 + half, (vd * ds) as f64 + half);
                let z = fb / d;
                let p = Point3::new(
                    (u - camera.cx_px) * z / camera.fx_px,
                    (v - camera.cy_px) * z / camera.fy_px,
                    z,
                );
                let q = odom_from_optical.transform_point(&p);
                let (dx, dy) = (q.x - robot.x, q.y - robot.y);
                if dx * dx + dy * dy <= max_r2 {
                    pts.push(q);
                }
            }
        }
        pts
    }

    fn bits(pts: &[Point3<f64>]) -> Vec<[u64; 3]> {
        pts.iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    }

    /// Disparities (px) of a w x h map: mostly 2..40, with NaN, infinite, negative, zero and
    /// sub-threshold values mixed in (a fixed LCG).
    fn disparities(w: usize, h: usize, scale: f32) -> Vec<f32> {
        let mut x = 12345u64;
        (0..w * h)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let r = (x >> 33) as f32 / (1u64 << 31) as f32;
                match (x >> 20) % 23 {
                    0 => f32::NAN,
                    1 => f32::INFINITY,
                    2 => -r,
                    3 => 0.0,
                    4 => 0.4 * r / scale,
                    _ => (2.0 + 38.0 * r) / scale,
                }
            })
            .collect()
    }

    fn pose(camera: slipmap_geometry::PinholeCamera) -> FramePose {
        let base_from_optical = slipmap_geometry::patch::base_from_optical_looking_forward(
            Vector3::new(0.2, 0.05, 0.8),
            0.3,
        );
        let odom_from_base = Isometry3::new(Vector3::new(3.0, -2.0, 0.4), Vector3::z() * 0.7);
        let odom_from_level_base = Isometry3::new(
            Vector3::new(3.0, -2.0, 0.35),
            Vector3::new(0.02, -0.03, 0.7),
        );
        FramePose {
            stamp_ns: 0,
            camera,
            base_from_optical,
            odom_from_base,
            odom_from_level_base,
        }
    }

    #[test]
    fn reprojection_matches_the_former_pipeline_loop_bit_for_bit() {
        let (w, h) = (320u32, 240u32);
        let camera =
            slipmap_geometry::PinholeCamera::new(260.0, 261.0, 161.3, 118.7, w, h).unwrap();
        let pose = pose(camera);
        let b_m = 0.12;
        let rig = StereoRig::new(camera, b_m, 0.0).unwrap();
        for ds in [1usize, 2, 4] {
            let (dw, dh) = (w as usize / ds, h as usize / ds);
            let disp = disparities(dw, dh, ds as f32);
            let want = former_loop(&disp, w, h, ds, &camera, b_m, &pose, 6.0);
            let map = DisparityMap::from_vec(dw, dh, disp).unwrap();
            let got = points_in_odom(&rig, &map, ds, &pose, 6.0);
            assert!(want.len() > 500, "ds {ds}: only {} points", want.len());
            assert_eq!(bits(&got), bits(&want), "ds {ds}");
        }
    }

    #[test]
    fn disparity_image_points_match_the_former_pipeline_loop() {
        use crate::input::{DisparityFrame, ImageFrame, Picture};
        use std::sync::Arc;
        let (w, h) = (320u32, 240u32);
        let camera =
            slipmap_geometry::PinholeCamera::new(260.0, 261.0, 161.3, 118.7, w, h).unwrap();
        let pose = pose(camera);
        let disp = disparities(w as usize, h as usize, 1.0);
        let frame = SyncedFrame {
            stamp_ns: 0,
            left: ImageFrame {
                frame_id: "left_optical".into(),
                picture: Arc::new(Picture::Gray(image::GrayImage::new(w, h))),
            },
            right: None,
            disparity: Some(DisparityFrame {
                frame_id: "left_optical".into(),
                width_px: w,
                height_px: h,
                disparity_px: Arc::new(disp.clone()),
                focal_px: 300.0,
                baseline_m: 0.1,
            }),
        };
        let params = Params::default();
        let grid = CellGrid::new(params.cell_m).unwrap();
        let mut terrain = Terrain::new(grid, &params).unwrap();
        // The right camera info's baseline is unused with a disparity image.
        let got = terrain
            .points_in_odom(&frame, &pose, 0.0, &params)
            .unwrap()
            .0;
        let b_m = 300.0 * 0.1 / camera.fx_px;
        let want = former_loop(&disp, w, h, 1, &camera, b_m, &pose, params.max_range_m);
        assert!(want.len() > 500, "only {} points", want.len());
        assert_eq!(bits(&got), bits(&want));
    }

    /// A left/right pair (grey, w x h) of a flat textured ground (z = 0 of base_link) seen by
    /// `camera` at `base_from_optical` with baseline `b_m`, ray cast; the sky shows a texture of
    /// the ray direction (the same in both views: disparity 0).
    fn ground_pair(
        camera: &slipmap_geometry::PinholeCamera,
        base_from_optical: &Isometry3<f64>,
        b_m: f64,
    ) -> (image::GrayImage, image::GrayImage) {
        fn hash(ix: i64, iy: i64) -> f64 {
            let mut x = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
            x ^= x >> 29;
            x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x ^= x >> 32;
            (x >> 11) as f64 / (1u64 << 53) as f64
        }
        // Bilinear value noise at 1.5 cm and 6 cm, grey levels 20..235.
        let noise = |x: f64, y: f64, cell: f64, salt: i64| {
            let (fx, fy) = (x / cell, y / cell);
            let (ix, iy) = (fx.floor() as i64, fy.floor() as i64);
            let (tx, ty) = (fx - ix as f64, fy - iy as f64);
            let h = |i: i64, j: i64| hash(i + salt, j - salt);
            let a = h(ix, iy) * (1.0 - tx) + h(ix + 1, iy) * tx;
            let b = h(ix, iy + 1) * (1.0 - tx) + h(ix + 1, iy + 1) * tx;
            a * (1.0 - ty) + b * ty
        };
        let tex = |x: f64, y: f64| {
            20.0 + 215.0 * (0.6 * noise(x, y, 0.015, 0) + 0.4 * noise(x, y, 0.06, 77))
        };
        let render = |offset_m: f64| {
            let o = base_from_optical * Point3::new(offset_m, 0.0, 0.0);
            image::GrayImage::from_fn(camera.width_px, camera.height_px, |u, v| {
                let r = base_from_optical.rotation
                    * camera.ray_in_optical(&nalgebra::Point2::new(f64::from(u), f64::from(v)));
                let g = if r.z < -1e-6 {
                    let t = -o.z / r.z;
                    tex(o.x + t * r.x, o.y + t * r.y)
                } else {
                    let d = r.normalize();
                    tex(40.0 * d.y, 40.0 * d.z)
                };
                image::Luma([g.round().clamp(0.0, 255.0) as u8])
            })
        };
        (render(0.0), render(b_m))
    }

    /// A low, wide-baseline rig: 320x240, fx 300 px, 0.25 m baseline, 0.6 m up, pitched down
    /// 25 deg; the nearest ground it sees has a disparity of about 98 px.
    fn wide_low_rig() -> (slipmap_geometry::PinholeCamera, Isometry3<f64>, f64) {
        let camera =
            slipmap_geometry::PinholeCamera::new(300.0, 300.0, 159.5, 119.5, 320, 240).unwrap();
        let bfo = slipmap_geometry::patch::base_from_optical_looking_forward(
            Vector3::new(0.1, 0.0, 0.6),
            25f64.to_radians(),
        );
        (camera, bfo, 0.25)
    }

    #[test]
    fn auto_stereo_plan_covers_the_nearest_ground_within_the_budget() {
        let (camera, bfo, b_m) = wide_low_rig();
        let rig = StereoRig::new(camera, b_m, 0.0).unwrap();
        let near = rig.max_plane_disparity_px(&bfo).unwrap();
        assert!((near - 97.8).abs() < 1.0, "{near}");
        let auto = StereoPlan::new(&Params::default(), &rig, &bfo);
        // 320 px wide: the width rule says full resolution, but 123 disparities there cost
        // 320 x 240 x 128, over the budget: matched at half resolution with 64.
        assert_eq!(
            auto,
            StereoPlan {
                factor: 2,
                num_disparities: 64
            }
        );
        assert!(auto.reach_px() >= near * AUTO_DISPARITY_MARGIN);
        // Fixed settings are kept (the former default: 64 px at full resolution).
        let fixed = Params {
            max_disparity_px: 64,
            stereo_downsample: 1,
            ..Params::default()
        };
        assert_eq!(
            StereoPlan::new(&fixed, &rig, &bfo),
            StereoPlan {
                factor: 1,
                num_disparities: 65
            }
        );
        // A narrow rig keeps full resolution and a small range.
        let narrow = StereoRig::new(camera, 0.06, 0.0).unwrap();
        let p = StereoPlan::new(&Params::default(), &narrow, &bfo);
        assert_eq!((p.factor, p.num_disparities), (1, 32), "{p:?}");
        // A camera that sees no ground falls back to 64 px.
        let up = slipmap_geometry::patch::base_from_optical_looking_forward(
            Vector3::new(0.1, 0.0, 0.6),
            -60f64.to_radians(),
        );
        let p = StereoPlan::new(&Params::default(), &narrow, &up);
        assert_eq!((p.factor, p.num_disparities), (2, 48), "{p:?}");
    }

    #[test]
    fn wide_baseline_close_ground_reprojects_onto_the_ground() {
        use crate::input::{ImageFrame, Picture};
        use std::sync::Arc;
        let (camera, bfo, b_m) = wide_low_rig();
        let (left, right) = ground_pair(&camera, &bfo, b_m);
        let pose = FramePose {
            stamp_ns: 0,
            camera,
            base_from_optical: bfo,
            odom_from_base: Isometry3::identity(),
            odom_from_level_base: Isometry3::identity(),
        };
        let on_ground = |pts: &[Point3<f64>]| {
            pts.iter().filter(|p| p.z.abs() < 0.03).count() as f64 / pts.len().max(1) as f64
        };
        let below = |pts: &[Point3<f64>]| {
            pts.iter().filter(|p| p.z < -0.03).count() as f64 / pts.len().max(1) as f64
        };
        let near = |pts: &[Point3<f64>]| pts.iter().filter(|p| p.x < 1.2).count();
        // The former default (64 disparities at full resolution, nothing dropped) cannot match
        // the nearest ground: none of it within 1 m, and wrong matches below the ground.
        let mut old = SgmMatcher::new(SgmParams::default().num_disparities(64)).unwrap();
        let rig = StereoRig::new(camera, b_m, 0.0).unwrap();
        let d = old.compute(&left, &right).unwrap();
        let old_pts = points_in_odom(&rig, &d, 1, &pose, 6.0);
        assert!(below(&old_pts) > 0.025, "{}", below(&old_pts));
        assert!(near(&old_pts) < 1500, "{}", near(&old_pts));
        // The shipped defaults: the range follows the rig.
        let frame = SyncedFrame {
            stamp_ns: 0,
            left: ImageFrame {
                frame_id: "left".into(),
                picture: Arc::new(Picture::Gray(left)),
            },
            right: Some(ImageFrame {
                frame_id: "right".into(),
                picture: Arc::new(Picture::Gray(right)),
            }),
            disparity: None,
        };
        let params = Params::default();
        let mut terrain = Terrain::new(CellGrid::new(params.cell_m).unwrap(), &params).unwrap();
        let pts = terrain
            .points_in_odom(&frame, &pose, b_m, &params)
            .unwrap()
            .0;
        assert!(pts.len() > 2000, "{} points", pts.len());
        assert!(on_ground(&pts) > 0.98, "{}", on_ground(&pts));
        assert!(below(&pts) < 0.012, "{}", below(&pts));
        assert!(near(&pts) > 4000, "{} points nearer than 1.2 m", near(&pts));
        // A fixed range too short for the rig drops the ground it cannot reach instead.
        let short = Params {
            max_disparity_px: 64,
            stereo_downsample: 1,
            ..Params::default()
        };
        let pts = terrain
            .points_in_odom(&frame, &pose, b_m, &short)
            .unwrap()
            .0;
        assert!(on_ground(&pts) > 0.97, "{}", on_ground(&pts));
    }

    /// `n` points per cell on z = g x over the cells `ix0..=ix1` x `-1..=1` (0.4 m cells),
    /// on a 0.4 / k grid inside each cell.
    fn block(ix0: i32, ix1: i32, g: f64, k: usize) -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for ix in ix0..=ix1 {
            for iy in -1..=1 {
                for a in 0..k {
                    for b in 0..k {
                        let x = 0.4 * (f64::from(ix) + (a as f64 + 0.5) / k as f64);
                        let y = 0.4 * (f64::from(iy) + (b as f64 + 0.5) / k as f64);
                        v.push(Point3::new(x, y, g * x));
                    }
                }
            }
        }
        v
    }

    /// `Terrain::add_points` with the fixed 0.05 m gate only (no stereo noise model).
    fn add_points(
        terrain: &mut Terrain,
        points: &[Point3<f64>],
        robot: &Point2<f64>,
        cells: &mut CellMap<CellInfo>,
        n_frames: u64,
        params: &Params,
    ) {
        terrain.add_points(
            points,
            PointNoise::default(),
            robot,
            cells,
            n_frames,
            params,
        );
    }

    #[test]
    fn far_cells_keep_a_plane_through_the_stereo_noise_expected_there() {
        let params = Params::default();
        let grid = CellGrid::new(params.cell_m).unwrap();
        // A flat neighbourhood 5 m ahead whose points scatter +-0.12 m off the ground (RMS
        // about 0.08 m, over the 0.05 m floor), as a 240 px, 0.19 m rig matched at half
        // resolution sees it from 1.3 m up.
        let mut rng = 1u64;
        let noisy: Vec<Point3<f64>> = block(-1, 1, 0.0, 12)
            .into_iter()
            .map(|p| {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1);
                let u = ((rng >> 11) as f64) / (1u64 << 53) as f64;
                p + Vector3::z() * (0.24 * u - 0.12)
            })
            .collect();
        let robot = Point2::new(-5.0, 0.0);
        let c = CellIdx::new(0, 0);
        let run = |noise: PointNoise| {
            let mut terrain = Terrain::new(grid, &params).unwrap();
            let mut cells = CellMap::new(grid, params.window_m).unwrap();
            terrain.add_points(&noisy, noise, &robot, &mut cells, 0, &params);
            cells.get(c).and_then(|i| i.plane)
        };
        assert!(run(PointNoise::default()).is_none());
        let plane = run(PointNoise::new(240.0, 0.19, 2, 1.3)).expect("a plane");
        let (along, across) = plane.slopes_deg(0.0);
        assert!(along.abs() < 2.0 && across.abs() < 2.0, "{along} {across}");
        // the same points 1 m ahead are too rough for that rig's noise there
        assert!(PointNoise::new(240.0, 0.19, 2, 1.3).rms_limit_m(0.05, 1.0) < 0.06);
    }

    #[test]
    fn a_plane_is_refit_when_only_its_neighbours_get_points() {
        let params = Params::default();
        let grid = CellGrid::new(params.cell_m).unwrap();
        let mut terrain = Terrain::new(grid, &params).unwrap();
        let mut cells = CellMap::new(grid, params.window_m).unwrap();
        let robot = Point2::new(-2.0, 0.0);
        let c = CellIdx::new(0, 0);
        // First views: the cells ahead of c (ix = 1) come out 3 cm too high (a far, noisy view).
        let mut first = block(-1, 0, 0.0, 12);
        first.extend(
            block(1, 1, 0.0, 12)
                .into_iter()
                .map(|p| p + Vector3::z() * 0.03),
        );
        for k in 0..6 {
            add_points(&mut terrain, &first, &robot, &mut cells, k, &params);
        }
        let tilted = cells.get(c).and_then(|i| i.plane).unwrap();
        assert!(
            tilted.slopes_deg(0.0).0 > 1.5,
            "{:?}",
            tilted.slopes_deg(0.0)
        );
        // Later, nearer views see only the cells ahead (c has left the image), on the flat ground.
        let ahead = block(1, 1, 0.0, 12);
        for k in 6..14 {
            add_points(&mut terrain, &ahead, &robot, &mut cells, k, &params);
        }
        // One more frame that sees none of them: the final refit.
        add_points(
            &mut terrain,
            &block(5, 5, 0.0, 12),
            &robot,
            &mut cells,
            14,
            &params,
        );
        let plane = cells.get(c).and_then(|i| i.plane).unwrap();
        assert!(
            plane.slopes_deg(0.0).0.abs() < 0.1,
            "c kept the plane of its own last view: {:?}",
            plane.slopes_deg(0.0)
        );
    }

    #[test]
    fn no_final_plane_over_a_partly_seen_neighbourhood() {
        let params = Params::default();
        let grid = CellGrid::new(params.cell_m).unwrap();
        let mut terrain = Terrain::new(grid, &params).unwrap();
        let mut cells = CellMap::new(grid, params.window_m).unwrap();
        let robot = Point2::new(-2.0, 0.0);
        // The cells x = -1..0 of a 3x3 around (0, 0), but nothing at x = 1 (never seen: the
        // robot started there). While in view the cell has a plane (for the costmap)...
        let pts = block(-1, 0, 0.1, 12);
        for k in 0..3 {
            add_points(&mut terrain, &pts, &robot, &mut cells, k, &params);
        }
        let c = CellIdx::new(0, 0);
        assert!(cells.get(c).and_then(|i| i.plane).is_some());
        // ... once out of view, no final plane is fit over the partial neighbourhood: the cell
        // keeps the plane it had in view.
        let in_view = cells.get(c).and_then(|i| i.plane).unwrap();
        let elsewhere = block(6, 6, 0.0, 12);
        add_points(&mut terrain, &elsewhere, &robot, &mut cells, 3, &params);
        assert_eq!(cells.get(c).and_then(|i| i.plane), Some(in_view));
        // Seen again with the row ahead, it gets its plane back.
        for k in 4..6 {
            add_points(
                &mut terrain,
                &block(1, 1, 0.1, 12),
                &robot,
                &mut cells,
                k,
                &params,
            );
        }
        add_points(&mut terrain, &elsewhere, &robot, &mut cells, 6, &params);
        let plane = cells.get(c).and_then(|i| i.plane).unwrap();
        assert!((plane.slopes_deg(0.0).0 - 0.1f64.atan().to_degrees()).abs() < 0.1);
    }
}
