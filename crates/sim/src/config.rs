//! The world yaml (`config/worlds/*.yaml`): every section, with its documented defaults.
//!
//! Units are in the field names; positions are in the world frame of the yaml (x east/forward
//! at start, y left, z up, metres). The `odom` frame the rover's odometry and the truth topics
//! use coincides with it unless `odom_frame` places it elsewhere. Paths are relative to the
//! yaml file unless absolute. The sensor sections are in `config/sensors.rs`.

mod sensors;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use self::sensors::{
    CameraConfig, Encoding, ImuConfig, SensorsConfig, VoConfig, WheelOdomConfig,
};
use crate::error::{invalid, Result};

/// A whole world: terrain, terrain classes, rover, sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Name of the world (written into bag metadata and truth topics).
    pub name: String,
    /// Lower-left corner of the world rectangle in the world frame (m). Default [-10, -10].
    pub origin_m: [f64; 2],
    /// Size of the world rectangle in x and y (m). Default [40, 40].
    pub size_m: [f64; 2],
    /// Seed of the world's shape noise (roughness, patch edges); the run seed does not change the world. Default 7.
    pub terrain_seed: u64,
    /// Elevation model.
    pub heightmap: HeightmapConfig,
    /// Terrain kinds: appearance and slip curve. Default: none (a world must list them).
    pub terrains: Vec<TerrainConfig>,
    /// Where each terrain lies.
    pub class_map: ClassMapConfig,
    /// Random variation of the true slip around the terrain curve.
    pub slip_noise: SlipNoiseConfig,
    /// The rover and its path.
    pub rover: RoverConfig,
    /// Sensor models and rates.
    pub sensors: SensorsConfig,
    /// Where the `odom` frame lies relative to the world frame. Default: none (odom = world).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub odom_frame: Option<OdomFrameConfig>,
}

/// The pose of the world frame in `odom` (`odom_from_world`): a point at world position p is
/// at `Rz(yaw_deg) p + translation_m` in odom. The odom plane stays horizontal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdomFrameConfig {
    /// Position of the world origin in odom (m).
    pub translation_m: [f64; 3],
    /// Rotation of the world axes about odom z (deg, counter-clockwise).
    pub yaw_deg: f64,
}

impl OdomFrameConfig {
    /// True when the frame is the identity (odom = world).
    pub fn is_identity(&self) -> bool {
        self.translation_m == [0.0; 3] && self.yaw_deg == 0.0
    }
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            name: "world".into(),
            origin_m: [-10.0, -10.0],
            size_m: [40.0, 40.0],
            terrain_seed: 7,
            heightmap: HeightmapConfig::default(),
            terrains: Vec::new(),
            class_map: ClassMapConfig::default(),
            slip_noise: SlipNoiseConfig::default(),
            rover: RoverConfig::default(),
            sensors: SensorsConfig::default(),
            odom_frame: None,
        }
    }
}

/// Elevation model: a base height, optional real DEM, Gaussian hills, small-scale roughness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeightmapConfig {
    /// Grid spacing of the heightmap (m). Default 0.1.
    pub resolution_m: f64,
    /// Height added everywhere (m). Default 0.
    pub base_height_m: f64,
    /// Procedural hills (anisotropic Gaussians) added to the surface. Default none.
    pub hills: Vec<HillConfig>,
    /// Real elevation grid stretched over the world. Default none.
    pub dem: Option<DemConfig>,
    /// Amplitude of smooth value-noise roughness (m). Default 0.03.
    pub roughness_m: f64,
    /// Wavelength of the roughness (m). Default 2.0.
    pub roughness_wavelength_m: f64,
}

impl Default for HeightmapConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.1,
            base_height_m: 0.0,
            hills: Vec::new(),
            dem: None,
            roughness_m: 0.03,
            roughness_wavelength_m: 2.0,
        }
    }
}

/// One anisotropic Gaussian hill (negative height makes a hollow).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HillConfig {
    /// Centre in the world frame (m).
    pub center_m: [f64; 2],
    /// Peak height (m).
    pub height_m: f64,
    /// Standard deviations along the hill's own axes (m); max slope ~ atan(0.61 h / sigma).
    pub sigma_m: [f64; 2],
    /// Standard deviation on the +first-axis side (m), making the hill asymmetric: a rover
    /// driving along +first axis climbs the `sigma_m[0]` side and descends this one. Default: `sigma_m[0]`.
    #[serde(default)]
    pub sigma_back_m: Option<f64>,
    /// Rotation of the hill's first axis from odom x (degrees, counter-clockwise). Default 0.
    #[serde(default)]
    pub rotation_deg: f64,
}

