//! Gravity levelling and robust per-cell slope (DESIGN.md §4).
//!
//! Points are expressed in a gravity-levelled frame (z up, against gravity), obtained by removing
//! the IMU's roll and pitch ([`level_from_body`]). A plane is fitted by total least squares with
//! iterative reweighting (Tukey biweight on orthogonal residuals, robust MAD scale) and a final
//! refit on the inliers. The longitudinal slope along a heading is the angle of the plane's
//! gradient along that heading (degrees, uphill positive); the lateral slope is along the
//! heading's left (positive when the ground rises to the left).

use nalgebra::{Matrix3, Point3, SymmetricEigen, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_param, GeometryError, Result};
use crate::grid::{CellIdx, CellMap};

/// Rotation `level_from_body`: the body's roll and pitch from `world_from_body` (IMU orientation,
/// world z up), without its yaw, so `level_from_body * v_in_body` is in a gravity-levelled frame
/// whose x axis is the body's heading projected on the horizontal plane.
pub fn level_from_body(world_from_body: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (_, _, yaw) = world_from_body.euler_angles();
    UnitQuaternion::from_euler_angles(0.0, 0.0, -yaw) * world_from_body
}

/// Heading (rad, about world z, from x toward y) of a body's x axis projected on the horizontal plane.
pub fn heading_rad(world_from_body: &UnitQuaternion<f64>) -> f64 {
    let fwd = world_from_body * Vector3::x();
    fwd.y.atan2(fwd.x)
}

/// Parameters of the robust plane fit and of the per-cell quality gate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlaneFitParams {
    /// Minimum points (cell plus 8 neighbours) for a slope sample.
    pub min_points: usize,
    /// Maximum RMS orthogonal residual of the inliers (m) for a slope sample.
    pub max_rms_m: f64,
    /// Reweighting iterations.
    pub iterations: usize,
    /// Tukey biweight constant in robust sigmas (4.685 gives 95% efficiency).
    pub tukey_c: f64,
    /// Final inlier threshold in robust sigmas.
    pub inlier_sigmas: f64,
    /// Floor on the robust residual scale (m), the expected sensor noise floor.
    pub min_sigma_m: f64,
    /// Minimum fraction of inliers for a slope sample.
    pub min_inlier_frac: f64,
}

impl Default for PlaneFitParams {
    fn default() -> Self {
        Self {
            min_points: 30,
            max_rms_m: 0.05,
            iterations: 15,
            tukey_c: 4.685,
            inlier_sigmas: 3.0,
            min_sigma_m: 0.002,
            min_inlier_frac: 0.5,
        }
    }
}

impl PlaneFitParams {
    /// Checks every field, naming the offending one.
    pub fn check(&self) -> Result<()> {
        check_param(
            self.min_points >= 3,
            "min_points",
            self.min_points as f64,
            ">= 3",
        )?;
        check_param(self.max_rms_m > 0.0, "max_rms_m", self.max_rms_m, "> 0")?;
        check_param(self.tukey_c > 0.0, "tukey_c", self.tukey_c, "> 0")?;
        check_param(
            self.inlier_sigmas > 0.0,
            "inlier_sigmas",
            self.inlier_sigmas,
            "> 0",
        )?;
        check_param(
            self.min_sigma_m > 0.0,
            "min_sigma_m",
            self.min_sigma_m,
            "> 0",
        )?;
        check_param(
            (0.0..=1.0).contains(&self.min_inlier_frac),
            "min_inlier_frac",
            self.min_inlier_frac,
            "in [0, 1]",
        )?;
        Ok(())
    }
}

/// A fitted plane in the levelled frame, with fit quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlaneFit {
    /// Unit normal, pointing up (z >= 0).
    pub normal: Vector3<f64>,
    /// A point on the plane: the inliers' centroid (m).
    pub centroid: Point3<f64>,
    /// Points given to the fit.
    pub n_points: usize,
    /// Points within the final inlier threshold.
    pub n_inliers: usize,
    /// RMS orthogonal residual of the inliers (m).
    pub rms_residual_m: f64,
}

impl PlaneFit {
    /// Height gradient (dz/dx, dz/dy) of the plane (m/m).
    pub fn gradient(&self) -> Vector2<f64> {
        Vector2::new(
            -self.normal.x / self.normal.z,
            -self.normal.y / self.normal.z,
        )
    }

