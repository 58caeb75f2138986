//! The [`Pipeline`]: decoded messages in (stamp order), messages to publish out.
//!
//! Per stereo frame (DESIGN.md section 4): disparity (internal SGM, or a DisparityImage), points
//! reprojected and gravity-levelled into `odom`, binned into the rolling 0.4 m cell window; a robust
//! plane per cell over the cell and its 8 neighbours; the patch of each cell nearest 1.5 m ahead
//! with its features; prediction for every observed cell at its slope along the current heading.
//! Per VO odometry message: slip from commanded (wheel) vs actual (VO) forward speed in the cell
//! under base_link; leaving a cell emits a sample (logged, published, and counted for training).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::{GrayImage, RgbImage};
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use slipmap_geometry::grid::{CellGrid, CellIdx, CellMap};
use slipmap_geometry::patch::{cell_patch, BestPatch, PatchParams};
use slipmap_geometry::slip::{SlipMeter, SlipParams};
use slipmap_geometry::slope::{
    fit_plane_robust, heading_rad, level_from_body, CellPoints, PlaneFit, PlaneFitParams,
};
use slipmap_geometry::stereo::{SgmMatcher, SgmParams};
use slipmap_geometry::PinholeCamera;
use slipmap_learn::{ClassCount, Scenario, SlipDataset, SlipEm, SlipModel, SlipPrediction};
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::slipmap_msgs::SlipSample;
use slipmap_vision::{FeatureKind, Featurizer, FeaturizerParams, PatchRef};

use crate::error::{PipelineError, Result};
use crate::input::{
    Attitude, CameraModel, DisparityFrame, DropReason, ImageFrame, Input, OdomSample, Picture,
    TfEdge,
};
use crate::output::{self, Output};
use crate::params::Params;
use crate::persist::{self, SampleLog};
use crate::raster::WindowGeometry;
use crate::sync::StampBuffer;
use crate::trainer::{JobInfo, TrainOutcome, Trainer};

/// Largest number of stereo points kept per cell (ring buffer).
const MAX_POINTS_PER_CELL: usize = 120;
/// Longest horizontal step (m) between frames integrated on the tilt plane (`height_from_tilt`).
const MAX_TILT_STEP_M: f64 = 1.0;
/// Pixel stride of the reprojection (every n-th row and column).
const POINT_STRIDE_PX: usize = 2;
/// Images kept waiting for their partner / odometry.
const IMAGE_BUFFER_LEN: usize = 8;
/// A cell's plane is refit at most every this many frames once known.
const PLANE_REFIT_FRAMES: u64 = 3;

/// State of the tilt-integrated base_link height (`height_from_tilt`).
#[derive(Debug, Clone, Copy)]
struct TiltHeight {
    /// Odometry position on the odom plane at the previous frame (m).
    xy: Vector2<f64>,
    /// Odometry height at the previous frame (m).
    odom_z_m: f64,
    /// Ground normal (levelled odom) at the previous frame.
    normal: Vector3<f64>,
    /// Integrated height (m).
    z_m: f64,
}

impl TiltHeight {
    /// Height of base_link (m) after a move to `odom_t`: the horizontal displacement since the
    /// previous frame integrated on the ground plane under the robot (its normal from the IMU
    /// tilt, `odom_from_body` levelled, averaged over both ends of the step). Steps longer than
    /// [`MAX_TILT_STEP_M`] (a relocalisation) or on a near-vertical plane take the odometry's own
    /// height change; the first call starts at the odometry's height.
    fn step(
        state: &mut Option<Self>,
        odom_t: &Vector3<f64>,
        odom_from_body: &UnitQuaternion<f64>,
    ) -> f64 {
        let normal = odom_from_body * Vector3::z();
        let xy = Vector2::new(odom_t.x, odom_t.y);
        let Some(h) = state.as_mut() else {
            *state = Some(Self {
                xy,
                odom_z_m: odom_t.z,
                normal,
                z_m: odom_t.z,
            });
            return odom_t.z;
        };
        let d = xy - h.xy;
        let n = 0.5 * (normal + h.normal);
        let tilt_dz = -(n.x * d.x + n.y * d.y) / n.z;
        h.z_m += if d.norm() > MAX_TILT_STEP_M || n.z < 0.5 || !tilt_dz.is_finite() {
            odom_t.z - h.odom_z_m
        } else {
            tilt_dz
        };
        h.xy = xy;
        h.odom_z_m = odom_t.z;
        h.normal = normal;
        h.z_m
    }
}

/// A cell's best patch: its features and where it was seen from.
#[derive(Debug, Clone)]
pub struct PatchInfo {
    /// Appearance features (None until the texton featurizer is fit).
    pub features: Option<Vec<f64>>,
    /// Crop kept until features can be computed (texton before the featurizer fit).
    crop: Option<Arc<Picture>>,
    /// Stamp of the image the patch came from (ns).
    pub observed_stamp_ns: i64,
    /// Distance ahead of base_link when seen (m).
    pub ahead_m: f64,
    /// The crop was handed to the featurizer bank.
    banked: bool,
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
    /// Samples this cell produced.
    pub n_samples: u32,
}

impl CellInfo {
    fn new(target_m: f64) -> Self {
        Self {
            patch: BestPatch::new(target_m),
            plane: None,
            prediction: None,
            slope_deg: None,
            n_samples: 0,
        }
    }

    /// Features of the best patch, if known.
    pub fn features(&self) -> Option<&[f64]> {
        self.patch.best().and_then(|(_, p)| p.features.as_deref())
    }
}

/// The running state of one traversal of a cell by base_link.
#[derive(Debug, Clone)]
struct Traverse {
    cell: CellIdx,
    sum_cos: f64,
    sum_sin: f64,
    slips_pct: Vec<f64>,
}

/// A pending deterministic model swap.
#[derive(Debug, Clone, Copy)]
struct PendingSwap {
    due_stamp_ns: i64,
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
}

