//! The simulator's ground truth as domain types: the truth grid (class, elevation and plane
//! gradient per cell), the noise-free slip curve per terrain, and the true pose track.

use anyhow::{bail, ensure};
use nalgebra::Isometry3;

use super::grid::GridFrame;

/// Why a cell could not be given a true slip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellMiss {
    /// The point is outside the truth grid.
    OutsideGrid,
    /// A truth layer is NaN (or infinite) there.
    NanTruth,
    /// The cell's terrain class has no curve.
    UnknownClass,
}

/// Truth of one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthCell {
    /// Terrain class id (index into the curves by `class_id`).
    pub class_id: u8,
    /// Elevation in odom (m).
    pub elevation_m: f64,
    /// Plane gradient dz/dx along odom x.
    pub dzdx: f64,
    /// Plane gradient dz/dy along odom y.
    pub dzdy: f64,
}

impl TruthCell {
    /// Slope (deg, uphill positive) along a heading (rad from odom x):
    /// atan(dzdx cos h + dzdy sin h).
    pub fn slope_along_deg(&self, heading_rad: f64) -> f64 {
        let (s, c) = heading_rad.sin_cos();
        (self.dzdx * c + self.dzdy * s).atan().to_degrees()
    }
}

/// The truth grid: layers in grid_map layout over a possibly rotated, offset [`GridFrame`].
/// The gradient layers are along the grid's own axes; [`TruthGrid::cell`] turns them into odom.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthGrid {
    frame: GridFrame,
    z_offset_m: f64,
    class_id: Vec<f32>,
    elevation_m: Vec<f32>,
    dzdx: Vec<f32>,
    dzdy: Vec<f32>,
}

impl TruthGrid {
    /// Builds the grid; every layer must have `frame.n_cells()` values (column-major). The
    /// elevation layer is relative to the grid pose's z, `z_offset_m`.
    pub fn new(
        frame: GridFrame,
        z_offset_m: f64,
        class_id: Vec<f32>,
        elevation_m: Vec<f32>,
        dzdx: Vec<f32>,
        dzdy: Vec<f32>,
    ) -> anyhow::Result<Self> {
        let n = frame.n_cells();
        for (name, l) in [
            ("terrain_class", &class_id),
            ("elevation_m", &elevation_m),
            ("dzdx", &dzdx),
            ("dzdy", &dzdy),
        ] {
            ensure!(
                l.len() == n,
                "truth grid layer {name} has {} values, expected {} x {} = {n}",
                l.len(),
                frame.rows,
                frame.cols
            );
        }
        ensure!(z_offset_m.is_finite(), "truth grid pose z is not finite");
        Ok(Self {
            frame,
            z_offset_m,
            class_id,
            elevation_m,
            dzdx,
            dzdy,
        })
    }

    /// Elevation (m, odom) of the truth cell containing a point, if finite.
    pub fn elevation_at(&self, x_m: f64, y_m: f64) -> Option<f64> {
        let (r, c) = self.frame.index_of(x_m, y_m)?;
        let z = f64::from(self.elevation_m[self.frame.data_index(r, c)]);
        z.is_finite().then_some(z + self.z_offset_m)
    }

    /// Truth of the cell containing a point (gradient along odom axes).
    pub fn cell(&self, x_m: f64, y_m: f64) -> Result<TruthCell, CellMiss> {
        let (r, c) = self.frame.index_of(x_m, y_m).ok_or(CellMiss::OutsideGrid)?;
        let i = self.frame.data_index(r, c);
        let v = [
            self.class_id[i],
            self.elevation_m[i],
            self.dzdx[i],
            self.dzdy[i],
        ]
        .map(f64::from);
        if v.iter().any(|x| !x.is_finite()) {
            return Err(CellMiss::NanTruth);
        }
        let class = v[0].round();
        if !(0.0..=255.0).contains(&class) {
            return Err(CellMiss::UnknownClass);
        }
        let (dzdx, dzdy) = self.frame.vector_to_odom(v[2], v[3]);
        Ok(TruthCell {
            class_id: class as u8,
            elevation_m: v[1] + self.z_offset_m,
            dzdx,
            dzdy,
        })
    }
}

/// A terrain's noise-free slip curve, piecewise linear in slope.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Terrain name.
    pub name: String,
    /// Class id in the truth grid.
    pub class_id: u8,
    slope_deg: Vec<f64>,
    slip_pct: Vec<f64>,
}

impl Curve {
    /// Checks: at least one point, equal lengths, finite values, strictly increasing slopes.
    pub fn new(
        name: &str,
        class_id: u8,
        slope_deg: Vec<f64>,
        slip_pct: Vec<f64>,
    ) -> anyhow::Result<Self> {
        ensure!(
            !slope_deg.is_empty() && slope_deg.len() == slip_pct.len(),
            "curve of {name}: {} slopes and {} slips",
            slope_deg.len(),
            slip_pct.len()
        );
        ensure!(
            slope_deg.iter().chain(&slip_pct).all(|v| v.is_finite()),
            "curve of {name} has non-finite values"
        );
        ensure!(
            slope_deg.windows(2).all(|w| w[0] < w[1]),
            "curve of {name}: slopes are not strictly increasing"
        );
        Ok(Self {
            name: name.to_string(),
            class_id,
            slope_deg,
            slip_pct,
        })
    }