    /// Total tilt of the plane from horizontal (deg).
    pub fn tilt_deg(&self) -> f64 {
        self.normal.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// (longitudinal, lateral) slope (deg) for travel along `heading_rad`: uphill positive, and
    /// positive when the ground rises to the left.
    pub fn slopes_deg(&self, heading_rad: f64) -> (f64, f64) {
        let g = self.gradient();
        let fwd = Vector2::new(heading_rad.cos(), heading_rad.sin());
        let left = Vector2::new(-heading_rad.sin(), heading_rad.cos());
        (
            g.dot(&fwd).atan().to_degrees(),
            g.dot(&left).atan().to_degrees(),
        )
    }
}

fn weighted_plane(points: &[Point3<f64>], weights: &[f64]) -> Option<(Vector3<f64>, Point3<f64>)> {
    let wsum: f64 = weights.iter().sum();
    if wsum.is_nan() || wsum <= 0.0 {
        return None;
    }
    let mut c = Vector3::zeros();
    for (p, w) in points.iter().zip(weights) {
        c += p.coords * *w;
    }
    c /= wsum;
    let mut cov = Matrix3::zeros();
    for (p, w) in points.iter().zip(weights) {
        let d = p.coords - c;
        cov += d * d.transpose() * *w;
    }
    let eig = SymmetricEigen::new(cov / wsum);
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut sorted: Vec<f64> = eig.eigenvalues.iter().copied().collect();
    sorted.sort_by(f64::total_cmp);
    // Degenerate (collinear) point sets have two vanishing eigenvalues.
    if sorted[1].is_nan() || sorted[1] <= 1e-12 {
        return None;
    }
    let mut n: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
    if n.z < 0.0 {
        n = -n;
    }
    Some((n, Point3::from(c)))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    v[mid]
}

/// Robust plane fit of points in a gravity-levelled frame (m).
///
/// ```
/// use nalgebra::Point3;
/// use slipmap_geometry::slope::{fit_plane_robust, PlaneFitParams};
/// // z = 0.1 x: a 5.7 deg slope along +x.
/// let pts: Vec<_> = (0..100).map(|i| {
///     let (x, y) = ((i % 10) as f64 * 0.1, (i / 10) as f64 * 0.1);
///     Point3::new(x, y, 0.1 * x)
/// }).collect();
/// let fit = fit_plane_robust(&pts, &PlaneFitParams::default()).unwrap();
/// let (lon, lat) = fit.slopes_deg(0.0);
/// assert!((lon - 0.1f64.atan().to_degrees()).abs() < 1e-6 && lat.abs() < 1e-6);
/// ```
pub fn fit_plane_robust(
    points_in_level: &[Point3<f64>],
    params: &PlaneFitParams,
) -> Result<PlaneFit> {
    params.check()?;
    let pts: Vec<Point3<f64>> = points_in_level
        .iter()
        .filter(|p| p.coords.iter().all(|c| c.is_finite()))
        .copied()
        .collect();
    if pts.len() < params.min_points.max(3) {
        return Err(GeometryError::NotEnoughPoints {
            got: pts.len(),
            needed: params.min_points.max(3),
        });
    }
    let n = pts.len();
    // Initial fit: ordinary TLS, then a median-based re-centring, so a minority of outliers
    // cannot drag the start too far.
    let mut w = vec![1.0; n];
    let (mut normal, mut centroid) = weighted_plane(&pts, &w).ok_or(
        GeometryError::DegenerateFit("collinear or coincident points"),
    )?;
    let mut res = vec![0.0; n];
    let mut abs_buf = vec![0.0; n];
    for iter in 0..params.iterations {
        for (r, p) in res.iter_mut().zip(&pts) {
            *r = normal.dot(&(p - centroid));
        }
        abs_buf.iter_mut().zip(&res).for_each(|(a, r)| *a = r.abs());
        let sigma = (1.4826 * median(&mut abs_buf)).max(params.min_sigma_m);
        // Start wide (3x c) and tighten, which avoids locking onto a wrong start.
        let scale = if iter < 3 {
            3.0 - iter as f64 * 2.0 / 3.0
        } else {
            1.0
        };
        let c = params.tukey_c * sigma * scale;
        for (wi, r) in w.iter_mut().zip(&res) {
            let u = r / c;
            *wi = if u.abs() < 1.0 {
                (1.0 - u * u).powi(2)
            } else {
                0.0
            };
        }
        match weighted_plane(&pts, &w) {
            Some((nn, cc)) => {
                let moved = (nn - normal).norm();
                normal = nn;
                centroid = cc;
                if moved < 1e-9 && iter >= 3 {
                    break;
                }
            }
            None => break,
        }
    }
    // Final refit on inliers.
    for (r, p) in res.iter_mut().zip(&pts) {
        *r = normal.dot(&(p - centroid));
    }
    abs_buf.iter_mut().zip(&res).for_each(|(a, r)| *a = r.abs());
    let sigma = (1.4826 * median(&mut abs_buf)).max(params.min_sigma_m);
    let thr = params.inlier_sigmas * sigma;
    let inlier_w: Vec<f64> = res
        .iter()
        .map(|r| if r.abs() <= thr { 1.0 } else { 0.0 })
        .collect();
    let n_inliers = inlier_w.iter().filter(|w| **w > 0.0).count();
    if n_inliers >= 3 {
        if let Some((nn, cc)) = weighted_plane(&pts, &inlier_w) {
            normal = nn;
            centroid = cc;
        }
    }
    let mut ss = 0.0;
    for (p, wi) in pts.iter().zip(&inlier_w) {
        if *wi > 0.0 {
            ss += normal.dot(&(p - centroid)).powi(2);
        }
    }
    let rms_residual_m = if n_inliers > 0 {
        (ss / n_inliers as f64).sqrt()
    } else {
        f64::INFINITY
    };
    if normal.z.is_nan() || normal.z <= 1e-3 {
        return Err(GeometryError::DegenerateFit(
            "plane is vertical in the levelled frame",
        ));
    }
    Ok(PlaneFit {
        normal,
        centroid,
        n_points: n,
        n_inliers,
        rms_residual_m,
    })
}

/// Slope measurement of one cell, with its quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CellSlope {
    /// The cell.
    pub cell: CellIdx,
    /// Longitudinal slope along the heading (deg, uphill positive).
    pub longitudinal_deg: f64,
    /// Lateral slope (deg, positive when rising to the left of the heading).
    pub lateral_deg: f64,
    /// Total tilt (deg).
    pub tilt_deg: f64,
    /// Points used (cell and 8 neighbours).
    pub n_points: usize,
    /// Inlier points.
    pub n_inliers: usize,
    /// RMS orthogonal residual of the inliers (m).
    pub rms_residual_m: f64,
}