/// A real elevation grid (16-bit PNG) rescaled to the world rectangle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemConfig {
    /// Path of the 16-bit grey PNG, relative to the yaml or absolute.
    pub path: PathBuf,
    /// Crop of the DEM in pixels [x, y, w, h]. Default: the whole grid.
    #[serde(default)]
    pub crop_px: Option<[u32; 4]>,
    /// Height range (m) the crop's elevations are rescaled to (min -> 0, max -> relief). Default 4.
    #[serde(default = "default_relief_m")]
    pub relief_m: f64,
}

fn default_relief_m() -> f64 {
    4.0
}

/// One terrain kind: its name, photo and slip curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainConfig {
    /// Terrain name, e.g. "sand" (class ids follow the list order, from 0).
    pub name: String,
    /// Real photo tiled over the ground.
    pub texture: TextureConfig,
    /// Noise-free slip (%) as a function of longitudinal slope (deg).
    pub slip: SlipCurve,
}

/// A ground photo tiled (mirrored) over the terrain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TextureConfig {
    /// Image path (PNG/JPEG), relative to the yaml or absolute.
    pub path: PathBuf,
    /// Crop [x, y, w, h] in pixels. Default: the whole image.
    #[serde(default)]
    pub crop_px: Option<[u32; 4]>,
    /// Ground size covered by one copy of the (cropped) image along x (m). Default 1.0.
    #[serde(default = "default_tile_m")]
    pub tile_m: f64,
    /// Brightness gain applied to the photo. Default 1.0.
    #[serde(default = "default_gain")]
    pub gain: f64,
}

fn default_tile_m() -> f64 {
    1.0
}
fn default_gain() -> f64 {
    1.0
}

/// Noise-free slip curve of one terrain, slip (%) against longitudinal slope s (deg, uphill +).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum SlipCurve {
    /// `max_pct / (1 + exp(-(s - center_deg) / scale_deg))` (MER sand, soil).
    Logistic {
        /// Saturation slip (%).
        max_pct: f64,
        /// Slope of half saturation (deg).
        center_deg: f64,
        /// Width of the transition (deg).
        scale_deg: f64,
    },
    /// `sum_k coeffs_pct[k] * s^k` (MER gravel: [0, 0.2, 0.04]).
    Polynomial {
        /// Coefficients from the constant term up (% per deg^k).
        coeffs_pct: Vec<f64>,
    },
}

impl SlipCurve {
    /// Noise-free slip (%) at a longitudinal slope (deg, uphill positive).
    pub fn slip_pct_at(&self, slope_deg: f64) -> f64 {
        match self {
            SlipCurve::Logistic {
                max_pct,
                center_deg,
                scale_deg,
            } => max_pct / (1.0 + (-(slope_deg - center_deg) / scale_deg).exp()),
            SlipCurve::Polynomial { coeffs_pct } => coeffs_pct
                .iter()
                .rev()
                .fold(0.0, |acc, c| acc * slope_deg + c),
        }
    }

    /// A short formula text of the curve, e.g. `100/(1+exp(-(s-12)/3))`.
    pub fn formula(&self) -> String {
        match self {
            SlipCurve::Logistic {
                max_pct,
                center_deg,
                scale_deg,
            } => format!("{max_pct}/(1+exp(-(s-{center_deg})/{scale_deg}))"),
            SlipCurve::Polynomial { coeffs_pct } => coeffs_pct
                .iter()
                .enumerate()
                .map(|(k, c)| match k {
                    0 => format!("{c}"),
                    1 => format!("{c}*s"),
                    _ => format!("{c}*s^{k}"),
                })
                .collect::<Vec<_>>()
                .join(" + "),
        }
    }

