//! Parameters of the pipeline: one struct whose `Default` holds the documented defaults, loaded
//! from a ROS 2 params file (`slipmap: ros__parameters: ...`) and overridden by `-p name:=value`.
//!
//! Every field is documented in the crate README's parameter table (same order as here).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{PipelineError, Result};

/// Accepted values of the `features` parameter.
pub const FEATURE_CHOICES: [&str; 5] = ["auto", "ground", "ground_colour", "rg", "texton"];

/// Every parameter of the slip-learning pipeline (topics, frames, geometry, learning, outputs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    // ---- subscribed topics
    /// Left rectified image topic (sensor_msgs/Image, mono8/rgb8/bgr8).
    pub left_image_topic: String,
    /// Right rectified image topic (sensor_msgs/Image).
    pub right_image_topic: String,
    /// Left camera info topic (sensor_msgs/CameraInfo).
    pub left_info_topic: String,
    /// Right camera info topic (sensor_msgs/CameraInfo; baseline from `P[3]` = -fx * B).
    pub right_info_topic: String,
    /// Optional disparity topic (stereo_msgs/DisparityImage); when present internal stereo is skipped.
    pub disparity_topic: String,
    /// IMU topic (sensor_msgs/Imu; orientation used for gravity levelling).
    pub imu_topic: String,
    /// Optional fused pose topic (geometry_msgs/PoseStamped); tilt source when the IMU has no orientation.
    pub global_pose_topic: String,
    /// Wheel odometry topic (nav_msgs/Odometry): commanded (kinematic) velocity.
    pub wheel_odom_topic: String,
    /// Visual odometry topic (nav_msgs/Odometry): actual motion and the odom pose.
    pub vo_odom_topic: String,
    /// Transform topic (tf2_msgs/TFMessage).
    pub tf_topic: String,
    /// Static transform topic (tf2_msgs/TFMessage, transient local).
    pub tf_static_topic: String,
    // ---- published topics
    /// Predicted-slip costmap topic (nav_msgs/OccupancyGrid, 0..100 %, -1 unknown).
    pub costmap_topic: String,
    /// Grid map topic (grid_map_msgs/GridMap) with the slip, class and slope layers.
    pub grid_map_topic: String,
    /// Nav2 speed mask topic (nav_msgs/OccupancyGrid, percent of maximum speed).
    pub speed_mask_topic: String,
    /// Nav2 costmap filter info topic (nav2_msgs/CostmapFilterInfo).
    pub filter_info_topic: String,
    /// Training sample topic (slipmap_msgs/SlipSample).
    pub samples_topic: String,
    /// Terrain model topic (slipmap_msgs/TerrainModel).
    pub model_topic: String,
    /// Training status topic (slipmap_msgs/TrainingStatus).
    pub status_topic: String,
    // ---- frames
    /// Fixed frame of the cell map and costmaps (REP-105).
    pub odom_frame: String,
    /// Robot body frame (REP-105).
    pub base_frame: String,
    // ---- synchronisation
    /// Largest stamp difference (s) between the left and right image of a pair.
    pub stereo_sync_tolerance_s: f64,
    /// Largest stamp difference (s) between a frame and the IMU / odometry used with it.
    pub sync_tolerance_s: f64,
    /// Capacity of each stamp-ordered message buffer (messages).
    pub buffer_len: i64,
    /// Largest accepted backward jump of /clock or of a topic's stamps (s) before the map is reset.
    pub clock_jump_reset_s: f64,
    // ---- stereo and cells
    /// Disparity search range of the internal stereo matcher (full-resolution px); 0 = auto:
    /// 1.25 times the disparity of the nearest flat ground the camera sees (from the camera
    /// info and base_link's tf), rounded up to 16 disparities at the matched scale.
    pub max_disparity_px: i64,
    /// Process every n-th synchronised stereo frame (1 = all).
    pub frame_decimation: i64,
    /// Stereo is matched on images shrunk by this factor (1, 2 or 4; box average; 0 = auto: the
    /// largest that keeps at least 320 px of width, doubled (up to 4) while the matching cost,
    /// pixels x disparities, exceeds that of 320x240 with 64). 2 costs about 1/8 of full resolution.
    pub stereo_downsample: i64,
    /// Side of a square terrain cell in the odom plane (m).
    pub cell_m: f64,
    /// Side of the square rolling window of the costmap and cell map, centred on the robot (m).
    pub window_m: f64,
    /// Farthest stereo point used for slope (m, horizontal range from the robot).
    pub max_range_m: f64,
    /// Integrate base_link's height from the IMU ground tilt and the odometry's horizontal motion
    /// instead of trusting the odometry's z (visual odometry drifts vertically, which tilts slopes).
    pub height_from_tilt: bool,
    /// Least stereo points in a cell and its 8 neighbours to fit its slope plane.
    pub min_cell_points: i64,
    /// Nearest distance ahead (m) at which a cell's patch may be taken.
    pub patch_min_range_m: f64,
    /// Farthest distance ahead (m) at which a cell's patch may be taken.
    pub patch_max_range_m: f64,
    /// Preferred patch distance (m): the observation nearest to it is kept.
    pub patch_best_range_m: f64,
    // ---- slip measurement
    /// Least commanded speed (m/s) for a slip measurement to count.
    pub min_speed_mps: f64,
    /// Least slip measurements while inside a cell for it to produce a sample.
    pub min_slip_measurements: i64,
    /// Slips outside [-slip_clip_pct, slip_clip_pct] are clipped (%).
    pub slip_clip_pct: f64,
    // ---- features and learning
    /// Appearance features: `auto` (ground-patch statistics, with colour when the camera has it), `ground`, `ground_colour`, `rg` (normalised colour) or `texton` (texton histogram + Isomap).
    pub features: String,
    /// Patches collected before the texton dictionary and Isomap are fit (texton features only).
    pub featurizer_fit_patches: i64,
    /// Number of terrain classes K (0 = choose among 1..=`max_classes` by `class_selection`).
    pub n_classes: i64,
    /// Largest K tried when `n_classes` is 0.
    pub max_classes: i64,
    /// How K is chosen when `n_classes` is 0: `bic` (lowest BIC) or `slip_cv` (smallest K within
    /// one standard error of the best cross-validated slip error).
    pub class_selection: String,
    /// EM iterations per fit.
    pub em_max_iters: i64,
    /// EM restarts (k-means++ initialisations) on a cold fit.
    pub em_restarts: i64,
    /// Most appearance components per terrain class the training's class search tries (1 = the
    /// paper's joint EM only; the fit of lowest BIC is kept).
    pub em_sub_components: i64,
    /// Constrain slip-curve coefficients to be non-negative (the paper's field setting).
    pub nonneg_theta: bool,
    /// Offset (deg) of the slip-curve basis' slope scaling `u = (slope + offset) / scale`: slopes
    /// below `-offset` share the curve's value at `u_min` (the paper: 10).
    pub curve_slope_offset_deg: f64,
    /// Scale (deg) of the slip-curve basis' slope scaling (the paper: 30).
    pub curve_slope_scale_deg: f64,
    /// Ridge of the slip-curve least squares, relative, times the class's sample count.
    pub curve_ridge: f64,
    /// Partial pooling of the slip curves (samples): each class's curve is fit as if it also
    /// had this many samples on the shape of all classes pooled, keeping its own level (0: the
    /// paper's independent curves).
    pub curve_pool_samples: f64,
    /// Partial pooling of the final slip curves only (samples): after the classes are found
    /// with independent curves, each is refit as if it also had this many samples on the pooled
    /// shape, keeping its own level (0: the paper's curves).
    pub final_curve_pool_samples: f64,
    /// Carry each terrain's slip curve beyond the slopes it was driven on along the trend of
    /// all terrains (where that trend rises uphill or falls downhill) instead of holding it flat.
    pub curve_trend: bool,
    /// Cells whose slope lies more than this (deg) above the steepest slopes their likely
    /// classes were trained on are unknown in the costmap and the speed mask instead of
    /// extrapolated (the grid map keeps the extrapolation; 90: always publish).
    pub max_extrapolation_deg: f64,
    /// Probability (0..1) of the central slip interval published as the grid map's
    /// `slip_lo_pct` / `slip_hi_pct` layers, calibrated on the rover's own traversals.
    pub interval_coverage: f64,
    /// What the costmap and the speed mask publish per cell: 0 the mean predicted slip, else
    /// this upper quantile (0.5..1, calibrated like the interval, never below the mean) of the
    /// slip, for a cautious planner.
    pub cost_quantile: f64,
    /// Seed of every random number generator in the pipeline.
    pub seed: i64,
    /// Least samples before the first training.
    pub min_train_samples: i64,
    /// Re-train after this many new samples.
    pub retrain_every_samples: i64,
    /// Re-train after this much stamp time (s) with at least one new sample.
    pub retrain_period_s: f64,
    /// Most samples a retrain fits (0: all): past it, the newest half and the rest of the log
    /// stratified by class and slope (crate::training_set); the sample log keeps every sample.
    pub max_train_samples: i64,
    /// Deterministic model swap: a model trained at a trigger is used from the first frame
    /// `train_latency_s` after the trigger, waiting for it if needed (replay); false: swapped in
    /// as soon as it is ready (live node).
    pub deterministic_training: bool,
    /// Stamp time (s) between a training trigger and the deterministic model swap.
    pub train_latency_s: f64,
    /// Threads of the trainer's own rayon pool (the message path keeps the other cores).
    pub trainer_threads: i64,
    /// Nice value (0-19) of the trainer's threads (Linux): above 0 they yield the CPU to the
    /// message path when every core is busy.
    pub trainer_nice: i64,
    // ---- outputs
    /// Predicted slip (%) at which the Nav2 speed mask reaches `min_speed_pct`.
    pub stop_slip_pct: f64,
    /// Lowest speed limit written to the speed mask (% of maximum speed).
    pub min_speed_pct: f64,
    /// Publish the status message every n processed frames.
    pub status_every_frames: i64,
    /// Data directory: sample log and model snapshots (docs/DESIGN.md section 5).
    pub data_dir: String,
    /// Reload the sample log and latest model from `data_dir` on start.
    pub load_on_start: bool,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            left_image_topic: "/stereo/left/image_rect".into(),
            right_image_topic: "/stereo/right/image_rect".into(),
            left_info_topic: "/stereo/left/camera_info".into(),
            right_info_topic: "/stereo/right/camera_info".into(),
            disparity_topic: "/stereo/disparity".into(),
            imu_topic: "/imu/data".into(),
            global_pose_topic: "/global_pose".into(),
            wheel_odom_topic: "/odom/wheel".into(),
            vo_odom_topic: "/vo/odom".into(),
            tf_topic: "/tf".into(),
            tf_static_topic: "/tf_static".into(),
            costmap_topic: "/slipmap/costmap".into(),
            grid_map_topic: "/slipmap/grid_map".into(),
            speed_mask_topic: "/slipmap/speed_mask".into(),
            filter_info_topic: "/slipmap/filter_info".into(),
            samples_topic: "/slipmap/samples".into(),
            model_topic: "/slipmap/model".into(),
            status_topic: "/slipmap/status".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            stereo_sync_tolerance_s: 0.005,
            sync_tolerance_s: 0.1,
            buffer_len: 200,
            clock_jump_reset_s: 1.0,
            max_disparity_px: 0,
            frame_decimation: 1,
            stereo_downsample: 0,
            cell_m: 0.4,
            window_m: 20.0,
            max_range_m: 6.0,
            height_from_tilt: true,
            min_cell_points: 30,
            patch_min_range_m: 1.0,
            patch_max_range_m: 2.0,
            patch_best_range_m: 1.5,
            min_speed_mps: 0.05,
            min_slip_measurements: 2,
            slip_clip_pct: 150.0,
            features: "auto".into(),
            featurizer_fit_patches: 150,
            n_classes: 0,
            max_classes: 6,
            class_selection: "bic".into(),
            em_max_iters: 200,
            em_restarts: 5,
            em_sub_components: 8,
            nonneg_theta: false,
            curve_slope_offset_deg: 25.0,
            curve_slope_scale_deg: 45.0,
            curve_ridge: 1e-6,
            curve_pool_samples: 0.0,
            final_curve_pool_samples: 0.0,
            curve_trend: true,
            max_extrapolation_deg: 4.0,
            interval_coverage: 0.9,
            cost_quantile: 0.0,
            seed: 7,
            min_train_samples: 20,
            retrain_every_samples: 20,
            retrain_period_s: 30.0,
            max_train_samples: 2000,
            deterministic_training: false,
            train_latency_s: 1.0,
            trainer_threads: 1,
            trainer_nice: 10,
            stop_slip_pct: 60.0,
            min_speed_pct: 10.0,
            status_every_frames: 10,
            data_dir: "slipmap_data".into(),
            load_on_start: true,
        }
    }
}

