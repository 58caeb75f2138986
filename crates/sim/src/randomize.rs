//! Randomized worlds for held-out testing: `slipmap sim --randomize N` draws a whole world and
//! robot from seed N, deterministically (same N, same [`WorldConfig`], same bag bytes).
//!
//! What is drawn (see crates/sim/README.md, "Randomized worlds"):
//! - camera: encoding mono8 / rgb8 / bgr8, resolution 320x240 .. 1024x768 (4:3), horizontal
//!   field of view 50-90 deg, baseline 0.09-0.3 m, height 0.6-1.5 m, pitch down 5-25 deg;
//! - rates: image 5-15 Hz (VO at the image rate), IMU 50-200 Hz, wheel odometry 10-50 Hz, on a
//!   1200 Hz physics tick (a common multiple of all of them);
//! - noise: VO noise, scale bias and drift, IMU noise and a constant IMU yaw offset, wheel noise,
//!   slip noise and outliers on 0-5 % of the cell traversals;
//! - the `odom` frame 50-400 m from the start pose and turned by 20-180 deg (start yaw in odom
//!   at least 15 deg from 0);
//! - 3-5 terrains from different photo sources ([`photos`]) with curves from [`curves`], laid
//!   out as a Voronoi mosaic of 2.5-4.5 m cells around a looped path ([`layout`]) that turns in
//!   place at its sharp corners; heightmap from the real DEM or synthetic hills, scaled so the
//!   loop's steepest slope is 15-20 deg.
//!
//! Seeds 0-999 draw only TUNING photos, seeds >= 1000 only HELD-OUT photos ([`photos`]).

pub mod curves;
pub mod layout;
pub mod photos;
mod yaml;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use self::photos::{PhotoSet, HELD_OUT_FIRST_SEED, MARS_SPLIT_X_PX};
use crate::config::{
    CameraConfig, ClassMapConfig, Encoding, ImuConfig, OdomFrameConfig, PatchConfig, RoverConfig,
    SensorsConfig, SlipNoiseConfig, TerrainConfig, VoConfig, WheelOdomConfig, WorldConfig,
};
use crate::error::{Result, SimError};
use crate::rover::wrap_angle;
use crate::terrain::mix64;
use crate::world::CELL_M;

/// Image sizes a randomized camera draws from (4:3).
pub const RESOLUTIONS: [(u32, u32); 7] = [
    (320, 240),
    (384, 288),
    (448, 336),
    (512, 384),
    (640, 480),
    (800, 600),
    (1024, 768),
];
/// Image (and VO) rates (Hz).
pub const IMAGE_RATES_HZ: [u32; 6] = [5, 6, 8, 10, 12, 15];
/// IMU rates (Hz).
pub const IMU_RATES_HZ: [u32; 8] = [50, 60, 75, 80, 100, 120, 150, 200];
/// Wheel-odometry rates (Hz).
pub const WHEEL_RATES_HZ: [u32; 11] = [10, 12, 15, 16, 20, 24, 25, 30, 40, 48, 50];
/// Physics tick of randomized worlds (Hz): a multiple of every rate above.
pub const PHYSICS_RATE_HZ: u32 = 1200;

/// The shared data folder: `$SLIPMAP_SHARED_DATA`, else `../shared/data` from the working
/// directory, else the one beside this source tree; None when none exists.
pub fn default_data_dir() -> Option<PathBuf> {
    let mut candidates = Vec::new();
    if let Some(p) = std::env::var_os("SLIPMAP_SHARED_DATA") {
        candidates.push(PathBuf::from(p));
    }
    candidates.push(PathBuf::from("../shared/data"));
    candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"));
    candidates.into_iter().find(|p| p.join("textures").is_dir())
}

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

fn pick<T: Copy>(rng: &mut ChaCha8Rng, v: &[T]) -> T {
    v[rng.gen_range(0..v.len())]
}