    fn check(&self, field: &str) -> Result<()> {
        match self {
            SlipCurve::Logistic {
                max_pct,
                center_deg,
                scale_deg,
            } => {
                if !max_pct.is_finite() || !center_deg.is_finite() {
                    return Err(invalid(field, format!("{max_pct}, {center_deg}"), "finite"));
                }
                if scale_deg.is_nan() || *scale_deg <= 0.0 || !scale_deg.is_finite() {
                    return Err(invalid(&format!("{field}.scale_deg"), scale_deg, "> 0"));
                }
            }
            SlipCurve::Polynomial { coeffs_pct } => {
                if coeffs_pct.is_empty() || coeffs_pct.iter().any(|c| !c.is_finite()) {
                    return Err(invalid(
                        &format!("{field}.coeffs_pct"),
                        format!("{coeffs_pct:?}"),
                        "a non-empty list of finite numbers",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Where each terrain lies: a base terrain and patches painted on top in list order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassMapConfig {
    /// Terrain everywhere no patch covers. Default: the first terrain.
    pub base: Option<String>,
    /// Patches; later ones paint over earlier ones.
    pub patches: Vec<PatchConfig>,
    /// Amplitude of smooth noise that makes patch edges irregular (m). Default 0.3.
    pub edge_noise_m: f64,
    /// Resolution of the rasterised class map (m). Default 0.05.
    pub resolution_m: f64,
}

impl Default for ClassMapConfig {
    fn default() -> Self {
        Self {
            base: None,
            patches: Vec::new(),
            edge_noise_m: 0.3,
            resolution_m: 0.05,
        }
    }
}

/// One terrain patch: a terrain name and exactly one of `circle`, `rect`, `polygon_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchConfig {
    /// Terrain name (one of `terrains`).
    pub terrain: String,
    /// A disc: centre and radius (m).
    #[serde(default)]
    pub circle: Option<CircleConfig>,
    /// An axis-aligned rectangle (m).
    #[serde(default)]
    pub rect: Option<RectConfig>,
    /// A simple polygon's vertices (m), at least 3 (even-odd rule).
    #[serde(default)]
    pub polygon_m: Option<Vec<[f64; 2]>>,
}

/// A disc patch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CircleConfig {
    /// Centre (m).
    pub center_m: [f64; 2],
    /// Radius (m).
    pub radius_m: f64,
}

/// An axis-aligned rectangle patch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectConfig {
    /// Lower-left corner (m).
    pub min_m: [f64; 2],
    /// Upper-right corner (m).
    pub max_m: [f64; 2],
}

/// Shape of a terrain patch in the world frame (m), resolved from a [`PatchConfig`].
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A disc.
    Circle {
        /// Centre (m).
        center_m: [f64; 2],
        /// Radius (m).
        radius_m: f64,
    },
    /// An axis-aligned rectangle.
    Rect {
        /// Lower-left corner (m).
        min_m: [f64; 2],
        /// Upper-right corner (m).
        max_m: [f64; 2],
    },
    /// A simple polygon (even-odd rule).
    Polygon {
        /// Vertices (m), at least 3.
        points_m: Vec<[f64; 2]>,
    },
}

impl PatchConfig {
    /// The patch's shape; an error unless exactly one shape is given.
    pub fn shape(&self, field: &str) -> Result<Shape> {
        match (&self.circle, &self.rect, &self.polygon_m) {
            (Some(c), None, None) => Ok(Shape::Circle {
                center_m: c.center_m,
                radius_m: c.radius_m,
            }),
            (None, Some(r), None) => Ok(Shape::Rect {
                min_m: r.min_m,
                max_m: r.max_m,
            }),
            (None, None, Some(p)) => Ok(Shape::Polygon {
                points_m: p.clone(),
            }),
            _ => Err(invalid(
                field,
                &self.terrain,
                "a patch with exactly one of circle, rect, polygon_m",
            )),
        }
    }
}

/// Variation of the true slip around the noise-free curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlipNoiseConfig {
    /// Standard deviation of the (Ornstein-Uhlenbeck) slip noise (% points). Default 3.
    pub std_pct: f64,
    /// Correlation time of the slip noise (s). Default 0.5.
    pub correlation_s: f64,
    /// Rate of non-modelled slip events (outliers) (1/s). Default 0.01.
    pub outlier_rate_hz: f64,
    /// Duration of one outlier event (s). Default 1.5.
    pub outlier_duration_s: f64,
    /// Lowest true slip (%) (downhill skid limit). Default -20.
    pub min_slip_pct: f64,
    /// Highest true slip (%) (100 = stuck). Default 98.
    pub max_slip_pct: f64,
}

impl Default for SlipNoiseConfig {
    fn default() -> Self {
        Self {
            std_pct: 3.0,
            correlation_s: 0.5,
            outlier_rate_hz: 0.01,
            outlier_duration_s: 1.5,
            min_slip_pct: -20.0,
            max_slip_pct: 98.0,
        }
    }
}

/// A LAGR-like differential-drive rover and the path it follows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoverConfig {
    /// Wheel radius (m). Default 0.25.
    pub wheel_radius_m: f64,
    /// Distance between the two drive wheels (m). Default 0.75.
    pub track_width_m: f64,
    /// Length over which the body pitch is taken from the ground (m). Default 1.0.
    pub footprint_length_m: f64,
    /// Commanded forward speed (m/s). Default 0.6.
    pub speed_mps: f64,
    /// Largest commanded yaw rate (rad/s). Default 0.6.
    pub max_yaw_rate_rps: f64,
    /// Pure-pursuit look-ahead distance (m). Default 1.5.
    pub lookahead_m: f64,
    /// Path waypoints in the world frame (m); the rover starts on the first, facing the second.
    pub waypoints_m: Vec<[f64; 2]>,
    /// After the last waypoint, drive back to the first and repeat. Default true.
    pub loop_path: bool,
    /// Turn in place at sharp corners: at a waypoint where the path turns by more than this
    /// (deg), the rover drives onto the waypoint, stops and rotates on the spot (zero forward
    /// speed) until it faces the next segment, then goes on. Default: none (pure pursuit
    /// rounds every corner).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub turn_in_place_deg: Option<f64>,
}

impl Default for RoverConfig {
    fn default() -> Self {
        Self {
            wheel_radius_m: 0.25,
            track_width_m: 0.75,
            footprint_length_m: 1.0,
            speed_mps: 0.6,
            max_yaw_rate_rps: 0.6,
            lookahead_m: 1.5,
            waypoints_m: vec![[0.0, 0.0], [10.0, 0.0]],
            loop_path: true,
            turn_in_place_deg: None,
        }
    }
}

pub(crate) fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, v, "> 0 and finite"))
    }
}