fn range(ok: bool, field: &'static str, value: impl ToString, rule: &'static str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(PipelineError::Param {
            field,
            value: value.to_string(),
            rule,
        })
    }
}

impl Params {
    /// The stereo downsampling factor for images `width_px` wide by the width rule alone (0 =
    /// auto: the largest keeping 320 px); the pipeline doubles an auto factor for a large
    /// disparity range (`terrain::StereoPlan`).
    pub fn stereo_factor(&self, width_px: u32) -> u32 {
        match self.stereo_downsample {
            0 => [4u32, 2]
                .into_iter()
                .find(|f| width_px / f >= 320)
                .unwrap_or(1),
            f => f.clamp(1, 4) as u32,
        }
    }

    /// Checks every parameter, naming the first bad field, its value and the rule it breaks.
    pub fn check(&self) -> Result<()> {
        let topics: [(&'static str, &String); 18] = [
            ("left_image_topic", &self.left_image_topic),
            ("right_image_topic", &self.right_image_topic),
            ("left_info_topic", &self.left_info_topic),
            ("right_info_topic", &self.right_info_topic),
            ("disparity_topic", &self.disparity_topic),
            ("imu_topic", &self.imu_topic),
            ("global_pose_topic", &self.global_pose_topic),
            ("wheel_odom_topic", &self.wheel_odom_topic),
            ("vo_odom_topic", &self.vo_odom_topic),
            ("tf_topic", &self.tf_topic),
            ("tf_static_topic", &self.tf_static_topic),
            ("costmap_topic", &self.costmap_topic),
            ("grid_map_topic", &self.grid_map_topic),
            ("speed_mask_topic", &self.speed_mask_topic),
            ("filter_info_topic", &self.filter_info_topic),
            ("samples_topic", &self.samples_topic),
            ("model_topic", &self.model_topic),
            ("status_topic", &self.status_topic),
        ];
        for (field, t) in topics {
            range(
                t.starts_with('/') && !t.contains(' '),
                field,
                t,
                "a topic name starting with '/' without spaces",
            )?;
        }
        range(
            !self.odom_frame.is_empty(),
            "odom_frame",
            &self.odom_frame,
            "not empty",
        )?;
        range(
            !self.base_frame.is_empty(),
            "base_frame",
            &self.base_frame,
            "not empty",
        )?;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        range(
            pos(self.stereo_sync_tolerance_s),
            "stereo_sync_tolerance_s",
            self.stereo_sync_tolerance_s,
            "> 0",
        )?;
        range(
            pos(self.sync_tolerance_s),
            "sync_tolerance_s",
            self.sync_tolerance_s,
            "> 0",
        )?;
        range(
            (2..=100_000).contains(&self.buffer_len),
            "buffer_len",
            self.buffer_len,
            "in 2..=100000",
        )?;
        range(
            pos(self.clock_jump_reset_s),
            "clock_jump_reset_s",
            self.clock_jump_reset_s,
            "> 0",
        )?;
        range(
            self.max_disparity_px == 0 || (8..=512).contains(&self.max_disparity_px),
            "max_disparity_px",
            self.max_disparity_px,
            "0 (auto) or in 8..=512",
        )?;
        range(
            (1..=1000).contains(&self.frame_decimation),
            "frame_decimation",
            self.frame_decimation,
            "in 1..=1000",
        )?;
        range(
            matches!(self.stereo_downsample, 0 | 1 | 2 | 4),
            "stereo_downsample",
            self.stereo_downsample,
            "0 (auto), 1, 2 or 4",
        )?;
        range(
            pos(self.cell_m) && self.cell_m <= 10.0,
            "cell_m",
            self.cell_m,
            "in (0, 10]",
        )?;
        range(
            pos(self.window_m)
                && self.window_m >= 4.0 * self.cell_m
                && self.window_m / self.cell_m <= 2000.0,
            "window_m",
            self.window_m,
            ">= 4 * cell_m and <= 2000 * cell_m",
        )?;
        range(
            self.max_extrapolation_deg >= 0.0 && self.max_extrapolation_deg <= 90.0,
            "max_extrapolation_deg",
            self.max_extrapolation_deg,
            "in 0..=90",
        )?;
        range(
            self.interval_coverage > 0.0 && self.interval_coverage < 1.0,
            "interval_coverage",
            self.interval_coverage,
            "in (0, 1)",
        )?;
        range(
            self.cost_quantile == 0.0 || (self.cost_quantile >= 0.5 && self.cost_quantile < 1.0),
            "cost_quantile",
            self.cost_quantile,
            "0 (the mean) or an upper quantile in [0.5, 1)",
        )?;
        range(
            pos(self.max_range_m),
            "max_range_m",
            self.max_range_m,
            "> 0",
        )?;
        range(
            self.min_cell_points >= 3,
            "min_cell_points",
            self.min_cell_points,
            ">= 3",
        )?;
        range(
            pos(self.patch_min_range_m),
            "patch_min_range_m",
            self.patch_min_range_m,
            "> 0",
        )?;
        range(
            self.patch_max_range_m.is_finite() && self.patch_max_range_m > self.patch_min_range_m,
            "patch_max_range_m",
            self.patch_max_range_m,
            "> patch_min_range_m",
        )?;
        range(
            self.patch_best_range_m >= self.patch_min_range_m
                && self.patch_best_range_m <= self.patch_max_range_m,
            "patch_best_range_m",
            self.patch_best_range_m,
            "in [patch_min_range_m, patch_max_range_m]",
        )?;
        range(
            pos(self.min_speed_mps),
            "min_speed_mps",
            self.min_speed_mps,
            "> 0",
        )?;
        range(
            self.min_slip_measurements >= 1,
            "min_slip_measurements",
            self.min_slip_measurements,
            ">= 1",
        )?;
        range(
            pos(self.slip_clip_pct),
            "slip_clip_pct",
            self.slip_clip_pct,
            "> 0",
        )?;
        range(
            self.curve_slope_offset_deg.is_finite() && self.curve_slope_offset_deg >= 0.0,
            "curve_slope_offset_deg",
            self.curve_slope_offset_deg,
            "finite and >= 0",
        )?;
        range(
            pos(self.curve_slope_scale_deg),
            "curve_slope_scale_deg",
            self.curve_slope_scale_deg,
            "> 0",
        )?;
        range(
            self.curve_ridge.is_finite() && self.curve_ridge >= 0.0,
            "curve_ridge",
            self.curve_ridge,
            "finite and >= 0",
        )?;
        range(
            self.curve_pool_samples.is_finite() && self.curve_pool_samples >= 0.0,
            "curve_pool_samples",
            self.curve_pool_samples,
            "finite and >= 0",
        )?;
        range(
            self.final_curve_pool_samples.is_finite() && self.final_curve_pool_samples >= 0.0,
            "final_curve_pool_samples",
            self.final_curve_pool_samples,
            "finite and >= 0",
        )?;
        range(
            FEATURE_CHOICES.contains(&self.features.as_str()),
            "features",
            &self.features,
            "one of auto, ground, ground_colour, rg, texton",
        )?;
        range(
            self.featurizer_fit_patches >= 20,
            "featurizer_fit_patches",
            self.featurizer_fit_patches,
            ">= 20",
        )?;
        range(
            (0..=20).contains(&self.n_classes),
            "n_classes",
            self.n_classes,
            "in 0..=20 (0 = chosen by class_selection)",
        )?;
        range(
            self.class_selection
                .parse::<slipmap_learn::ClassSelection>()
                .is_ok(),
            "class_selection",
            &self.class_selection,
            "bic or slip_cv",
        )?;
        range(
            (1..=20).contains(&self.max_classes),
            "max_classes",
            self.max_classes,
            "in 1..=20",
        )?;
        range(
            (1..=100_000).contains(&self.em_max_iters),
            "em_max_iters",
            self.em_max_iters,
            "in 1..=100000",
        )?;
        range(
            (1..=100).contains(&self.em_restarts),
            "em_restarts",
            self.em_restarts,
            "in 1..=100",
        )?;
        range(
            (1..=8).contains(&self.em_sub_components),
            "em_sub_components",
            self.em_sub_components,
            "in 1..=8",
        )?;
        range(self.seed >= 0, "seed", self.seed, ">= 0")?;
        range(
            self.min_train_samples >= 2,
            "min_train_samples",
            self.min_train_samples,
            ">= 2",
        )?;
        range(
            self.retrain_every_samples >= 1,
            "retrain_every_samples",
            self.retrain_every_samples,
            ">= 1",
        )?;
        range(
            self.max_train_samples == 0 || self.max_train_samples >= 2 * self.min_train_samples,
            "max_train_samples",
            self.max_train_samples,
            "0 (all) or >= 2 x min_train_samples",
        )?;
        range(
            pos(self.retrain_period_s),
            "retrain_period_s",
            self.retrain_period_s,
            "> 0",
        )?;
        range(
            self.train_latency_s.is_finite() && self.train_latency_s >= 0.0,
            "train_latency_s",
            self.train_latency_s,
            ">= 0",
        )?;
        range(
            (1..=64).contains(&self.trainer_threads),
            "trainer_threads",
            self.trainer_threads,
            "in 1..=64",
        )?;
        range(
            (0..=19).contains(&self.trainer_nice),
            "trainer_nice",
            self.trainer_nice,
            "in 0..=19",
        )?;
        range(
            pos(self.stop_slip_pct),
            "stop_slip_pct",
            self.stop_slip_pct,
            "> 0",
        )?;
        range(
            self.min_speed_pct.is_finite() && (0.0..=100.0).contains(&self.min_speed_pct),
            "min_speed_pct",
            self.min_speed_pct,
            "in [0, 100]",
        )?;
        range(
            self.status_every_frames >= 1,
            "status_every_frames",
            self.status_every_frames,
            ">= 1",
        )?;
        range(
            !self.data_dir.is_empty(),
            "data_dir",
            &self.data_dir,
            "not empty",
        )?;
        Ok(())
    }

    /// Parses a ROS 2 params file body: `<node>: ros__parameters: {...}` (also `/**:`); the
    /// first node's parameters are used. Unknown names are an error.
    pub fn from_ros_yaml(text: &str) -> Result<Self> {
        let doc: serde_yaml::Value =
            serde_yaml::from_str(text).map_err(|e| PipelineError::ParamsFile {
                reason: e.to_string(),
            })?;
        let map = doc.as_mapping().ok_or_else(|| PipelineError::ParamsFile {
            reason: "top level is not a mapping of node names".into(),
        })?;
        let mut found = None;
        for (node, body) in map {
            if let Some(p) = body.get("ros__parameters") {
                found = Some(p.clone());
                break;
            }
            let _ = node;
        }
        let body = found.ok_or_else(|| PipelineError::ParamsFile {
            reason:
                "no `<node>: ros__parameters:` section (expected `slipmap: ros__parameters: ...`)"
                    .into(),
        })?;
        let params: Params =
            serde_yaml::from_value(body).map_err(|e| PipelineError::ParamsFile {
                reason: e.to_string(),
            })?;
        Ok(params)
    }

    /// Reads and parses a ROS 2 params file (see [`Params::from_ros_yaml`]); does not `check()`.
    pub fn from_ros_yaml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| PipelineError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_ros_yaml(&text).map_err(|e| match e {
            PipelineError::ParamsFile { reason } => PipelineError::ParamsFile {
                reason: format!("{}: {reason}", path.display()),
            },
            other => other,
        })
    }

