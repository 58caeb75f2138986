//! Sensor models and rates of the world yaml (`sensors:`), with their documented defaults.

use serde::{Deserialize, Serialize};

use super::{non_negative, positive};
use crate::error::{invalid, Result};

/// Sensor models, rates and the base tick of the simulation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorsConfig {
    /// Physics tick rate (Hz, at most 1e6); every sensor rate must divide it. Tick k is stamped
    /// `start_stamp_ns + floor(k * 1e9 / physics_rate_hz)` ns (exact multiples of the period
    /// when the rate divides 1e9, e.g. 100 or 1000; 1200 Hz allows 12 and 15 Hz cameras).
    /// Default 100.
    pub physics_rate_hz: u32,
    /// Stamp of the first tick (ns). Default 1e9 (stamp 0 means "unset" in ROS).
    pub start_stamp_ns: u64,
    /// Stereo camera.
    pub camera: CameraConfig,
    /// IMU.
    pub imu: ImuConfig,
    /// Wheel odometry (kinematic, commanded velocity).
    pub wheel_odom: WheelOdomConfig,
    /// Visual odometry (actual motion + noise + drift).
    pub vo: VoConfig,
    /// Rate of /sim/truth/pose and /sim/truth/slip (Hz). Default 20.
    pub truth_rate_hz: u32,
    /// Rate of /clock (Hz). Default 100.
    pub clock_rate_hz: u32,
}

impl Default for SensorsConfig {
    fn default() -> Self {
        Self {
            physics_rate_hz: 100,
            start_stamp_ns: 1_000_000_000,
            camera: CameraConfig::default(),
            imu: ImuConfig::default(),
            wheel_odom: WheelOdomConfig::default(),
            vo: VoConfig::default(),
            truth_rate_hz: 20,
            clock_rate_hz: 100,
        }
    }
}

/// Image encoding of the rendered stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Encoding {
    /// 8-bit grey (as Mars rover navigation cameras).
    Mono8,
    /// 8-bit red, green, blue.
    Rgb8,
    /// 8-bit blue, green, red (the rgb8 image with the first and third bytes of every pixel
    /// swapped).
    Bgr8,
}

impl Encoding {
    /// The ROS `sensor_msgs/Image.encoding` string.
    pub fn ros_name(self) -> &'static str {
        match self {
            Encoding::Mono8 => "mono8",
            Encoding::Rgb8 => "rgb8",
            Encoding::Bgr8 => "bgr8",
        }
    }
    /// Bytes per pixel.
    pub fn channels(self) -> usize {
        match self {
            Encoding::Mono8 => 1,
            Encoding::Rgb8 | Encoding::Bgr8 => 3,
        }
    }
}

impl std::str::FromStr for Encoding {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "mono8" => Ok(Encoding::Mono8),
            "rgb8" => Ok(Encoding::Rgb8),
            "bgr8" => Ok(Encoding::Bgr8),
            other => Err(format!(
                "unknown encoding `{other}` (use mono8, rgb8 or bgr8)"
            )),
        }
    }
}

/// A rectified stereo pair on a mast, pitched down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Render and publish images (false: only odometry, IMU and truth; for fast tests). Default true.
    pub enabled: bool,
    /// Image width (px). Default 640.
    pub width: u32,
    /// Image height (px). Default 480.
    pub height: u32,
    /// Horizontal field of view (deg). Default 70.
    pub hfov_deg: f64,
    /// Stereo baseline (m). Default 0.12.
    pub baseline_m: f64,
    /// Left camera centre in `base_link` (m). Default [0.2, 0.06, 1.0].
    pub mount_xyz_m: [f64; 3],
    /// Downward pitch of the cameras (deg). Default 35.
    pub pitch_down_deg: f64,
    /// Frame rate (Hz). Default 10.
    pub rate_hz: u32,
    /// Image encoding. Default mono8.
    pub encoding: Encoding,
    /// Pixel noise standard deviation (grey levels). Default 2.
    pub noise_std_dn: f64,
    /// Sun elevation above the horizon (deg). Default 50.
    pub sun_elevation_deg: f64,
    /// Sun azimuth, counter-clockwise from odom x (deg). Default 135.
    pub sun_azimuth_deg: f64,
    /// Ambient share of the lighting (0..1). Default 0.35.
    pub ambient: f64,
    /// Farthest rendered distance (m); beyond is sky. Default 60.
    pub max_range_m: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            width: 640,
            height: 480,
            hfov_deg: 70.0,
            baseline_m: 0.12,
            mount_xyz_m: [0.2, 0.06, 1.0],
            pitch_down_deg: 35.0,
            rate_hz: 10,
            encoding: Encoding::Mono8,
            noise_std_dn: 2.0,
            sun_elevation_deg: 50.0,
            sun_azimuth_deg: 135.0,
            ambient: 0.35,
            max_range_m: 60.0,
        }
    }
}