pub(crate) fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, v, ">= 0 and finite"))
    }
}

impl WorldConfig {
    /// Parses a world from yaml text (unknown fields are errors).
    pub fn from_yaml_str(text: &str, path_for_errors: &std::path::Path) -> Result<Self> {
        serde_yaml::from_str(text).map_err(|e| crate::SimError::ParseWorld {
            path: path_for_errors.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Checks every value (sizes, rates, names, curves) and names the first bad one.
    pub fn check(&self) -> Result<()> {
        positive("size_m[0]", self.size_m[0])?;
        positive("size_m[1]", self.size_m[1])?;
        if self.origin_m.iter().any(|v| !v.is_finite()) {
            return Err(invalid(
                "origin_m",
                format!("{:?}", self.origin_m),
                "finite",
            ));
        }
        let h = &self.heightmap;
        positive("heightmap.resolution_m", h.resolution_m)?;
        let cells = (self.size_m[0] / h.resolution_m) * (self.size_m[1] / h.resolution_m);
        if cells > 4.0e7 {
            return Err(invalid(
                "heightmap.resolution_m",
                h.resolution_m,
                "coarse enough for at most 4e7 heightmap cells",
            ));
        }
        non_negative("heightmap.roughness_m", h.roughness_m)?;
        positive("heightmap.roughness_wavelength_m", h.roughness_wavelength_m)?;
        for (k, hill) in h.hills.iter().enumerate() {
            positive(&format!("heightmap.hills[{k}].sigma_m[0]"), hill.sigma_m[0])?;
            positive(&format!("heightmap.hills[{k}].sigma_m[1]"), hill.sigma_m[1])?;
            if let Some(b) = hill.sigma_back_m {
                positive(&format!("heightmap.hills[{k}].sigma_back_m"), b)?;
            }
            if !hill.height_m.is_finite() || !hill.rotation_deg.is_finite() {
                return Err(invalid(
                    &format!("heightmap.hills[{k}].height_m"),
                    hill.height_m,
                    "finite",
                ));
            }
        }
        if let Some(dem) = &h.dem {
            non_negative("heightmap.dem.relief_m", dem.relief_m)?;
        }
        if self.terrains.is_empty() {
            return Err(invalid("terrains", "[]", "a non-empty list"));
        }
        if self.terrains.len() > 250 {
            return Err(invalid(
                "terrains",
                self.terrains.len(),
                "at most 250 terrains",
            ));
        }
        for (k, t) in self.terrains.iter().enumerate() {
            if self.terrains[..k].iter().any(|o| o.name == t.name) {
                return Err(invalid("terrains[].name", &t.name, "unique"));
            }
            positive(&format!("terrains[{k}].texture.tile_m"), t.texture.tile_m)?;
            positive(&format!("terrains[{k}].texture.gain"), t.texture.gain)?;
            t.slip.check(&format!("terrains[{k}].slip"))?;
        }
        let names: Vec<&str> = self.terrains.iter().map(|t| t.name.as_str()).collect();
        if let Some(b) = &self.class_map.base {
            if !names.contains(&b.as_str()) {
                return Err(invalid(
                    "class_map.base",
                    b,
                    &format!("one of the terrains {names:?}"),
                ));
            }
        }
        positive("class_map.resolution_m", self.class_map.resolution_m)?;
        non_negative("class_map.edge_noise_m", self.class_map.edge_noise_m)?;
        for (k, p) in self.class_map.patches.iter().enumerate() {
            if !names.contains(&p.terrain.as_str()) {
                return Err(invalid(
                    &format!("class_map.patches[{k}].terrain"),
                    &p.terrain,
                    &format!("one of the terrains {names:?}"),
                ));
            }
            match p.shape(&format!("class_map.patches[{k}]"))? {
                Shape::Circle { radius_m, .. } => {
                    positive(&format!("class_map.patches[{k}].radius_m"), radius_m)?
                }
                Shape::Rect { min_m, max_m } => {
                    if !(max_m[0] > min_m[0] && max_m[1] > min_m[1]) {
                        return Err(invalid(
                            &format!("class_map.patches[{k}].max_m"),
                            format!("{max_m:?}"),
                            "greater than min_m in x and y",
                        ));
                    }
                }
                Shape::Polygon { points_m } => {
                    if points_m.len() < 3 {
                        return Err(invalid(
                            &format!("class_map.patches[{k}].points_m"),
                            points_m.len(),
                            "at least 3 points",
                        ));
                    }
                }
            }
        }
        let n = &self.slip_noise;
        non_negative("slip_noise.std_pct", n.std_pct)?;
        positive("slip_noise.correlation_s", n.correlation_s)?;
        non_negative("slip_noise.outlier_rate_hz", n.outlier_rate_hz)?;
        non_negative("slip_noise.outlier_duration_s", n.outlier_duration_s)?;
        if !(n.min_slip_pct < n.max_slip_pct && n.max_slip_pct <= 100.0) {
            return Err(invalid(
                "slip_noise.max_slip_pct",
                n.max_slip_pct,
                "> min_slip_pct and <= 100",
            ));
        }
        let r = &self.rover;
        positive("rover.wheel_radius_m", r.wheel_radius_m)?;
        positive("rover.track_width_m", r.track_width_m)?;
        positive("rover.footprint_length_m", r.footprint_length_m)?;
        positive("rover.speed_mps", r.speed_mps)?;
        positive("rover.max_yaw_rate_rps", r.max_yaw_rate_rps)?;
        positive("rover.lookahead_m", r.lookahead_m)?;
        if let Some(t) = r.turn_in_place_deg {
            if !(t.is_finite() && t > 0.0 && t < 180.0) {
                return Err(invalid("rover.turn_in_place_deg", t, "in (0, 180)"));
            }
        }
        if r.waypoints_m.len() < 2 {
            return Err(invalid(
                "rover.waypoints_m",
                r.waypoints_m.len(),
                "at least 2 waypoints",
            ));
        }
        for (k, w) in r.waypoints_m.windows(2).enumerate() {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            if d.is_nan() || d <= 1e-3 {
                return Err(invalid(
                    &format!("rover.waypoints_m[{}]", k + 1),
                    format!("{:?}", w[1]),
                    "distinct from the previous waypoint",
                ));
            }
        }
        if let Some(o) = &self.odom_frame {
            if o.translation_m.iter().any(|v| !v.is_finite()) || !o.yaw_deg.is_finite() {
                return Err(invalid(
                    "odom_frame",
                    format!("{:?} {}", o.translation_m, o.yaw_deg),
                    "finite",
                ));
            }
        }
        self.sensors.check()
    }
}