    /// Slip (%) at a slope: linear interpolation, the end values beyond the sampled range.
    pub fn slip_at(&self, slope_deg: f64) -> f64 {
        let (s, p) = (&self.slope_deg, &self.slip_pct);
        let n = s.len();
        if slope_deg <= s[0] {
            return p[0];
        }
        if slope_deg >= s[n - 1] {
            return p[n - 1];
        }
        let i = s.partition_point(|x| *x <= slope_deg).clamp(1, n - 1);
        let t = (slope_deg - s[i - 1]) / (s[i] - s[i - 1]);
        p[i - 1] + t * (p[i] - p[i - 1])
    }
}

/// Every terrain's curve, by class id.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthCurves {
    curves: Vec<Curve>,
}

impl TruthCurves {
    /// At least one curve, class ids distinct; kept in class-id order.
    pub fn new(mut curves: Vec<Curve>) -> anyhow::Result<Self> {
        ensure!(!curves.is_empty(), "no terrain curves");
        curves.sort_by_key(|c| c.class_id);
        if let Some(w) = curves.windows(2).find(|w| w[0].class_id == w[1].class_id) {
            bail!(
                "two terrain curves with class id {} ({} and {})",
                w[0].class_id,
                w[0].name,
                w[1].name
            );
        }
        Ok(Self { curves })
    }

    /// The curve of a class.
    pub fn get(&self, class_id: u8) -> Option<&Curve> {
        self.curves
            .binary_search_by_key(&class_id, |c| c.class_id)
            .ok()
            .map(|i| &self.curves[i])
    }

    /// Curves in class-id order.
    pub fn iter(&self) -> impl Iterator<Item = &Curve> {
        self.curves.iter()
    }

    /// The terrain-blind prediction: mean over all terrains of their curves at a slope.
    pub fn terrain_blind_at(&self, slope_deg: f64) -> f64 {
        let sum: f64 = self.curves.iter().map(|c| c.slip_at(slope_deg)).sum();
        sum / self.curves.len() as f64
    }
}

/// Why no true pose was found for a stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseMiss {
    /// Before the first or after the last pose.
    OutsideRange,
    /// Inside the range but the nearest pose is more than the allowed gap away.
    Gap,
}

/// True poses odom_from_base in stamp order.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseTrack {
    stamps_ns: Vec<i64>,
    poses: Vec<Isometry3<f64>>,
    max_gap_ns: i64,
}

impl PoseTrack {
    /// Sorts the poses by stamp (stable: the first of equal stamps is found first); `max_gap_ns`
    /// is the farthest a nearest pose may be.
    pub fn new(mut poses: Vec<(i64, Isometry3<f64>)>, max_gap_ns: i64) -> anyhow::Result<Self> {
        ensure!(!poses.is_empty(), "no true poses");
        poses.sort_by_key(|p| p.0);
        let (stamps_ns, poses) = poses.into_iter().unzip();
        Ok(Self {
            stamps_ns,
            poses,
            max_gap_ns,
        })
    }

    /// First and last stamp (ns).
    pub fn range_ns(&self) -> (i64, i64) {
        (self.stamps_ns[0], self.stamps_ns[self.stamps_ns.len() - 1])
    }

    /// The pose nearest in time (the earlier one on a tie).
    pub fn nearest(&self, stamp_ns: i64) -> Result<&Isometry3<f64>, PoseMiss> {
        let (a, b) = self.range_ns();
        if stamp_ns < a || stamp_ns > b {
            return Err(PoseMiss::OutsideRange);
        }
        let i = self.stamps_ns.partition_point(|t| *t < stamp_ns);
        let j = if i == 0 {
            0
        } else if i == self.stamps_ns.len()
            || stamp_ns - self.stamps_ns[i - 1] <= self.stamps_ns[i] - stamp_ns
        {
            i - 1
        } else {
            i
        };
        if (self.stamps_ns[j] - stamp_ns).abs() > self.max_gap_ns {
            return Err(PoseMiss::Gap);
        }
        Ok(&self.poses[j])
    }
}

/// Heading (rad from odom x) of a base pose: its x axis projected on the odom plane.
pub fn heading_rad(odom_from_base: &Isometry3<f64>) -> f64 {
    let x = odom_from_base.rotation * nalgebra::Vector3::x();
    x.y.atan2(x.x)
}