impl CameraConfig {
    /// Focal length (px) from the width and horizontal field of view.
    pub fn fx_px(&self) -> f64 {
        0.5 * self.width as f64 / (0.5 * self.hfov_deg.to_radians()).tan()
    }
    /// Principal point (px): the image centre, (w-1)/2, (h-1)/2.
    pub fn principal_px(&self) -> (f64, f64) {
        (
            (self.width as f64 - 1.0) * 0.5,
            (self.height as f64 - 1.0) * 0.5,
        )
    }
}

/// IMU noise model (white noise plus a constant bias drawn per run).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuConfig {
    /// Rate (Hz). Default 100.
    pub rate_hz: u32,
    /// Gyro white noise (rad/s). Default 0.003.
    pub gyro_noise_rps: f64,
    /// Gyro bias standard deviation (rad/s). Default 0.001.
    pub gyro_bias_rps: f64,
    /// Accelerometer white noise (m/s^2). Default 0.03.
    pub accel_noise_mps2: f64,
    /// Accelerometer bias standard deviation (m/s^2). Default 0.02.
    pub accel_bias_mps2: f64,
    /// Orientation (AHRS) roll/pitch noise (deg). Default 0.2.
    pub tilt_noise_deg: f64,
    /// Orientation yaw random-walk (deg/sqrt(s)). Default 0.05.
    pub yaw_drift_deg_per_sqrt_s: f64,
    /// Constant yaw offset of the orientation's reference from `odom` (deg): the reported
    /// orientation is Rz(offset + drift) * odom_from_base (roll and pitch stay true, as of an
    /// AHRS whose heading reference is not the odometry's). Default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub yaw_offset_deg: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100,
            gyro_noise_rps: 0.003,
            gyro_bias_rps: 0.001,
            accel_noise_mps2: 0.03,
            accel_bias_mps2: 0.02,
            tilt_noise_deg: 0.2,
            yaw_drift_deg_per_sqrt_s: 0.05,
            yaw_offset_deg: 0.0,
        }
    }
}

/// Wheel-encoder odometry: kinematic velocity from the commanded wheel speeds plus encoder noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WheelOdomConfig {
    /// Rate (Hz). Default 20.
    pub rate_hz: u32,
    /// Wheel angular speed noise (rad/s). Default 0.01.
    pub wheel_noise_rps: f64,
}

impl Default for WheelOdomConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20,
            wheel_noise_rps: 0.01,
        }
    }
}

/// Visual odometry: the true motion between frames with relative noise, scale bias and drift.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VoConfig {
    /// Rate (Hz). Default 10.
    pub rate_hz: u32,
    /// Translation noise per frame, relative to the distance moved (fraction). Default 0.01.
    pub translation_noise_frac: f64,
    /// Translation noise per frame, absolute (m). Default 0.001.
    pub translation_noise_m: f64,
    /// Rotation noise per frame (deg). Default 0.05.
    pub rotation_noise_deg: f64,
    /// Standard deviation of the per-run scale bias (fraction). Default 0.005.
    pub scale_bias_frac: f64,
}

impl Default for VoConfig {
    fn default() -> Self {
        Self {
            rate_hz: 10,
            translation_noise_frac: 0.01,
            translation_noise_m: 0.001,
            rotation_noise_deg: 0.05,
            scale_bias_frac: 0.005,
        }
    }
}

