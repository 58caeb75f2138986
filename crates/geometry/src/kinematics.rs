//! Differential-drive rover kinematics: the commanded (kinematic) forward velocity from wheel
//! speeds, and the actual forward velocity from visual odometry, both along base_link's x axis.

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_param, Result};

/// Differential-drive geometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DiffDrive {
    /// Wheel radius (m).
    pub wheel_radius_m: f64,
    /// Distance between left and right wheel contact lines (m).
    pub track_width_m: f64,
}

impl DiffDrive {
    /// Builds the model, checking both lengths are finite and > 0.
    pub fn new(wheel_radius_m: f64, track_width_m: f64) -> Result<Self> {
        check_param(
            wheel_radius_m.is_finite() && wheel_radius_m > 0.0,
            "wheel_radius_m",
            wheel_radius_m,
            "finite and > 0",
        )?;
        check_param(
            track_width_m.is_finite() && track_width_m > 0.0,
            "track_width_m",
            track_width_m,
            "finite and > 0",
        )?;
        Ok(Self {
            wheel_radius_m,
            track_width_m,
        })
    }

    /// Kinematic forward speed (m/s) from left and right wheel angular speeds (rad/s).
    pub fn forward_speed_mps(&self, left_rad_s: f64, right_rad_s: f64) -> f64 {
        0.5 * self.wheel_radius_m * (left_rad_s + right_rad_s)
    }

    /// Kinematic yaw rate (rad/s, counter-clockwise positive) from wheel angular speeds (rad/s).
    pub fn yaw_rate_rad_s(&self, left_rad_s: f64, right_rad_s: f64) -> f64 {
        self.wheel_radius_m * (right_rad_s - left_rad_s) / self.track_width_m
    }
}

/// Forward speed (m/s) of a twist given in base_link (nav_msgs/Odometry child frame): its x component.
pub fn forward_speed_from_twist(linear_in_base_mps: &Vector3<f64>) -> f64 {
    linear_in_base_mps.x
}

/// Forward speed (m/s) of a velocity given in odom, projected on base_link's x axis.
pub fn forward_speed_in_odom(
    velocity_in_odom_mps: &Vector3<f64>,
    odom_from_base: &Isometry3<f64>,
) -> f64 {
    let fwd_in_odom = odom_from_base.rotation * Vector3::x();
    velocity_in_odom_mps.dot(&fwd_in_odom)
}

/// Forward speed (m/s) between two poses `dt_s` apart: the displacement expressed in the first
/// pose's base_link, x component, over `dt_s`; `None` when `dt_s` is not > 0.
pub fn forward_speed_from_poses(
    odom_from_base_0: &Isometry3<f64>,
    odom_from_base_1: &Isometry3<f64>,
    dt_s: f64,
) -> Option<f64> {
    if dt_s.is_nan() || dt_s <= 0.0 {
        return None;
    }
    let base0_from_base1 = odom_from_base_0.inverse() * odom_from_base_1;
    Some(base0_from_base1.translation.vector.x / dt_s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use proptest::prelude::*;

    #[test]
    fn diff_drive_speeds() {
        let dd = DiffDrive::new(0.1, 0.5).unwrap();
        assert!((dd.forward_speed_mps(5.0, 5.0) - 0.5).abs() < 1e-12);
        assert!((dd.forward_speed_mps(-2.0, 2.0)).abs() < 1e-12);
        assert!((dd.yaw_rate_rad_s(-2.0, 2.0) - 0.8).abs() < 1e-12);
        assert!(DiffDrive::new(0.0, 0.5).is_err());
        assert!(DiffDrive::new(0.1, f64::NAN).is_err());
    }

    #[test]
    fn vo_speed_along_forward_axis() {
        let yaw: f64 = 0.9;
        let odom_from_base = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        let v = Vector3::new(yaw.cos(), yaw.sin(), 0.0) * 0.3
            + Vector3::new(-yaw.sin(), yaw.cos(), 0.0) * 0.1;
        assert!((forward_speed_in_odom(&v, &odom_from_base) - 0.3).abs() < 1e-12);
        let step = Isometry3::from_parts(
            Translation3::new(0.05, 0.01, 0.0),
            UnitQuaternion::identity(),
        );
        let s = forward_speed_from_poses(&odom_from_base, &(odom_from_base * step), 0.1).unwrap();
        assert!((s - 0.5).abs() < 1e-12);
        assert!(forward_speed_from_poses(&odom_from_base, &odom_from_base, 0.0).is_none());
    }

    proptest! {
        #[test]
        fn a_from_b_times_b_from_a_is_identity(
            x in -50.0f64..50.0, y in -50.0f64..50.0, z in -5.0f64..5.0,
            r in -3.0f64..3.0, p in -1.5f64..1.5, w in -3.0f64..3.0,
        ) {
            let a_from_b = Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(r, p, w));
            let b_from_a = a_from_b.inverse();
            let id = a_from_b * b_from_a;
            prop_assert!(id.translation.vector.norm() < 1e-9);
            prop_assert!(id.rotation.angle() < 1e-9);
        }
    }
}