/// Fits a plane and returns the slope along `heading_rad` only when the fit passes the quality gate
/// (enough points, inlier fraction, RMS residual); `Ok(None)` for a poorly observed cell.
pub fn slope_sample(
    cell: CellIdx,
    points_in_level: &[Point3<f64>],
    heading_rad: f64,
    params: &PlaneFitParams,
) -> Result<Option<CellSlope>> {
    params.check()?;
    if !heading_rad.is_finite() {
        return Err(GeometryError::NonFinite("heading_rad"));
    }
    let fit = match fit_plane_robust(points_in_level, params) {
        Ok(f) => f,
        Err(GeometryError::NotEnoughPoints { .. }) | Err(GeometryError::DegenerateFit(_)) => {
            return Ok(None)
        }
        Err(e) => return Err(e),
    };
    if fit.rms_residual_m > params.max_rms_m
        || (fit.n_inliers as f64) < params.min_inlier_frac * fit.n_points as f64
    {
        return Ok(None);
    }
    let (longitudinal_deg, lateral_deg) = fit.slopes_deg(heading_rad);
    Ok(Some(CellSlope {
        cell,
        longitudinal_deg,
        lateral_deg,
        tilt_deg: fit.tilt_deg(),
        n_points: fit.n_points,
        n_inliers: fit.n_inliers,
        rms_residual_m: fit.rms_residual_m,
    }))
}

/// Bounded per-cell store of levelled ground points, for slope over a cell and its 8 neighbours.
#[derive(Debug, Clone)]
pub struct CellPoints {
    /// Points per cell, in the levelled odom frame (m).
    pub map: CellMap<Vec<Point3<f64>>>,
    /// Maximum points kept per cell (older points are overwritten in ring order).
    pub max_points_per_cell: usize,
    counters: std::collections::BTreeMap<CellIdx, usize>,
}

impl CellPoints {
    /// Wraps a cell map, keeping at most `max_points_per_cell` (> 0) points per cell.
    pub fn new(map: CellMap<Vec<Point3<f64>>>, max_points_per_cell: usize) -> Result<Self> {
        check_param(
            max_points_per_cell > 0,
            "max_points_per_cell",
            max_points_per_cell as f64,
            "> 0",
        )?;
        Ok(Self {
            map,
            max_points_per_cell,
            counters: Default::default(),
        })
    }