    /// Sets one parameter from its text form, as in `-p name:=value` (YAML scalar syntax).
    pub fn set(&mut self, name: &str, value: &str) -> Result<()> {
        let mut v = serde_yaml::to_value(&*self).map_err(|e| PipelineError::ParamsFile {
            reason: e.to_string(),
        })?;
        let map = v
            .as_mapping_mut()
            .ok_or_else(|| PipelineError::ParamsFile {
                reason: "params are not a mapping".into(),
            })?;
        let key = serde_yaml::Value::String(name.to_string());
        let old = map
            .get(&key)
            .cloned()
            .ok_or_else(|| PipelineError::UnknownParam {
                name: name.to_string(),
            })?;
        let parsed: serde_yaml::Value = match old {
            // Strings keep the text as is (a topic named "1" stays a string).
            serde_yaml::Value::String(_) => serde_yaml::Value::String(value.to_string()),
            _ => serde_yaml::from_str(value).map_err(|e| PipelineError::BadParamValue {
                name: name.to_string(),
                value: value.to_string(),
                reason: e.to_string(),
            })?,
        };
        map.insert(key, parsed);
        *self = serde_yaml::from_value(v).map_err(|e| PipelineError::BadParamValue {
            name: name.to_string(),
            value: value.to_string(),
            reason: e.to_string(),
        })?;
        Ok(())
    }