/// Everything the scorer compares against.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// The truth grid.
    pub grid: TruthGrid,
    /// The noise-free curves.
    pub curves: TruthCurves,
    /// The true pose track.
    pub poses: PoseTrack,
    /// The robot's own odom -> base_link (its odometry on /tf), through which every costmap is
    /// registered to the truth (`score::register`); `None`: the frames are taken as one.
    pub robot_poses: Option<PoseTrack>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn curve_interpolates_linearly_and_clamps() {
        let c = Curve::new("sand", 1, vec![-10.0, 0.0, 10.0], vec![-5.0, 0.0, 40.0]).unwrap();
        assert!((c.slip_at(2.5) - 10.0).abs() < 1e-12);
        assert!((c.slip_at(-5.0) + 2.5).abs() < 1e-12);
        assert!((c.slip_at(0.0)).abs() < 1e-12);
        assert!((c.slip_at(10.0) - 40.0).abs() < 1e-12);
        assert!((c.slip_at(25.0) - 40.0).abs() < 1e-12);
        assert!((c.slip_at(-30.0) + 5.0).abs() < 1e-12);
        assert!(Curve::new("x", 0, vec![1.0, 1.0], vec![0.0, 0.0]).is_err());
        assert!(Curve::new("x", 0, vec![1.0], vec![]).is_err());
        assert!(Curve::new("x", 0, vec![f64::NAN], vec![0.0]).is_err());
    }

    #[test]
    fn terrain_blind_is_the_mean_of_the_curves() {
        let a = Curve::new("a", 0, vec![0.0, 10.0], vec![0.0, 10.0]).unwrap();
        let b = Curve::new("b", 3, vec![0.0, 10.0], vec![20.0, 60.0]).unwrap();
        let cs = TruthCurves::new(vec![b, a]).unwrap();
        // At 5 deg: a = 5, b = 40 -> 22.5.
        assert!((cs.terrain_blind_at(5.0) - 22.5).abs() < 1e-12);
        assert_eq!(cs.get(3).unwrap().name, "b");
        assert!(cs.get(1).is_none());
        let dup = Curve::new("c", 0, vec![0.0], vec![0.0]).unwrap();
        let a2 = Curve::new("a", 0, vec![0.0], vec![0.0]).unwrap();
        assert!(TruthCurves::new(vec![a2, dup]).is_err());
    }

    #[test]
    fn rotated_grid_gradient_is_turned_into_odom() {
        // One cell, grid turned +90 deg: a gradient along the grid's x points along odom +y.
        let frame = GridFrame::new(0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.4, 1, 1).unwrap();
        let g = TruthGrid::new(frame, 1.5, vec![2.0], vec![0.25], vec![0.1], vec![0.0]).unwrap();
        let c = g.cell(0.1, 0.1).unwrap();
        assert_eq!(c.class_id, 2);
        assert!((c.elevation_m - 1.75).abs() < 1e-9);
        assert!(c.dzdx.abs() < 1e-9 && (c.dzdy - 0.1).abs() < 1e-7);
        // Driving along odom +y climbs atan(0.1); along odom +x is flat.
        let up = c.slope_along_deg(std::f64::consts::FRAC_PI_2);
        assert!((up - 0.1f64.atan().to_degrees()).abs() < 1e-5, "{up}");
        assert!(c.slope_along_deg(0.0).abs() < 1e-6);
        assert_eq!(g.cell(0.3, 0.0), Err(CellMiss::OutsideGrid));
        let nan = TruthGrid::new(frame, 0.0, vec![f32::NAN], vec![0.0], vec![0.0], vec![0.0]);
        assert_eq!(nan.unwrap().cell(0.0, 0.0), Err(CellMiss::NanTruth));
        assert!(TruthGrid::new(frame, 0.0, vec![], vec![0.0], vec![0.0], vec![0.0]).is_err());
    }

    fn pose(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    #[test]
    fn nearest_pose_and_range() {
        let t = PoseTrack::new(
            vec![
                (200, pose(2.0, 0.0)),
                (100, pose(1.0, 0.0)),
                (400, pose(4.0, 0.0)),
            ],
            150,
        )
        .unwrap();
        assert_eq!(t.range_ns(), (100, 400));
        assert!((t.nearest(140).unwrap().translation.x - 1.0).abs() < 1e-12);
        assert!((t.nearest(150).unwrap().translation.x - 1.0).abs() < 1e-12);
        assert!((t.nearest(160).unwrap().translation.x - 2.0).abs() < 1e-12);
        assert!((t.nearest(400).unwrap().translation.x - 4.0).abs() < 1e-12);
        assert_eq!(t.nearest(99), Err(PoseMiss::OutsideRange));
        assert_eq!(t.nearest(401), Err(PoseMiss::OutsideRange));
        let gappy = PoseTrack::new(vec![(0, pose(0.0, 0.0)), (1000, pose(1.0, 0.0))], 100);
        assert_eq!(gappy.unwrap().nearest(500), Err(PoseMiss::Gap));
    }

    #[test]
    fn heading_ignores_pitch() {
        let p = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, -0.3, 1.0),
        );
        assert!((heading_rad(&p) - 1.0).abs() < 1e-12);
    }
}