    /// Adds points in the levelled odom frame (m); points outside the window or non-finite are
    /// skipped. Returns how many were stored.
    pub fn add(&mut self, points_in_level_odom: &[Point3<f64>]) -> usize {
        let grid = *self.map.grid();
        let cap = self.max_points_per_cell;
        let mut stored = 0;
        for p in points_in_level_odom {
            if !p.coords.iter().all(|c| c.is_finite()) {
                continue;
            }
            let Some(idx) = grid.cell_of_point(p) else {
                continue;
            };
            let Some(v) = self.map.get_or_insert_with(idx, Vec::new) else {
                continue;
            };
            if v.len() < cap {
                v.push(*p);
            } else {
                let k = self.counters.entry(idx).or_insert(0);
                v[*k % cap] = *p;
                *k += 1;
            }
            stored += 1;
        }
        stored
    }

    /// Like [`Self::add`], but stores at most `max_per_cell` of the given points in any one cell,
    /// evenly spread over that cell's points in their given order (a frame's points come in
    /// image order, so the kept ones cover the whole visible part of the cell). With
    /// `max_per_cell` a fraction of `max_points_per_cell`, a cell holds points from several
    /// frames instead of the tail of the last one. Returns how many were stored.
    pub fn add_spread(
        &mut self,
        points_in_level_odom: &[Point3<f64>],
        max_per_cell: usize,
    ) -> usize {
        let grid = *self.map.grid();
        let finite = |p: &Point3<f64>| p.coords.iter().all(|c| c.is_finite());
        let mut counts: std::collections::BTreeMap<CellIdx, (usize, usize)> = Default::default();
        for p in points_in_level_odom.iter().filter(|p| finite(p)) {
            if let Some(idx) = grid.cell_of_point(p) {
                counts.entry(idx).or_insert((0, 0)).0 += 1;
            }
        }
        let k = max_per_cell.max(1);
        let mut kept = Vec::with_capacity(points_in_level_odom.len().min(counts.len() * k));
        for p in points_in_level_odom.iter().filter(|p| finite(p)) {
            let Some(idx) = grid.cell_of_point(p) else {
                continue;
            };
            let Some((n, j)) = counts.get_mut(&idx) else {
                continue;
            };
            // The j-th of n points is kept when floor(j k / n) steps: k evenly spaced ones.
            if *n <= k || (*j * k) / *n != ((*j + 1) * k) / *n {
                kept.push(*p);
            }
            *j += 1;
        }
        self.add(&kept)
    }

    /// Moves the window with the robot (odom, m); evicted cells' points are dropped. Returns how many cells.
    pub fn recentre(&mut self, robot_in_odom: &nalgebra::Point2<f64>) -> usize {
        let ev = self.map.recentre(robot_in_odom);
        for (k, _) in &ev {
            self.counters.remove(k);
        }
        ev.len()
    }

    /// Points of a cell and its 8 neighbours (m).
    pub fn neighbourhood(&self, cell: CellIdx) -> Vec<Point3<f64>> {
        let mut out = Vec::new();
        for n in cell.with_neighbours() {
            if let Some(v) = self.map.get(n) {
                out.extend_from_slice(v);
            }
        }
        out
    }

