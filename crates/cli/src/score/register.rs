//! Registration of a costmap to the truth through the robot.
//!
//! The costmap is in the robot's own odom frame (odom -> base_link of its odometry, which drifts:
//! VO scale bias, yaw drift), the truth in the true odom frame. A planner reads the costmap
//! relative to the robot's own pose, so a cell at some offset from the robot in the costmap is
//! the ground at that offset from the TRUE robot: each costmap's cells are mapped through
//! `true_pose * estimated_pose^-1` at its stamp (yaw and horizontal translation). Without the
//! robot's poses, the frames are taken as one (the drift then shifts the map against the truth).

use nalgebra::Isometry3;

use super::truth::heading_rad;

/// A horizontal rigid transform: rotation by a yaw, then a translation (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planar {
    cos: f64,
    sin: f64,
    tx_m: f64,
    ty_m: f64,
}

impl Planar {
    /// The identity.
    pub const IDENTITY: Planar = Planar {
        cos: 1.0,
        sin: 0.0,
        tx_m: 0.0,
        ty_m: 0.0,
    };

    /// The transform taking a point of the robot's estimated odom frame to the true odom frame
    /// when the robot is at `estimated` (its own odom -> base_link) and truly at `truth`.
    pub fn between(estimated: &Isometry3<f64>, truth: &Isometry3<f64>) -> Self {
        let yaw = heading_rad(truth) - heading_rad(estimated);
        let (sin, cos) = yaw.sin_cos();
        let (ex, ey) = (estimated.translation.x, estimated.translation.y);
        Planar {
            cos,
            sin,
            tx_m: truth.translation.x - (cos * ex - sin * ey),
            ty_m: truth.translation.y - (sin * ex + cos * ey),
        }
    }

    /// The point (m) in the target frame.
    pub fn apply(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        (
            self.cos * x_m - self.sin * y_m + self.tx_m,
            self.sin * x_m + self.cos * y_m + self.ty_m,
        )
    }

    /// The point (m) back in the source frame.
    pub fn invert(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (dx, dy) = (x_m - self.tx_m, y_m - self.ty_m);
        (
            self.cos * dx + self.sin * dy,
            -self.sin * dx + self.cos * dy,
        )
    }
}

/// Horizontal distance (m) and yaw difference (deg, wrapped) between two poses.
pub fn drift(estimated: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    let d = (truth.translation.x - estimated.translation.x)
        .hypot(truth.translation.y - estimated.translation.y);
    let yaw = heading_rad(truth) - heading_rad(estimated);
    (d, yaw.sin().atan2(yaw.cos()).to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn pose(x: f64, y: f64, yaw_deg: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, 0.3),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
        )
    }

    #[test]
    fn a_cell_ahead_of_the_estimated_robot_is_ahead_of_the_true_one() {
        // The robot believes it is at (10, 0) heading +x; it is truly at (9, 2) heading +y.
        let (est, truth) = (pose(10.0, 0.0, 0.0), pose(9.0, 2.0, 90.0));
        let r = Planar::between(&est, &truth);
        // 3 m ahead in its own map is 3 m ahead of the true robot: (9, 5).
        let (x, y) = r.apply(13.0, 0.0);
        assert!(
            (x - 9.0).abs() < 1e-12 && (y - 5.0).abs() < 1e-12,
            "({x}, {y})"
        );
        // 1 m to its left: (8, 2).
        let (x, y) = r.apply(10.0, 1.0);
        assert!(
            (x - 8.0).abs() < 1e-12 && (y - 2.0).abs() < 1e-12,
            "({x}, {y})"
        );
        let (bx, by) = r.invert(8.0, 2.0);
        assert!((bx - 10.0).abs() < 1e-12 && (by - 1.0).abs() < 1e-12);
        let (d, yaw) = drift(&est, &truth);
        assert!((d - 5f64.sqrt()).abs() < 1e-12 && (yaw - 90.0).abs() < 1e-9);
        assert_eq!(Planar::IDENTITY.apply(1.5, -2.0), (1.5, -2.0));
        assert_eq!(Planar::between(&est, &est).apply(4.0, 7.0), (4.0, 7.0));
    }
}
