//! State shared by the pipeline's stages: what is known per cell ([`CellInfo`], [`PatchInfo`]),
//! the pose of the current stereo frame ([`FramePose`]), the drop counters ([`Drops`]) and the
//! counter snapshot the node publishes ([`Status`]).

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::Isometry3;
use slipmap_geometry::patch::BestPatch;
use slipmap_geometry::slope::PlaneFit;
use slipmap_geometry::PinholeCamera;
use slipmap_learn::SlipPrediction;

use crate::calibration::NominalQuantiles;

use crate::input::{DropReason, Picture};
pub use crate::lookahead::CellView;

/// A cell's best patch: its features and where it was seen from.
#[derive(Debug, Clone)]
pub struct PatchInfo {
    /// Appearance features (None until the texton featurizer is fit).
    pub features: Option<Vec<f64>>,
    /// Crop kept until features can be computed (texton before the featurizer fit).
    pub(crate) crop: Option<Arc<Picture>>,
    /// Stamp of the image the patch came from (ns).
    pub observed_stamp_ns: i64,
    /// Distance ahead of base_link when seen (m).
    pub ahead_m: f64,
    /// The crop was handed to the featurizer bank.
    pub(crate) banked: bool,
}

/// What the pipeline knows about one 0.4 m cell.
#[derive(Debug, Clone)]
pub struct CellInfo {
    /// Best patch (nearest `patch_best_range_m`).
    pub patch: BestPatch<PatchInfo>,
    /// Plane through the cell and its 8 neighbours (levelled odom), when well observed.
    pub plane: Option<PlaneFit>,
    /// Latest prediction (at the slope along the robot's heading).
    pub prediction: Option<SlipPrediction>,
    /// Slope (deg) along the current heading, when the plane is known.
    pub slope_deg: Option<f64>,
    /// Calibrated central slip interval `[lo, hi]` (%) of the latest prediction at
    /// `interval_coverage` (crate::calibration).
    pub interval_pct: Option<[f64; 2]>,
    /// Slip (%) the costmap publishes: the mean, or the calibrated `cost_quantile`.
    pub cost_slip_pct: Option<f64>,
    /// The first prediction in each range band from base_link on the way in: what its
    /// traversal's measured slip tests (crate::calibration).
    pub(crate) band_tests: Vec<NominalQuantiles>,
    /// Samples this cell produced.
    pub n_samples: u32,
    /// Best look-ahead view so far (ground features at any range up to `max_range_m`).
    pub view: Option<CellView>,
    /// The first view in each 1 m range band on the way in, farthest first (the view noise's
    /// pairs once the cell has its training patch: crate::view_noise).
    pub(crate) band_views: Vec<CellView>,
}

impl CellInfo {
    /// A cell nothing is known about yet; its patch is kept nearest `target_m` ahead.
    pub(crate) fn new(target_m: f64) -> Self {
        Self {
            patch: BestPatch::new(target_m),
            plane: None,
            prediction: None,
            slope_deg: None,
            interval_pct: None,
            cost_slip_pct: None,
            band_tests: Vec::new(),
            n_samples: 0,
            view: None,
            band_views: Vec::new(),
        }
    }

    /// Features for prediction with the range (m) of the look-ahead view they come from: the
    /// training patch's (seen in the 1-2 m band, no range) when known, else the best view's.
    pub fn appearance(&self) -> Option<(&[f64], Option<f64>)> {
        self.patch
            .best()
            .and_then(|(_, p)| p.features.as_deref())
            .map(|f| (f, None))
            .or_else(|| {
                self.view
                    .as_ref()
                    .map(|v| (v.features.as_slice(), Some(v.range_m)))
            })
    }

    /// Features for prediction ([`CellInfo::appearance`] without the range).
    pub fn features(&self) -> Option<&[f64]> {
        self.appearance().map(|(f, _)| f)
    }
}

/// Where the left camera of one stereo frame was, and how it sees.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FramePose {
    /// Stamp of the frame (ns).
    pub stamp_ns: i64,
    /// Left camera intrinsics (full-resolution pixels).
    pub camera: PinholeCamera,
    /// Left optical frame in base_link (tf tree).
    pub base_from_optical: Isometry3<f64>,
    /// base_link in odom (VO, interpolated at the frame stamp).
    pub odom_from_base: Isometry3<f64>,
    /// base_link in the gravity-levelled odom frame (IMU attitude, tilt-integrated height).
    pub odom_from_level_base: Isometry3<f64>,
}

impl FramePose {
    /// The left optical frame in the levelled odom frame.
    pub fn odom_from_optical(&self) -> Isometry3<f64> {
        self.odom_from_level_base * self.base_from_optical
    }
}

/// Dropped inputs, counted by reason name (sorted).
#[derive(Debug, Clone, Default)]
pub(crate) struct Drops(BTreeMap<&'static str, u64>);

impl Drops {
    /// Counts one drop, warning at every power of two of its reason's count.
    pub fn count(&mut self, reason: DropReason) {
        let n = self.0.entry(reason.name()).or_insert(0);
        *n += 1;
        if n.is_power_of_two() {
            tracing::warn!(reason = reason.name(), count = *n, "dropped input");
        }
    }

    /// Adds `n` to a named counter without a warning (`prediction_failed`, `training_failed`).
    pub fn add_named(&mut self, name: &'static str, n: u64) {
        *self.0.entry(name).or_insert(0) += n;
    }

    /// The counters.
    pub fn counts(&self) -> &BTreeMap<&'static str, u64> {
        &self.0
    }
}

/// A snapshot of the pipeline's counters (the node's status and diagnostics).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Status {
    /// Stereo frames processed.
    pub n_frames: u64,
    /// Training samples (including those reloaded from the log).
    pub n_samples: u64,
    /// Cells in the rolling window.
    pub n_cells: u64,
    /// Version of the model used for prediction (0 = none).
    pub model_version: u32,
    /// Completed trainings (this run).
    pub n_trainings: u32,
    /// A training job is running.
    pub training_active: bool,
    /// Training is paused (`~/pause_training`).
    pub paused: bool,
    /// Dropped inputs by reason (sorted).
    pub drops: BTreeMap<&'static str, u64>,
    /// Log-likelihood of the current model (nats).
    pub log_likelihood: f64,
    /// EM iterations of the current model.
    pub n_iters: u32,
    /// Wall time of the last training (s); 0 in deterministic mode (wall time never reaches outputs there).
    pub last_training_s: f64,
    /// Stamp at which the current model was swapped in (ns).
    pub last_training_stamp_ns: i64,
    /// Newest stamp seen (ns).
    pub stamp_ns: i64,
    /// Appearance features in use (`ground`, `ground_colour`, `rg`, `texton`; `auto` until the
    /// first image resolves it).
    pub feature_kind: String,
    /// Traversals that tested their cell's prediction (crate::calibration).
    pub interval_pairs: u64,
    /// Share (%) of them whose slip the calibrated interval then held (None before the first).
    pub interval_coverage_pct: Option<f64>,
    /// Mean width (points) of those intervals (None before the first).
    pub interval_width_pct: Option<f64>,
}