/// The online slip-learning pipeline (the node and `slipmap replay` both drive it).
///
/// ```no_run
/// use slipmap_pipeline::{Params, Pipeline};
/// let mut params = Params::default();
/// params.deterministic_training = true;
/// let mut p = Pipeline::new(params, std::path::Path::new("/tmp/slipmap_data")).unwrap();
/// // for each decoded message in stamp order:
/// // for out in p.handle(input, stamp_ns) { publish(&out.topic, &out.message) }
/// assert_eq!(p.status().n_frames, 0);
/// ```
pub struct Pipeline {
    params: Params,
    data_dir: PathBuf,
    grid: CellGrid,
    // input buffers
    left: StampBuffer<ImageFrame>,
    right: StampBuffer<ImageFrame>,
    disparity: StampBuffer<DisparityFrame>,
    imu: StampBuffer<Attitude>,
    global_pose: StampBuffer<Attitude>,
    wheel: StampBuffer<OdomSample>,
    vo: StampBuffer<OdomSample>,
    left_info: Option<CameraModel>,
    right_info: Option<CameraModel>,
    tf: BTreeMap<String, (String, Isometry3<f64>)>,
    newest_stamp_ns: i64,
    frame_counter: u64,
    // map
    points: CellPoints,
    cells: CellMap<CellInfo>,
    matcher: Option<(u32, SgmMatcher)>,
    heading_rad: f64,
    robot_cell: Option<CellIdx>,
    tilt_height: Option<TiltHeight>,
    // slip
    meter: SlipMeter,
    traverse: Option<Traverse>,
    last_traverse: Option<Traverse>,
    // learning
    samples: Vec<SlipSample>,
    log: SampleLog,
    featurizer: Option<Arc<Featurizer>>,
    featurizer_bank: Vec<Arc<Picture>>,
    model: Option<Arc<SlipModel>>,
    model_version: u32,
    model_n_samples: usize,
    trainer: Trainer<SlipModel>,
    pending: Option<PendingSwap>,
    last_trigger_stamp_ns: Option<i64>,
    paused: bool,
    // bookkeeping
    drops: BTreeMap<&'static str, u64>,
    n_frames: u64,
    n_trainings: u32,
    last_training_s: f64,
    last_training_stamp_ns: i64,
    filter_info_sent: bool,
}

fn grid_err(e: slipmap_geometry::GeometryError) -> PipelineError {
    PipelineError::Param {
        field: "cell_m",
        value: e.to_string(),
        rule: "valid grid parameters",
    }
}

fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    heading_rad(q)
}

impl Pipeline {
    /// Builds a pipeline (checks `params`), reloading the sample log and the newest model
    /// snapshot from `data_dir` when `load_on_start` is set.
    pub fn new(params: Params, data_dir: &Path) -> Result<Self> {
        params.check()?;
        let grid = CellGrid::new(params.cell_m).map_err(grid_err)?;
        let cells = CellMap::new(grid, params.window_m).map_err(grid_err)?;
        // Points are kept one cell beyond the window so that border cells have neighbours.
        let pmap = CellMap::new(grid, params.window_m + 2.0 * params.cell_m).map_err(grid_err)?;
        let points = CellPoints::new(pmap, MAX_POINTS_PER_CELL).map_err(grid_err)?;
        let slip_params = SlipParams {
            min_speed_mps: params.min_speed_mps,
            min_slip_pct: -params.slip_clip_pct,
            max_slip_pct: params.slip_clip_pct,
            ..SlipParams::default()
        };
        let meter = SlipMeter::new(slip_params).map_err(|e| PipelineError::Param {
            field: "min_speed_mps",
            value: e.to_string(),
            rule: "valid slip parameters",
        })?;
        std::fs::create_dir_all(data_dir).map_err(|e| PipelineError::Io {
            path: data_dir.display().to_string(),
            reason: e.to_string(),
        })?;
        let (log, old_samples) = SampleLog::open(data_dir)?;
        let n = params.buffer_len as usize;
        let trainer = Trainer::new(params.trainer_threads as usize)?;
        let mut p = Self {
            grid,
            left: StampBuffer::new(IMAGE_BUFFER_LEN),
            right: StampBuffer::new(IMAGE_BUFFER_LEN),
            disparity: StampBuffer::new(IMAGE_BUFFER_LEN),
            imu: StampBuffer::new(n),
            global_pose: StampBuffer::new(n),
            wheel: StampBuffer::new(n),
            vo: StampBuffer::new(n),
            left_info: None,
            right_info: None,
            tf: BTreeMap::new(),
            newest_stamp_ns: i64::MIN,
            frame_counter: 0,
            points,
            cells,
            matcher: None,
            heading_rad: 0.0,
            robot_cell: None,
            tilt_height: None,
            meter,
            traverse: None,
            last_traverse: None,
            samples: Vec::new(),
            log,
            featurizer: None,
            featurizer_bank: Vec::new(),
            model: None,
            model_version: 0,
            model_n_samples: 0,
            trainer,
            pending: None,
            last_trigger_stamp_ns: None,
            paused: false,
            drops: BTreeMap::new(),
            n_frames: 0,
            n_trainings: 0,
            last_training_s: 0.0,
            last_training_stamp_ns: 0,
            filter_info_sent: false,
            data_dir: data_dir.to_path_buf(),
            params,
        };
        if p.params.features == "rg" {
            // rg needs no fit: a featurizer without dictionary or Isomap computes mean (r, g).
            let f = Featurizer {
                params: FeaturizerParams::new(FeatureKind::Rg),
                dictionary: None,
                isomap: None,
            };
            p.featurizer = Some(Arc::new(f));
        }
        if p.params.load_on_start {
            p.samples = old_samples;
            if !p.samples.is_empty() {
                tracing::info!(n = p.samples.len(), "reloaded samples from the sample log");
            }
            p.load_featurizer()?;
            if let Err(e) = p.load_model() {
                tracing::warn!("no model reloaded: {e}");
            }
        }
        Ok(p)
    }

    /// The parameters in use.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The data directory (sample log and snapshots).
    pub fn data_dir(&self) -> &Path {
        &self.data_dir
    }

    /// Every training sample so far (reloaded ones first), oldest first.
    pub fn samples(&self) -> &[SlipSample] {
        &self.samples
    }

    /// The model used for prediction, if any.
    pub fn model(&self) -> Option<Arc<SlipModel>> {
        self.model.clone()
    }

    /// The appearance featurizer, once fit.
    pub fn featurizer(&self) -> Option<Arc<Featurizer>> {
        self.featurizer.clone()
    }

    /// The cells of the rolling window (index order).
    pub fn cells(&self) -> impl Iterator<Item = (&CellIdx, &CellInfo)> {
        self.cells.iter()
    }

    /// The window placement, once the robot pose is known.
    pub fn window(&self) -> Option<WindowGeometry> {
        self.cells.centre().map(|centre| WindowGeometry {
            centre,
            half_cells: self.cells.half_window_cells(),
            cell_m: self.params.cell_m,
        })
    }

    /// Counters and training state.
    pub fn status(&self) -> Status {
        Status {
            n_frames: self.n_frames,
            n_samples: self.samples.len() as u64,
            n_cells: self.cells.len() as u64,
            model_version: self.model_version,
            n_trainings: self.n_trainings,
            training_active: self.trainer.in_flight().is_some(),
            paused: self.paused,
            drops: self.drops.clone(),
            log_likelihood: self
                .model
                .as_ref()
                .map(|m| m.summary().log_likelihood)
                .unwrap_or(0.0),
            n_iters: self
                .model
                .as_ref()
                .map(|m| m.summary().n_iters as u32)
                .unwrap_or(0),
            last_training_s: self.last_training_s,
            last_training_stamp_ns: self.last_training_stamp_ns,
            stamp_ns: self.newest_stamp_ns.max(0),
        }
    }