    /// Every parameter as (name, value text), in declaration order (for the node's declarations).
    pub fn to_pairs(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        if let Ok(serde_yaml::Value::Mapping(m)) = serde_yaml::to_value(self) {
            for (k, v) in m {
                let name = k.as_str().unwrap_or_default().to_string();
                let text = match v {
                    serde_yaml::Value::String(s) => s,
                    other => serde_yaml::to_string(&other)
                        .unwrap_or_default()
                        .trim()
                        .to_string(),
                };
                out.push((name, text));
            }
        }
        out
    }

    /// The params as a ROS 2 params file (`slipmap: ros__parameters: ...`).
    pub fn to_ros_yaml(&self) -> String {
        let body = serde_yaml::to_string(self).unwrap_or_default();
        let mut out = String::from("slipmap:\n  ros__parameters:\n");
        for line in body.lines() {
            out.push_str("    ");
            out.push_str(line);
            out.push('\n');
        }
        out
    }

    /// Cells along one side of the rolling window.
    pub fn window_cells(&self) -> i32 {
        ((self.window_m / self.cell_m).round() as i32).max(4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_check() {
        Params::default().check().unwrap();
    }

    #[test]
    fn config_file_matches_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/slipmap.yaml");
        let p = Params::from_ros_yaml_file(&path).unwrap();
        assert_eq!(
            p,
            Params::default(),
            "config/slipmap.yaml must hold every default"
        );
        // and it must name every parameter
        let text = std::fs::read_to_string(&path).unwrap();
        for (name, _) in Params::default().to_pairs() {
            assert!(
                text.contains(&format!("{name}:")),
                "config/slipmap.yaml misses {name}"
            );
        }
    }

    #[test]
    fn readme_documents_every_parameter() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md");
        let text = std::fs::read_to_string(path).unwrap();
        for (name, _) in Params::default().to_pairs() {
            assert!(
                text.contains(&format!("| `{name}` |")),
                "README misses {name}"
            );
        }
    }