    /// Slope sample of a cell along `heading_rad` (see [`slope_sample`]).
    pub fn slope(
        &self,
        cell: CellIdx,
        heading_rad: f64,
        params: &PlaneFitParams,
    ) -> Result<Option<CellSlope>> {
        slope_sample(cell, &self.neighbourhood(cell), heading_rad, params)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellGrid;
    use nalgebra::Point2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// Points on a plane rising `slope_deg` along `uphill_rad`, noisy (sigma m), over a 1.2 m square.
    fn plane_points(
        slope_deg: f64,
        uphill_rad: f64,
        sigma: f64,
        n: usize,
        seed: u64,
    ) -> Vec<Point3<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).unwrap();
        let g = slope_deg.to_radians().tan();
        (0..n)
            .map(|_| {
                let x: f64 = rng.gen_range(-0.6..0.6);
                let y: f64 = rng.gen_range(-0.6..0.6);
                let z = g * (x * uphill_rad.cos() + y * uphill_rad.sin()) + 0.3;
                Point3::new(
                    x + noise.sample(&mut rng),
                    y + noise.sample(&mut rng),
                    z + noise.sample(&mut rng),
                )
            })
            .collect()
    }

    #[test]
    fn noisy_plane_slope_within_0_3_deg() {
        for (k, (slope, uphill, heading)) in [
            (10.0, 0.3, 0.3),
            (5.0, 1.0, 1.0 + std::f64::consts::PI),
            (20.0, -2.0, -2.0 + 0.5),
        ]
        .iter()
        .enumerate()
        {
            let pts = plane_points(*slope, *uphill, 0.01, 400, k as u64);
            let fit = fit_plane_robust(&pts, &PlaneFitParams::default()).unwrap();
            let (lon, lat) = fit.slopes_deg(*heading);
            let g = slope.to_radians().tan();
            let d = heading - uphill;
            let lon_true = (g * d.cos()).atan().to_degrees();
            let lat_true = (-g * d.sin()).atan().to_degrees();
            assert!(
                (lon - lon_true).abs() < 0.3,
                "case {k}: lon {lon} vs {lon_true}"
            );
            assert!(
                (lat - lat_true).abs() < 0.3,
                "case {k}: lat {lat} vs {lat_true}"
            );
            assert!((fit.tilt_deg() - slope).abs() < 0.3);
        }
        // Downhill travel gives a negative longitudinal slope.
        let fit = fit_plane_robust(
            &plane_points(8.0, 0.0, 0.005, 300, 9),
            &PlaneFitParams::default(),
        )
        .unwrap();
        assert!(fit.slopes_deg(std::f64::consts::PI).0 < -7.7);
    }

    #[test]
    fn ten_percent_outliers_move_slope_less_than_half_degree() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let clean = plane_points(12.0, 0.7, 0.01, 450, 4);
        let base = fit_plane_robust(&clean, &PlaneFitParams::default())
            .unwrap()
            .slopes_deg(0.7)
            .0;
        let mut pts = clean.clone();
        for _ in 0..50 {
            // Spurious stereo points 0.2-0.8 m above the ground on one side (a bush, mismatches).
            let x: f64 = rng.gen_range(0.2..0.6);
            let y: f64 = rng.gen_range(-0.6..0.6);
            pts.push(Point3::new(x, y, 0.3 + rng.gen_range(0.2..0.8)));
        }
        let robust = fit_plane_robust(&pts, &PlaneFitParams::default()).unwrap();
        let lon = robust.slopes_deg(0.7).0;
        assert!((lon - base).abs() < 0.5, "robust {lon} vs clean {base}");
        assert!((lon - 12.0).abs() < 0.5);
        // A plain least-squares fit is visibly worse, so the test can fail.
        let naive = weighted_plane(&pts, &vec![1.0; pts.len()]).unwrap();
        let naive_fit = PlaneFit {
            normal: naive.0,
            centroid: naive.1,
            n_points: 0,
            n_inliers: 0,
            rms_residual_m: 0.0,
        };
        assert!((naive_fit.slopes_deg(0.7).0 - 12.0).abs() > 1.0);
    }

    #[test]
    fn tilted_imu_is_levelled() {
        // Flat ground seen from a body rolled 7 deg and pitched -9 deg, yawed 40 deg.
        let world_from_body =
            UnitQuaternion::from_euler_angles(7f64.to_radians(), -9f64.to_radians(), 0.7);
        let flat = plane_points(0.0, 0.0, 0.005, 300, 11);
        let body_from_world = world_from_body.inverse();
        let level_from_body = level_from_body(&world_from_body);
        let levelled: Vec<_> = flat
            .iter()
            .map(|p| level_from_body * (body_from_world * p))
            .collect();
        let fit = fit_plane_robust(&levelled, &PlaneFitParams::default()).unwrap();
        assert!(fit.tilt_deg() < 0.3, "tilt {}", fit.tilt_deg());
        // Without levelling, the body-frame points look tilted by ~11 deg.
        let raw: Vec<_> = flat.iter().map(|p| body_from_world * p).collect();
        assert!(
            fit_plane_robust(&raw, &PlaneFitParams::default())
                .unwrap()
                .tilt_deg()
                > 10.0
        );
        assert!((heading_rad(&world_from_body) - 0.7).abs() < 0.1);
        let (r, p, y) = level_from_body.euler_angles();
        assert!(
            (r - 7f64.to_radians()).abs() < 1e-9
                && (p + 9f64.to_radians()).abs() < 1e-9
                && y.abs() < 1e-9
        );
    }

    #[test]
    fn poor_cells_give_no_sample() {
        let p = PlaneFitParams::default();
        let few = plane_points(5.0, 0.0, 0.01, 10, 1);
        assert!(slope_sample(CellIdx::new(0, 0), &few, 0.0, &p)
            .unwrap()
            .is_none());
        let rough = plane_points(5.0, 0.0, 0.2, 300, 1);
        assert!(slope_sample(CellIdx::new(0, 0), &rough, 0.0, &p)
            .unwrap()
            .is_none());
        let good = plane_points(5.0, 0.0, 0.01, 300, 1);
        let s = slope_sample(CellIdx::new(0, 0), &good, 0.0, &p)
            .unwrap()
            .unwrap();
        assert!((s.longitudinal_deg - 5.0).abs() < 0.3);
        assert!(slope_sample(CellIdx::new(0, 0), &good, f64::NAN, &p).is_err());
        assert!(fit_plane_robust(&good, &PlaneFitParams { min_points: 2, ..p }).is_err());
        assert!(fit_plane_robust(
            &good,
            &PlaneFitParams {
                max_rms_m: 0.0,
                ..p
            }
        )
        .is_err());
        assert!(fit_plane_robust(
            &good,
            &PlaneFitParams {
                min_inlier_frac: 2.0,
                ..p
            }
        )
        .is_err());
        let line: Vec<_> = (0..50).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
        assert!(matches!(
            fit_plane_robust(&line, &p),
            Err(GeometryError::DegenerateFit(_))
        ));
    }

    #[test]
    fn add_spread_keeps_an_even_share_of_each_frame() {
        let grid = CellGrid::default();
        let map = CellMap::new(grid, 4.0).unwrap();
        let mut cp = CellPoints::new(map, 120).unwrap();
        cp.recentre(&Point2::new(0.0, 0.0));
        // One "frame": 100 points across cell (0, 0) (x = 0.002 .. 0.398), 5 in cell (1, 0).
        let frame = |z: f64| -> Vec<Point3<f64>> {
            let mut v: Vec<_> = (0..100)
                .map(|i| Point3::new(0.002 + 0.004 * i as f64, 0.2, z))
                .collect();
            v.extend((0..5).map(|i| Point3::new(0.5 + 0.01 * i as f64, 0.2, z)));
            v
        };
        assert_eq!(cp.add_spread(&frame(0.0), 20), 25);
        let c = cp.map.get(CellIdx::new(0, 0)).unwrap();
        assert_eq!(c.len(), 20);
        // Evenly spaced over the cell: every 5th point, up to its far edge.
        let xs: Vec<f64> = c.iter().map(|p| p.x).collect();
        assert!(
            (xs[0] - 0.018).abs() < 1e-9 && (xs[19] - 0.398).abs() < 1e-9,
            "{xs:?}"
        );
        assert!(xs.windows(2).all(|w| (w[1] - w[0] - 0.02).abs() < 1e-9));
        assert_eq!(cp.map.get(CellIdx::new(1, 0)).unwrap().len(), 5);
        // Six more frames: the ring holds the last six, 20 points each.
        for k in 1..=6 {
            cp.add_spread(&frame(f64::from(k)), 20);
        }
        let mut zs: Vec<i64> = cp
            .map
            .get(CellIdx::new(0, 0))
            .unwrap()
            .iter()
            .map(|p| p.z as i64)
            .collect();
        zs.sort_unstable();
        zs.dedup();
        assert_eq!(zs, vec![1, 2, 3, 4, 5, 6]);
        // Non-finite points are skipped.
        assert_eq!(cp.add_spread(&[Point3::new(f64::NAN, 0.2, 0.0)], 20), 0);
    }

    #[test]
    fn cell_points_neighbourhood_slope() {
        let grid = CellGrid::default();
        let map = CellMap::new(grid, 4.0).unwrap();
        let mut cp = CellPoints::new(map, 200).unwrap();
        cp.recentre(&Point2::new(0.0, 0.0));
        let pts: Vec<_> = plane_points(6.0, 0.0, 0.005, 2000, 2)
            .into_iter()
            .map(|p| p + Vector3::new(0.2, 0.2, 0.0))
            .collect();
        assert_eq!(cp.add(&pts), 2000);
        assert!(cp.map.iter().all(|(_, v)| v.len() <= 200));
        let s = cp
            .slope(CellIdx::new(0, 0), 0.0, &PlaneFitParams::default())
            .unwrap()
            .unwrap();
        assert!((s.longitudinal_deg - 6.0).abs() < 0.3, "{s:?}");
        assert!(cp.recentre(&Point2::new(100.0, 0.0)) > 0);
        assert!(cp.neighbourhood(CellIdx::new(0, 0)).is_empty());
    }
}