    /// Pauses or resumes training (`~/pause_training`); prediction goes on with the current model.
    pub fn set_training_paused(&mut self, paused: bool) {
        self.paused = paused;
    }

    /// Writes the current model as a snapshot; returns its path (`~/save_model`).
    pub fn save_model(&self) -> Result<PathBuf> {
        let model = self.model.as_ref().ok_or_else(|| PipelineError::Training {
            reason: "no model trained yet".into(),
        })?;
        let text = snapshot_json(model, self.model_version, self.model_n_samples)?;
        persist::write_model_snapshot(&self.data_dir, self.model_version, &text)
    }

    /// Loads the newest model snapshot of the data directory (`~/load_model`); returns its version.
    pub fn load_model(&mut self) -> Result<u32> {
        let (version, path, text) =
            persist::latest_model_snapshot(&self.data_dir)?.ok_or_else(|| {
                PipelineError::Model {
                    path: self.data_dir.join("models").display().to_string(),
                    reason: "no snapshot".into(),
                }
            })?;
        let (model, n_samples) = parse_snapshot(&text).map_err(|reason| PipelineError::Model {
            path: path.display().to_string(),
            reason,
        })?;
        self.model = Some(Arc::new(model));
        self.model_version = version;
        self.model_n_samples = n_samples.min(self.samples.len());
        tracing::info!(
            version,
            n_samples,
            "loaded model snapshot {}",
            path.display()
        );
        Ok(version)
    }

    /// Forgets everything learnt (`~/reset`): samples (and the log), model, cell map.
    pub fn reset(&mut self) -> Result<()> {
        if self.trainer.in_flight().is_some() {
            let _ = self.trainer.wait()?;
        }
        self.pending = None;
        self.samples.clear();
        self.log.clear()?;
        self.model = None;
        self.model_version = 0;
        self.model_n_samples = 0;
        self.last_trigger_stamp_ns = None;
        self.reset_map();
        Ok(())
    }

    fn reset_map(&mut self) {
        self.left.clear();
        self.right.clear();
        self.disparity.clear();
        self.imu.clear();
        self.global_pose.clear();
        self.wheel.clear();
        self.vo.clear();
        self.points.map.clear();
        self.cells.clear();
        self.traverse = None;
        self.last_traverse = None;
        self.robot_cell = None;
        self.tilt_height = None;
        let sp = SlipParams {
            min_speed_mps: self.params.min_speed_mps,
            min_slip_pct: -self.params.slip_clip_pct,
            max_slip_pct: self.params.slip_clip_pct,
            ..SlipParams::default()
        };
        if let Ok(m) = SlipMeter::new(sp) {
            self.meter = m;
        }
    }

    fn drop_msg(&mut self, reason: DropReason) {
        let n = self.drops.entry(reason.name()).or_insert(0);
        *n += 1;
        if n.is_power_of_two() {
            tracing::warn!(reason = reason.name(), count = *n, "dropped input");
        }
    }

    /// Counts a drop decided outside the pipeline (e.g. an undecodable message in the node).
    pub fn count_drop(&mut self, reason: DropReason) {
        self.drop_msg(reason);
    }