    #[test]
    fn roundtrip_ros_yaml() {
        let p = Params {
            cell_m: 0.5,
            features: "texton".into(),
            ..Default::default()
        };
        let back = Params::from_ros_yaml(&p.to_ros_yaml()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn unknown_field_rejected() {
        let e = Params::from_ros_yaml("slipmap:\n  ros__parameters:\n    cell_size: 0.3\n")
            .unwrap_err();
        assert!(e.to_string().contains("cell_size"), "{e}");
    }

    #[test]
    fn missing_section_rejected() {
        assert!(Params::from_ros_yaml("cell_m: 0.3\n").is_err());
    }

    #[test]
    fn set_overrides() {
        let mut p = Params::default();
        p.set("cell_m", "0.5").unwrap();
        p.set("costmap_topic", "/x/cost").unwrap();
        p.set("nonneg_theta", "true").unwrap();
        p.set("n_classes", "4").unwrap();
        assert_eq!(p.cell_m, 0.5);
        assert_eq!(p.costmap_topic, "/x/cost");
        assert!(p.nonneg_theta);
        assert_eq!(p.n_classes, 4);
        assert!(matches!(
            p.set("nope", "1"),
            Err(PipelineError::UnknownParam { .. })
        ));
        assert!(matches!(
            p.set("cell_m", "abc"),
            Err(PipelineError::BadParamValue { .. })
        ));
    }

    fn rejects(f: impl FnOnce(&mut Params), field: &str) {
        let mut p = Params::default();
        f(&mut p);
        match p.check() {
            Err(PipelineError::Param { field: got, .. }) => assert_eq!(got, field),
            other => panic!("expected rejection of {field}, got {other:?}"),
        }
    }

    #[test]
    fn test_invalid_params() {
        rejects(|p| p.costmap_topic = "nope".into(), "costmap_topic");
        rejects(|p| p.odom_frame.clear(), "odom_frame");
        rejects(
            |p| p.stereo_sync_tolerance_s = 0.0,
            "stereo_sync_tolerance_s",
        );
        rejects(|p| p.sync_tolerance_s = f64::NAN, "sync_tolerance_s");
        rejects(|p| p.buffer_len = 1, "buffer_len");
        rejects(|p| p.max_disparity_px = 4, "max_disparity_px");
        rejects(|p| p.frame_decimation = 0, "frame_decimation");
        rejects(|p| p.stereo_downsample = 3, "stereo_downsample");
        let auto = Params::default();
        assert_eq!(
            [320, 640, 1279, 1280, 2000].map(|w| auto.stereo_factor(w)),
            [1, 2, 2, 4, 4]
        );
        let two = Params {
            stereo_downsample: 2,
            ..Params::default()
        };
        assert_eq!(two.stereo_factor(320), 2);
        rejects(|p| p.cell_m = -0.4, "cell_m");
        rejects(|p| p.window_m = 0.5, "window_m");
        rejects(|p| p.min_cell_points = 2, "min_cell_points");
        rejects(|p| p.patch_max_range_m = 0.5, "patch_max_range_m");
        rejects(|p| p.patch_best_range_m = 3.0, "patch_best_range_m");
        rejects(|p| p.min_speed_mps = 0.0, "min_speed_mps");
        rejects(|p| p.features = "sift".into(), "features");
        rejects(|p| p.n_classes = 50, "n_classes");
        rejects(|p| p.class_selection = "aic".into(), "class_selection");
        rejects(|p| p.em_max_iters = 0, "em_max_iters");
        rejects(|p| p.em_sub_components = 0, "em_sub_components");
        rejects(|p| p.seed = -1, "seed");
        rejects(|p| p.min_train_samples = 1, "min_train_samples");
        rejects(|p| p.retrain_every_samples = 0, "retrain_every_samples");
        rejects(|p| p.max_train_samples = 30, "max_train_samples");
        rejects(|p| p.max_train_samples = -1, "max_train_samples");
        rejects(|p| p.train_latency_s = -1.0, "train_latency_s");
        rejects(|p| p.min_speed_pct = 120.0, "min_speed_pct");
        rejects(|p| p.data_dir.clear(), "data_dir");
    }
}