fn divides(field: &str, rate_hz: u32, physics_rate_hz: u32) -> Result<()> {
    if rate_hz == 0 || !physics_rate_hz.is_multiple_of(rate_hz) {
        Err(invalid(
            field,
            rate_hz,
            &format!("> 0 and a divisor of physics_rate_hz ({physics_rate_hz})"),
        ))
    } else {
        Ok(())
    }
}

impl SensorsConfig {
    /// Checks rates, image size and noise levels.
    pub fn check(&self) -> Result<()> {
        let p = self.physics_rate_hz;
        if p == 0 || p > 1_000_000 {
            return Err(invalid(
                "sensors.physics_rate_hz",
                p,
                "in 1..=1000000 (ticks of at least 1 us)",
            ));
        }
        divides("sensors.camera.rate_hz", self.camera.rate_hz, p)?;
        divides("sensors.imu.rate_hz", self.imu.rate_hz, p)?;
        divides("sensors.wheel_odom.rate_hz", self.wheel_odom.rate_hz, p)?;
        divides("sensors.vo.rate_hz", self.vo.rate_hz, p)?;
        divides("sensors.truth_rate_hz", self.truth_rate_hz, p)?;
        divides("sensors.clock_rate_hz", self.clock_rate_hz, p)?;
        let c = &self.camera;
        if c.width < 8 || c.height < 8 || c.width > 8192 || c.height > 8192 {
            return Err(invalid(
                "sensors.camera.width/height",
                format!("{}x{}", c.width, c.height),
                "between 8 and 8192 px",
            ));
        }
        if !(c.hfov_deg > 1.0 && c.hfov_deg < 170.0) {
            return Err(invalid(
                "sensors.camera.hfov_deg",
                c.hfov_deg,
                "in (1, 170)",
            ));
        }
        positive("sensors.camera.baseline_m", c.baseline_m)?;
        positive("sensors.camera.max_range_m", c.max_range_m)?;
        non_negative("sensors.camera.noise_std_dn", c.noise_std_dn)?;
        if !(0.0..=1.0).contains(&c.ambient) {
            return Err(invalid("sensors.camera.ambient", c.ambient, "in [0, 1]"));
        }
        if c.mount_xyz_m.iter().any(|v| !v.is_finite()) || !c.pitch_down_deg.is_finite() {
            return Err(invalid(
                "sensors.camera.mount_xyz_m/pitch_down_deg",
                format!("{:?} {}", c.mount_xyz_m, c.pitch_down_deg),
                "finite",
            ));
        }
        let i = &self.imu;
        if !i.yaw_offset_deg.is_finite() {
            return Err(invalid(
                "sensors.imu.yaw_offset_deg",
                i.yaw_offset_deg,
                "finite",
            ));
        }
        for (f, v) in [
            ("sensors.imu.gyro_noise_rps", i.gyro_noise_rps),
            ("sensors.imu.gyro_bias_rps", i.gyro_bias_rps),
            ("sensors.imu.accel_noise_mps2", i.accel_noise_mps2),
            ("sensors.imu.accel_bias_mps2", i.accel_bias_mps2),
            ("sensors.imu.tilt_noise_deg", i.tilt_noise_deg),
            (
                "sensors.imu.yaw_drift_deg_per_sqrt_s",
                i.yaw_drift_deg_per_sqrt_s,
            ),
            (
                "sensors.wheel_odom.wheel_noise_rps",
                self.wheel_odom.wheel_noise_rps,
            ),
            (
                "sensors.vo.translation_noise_frac",
                self.vo.translation_noise_frac,
            ),
            (
                "sensors.vo.translation_noise_m",
                self.vo.translation_noise_m,
            ),
            ("sensors.vo.rotation_noise_deg", self.vo.rotation_noise_deg),
            ("sensors.vo.scale_bias_frac", self.vo.scale_bias_frac),
        ] {
            non_negative(f, v)?;
        }
        Ok(())
    }
}