    /// Feeds one message received at `stamp_ns` (its log / receive time, ns); returns what to publish.
    pub fn handle(&mut self, input: Input, stamp_ns: i64) -> Vec<Output> {
        let mut out = Vec::new();
        // Clock jump backwards: forget the transient state (like ROS nodes on a sim-time reset).
        if self.newest_stamp_ns != i64::MIN
            && stamp_ns < self.newest_stamp_ns - (self.params.clock_jump_reset_s * 1e9) as i64
        {
            tracing::warn!(
                from_ns = self.newest_stamp_ns,
                to_ns = stamp_ns,
                "clock jumped backwards: cell map reset"
            );
            self.drop_msg(DropReason::ClockJumpBackwards);
            if self.pending.is_some() || self.trainer.in_flight().is_some() {
                self.finish_training_blocking(&mut out);
            }
            self.reset_map();
            self.newest_stamp_ns = stamp_ns;
        }
        self.newest_stamp_ns = self.newest_stamp_ns.max(stamp_ns);
        self.poll_training(stamp_ns, &mut out);
        let tol = (self.params.sync_tolerance_s * 1e9) as i64;
        match input {
            Input::Clock(_) => {}
            Input::LeftInfo(m) => match CameraModel::try_from(&m) {
                Ok(c) => self.left_info = Some(c),
                Err(r) => self.drop_msg(r),
            },
            Input::RightInfo(m) => match CameraModel::try_from(&m) {
                Ok(c) => self.right_info = Some(c),
                Err(r) => self.drop_msg(r),
            },
            Input::Tf(m) | Input::TfStatic(m) => {
                for t in &m.transforms {
                    match TfEdge::try_from(t) {
                        Ok(e) => {
                            self.tf.insert(e.child, (e.parent, e.parent_from_child));
                        }
                        Err(r) => self.drop_msg(r),
                    }
                }
            }
            Input::Imu(m) => {
                let s = m.header.stamp.to_nanos();
                match Attitude::try_from(&m) {
                    Ok(a) => {
                        self.push(s, a, |p| &mut p.imu);
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
            Input::GlobalPose(m) => {
                let s = m.header.stamp.to_nanos();
                match Attitude::try_from(&m) {
                    Ok(a) => {
                        self.push(s, a, |p| &mut p.global_pose);
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
            Input::WheelOdom(m) => {
                let s = m.header.stamp.to_nanos();
                match OdomSample::try_from(&m) {
                    Ok(o) => {
                        self.push(s, o, |p| &mut p.wheel);
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
            Input::VoOdom(m) => {
                let s = m.header.stamp.to_nanos();
                match OdomSample::try_from(&m) {
                    Ok(o)
                        if !o.frame_id.is_empty()
                            && o.frame_id.trim_start_matches('/') != self.params.odom_frame =>
                    {
                        self.drop_msg(DropReason::WrongFrame)
                    }
                    Ok(o) => {
                        if self.push(s, o.clone(), |p| &mut p.vo) {
                            self.on_vo(s, &o, tol, &mut out);
                        }
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
            Input::LeftImage(m) => {
                let s = m.header.stamp.to_nanos();
                match ImageFrame::try_from(&m) {
                    Ok(f) => {
                        self.push(s, f, |p| &mut p.left);
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
            Input::RightImage(m) => {
                let s = m.header.stamp.to_nanos();
                match ImageFrame::try_from(&m) {
                    Ok(f) => {
                        self.push(s, f, |p| &mut p.right);
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
            Input::Disparity(m) => {
                let s = m.header.stamp.to_nanos();
                match DisparityFrame::try_from(&m) {
                    Ok(d) => {
                        self.push(s, d, |p| &mut p.disparity);
                    }
                    Err(r) => self.drop_msg(r),
                }
            }
        }
        self.process_ready_frames(&mut out);
        out
    }

    /// Pushes into a buffer, counting out-of-order stamps; returns true when accepted.
    fn push<T>(
        &mut self,
        stamp_ns: i64,
        v: T,
        buf: impl FnOnce(&mut Self) -> &mut StampBuffer<T>,
    ) -> bool {
        match buf(self).push(stamp_ns, v) {
            Ok(()) => true,
            Err(_) => {
                self.drop_msg(DropReason::OutOfOrder);
                false
            }
        }
    }

    // ------------------------------------------------------------------ slip and samples

    fn on_vo(&mut self, stamp_ns: i64, vo: &OdomSample, tol_ns: i64, out: &mut Vec<Output>) {
        let Some((_, wheel)) = self.wheel.nearest(stamp_ns, tol_ns) else {
            self.drop_msg(DropReason::NoOdometry);
            return;
        };
        let v_cmd = wheel.forward_speed_mps;
        let v_act = vo.forward_speed_mps;
        let pos = vo.odom_from_base.translation.vector;
        let Some(cell) = self.grid.cell_of(&Point2::new(pos.x, pos.y)) else {
            self.drop_msg(DropReason::NonFinite);
            return;
        };
        let yaw = yaw_of(&vo.odom_from_base.rotation);
        self.heading_rad = yaw;
        self.robot_cell = Some(cell);
        let new_cell = self.traverse.as_ref().is_none_or(|t| t.cell != cell);
        if new_cell {
            self.last_traverse = self.traverse.take();
            self.traverse = Some(Traverse {
                cell,
                sum_cos: 0.0,
                sum_sin: 0.0,
                slips_pct: Vec::new(),
            });
        }
        if let Some(t) = self.traverse.as_mut() {
            t.sum_cos += yaw.cos();
            t.sum_sin += yaw.sin();
            if v_cmd.abs() >= self.params.min_speed_mps {
                if let Some(s) = slipmap_geometry::slip::slip_pct(v_cmd, v_act) {
                    t.slips_pct
                        .push(s.clamp(-self.params.slip_clip_pct, self.params.slip_clip_pct));
                }
            }
        }
        if let Some(cs) = self.meter.push(stamp_ns, cell, v_cmd, v_act) {
            let trav = self.last_traverse.take().filter(|t| t.cell == cs.cell);
            self.make_sample(cs, trav, stamp_ns, out);
        }
    }

    fn make_sample(
        &mut self,
        cs: slipmap_geometry::slip::CellSlip,
        trav: Option<Traverse>,
        stamp_ns: i64,
        out: &mut Vec<Output>,
    ) {
        if (cs.n_intervals as i64) < self.params.min_slip_measurements {
            self.drop_msg(DropReason::CellFewMeasurements);
            return;
        }
        let heading = trav
            .as_ref()
            .map(|t| t.sum_sin.atan2(t.sum_cos))
            .unwrap_or(self.heading_rad);
        let slip_std = trav
            .as_ref()
            .map(|t| {
                let n = t.slips_pct.len().max(1) as f64;
                let m = t.slips_pct.iter().sum::<f64>() / n;
                (t.slips_pct.iter().map(|s| (s - m) * (s - m)).sum::<f64>() / n).sqrt()
            })
            .unwrap_or(0.0);
        self.ensure_features(cs.cell);
        let Some(info) = self.cells.get(cs.cell) else {
            self.drop_msg(DropReason::CellWithoutPatch);
            return;
        };
        let Some(plane) = info.plane else {
            self.drop_msg(DropReason::CellWithoutSlope);
            return;
        };
        let Some((obs, patch)) = info.patch.best() else {
            self.drop_msg(DropReason::CellWithoutPatch);
            return;
        };
        let Some(features) = patch.features.clone() else {
            self.drop_msg(DropReason::CellWithoutPatch);
            return;
        };
        let (lon, lat) = plane.slopes_deg(heading);
        let centre = self.grid.centre(cs.cell);
        let sample = SlipSample {
            header: output::header(stamp_ns, &self.params.odom_frame),
            sample_id: self.samples.len() as u64,
            cell_ix: cs.cell.ix,
            cell_iy: cs.cell.iy,
            cell_x_m: centre.x,
            cell_y_m: centre.y,
            cell_m: self.params.cell_m,
            feature_kind: self.params.features.clone(),
            features,
            slope_deg: lon,
            lateral_slope_deg: lat,
            slip_pct: cs.slip_pct,
            slip_std_pct: slip_std,
            n_slip_measurements: cs.n_intervals as u32,
            observed_stamp: Time::from_nanos(patch.observed_stamp_ns),
            patch_range_m: obs.ahead_m,
            traverse_start_stamp: Time::from_nanos(cs.enter_stamp_ns),
            traverse_end_stamp: Time::from_nanos(cs.exit_stamp_ns),
        };
        if let Some(c) = self.cells.get_mut(cs.cell) {
            c.n_samples += 1;
        }
        if let Err(e) = self.log.append(&sample) {
            tracing::error!("sample {} not logged: {e}", sample.sample_id);
        }
        out.push(Output::sample(&self.params, sample.clone()));
        self.samples.push(sample);
        self.maybe_trigger_training(stamp_ns);
    }

    // ------------------------------------------------------------------ training

    fn maybe_trigger_training(&mut self, stamp_ns: i64) {
        if self.paused || self.featurizer.is_none() {
            return;
        }
        let n = self.samples.len();
        if n < self.params.min_train_samples as usize {
            return;
        }
        let new = n.saturating_sub(self.model_n_samples);
        let by_count = self.model.is_none() || new >= self.params.retrain_every_samples as usize;
        let by_time = new > 0
            && self
                .last_trigger_stamp_ns
                .is_some_and(|t| stamp_ns - t >= (self.params.retrain_period_s * 1e9) as i64);
        if !(by_count || by_time) {
            return;
        }
        if self.trainer.in_flight().is_some() {
            return; // the next sample re-checks
        }
        let job = self.training_job();
        match self.trainer.submit(stamp_ns, n, job) {
            Ok(Some(_)) => {
                self.last_trigger_stamp_ns = Some(stamp_ns);
                self.model_n_samples = n; // samples counted from this trigger on
                if self.params.deterministic_training {
                    self.pending = Some(PendingSwap {
                        due_stamp_ns: stamp_ns + (self.params.train_latency_s * 1e9) as i64,
                    });
                }
            }
            Ok(None) => {}
            Err(e) => tracing::error!("cannot start training: {e}"),
        }
    }

    fn training_job(&self) -> crate::trainer::JobFn<SlipModel> {
        let d = self.samples.first().map(|s| s.features.len()).unwrap_or(0);
        let mut feats = Vec::with_capacity(self.samples.len() * d);
        let mut slope = Vec::with_capacity(self.samples.len());
        let mut slip = Vec::with_capacity(self.samples.len());
        for s in &self.samples {
            if s.features.len() == d && s.features.iter().all(|v| v.is_finite()) {
                feats.extend_from_slice(&s.features);
                slope.push(s.slope_deg);
                slip.push(s.slip_pct);
            }
        }
        let params = self.params.clone();
        let warm = self.model.as_ref().map(|m| (**m).clone());
        Box::new(move || train_model(&params, d, feats, slope, slip, warm))
    }

    /// Polls (live) or, at its due stamp, waits for (deterministic) the running training job.
    fn poll_training(&mut self, stamp_ns: i64, out: &mut Vec<Output>) {
        if self.params.deterministic_training {
            if let Some(p) = self.pending {
                if stamp_ns >= p.due_stamp_ns {
                    self.finish_training_blocking(out);
                }
            }
        } else if let Some(o) = self.trainer.try_take() {
            self.apply_outcome(o, stamp_ns, out);
        }
    }

    fn finish_training_blocking(&mut self, out: &mut Vec<Output>) {
        self.pending = None;
        match self.trainer.wait() {
            Ok(Some(o)) => {
                let stamp = self.newest_stamp_ns.max(0);
                self.apply_outcome(o, stamp, out)
            }
            Ok(None) => {}
            Err(e) => tracing::error!("{e}"),
        }
    }

    /// Blocks until any running training finishes and swaps its model in (end of a replay).
    pub fn flush_training(&mut self) -> Vec<Output> {
        let mut out = Vec::new();
        if self.trainer.in_flight().is_some() {
            self.finish_training_blocking(&mut out);
        }
        out
    }

    fn apply_outcome(&mut self, o: TrainOutcome<SlipModel>, stamp_ns: i64, out: &mut Vec<Output>) {
        let JobInfo { n_samples, .. } = o.info;
        match o.result {
            Ok(model) => {
                self.model_version += 1;
                self.n_trainings += 1;
                self.last_training_s = if self.params.deterministic_training {
                    0.0
                } else {
                    o.train_ms / 1e3
                };
                self.last_training_stamp_ns = stamp_ns;
                let model = Arc::new(model);
                self.model = Some(model.clone());
                tracing::info!(
                    version = self.model_version,
                    n_samples,
                    ll = model.summary().log_likelihood,
                    "model swapped in"
                );
                match snapshot_json(&model, self.model_version, n_samples) {
                    Ok(text) => {
                        if let Err(e) =
                            persist::write_model_snapshot(&self.data_dir, self.model_version, &text)
                        {
                            tracing::error!("model snapshot not written: {e}");
                        }
                    }
                    Err(e) => tracing::error!("model snapshot not written: {e}"),
                }
                out.push(Output::model(
                    &self.params,
                    &model,
                    self.model_version,
                    n_samples,
                    stamp_ns,
                ));
            }
            Err(e) => {
                tracing::warn!(n_samples, "training failed: {e}");
                self.drop_msg_name("training_failed");
            }
        }
    }

    fn drop_msg_name(&mut self, name: &'static str) {
        *self.drops.entry(name).or_insert(0) += 1;
    }

    // ------------------------------------------------------------------ frames

    fn process_ready_frames(&mut self, out: &mut Vec<Output>) {
        let stereo_tol = (self.params.stereo_sync_tolerance_s * 1e9) as i64;
        let tol = (self.params.sync_tolerance_s * 1e9) as i64;
        loop {
            let Some((ls, _)) = self.left.iter().next() else {
                break;
            };
            let use_disp = !self.disparity.is_empty();
            let partner = if use_disp {
                self.disparity.nearest(ls, stereo_tol).map(|(s, _)| s)
            } else {
                self.right.nearest(ls, stereo_tol).map(|(s, _)| s)
            };
            let Some(ps) = partner else {
                // Wait for the partner unless it can no longer come.
                let newest = if use_disp {
                    self.disparity.newest_ns()
                } else {
                    self.right.newest_ns()
                };
                if newest.is_some_and(|n| n > ls + stereo_tol)
                    || self.left.len() >= IMAGE_BUFFER_LEN
                {
                    self.left.take_exact(ls);
                    self.drop_msg(DropReason::UnpairedImage);
                    continue;
                }
                break;
            };
            // Wait for odometry at or after the frame stamp.
            match self.vo.newest_ns() {
                Some(n) if n >= ls => {}
                _ if self.left.len() >= IMAGE_BUFFER_LEN => {
                    self.left.take_exact(ls);
                    self.drop_msg(DropReason::NoOdometry);
                    continue;
                }
                _ => break,
            }
            let Some(left) = self.left.take_exact(ls) else {
                break;
            };
            let right = if use_disp {
                None
            } else {
                self.right.take_exact(ps)
            };
            let disp = if use_disp {
                self.disparity.take_exact(ps)
            } else {
                None
            };
            self.right.prune_before(ls - stereo_tol);
            self.disparity.prune_before(ls - stereo_tol);
            self.frame_counter += 1;
            if !(self.frame_counter - 1).is_multiple_of(self.params.frame_decimation as u64) {
                self.drop_msg(DropReason::Decimated);
                continue;
            }
            match self.process_frame(ls, &left, right.as_ref(), disp.as_ref(), tol) {
                Ok(()) => {
                    self.n_frames += 1;
                    self.publish_maps(ls, out);
                }
                Err(r) => self.drop_msg(r),
            }
        }
    }

    /// base_from_frame through the tf tree.
    fn lookup(&self, target: &str, source: &str) -> Option<Isometry3<f64>> {
        let chain = |start: &str| -> Option<(String, Isometry3<f64>)> {
            let mut frame = start.trim_start_matches('/').to_string();
            let mut root_from = Isometry3::identity();
            for _ in 0..32 {
                match self.tf.get(&frame) {
                    Some((parent, parent_from_child)) => {
                        root_from = parent_from_child * root_from;
                        frame = parent.clone();
                    }
                    None => return Some((frame, root_from)),
                }
            }
            None
        };
        let (ra, root_from_target) = chain(target)?;
        let (rb, root_from_source) = chain(source)?;
        if ra != rb {
            return None;
        }
        Some(root_from_target.inverse() * root_from_source)
    }

    fn odom_from_base_at(&self, stamp_ns: i64, tol_ns: i64) -> Option<Isometry3<f64>> {
        let ((sa, a), (sb, b)) = self.vo.bracket(stamp_ns, tol_ns)?;
        if sb == sa {
            return Some(a.odom_from_base);
        }
        let t = (stamp_ns - sa) as f64 / (sb - sa) as f64;
        let tr = a
            .odom_from_base
            .translation
            .vector
            .lerp(&b.odom_from_base.translation.vector, t);
        let rot = a
            .odom_from_base
            .rotation
            .try_slerp(&b.odom_from_base.rotation, t, 1e-9)
            .unwrap_or(a.odom_from_base.rotation);
        Some(Isometry3::from_parts(Translation3::from(tr), rot))
    }

    fn process_frame(
        &mut self,
        stamp_ns: i64,
        left: &ImageFrame,
        right: Option<&ImageFrame>,
        disp: Option<&DisparityFrame>,
        tol_ns: i64,
    ) -> std::result::Result<(), DropReason> {
        let (Some(li), Some(ri)) = (self.left_info.as_ref(), self.right_info.as_ref()) else {
            return Err(DropReason::MissingCameraInfo);
        };
        let (w, h) = left.picture.size_px();
        if li.width_px != w || li.height_px != h {
            return Err(DropReason::BadImageSize);
        }
        let camera = PinholeCamera::from_k(&li.k, w, h).map_err(|_| DropReason::BadCameraInfo)?;
        let baseline_m = if ri.p[0] > 0.0 {
            -ri.p[3] / ri.p[0]
        } else {
            0.0
        };
        let base_from_optical = self
            .lookup(&self.params.base_frame, &left.frame_id)
            .ok_or(DropReason::UnknownFrame)?;
        let odom_from_base = self
            .odom_from_base_at(stamp_ns, tol_ns)
            .ok_or(DropReason::NoOdometry)?;
        let attitude = self
            .imu
            .nearest(stamp_ns, tol_ns)
            .or_else(|| self.global_pose.nearest(stamp_ns, tol_ns))
            .map(|(_, a)| a.world_from_body)
            .unwrap_or(odom_from_base.rotation);
        let yaw = yaw_of(&odom_from_base.rotation);
        let odom_from_body_levelled =
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * level_from_body(&attitude);
        let mut t = odom_from_base.translation;
        if self.params.height_from_tilt {
            t.vector.z =
                TiltHeight::step(&mut self.tilt_height, &t.vector, &odom_from_body_levelled);
        }
        let odom_from_level_base = Isometry3::from_parts(t, odom_from_body_levelled);
        self.heading_rad = yaw;
        // Disparity, on a grid `ds` times coarser than the image (1 = full resolution).
        let (disp_px, b_m, ds): (Arc<Vec<f32>>, f64, usize) = match disp {
            Some(d) => {
                if d.width_px != w || d.height_px != h {
                    return Err(DropReason::BadImageSize);
                }
                // Disparity in pixels of a camera with focal d.focal_px; rescale to ours.
                let b = if camera.fx_px > 0.0 {
                    d.focal_px * d.baseline_m / camera.fx_px
                } else {
                    0.0
                };
                (d.disparity_px.clone(), b, 1)
            }
            None => {
                let right = right.ok_or(DropReason::UnpairedImage)?;
                if right.picture.size_px() != (w, h) {
                    return Err(DropReason::BadImageSize);
                }
                if !(baseline_m.is_finite() && baseline_m > 0.0) {
                    return Err(DropReason::BadCameraInfo);
                }
                let ds = self.params.stereo_factor(w);
                let lg = left.picture.to_gray_downsampled(ds);
                let rg = right.picture.to_gray_downsampled(ds);
                let map = self.stereo(&lg, &rg, ds)?;
                (Arc::new(map), baseline_m, ds as usize)
            }
        };
        // Reproject (the centre of a coarse pixel in full-image pixels), level, bin.
        let odom_from_optical = odom_from_level_base * base_from_optical;
        let robot = odom_from_base.translation.vector;
        let max_r2 = self.params.max_range_m * self.params.max_range_m;
        let (dw, dh) = (w as usize / ds, h as usize / ds);
        let fb = camera.fx_px * b_m;
        let step = (POINT_STRIDE_PX / ds).max(1);
        let half = (ds as f64 - 1.0) / 2.0;
        let mut pts = Vec::with_capacity((dw / step + 1) * (dh / step + 1));
        for vd in (0..dh).step_by(step) {
            for ud in (0..dw).step_by(step) {
                let d = f64::from(disp_px[vd * dw + ud]) * ds as f64;
                if !(d.is_finite() && d > 0.5) {
                    continue;
                }
                let (u, v) = ((ud * ds) as f64 + half, (vd * ds) as f64 + half);
                let z = fb / d;
                let p = Point3::new(
                    (u - camera.cx_px) * z / camera.fx_px,
                    (v - camera.cy_px) * z / camera.fy_px,
                    z,
                );
                let q = odom_from_optical.transform_point(&p);
                let (dx, dy) = (q.x - robot.x, q.y - robot.y);
                if dx * dx + dy * dy <= max_r2 {
                    pts.push(q);
                }
            }
        }
        let robot_xy = Point2::new(robot.x, robot.y);
        self.points.recentre(&robot_xy);
        let _ = self.cells.recentre(&robot_xy);
        self.points.add(&pts);
        let mut dirty = BTreeSet::new();
        for p in &pts {
            if let Some(c) = self.grid.cell_of_point(p) {
                dirty.insert(c);
            }
        }
        // Refit the planes of the cells that got points, each at most every PLANE_REFIT_FRAMES
        // frames (staggered by index) once it has a plane: bounded cost per frame.
        let phase = self.n_frames % PLANE_REFIT_FRAMES;
        let refit: Vec<CellIdx> = dirty
            .into_iter()
            .filter(|c| {
                let has = self.cells.get(*c).is_some_and(|i| i.plane.is_some());
                !has || (i64::from(c.ix) + i64::from(c.iy)).rem_euclid(PLANE_REFIT_FRAMES as i64)
                    as u64
                    == phase
            })
            .collect();
        let plane_params = PlaneFitParams {
            min_points: self.params.min_cell_points as usize,
            iterations: 5,
            ..PlaneFitParams::default()
        };
        let target = self.params.patch_best_range_m;
        for c in refit {
            if !self.cells.in_window(c) {
                continue;
            }
            let own = self.points.map.get(c).map(|v| v.len()).unwrap_or(0);
            if own == 0 {
                continue;
            }
            let nb = self.points.neighbourhood(c);
            let fit = fit_plane_robust(&nb, &plane_params).ok().filter(|f| {
                f.rms_residual_m <= plane_params.max_rms_m
                    && (f.n_inliers as f64) >= plane_params.min_inlier_frac * f.n_points as f64
            });
            if let Some(info) = self.cells.get_or_insert_with(c, || CellInfo::new(target)) {
                if fit.is_some() {
                    info.plane = fit;
                }
            }
        }
        // Patches nearest 1.5 m ahead.
        let patch_params = PatchParams {
            min_ahead_m: self.params.patch_min_range_m,
            max_ahead_m: self.params.patch_max_range_m,
            target_ahead_m: self.params.patch_best_range_m,
            ..PatchParams::default()
        };
        let reach = (self.params.patch_max_range_m / self.params.cell_m).ceil() as i32 + 1;
        if let Some(rc) = self.grid.cell_of(&robot_xy) {
            for ix in rc.ix - reach..=rc.ix + reach {
                for iy in rc.iy - reach..=rc.iy + reach {
                    let c = CellIdx::new(ix, iy);
                    let Some(info) = self.cells.get(c) else {
                        continue;
                    };
                    let Some(plane) = info.plane else { continue };
                    let centre = self.grid.centre(c);
                    let gz = plane.centroid.z
                        + plane.gradient().x * (centre.x - plane.centroid.x)
                        + plane.gradient().y * (centre.y - plane.centroid.y);
                    let Some(obs) = cell_patch(
                        &self.grid,
                        c,
                        gz,
                        &odom_from_level_base,
                        &base_from_optical,
                        &camera,
                        &patch_params,
                    ) else {
                        continue;
                    };
                    if !info.patch.would_keep(obs.ahead_m) {
                        continue;
                    }
                    let crop = crop_picture(&left.picture, &obs.pixel_box);
                    let patch_info = PatchInfo {
                        features: None,
                        crop: Some(Arc::new(crop)),
                        observed_stamp_ns: stamp_ns,
                        ahead_m: obs.ahead_m,
                        banked: false,
                    };
                    if let Some(info) = self.cells.get_mut(c) {
                        info.patch.offer(obs, patch_info);
                    }
                    self.ensure_features(c);
                }
            }
        }
        self.maybe_fit_featurizer();
        // Predict.
        let heading = self.heading_rad;
        let model = self.model.clone();
        let mut failed = 0u64;
        let keys: Vec<CellIdx> = self.cells.iter().map(|(k, _)| *k).collect();
        for c in keys {
            let Some(info) = self.cells.get_mut(c) else {
                continue;
            };
            info.slope_deg = info.plane.map(|p| p.slopes_deg(heading).0);
            info.prediction = match (
                &model,
                info.slope_deg,
                info.patch.best().and_then(|(_, p)| p.features.as_deref()),
            ) {
                (Some(m), Some(s), Some(f)) => match m.predict(f, s) {
                    Ok(p) => Some(p),
                    Err(_) => {
                        failed += 1;
                        None
                    }
                },
                _ => None,
            };
        }
        if failed > 0 {
            *self.drops.entry("prediction_failed").or_insert(0) += failed;
        }
        Ok(())
    }

    /// Matches a pair already shrunk `ds` times; the matcher is rebuilt when `ds` changes.
    fn stereo(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        ds: u32,
    ) -> std::result::Result<Vec<f32>, DropReason> {
        if self.matcher.as_ref().is_none_or(|(f, _)| *f != ds) {
            // Disparities at the matched scale: the full-resolution range shrinks with the image.
            let n = (self.params.max_disparity_px as usize)
                .div_ceil(ds as usize)
                .max(2);
            let p = SgmParams::default().num_disparities(n);
            let m = SgmMatcher::new(p).map_err(|_| DropReason::StereoFailed)?;
            self.matcher = Some((ds, m));
        }
        let (_, m) = self.matcher.as_mut().ok_or(DropReason::StereoFailed)?;
        let d = m
            .compute(left, right)
            .map_err(|_| DropReason::StereoFailed)?;
        Ok(d.as_slice().to_vec())
    }

    /// Computes a cell's patch features if the featurizer allows; banks texton crops until fit.
    fn ensure_features(&mut self, c: CellIdx) {
        let feat = self.featurizer.clone();
        let target = self.params.patch_best_range_m;
        let Some(info) = self.cells.get_mut(c) else {
            return;
        };
        let needs = info
            .patch
            .best()
            .is_some_and(|(_, p)| p.features.is_none() && p.crop.is_some());
        if !needs {
            return;
        }
        let Some((obs, mut p)) = info.patch.take() else {
            return;
        };
        let mut failed = false;
        let mut bank = None;
        if let Some(crop) = p.crop.clone() {
            match &feat {
                Some(f) => {
                    match f.transform(picture_ref(&crop)) {
                        Ok(v) if v.iter().all(|x| x.is_finite()) => p.features = Some(v),
                        _ => failed = true,
                    }
                    p.crop = None;
                }
                None if !p.banked => {
                    p.banked = true;
                    bank = Some(crop);
                }
                None => {}
            }
        }
        info.patch = BestPatch::new(target);
        if !failed {
            info.patch.offer(obs, p);
        }
        if failed {
            self.drop_msg(DropReason::FeatureFailed);
        }
        if let Some(b) = bank {
            if self.featurizer_bank.len() < self.params.featurizer_fit_patches as usize {
                self.featurizer_bank.push(b);
            }
        }
    }

    /// Fits the texton featurizer once enough patches are banked (then computes pending features).
    fn maybe_fit_featurizer(&mut self) {
        if self.featurizer.is_some()
            || self.featurizer_bank.len() < self.params.featurizer_fit_patches as usize
        {
            return;
        }
        let mut fp = FeaturizerParams::new(FeatureKind::Texton);
        fp.texton.seed = self.params.seed as u64;
        let refs: Vec<PatchRef<'_>> = self
            .featurizer_bank
            .iter()
            .map(|p| picture_ref(p))
            .collect();
        match fp.fit(&refs) {
            Ok(f) => {
                tracing::info!(n = refs.len(), dim = f.dim(), "texton featurizer fit");
                match serde_json::to_string(&f) {
                    Ok(text) => {
                        if let Err(e) =
                            persist::write_atomic(&self.data_dir.join("featurizer.json"), &text)
                        {
                            tracing::error!("featurizer not saved: {e}");
                        }
                    }
                    Err(e) => tracing::error!("featurizer not saved: {e}"),
                }
                self.featurizer = Some(Arc::new(f));
                self.featurizer_bank.clear();
                let keys: Vec<CellIdx> = self.cells.iter().map(|(k, _)| *k).collect();
                for k in keys {
                    self.ensure_features(k);
                }
            }
            Err(e) => {
                tracing::warn!("texton featurizer fit failed ({e}); collecting more patches");
                self.featurizer_bank.drain(..self.featurizer_bank.len() / 2);
            }
        }
    }

    fn load_featurizer(&mut self) -> Result<()> {
        if self.params.features != "texton" {
            return Ok(());
        }
        let path = self.data_dir.join("featurizer.json");
        if !path.exists() {
            return Ok(());
        }
        let text = std::fs::read_to_string(&path).map_err(|e| PipelineError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let f: Featurizer = serde_json::from_str(&text).map_err(|e| PipelineError::Model {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        self.featurizer = Some(Arc::new(f));
        Ok(())
    }

    fn publish_maps(&mut self, stamp_ns: i64, out: &mut Vec<Output>) {
        let Some(win) = self.window() else { return };
        out.extend(output::maps(
            &self.params,
            &win,
            &self.cells,
            self.model.is_some(),
            stamp_ns,
        ));
        if !self.filter_info_sent {
            out.push(Output::filter_info(&self.params, stamp_ns));
            self.filter_info_sent = true;
        }
        if self
            .n_frames
            .is_multiple_of(self.params.status_every_frames as u64)
        {
            out.push(Output::status(&self.params, &self.status(), stamp_ns));
        }
    }
}

/// A borrowed vision patch of a picture.
pub fn picture_ref(p: &Picture) -> PatchRef<'_> {
    match p {
        Picture::Rgb(i) => PatchRef::Rgb(i),
        Picture::Gray(i) => PatchRef::Gray(i),
    }
}

/// Crops a pixel box out of a picture.
pub fn crop_picture(p: &Picture, b: &slipmap_geometry::patch::PixelBox) -> Picture {
    let (w, h) = (b.width(), b.height());
    match p {
        Picture::Rgb(i) => Picture::Rgb(RgbImage::from_fn(w, h, |x, y| {
            *i.get_pixel(
                (b.u_min + x).min(i.width() - 1),
                (b.v_min + y).min(i.height() - 1),
            )
        })),
        Picture::Gray(i) => Picture::Gray(GrayImage::from_fn(w, h, |x, y| {
            *i.get_pixel(
                (b.u_min + x).min(i.width() - 1),
                (b.v_min + y).min(i.height() - 1),
            )
        })),
    }
}

/// Learner parameters of the pipeline for one scenario.
pub fn em_params(params: &Params, scenario: Scenario) -> slipmap_learn::SlipEmParams {
    let classes = if params.n_classes == 0 {
        ClassCount::Auto {
            min: 1,
            max: params.max_classes as usize,
        }
    } else {
        ClassCount::Fixed(params.n_classes as usize)
    };
    let mut p = SlipEm::params(3);
    p.classes = classes;
    p.scenario = scenario;
    p.max_iters = params.em_max_iters as usize;
    p.n_restarts = params.em_restarts as usize;
    p.sub_components = params.em_sub_components as usize;
    p.seed = params.seed as u64;
    p.nonneg = params.nonneg_theta;
    p
}

/// One training run: warm-started EM from the previous model and a cold EM with restarts; the
/// lower BIC wins (a warm start alone can stay in an early poor optimum).
fn train_model(
    params: &Params,
    d: usize,
    feats: Vec<f64>,
    slope: Vec<f64>,
    slip: Vec<f64>,
    warm: Option<SlipModel>,
) -> Result<SlipModel> {
    let ds =
        SlipDataset::new(d.max(1), feats, slope, slip).map_err(|e| PipelineError::Training {
            reason: e.to_string(),
        })?;
    let base = em_params(params, Scenario::Automatic);
    let cold = base.fit(&ds).map_err(|e| PipelineError::Training {
        reason: e.to_string(),
    });
    let warm_fit = match (warm, params.n_classes) {
        (Some(m), k) if k > 0 && m.n_features() == d && m.n_classes() == k as usize => {
            base.clone().warm_start(Some(m)).fit(&ds).ok()
        }
        _ => None,
    };
    match (cold, warm_fit) {
        (Ok(c), Some(w)) => Ok(if w.summary().fit_bic < c.summary().fit_bic {
            w
        } else {
            c
        }),
        (Ok(c), None) => Ok(c),
        (Err(_), Some(w)) => Ok(w),
        (Err(e), None) => Err(e),
    }
}

/// A model snapshot file: pipeline bookkeeping around the learner's versioned JSON.
fn snapshot_json(model: &SlipModel, version: u32, n_samples: usize) -> Result<String> {
    let m = model.to_json().map_err(|e| PipelineError::Training {
        reason: e.to_string(),
    })?;
    let mv: serde_json::Value = serde_json::from_str(&m).map_err(|e| PipelineError::Training {
        reason: e.to_string(),
    })?;
    let v = serde_json::json!({"format": 1, "model_version": version, "n_samples": n_samples, "model": mv});
    serde_json::to_string_pretty(&v).map_err(|e| PipelineError::Training {
        reason: e.to_string(),
    })
}

/// Parses a snapshot written by [`snapshot_json`] (or a bare learner model JSON).
fn parse_snapshot(text: &str) -> std::result::Result<(SlipModel, usize), String> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    if let Some(m) = v.get("model") {
        let n = v.get("n_samples").and_then(|x| x.as_u64()).unwrap_or(0) as usize;
        let model = SlipModel::from_json(&m.to_string()).map_err(|e| e.to_string())?;
        Ok((model, n))
    } else {
        let model = SlipModel::from_json(text).map_err(|e| e.to_string())?;
        let n = model.summary().n_samples;
        Ok((model, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Body attitude on a ramp rising `slope_deg` along heading `yaw_rad` (nose up).
    fn on_ramp(slope_deg: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad)
            * UnitQuaternion::from_euler_angles(0.0, -slope_deg.to_radians(), 0.0)
    }

    #[test]
    fn tilt_height_follows_the_ramp_and_ignores_odometry_z_drift() {
        // 10 m up a 10 deg ramp heading +y, 0.07 m steps; the odometry's z drifts by 5 cm/m.
        let (slope, yaw) = (10.0f64, std::f64::consts::FRAC_PI_2);
        let q = on_ramp(slope, yaw);
        let mut st = None;
        let mut z = 0.0;
        for k in 0..=143 {
            let s = 0.07 * k as f64;
            let true_z = 0.3 + s * slope.to_radians().tan();
            let odom = Vector3::new(2.0, 1.0 + s, true_z + 0.05 * s);
            z = TiltHeight::step(&mut st, &odom, &q);
            assert!((z - true_z).abs() < 1e-9, "step {k}: {z} vs {true_z}");
        }
        assert!((z - (0.3 + 10.01 * slope.to_radians().tan())).abs() < 1e-9);
        // Backwards down the same ramp (heading unchanged) goes down again.
        let odom = Vector3::new(2.0, 1.0 + 10.01 - 0.5, 0.0);
        let z2 = TiltHeight::step(&mut st, &odom, &q);
        assert!((z - z2 - 0.5 * slope.to_radians().tan()).abs() < 1e-9);
        // A jump over MAX_TILT_STEP_M takes the odometry's height change.
        let far = Vector3::new(2.0, 20.0, 5.0);
        let z3 = TiltHeight::step(&mut st, &far, &q);
        assert!((z3 - (z2 + 5.0)).abs() < 1e-9, "{z3} vs {}", z2 + 5.0);
    }

    #[test]
    fn tilt_height_is_flat_across_a_side_slope() {
        // Driving along +x on a hillside that rises to the left (+y): no height change.
        let q = UnitQuaternion::from_euler_angles(-8f64.to_radians(), 0.0, 0.0);
        let mut st = None;
        let mut z = 0.0;
        for k in 0..50 {
            z = TiltHeight::step(
                &mut st,
                &Vector3::new(0.1 * k as f64, 0.0, 0.02 * k as f64),
                &q,
            );
        }
        assert!(z.abs() < 1e-9, "{z}");
    }
}