/// Draws the world of seed `seed`, with photos from `data_dir` (absolute paths in the config).
pub fn randomize_world(seed: u64, data_dir: &Path) -> Result<WorldConfig> {
    let data_dir = data_dir.canonicalize().map_err(|e| SimError::LoadData {
        what: "shared data folder".into(),
        path: data_dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let set = PhotoSet::of_seed(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x52A4_D0E1_5EED_0000));
    let terrain_seed = mix64(seed ^ 0x7E44) & 0xFFFF_FFFF;

    // Camera and rates.
    let encoding = pick(&mut rng, &[Encoding::Mono8, Encoding::Rgb8, Encoding::Bgr8]);
    let (width, height) = pick(&mut rng, &RESOLUTIONS);
    let baseline_m = round(rng.gen_range(0.09..0.30), 3);
    let camera = CameraConfig {
        enabled: true,
        width,
        height,
        hfov_deg: round(rng.gen_range(50.0..90.0), 1),
        baseline_m,
        mount_xyz_m: [
            round(rng.gen_range(0.0..0.4), 3),
            round(0.5 * baseline_m, 4),
            round(rng.gen_range(0.6..1.5), 3),
        ],
        pitch_down_deg: round(rng.gen_range(5.0..25.0), 1),
        rate_hz: pick(&mut rng, &IMAGE_RATES_HZ),
        encoding,
        noise_std_dn: round(rng.gen_range(1.0..3.0), 2),
        sun_elevation_deg: round(rng.gen_range(30.0..70.0), 1),
        sun_azimuth_deg: round(rng.gen_range(0.0..360.0), 1),
        ambient: round(rng.gen_range(0.25..0.45), 2),
        max_range_m: 60.0,
    };
    let yaw_offset = rng.gen_range(10.0..180.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    let imu = ImuConfig {
        rate_hz: pick(&mut rng, &IMU_RATES_HZ),
        gyro_noise_rps: round(rng.gen_range(0.002..0.006), 4),
        gyro_bias_rps: round(rng.gen_range(0.0005..0.002), 5),
        accel_noise_mps2: round(rng.gen_range(0.02..0.05), 3),
        accel_bias_mps2: round(rng.gen_range(0.01..0.03), 3),
        tilt_noise_deg: round(rng.gen_range(0.1..0.3), 3),
        yaw_drift_deg_per_sqrt_s: round(rng.gen_range(0.02..0.1), 3),
        yaw_offset_deg: round(yaw_offset, 1),
    };
    let wheel_odom = WheelOdomConfig {
        rate_hz: pick(&mut rng, &WHEEL_RATES_HZ),
        wheel_noise_rps: round(rng.gen_range(0.005..0.02), 4),
    };
    let vo = VoConfig {
        rate_hz: camera.rate_hz,
        translation_noise_frac: round(rng.gen_range(0.005..0.02), 4),
        translation_noise_m: round(rng.gen_range(0.0005..0.002), 5),
        rotation_noise_deg: round(rng.gen_range(0.02..0.08), 3),
        scale_bias_frac: round(rng.gen_range(0.002..0.01), 4),
    };
    let sensors = SensorsConfig {
        physics_rate_hz: PHYSICS_RATE_HZ,
        camera,
        imu,
        wheel_odom,
        vo,
        ..SensorsConfig::default()
    };

    // Path and rover.
    let path = layout::draw_path(&mut rng);
    let lap_m = layout::loop_length_m(&path.waypoints);
    let lap_s = rng.gen_range(85.0..110.0);
    let rover = RoverConfig {
        wheel_radius_m: round(rng.gen_range(0.2..0.3), 3),
        track_width_m: round(rng.gen_range(0.6..0.9), 3),
        footprint_length_m: round(rng.gen_range(0.8..1.2), 2),
        speed_mps: round((lap_m / lap_s).clamp(0.45, 0.85), 2),
        max_yaw_rate_rps: round(rng.gen_range(0.4..0.8), 2),
        lookahead_m: round(rng.gen_range(1.2..2.0), 2),
        waypoints_m: path.waypoints.clone(),
        loop_path: true,
        turn_in_place_deg: Some(path.turn_in_place_deg),
    };

    // Terrains: 3-5 distinct photo sources, curves, shuffled class order.
    let k = rng.gen_range(3..=5usize);
    let mut sources = photos::SOURCES.to_vec();
    sources.shuffle(&mut rng);
    let curves = curves::draw_curves(&mut rng, k);
    let mut terrains = Vec::with_capacity(k);
    for (source, slip) in sources.iter().take(k).zip(curves) {
        let (texture, name) = photos::draw_texture(&mut rng, &data_dir, source, set)?;
        terrains.push(TerrainConfig {
            name,
            texture,
            slip,
        });
    }
    terrains.shuffle(&mut rng);

    // Terrain patches around the loop.
    let mosaic = layout::draw_mosaic(&mut rng, k, &path.waypoints);
    let base = 0usize;
    let patches = mosaic
        .polygons
        .iter()
        .zip(&mosaic.terrain)
        .filter(|(poly, t)| poly.len() >= 3 && **t != base)
        .map(|(poly, t)| PatchConfig {
            terrain: terrains[*t].name.clone(),
            circle: None,
            rect: None,
            polygon_m: Some(poly.clone()),
        })
        .collect();
    let class_map = ClassMapConfig {
        base: Some(terrains[base].name.clone()),
        patches,
        edge_noise_m: round(rng.gen_range(0.15..0.35), 2),
        resolution_m: 0.05,
    };

    // Relief.
    let target_slope_deg = rng.gen_range(15.0..20.0);
    let heightmap = layout::draw_heightmap(
        &mut rng,
        &data_dir,
        &path.waypoints,
        rover.footprint_length_m,
        target_slope_deg,
        terrain_seed,
    )?;

    // Slip noise: outliers on 0-5 % of the cell traversals. An event of duration d touches the
    // cells driven during d plus the one it starts in: rate = fraction / (d + cell / speed).
    let outlier_duration_s = round(rng.gen_range(1.0..2.0), 2);
    let outlier_fraction = rng.gen_range(0.0..0.05);
    let slip_noise = SlipNoiseConfig {
        std_pct: round(rng.gen_range(2.0..4.0), 2),
        correlation_s: round(rng.gen_range(0.3..0.8), 2),
        outlier_rate_hz: round(
            outlier_fraction / (outlier_duration_s + CELL_M / rover.speed_mps),
            5,
        ),
        outlier_duration_s,
        ..SlipNoiseConfig::default()
    };

    // The odom frame: far from the start pose, turned so the start yaw in odom is not 0.
    let w0 = path.waypoints[0];
    let start_yaw = layout::start_heading(&path.waypoints);
    let mut yaw_deg = rng.gen_range(20.0..180.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    if wrap_angle(start_yaw + f64::to_radians(yaw_deg)).abs() < 15f64.to_radians() {
        yaw_deg += 45.0;
    }
    let yaw_deg = round(wrap_angle(yaw_deg.to_radians()).to_degrees(), 2);
    let dist = rng.gen_range(50.0..400.0);
    let bearing = rng.gen_range(0.0..std::f64::consts::TAU);
    let (s, c) = yaw_deg.to_radians().sin_cos();
    let start_in_odom = [dist * bearing.cos(), dist * bearing.sin()];
    let odom_frame = OdomFrameConfig {
        translation_m: [
            round(start_in_odom[0] - (c * w0[0] - s * w0[1]), 3),
            round(start_in_odom[1] - (s * w0[0] + c * w0[1]), 3),
            round(rng.gen_range(-2.0..2.0), 3),
        ],
        yaw_deg,
    };

    Ok(WorldConfig {
        name: format!("rand_{seed}"),
        origin_m: [-layout::HALF_SIZE_M, -layout::HALF_SIZE_M],
        size_m: [2.0 * layout::HALF_SIZE_M, 2.0 * layout::HALF_SIZE_M],
        terrain_seed,
        heightmap,
        terrains,
        class_map,
        slip_noise,
        rover,
        sensors,
        odom_frame: Some(odom_frame),
    })
}

/// The yaml text of a drawn world (a valid `--world` file; paths are absolute).
pub fn to_yaml(cfg: &WorldConfig, seed: u64) -> Result<String> {
    let body = yaml::to_compact_yaml(cfg).map_err(|e| SimError::ParseWorld {
        path: PathBuf::from(format!("<randomized world {seed}>")),
        message: e.to_string(),
    })?;
    Ok(format!(
        "# Drawn by `slipmap sim --randomize {seed}` ({} photos; tuning seeds 0-999, judging \
         seeds 1000+).\n# Reproduce the bag: slipmap sim --world THIS.yaml --seed {seed} ...\n{body}",
        PhotoSet::of_seed(seed).name()
    ))
}

/// One line describing a world: camera, rates, odom offset, terrains and their curves.
pub fn summary(cfg: &WorldConfig) -> String {
    let s = &cfg.sensors;
    let c = &s.camera;
    let mut out = format!(
        "{}: {} {}x{} fx {:.1} px (hfov {} deg), baseline {} m, height {} m, pitch {} deg; \
         rates image {} Hz, vo {} Hz, imu {} Hz, wheel {} Hz, physics {} Hz",
        cfg.name,
        c.encoding.ros_name(),
        c.width,
        c.height,
        c.fx_px(),
        c.hfov_deg,
        c.baseline_m,
        c.mount_xyz_m[2],
        c.pitch_down_deg,
        c.rate_hz,
        s.vo.rate_hz,
        s.imu.rate_hz,
        s.wheel_odom.rate_hz,
        s.physics_rate_hz,
    );
    if let Some(o) = &cfg.odom_frame {
        let _ = write!(
            out,
            "; odom_from_world yaw {} deg, t {:?} m; imu yaw offset {} deg",
            o.yaw_deg, o.translation_m, s.imu.yaw_offset_deg
        );
    }
    let _ = write!(
        out,
        "; speed {} m/s, {} waypoints, turn in place > {} deg; terrains:",
        cfg.rover.speed_mps,
        cfg.rover.waypoints_m.len(),
        cfg.rover
            .turn_in_place_deg
            .map_or("-".to_string(), |t| t.to_string()),
    );
    for (k, t) in cfg.terrains.iter().enumerate() {
        let kind = match t.slip {
            crate::config::SlipCurve::Logistic { .. } => "logistic",
            crate::config::SlipCurve::Polynomial { ref coeffs_pct } if coeffs_pct.len() == 2 => {
                "linear"
            }
            crate::config::SlipCurve::Polynomial { .. } => "quadratic",
        };
        let _ = write!(out, " [{k}] {} {kind} {}", t.name, t.slip.formula());
        if k + 1 < cfg.terrains.len() {
            out.push(';');
        }
    }
    out
}
