//! Sensor models: IMU, wheel odometry, visual odometry (poses in `odom`).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::sensor_msgs::Imu;
use slipmap_msgs::tf2_msgs::TFMessage;

use super::ros::{diag3, gauss, gauss3, header, odometry, ros_quat, ros_transform, ros_vec};
use super::{Simulator, GRAVITY_MPS2};
use crate::config::SensorsConfig;
use crate::rover::RoverState;
use crate::topics;

impl Simulator {
    pub(super) fn imu(&mut self, st: &RoverState, s: &SensorsConfig, period_s: f64) -> Imu {
        let c = &s.imu;
        let rng = &mut self.rng_imu;
        self.imu_yaw_err += gauss(rng) * c.yaw_drift_deg_per_sqrt_s.to_radians() * period_s.sqrt();
        let tilt = c.tilt_noise_deg.to_radians();
        let noise_rot =
            UnitQuaternion::from_euler_angles(gauss(rng) * tilt, gauss(rng) * tilt, 0.0);
        // The reference of the reported orientation: odom, turned by the constant offset.
        let yaw_ref = if c.yaw_offset_deg != 0.0 {
            self.imu_yaw_err + c.yaw_offset_deg.to_radians()
        } else {
            self.imu_yaw_err
        };
        let odom_rot = match &self.odom_from_world {
            Some(t) => t.rotation * st.odom_from_base.rotation,
            None => st.odom_from_base.rotation,
        };
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_ref) * odom_rot * noise_rot;
        let gyro = st.angular_velocity_in_base_rps + self.gyro_bias + gauss3(rng, c.gyro_noise_rps);
        let specific = st.acceleration_in_odom_mps2 + Vector3::new(0.0, 0.0, GRAVITY_MPS2);
        let acc = st.odom_from_base.rotation.inverse() * specific
            + self.accel_bias
            + gauss3(rng, c.accel_noise_mps2);
        let yaw_sd = (c.yaw_drift_deg_per_sqrt_s.to_radians()
            * (self.tick as f64 / s.physics_rate_hz as f64).sqrt())
        .max(tilt);
        Imu {
            header: header(st.stamp_ns, topics::BASE_FRAME),
            orientation: ros_quat(&q),
            orientation_covariance: diag3([tilt * tilt, tilt * tilt, yaw_sd * yaw_sd]),
            angular_velocity: ros_vec(&gyro),
            angular_velocity_covariance: diag3([c.gyro_noise_rps.powi(2); 3]),
            linear_acceleration: ros_vec(&acc),
            linear_acceleration_covariance: diag3([c.accel_noise_mps2.powi(2); 3]),
        }
    }

    pub(super) fn wheel_odom(
        &mut self,
        st: &RoverState,
        s: &SensorsConfig,
        period_s: f64,
    ) -> Odometry {
        let r = &self.world.config.rover;
        let (wl, wr) = st.command.wheel_speeds_rps(r);
        let n = s.wheel_odom.wheel_noise_rps;
        let wl = wl + gauss(&mut self.rng_wheel) * n;
        let wr = wr + gauss(&mut self.rng_wheel) * n;
        let v = 0.5 * r.wheel_radius_m * (wl + wr);
        let w = r.wheel_radius_m * (wr - wl) / r.track_width_m;
        let (x, y, yaw) = self.wheel_pose;
        let (x, y, yaw) = if self.tick == 0 {
            (x, y, yaw)
        } else {
            let mid = yaw + 0.5 * w * period_s;
            (
                x + v * mid.cos() * period_s,
                y + v * mid.sin() * period_s,
                yaw + w * period_s,
            )
        };
        self.wheel_pose = (x, y, yaw);
        let pose = Isometry3::from_parts(
            Translation3::new(x, y, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        let sv = (r.wheel_radius_m * n).powi(2) * 0.5;
        let sw = (2.0 * r.wheel_radius_m * n / r.track_width_m).powi(2) * 0.5;
        let d = st.odometer_m.max(0.01);
        odometry(
            st.stamp_ns,
            &pose,
            &Vector3::new(v, 0.0, 0.0),
            &Vector3::new(0.0, 0.0, w),
            [0.01 * d, 0.01 * d, 1e6, 1e6, 1e6, 0.001 * d],
            [sv, 1e-6, 1e6, 1e6, 1e6, sw],
        )
    }

    pub(super) fn visual_odom(
        &mut self,
        st: &RoverState,
        s: &SensorsConfig,
        period_s: f64,
    ) -> (Odometry, TFMessage) {
        let c = &s.vo;
        let rel_true = self.vo_prev_true.inverse() * st.odom_from_base;
        self.vo_prev_true = st.odom_from_base;
        let t = rel_true.translation.vector;
        let dist = t.norm();
        let rng = &mut self.rng_vo;
        let sd = c.translation_noise_frac * dist + c.translation_noise_m;
        let t_noisy = t * self.vo_scale + gauss3(rng, sd);
        let rot_noise =
            UnitQuaternion::from_scaled_axis(gauss3(rng, c.rotation_noise_deg.to_radians()));
        let rel = Isometry3::from_parts(Translation3::from(t_noisy), rel_true.rotation * rot_noise);
        let (lin, ang) = if self.tick == 0 {
            (Vector3::zeros(), Vector3::zeros())
        } else {
            (t_noisy / period_s, rel.rotation.scaled_axis() / period_s)
        };
        if self.tick > 0 {
            self.vo_pose *= rel;
        }
        let sv = (sd / period_s).powi(2);
        let sr = (c.rotation_noise_deg.to_radians() / period_s).powi(2);
        let d = st.odometer_m.max(0.01);
        let odo = odometry(
            st.stamp_ns,
            &self.vo_pose,
            &lin,
            &ang,
            [
                (0.01 * d).powi(2) + 1e-6,
                (0.01 * d).powi(2) + 1e-6,
                (0.01 * d).powi(2) + 1e-6,
                1e-4,
                1e-4,
                1e-4 * d,
            ],
            [sv, sv, sv, sr, sr, sr],
        );
        let tf = TFMessage {
            transforms: vec![ros_transform(
                st.stamp_ns,
                topics::ODOM_FRAME,
                topics::BASE_FRAME,
                &self.vo_pose,
            )],
        };
        (odo, tf)
    }
}
