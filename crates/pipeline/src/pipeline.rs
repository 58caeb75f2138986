//! The [`Pipeline`]: decoded messages in (stamp order), messages to publish out.
//!
//! This file holds the state and the order of the stages; each stage is its own (crate-private)
//! module: `frames` (sync), `tf` (poses), `terrain` (points, cells, planes), `patches`
//! (appearance), `prediction`, `traversal` (slip and samples) and `training`.
//!
//! Per stereo frame (DESIGN.md section 4): disparity (internal SGM, or a DisparityImage), points
//! reprojected and gravity-levelled into `odom`, binned into the rolling 0.4 m cell window; a robust
//! plane per cell over the cell and its 8 neighbours; the patch of each cell nearest 1.5 m ahead
//! with its features; prediction for every observed cell at its slope along the current heading.
//! Per VO odometry message: slip from commanded (wheel) vs actual (VO) forward speed in the cell
//! under base_link; leaving a cell emits a sample (logged, published, and counted for training).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Point2;
use slipmap_geometry::grid::{CellGrid, CellIdx, CellMap};
use slipmap_geometry::slope::heading_rad;
use slipmap_learn::SlipModel;
use slipmap_vision::Featurizer;

use crate::calibration::Calibration;
use crate::error::{PipelineError, Result};
use crate::frames::{FrameSync, SyncedFrame};
use crate::input::{DropReason, Input, OdomSample};
use crate::output::{self, Output};
use crate::params::Params;
use crate::patches::Appearance;
use crate::persist::SampleLog;
use crate::raster::WindowGeometry;
use crate::sample::Sample;
use crate::state::{Drops, FramePose};
use crate::terrain::Terrain;
use crate::tf::{self, TfTree};
use crate::training::Training;
use crate::traversal::{self, Motion, Traversal};
use crate::view_noise::{BlurredModels, ViewNoise};

pub use crate::patches::{crop_picture, picture_ref};
pub use crate::state::{CellInfo, PatchInfo, Status};
pub use crate::training::{em_params, train_dataset};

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
    /// Input buffers, camera infos, frame pairing.
    sync: FrameSync,
    tf: TfTree,
    newest_stamp_ns: i64,
    /// What is known per cell of the rolling window.
    cells: CellMap<CellInfo>,
    terrain: Terrain,
    appearance: Appearance,
    /// Heading of base_link at the latest frame or VO message (rad).
    heading_rad: f64,
    traversal: Traversal,
    /// Every sample (reloaded ones first), oldest first.
    samples: Vec<Sample>,
    log: SampleLog,
    training: Training,
    drops: Drops,
    n_frames: u64,
    filter_info_sent: bool,
    /// Noise of look-ahead views against training patches, per range band.
    view_noise: ViewNoise,
    /// The model convolved with each band's view noise.
    blurred: BlurredModels,
    /// The slip intervals' calibration on the traversals so far.
    calibration: Calibration,
}

impl Pipeline {
    /// Builds a pipeline (checks `params`), reloading the sample log and the newest model
    /// snapshot from `data_dir` when `load_on_start` is set.
    pub fn new(params: Params, data_dir: &Path) -> Result<Self> {
        params.check()?;
        let grid_err = |source| PipelineError::Geometry {
            field: "cell_m",
            rule: "valid grid parameters",
            source,
        };
        let grid = CellGrid::new(params.cell_m).map_err(grid_err)?;
        let cells = CellMap::new(grid, params.window_m).map_err(grid_err)?;
        let terrain = Terrain::new(grid, &params)?;
        let traversal = Traversal::new(&params)?;
        std::fs::create_dir_all(data_dir).map_err(|source| PipelineError::File {
            path: data_dir.display().to_string(),
            source,
        })?;
        let (log, old_samples) = SampleLog::open(data_dir)?;
        let training = Training::new(&params)?;
        let mut p = Self {
            grid,
            sync: FrameSync::new(params.buffer_len as usize),
            tf: TfTree::default(),
            newest_stamp_ns: i64::MIN,
            cells,
            terrain,
            appearance: Appearance::new(&params),
            heading_rad: 0.0,
            traversal,
            samples: Vec::new(),
            log,
            training,
            drops: Drops::default(),
            n_frames: 0,
            filter_info_sent: false,
            view_noise: ViewNoise::default(),
            blurred: BlurredModels::default(),
            calibration: Calibration::new(params.interval_coverage, params.cost_quantile),
            data_dir: data_dir.to_path_buf(),
            params,
        };
        if p.params.load_on_start {
            p.samples = old_samples;
            if !p.samples.is_empty() {
                tracing::info!(n = p.samples.len(), "reloaded samples from the sample log");
            }
            match ViewNoise::load(&p.data_dir) {
                Ok(Some(v)) => {
                    tracing::info!(pairs = v.n_pairs(), "reloaded the look-ahead view noise");
                    p.view_noise = v;
                }
                Ok(None) => {}
                Err(e) => tracing::warn!(
                    "view noise not reloaded (learnt afresh): {}",
                    crate::refit::error_chain(&e)
                ),
            }
            let (cov, q) = (p.params.interval_coverage, p.params.cost_quantile);
            match Calibration::load(&p.data_dir, cov, q) {
                Ok((c, bad)) => {
                    if bad > 0 {
                        tracing::warn!(lines = bad, "calibration pairs unreadable (skipped)");
                        p.drops.add_named("calibration_lines_skipped", bad);
                    }
                    if c.n_pairs() > 0 {
                        tracing::info!(pairs = c.n_pairs(), "reloaded the interval calibration");
                    }
                    p.calibration = c;
                }
                Err(e) => tracing::warn!(
                    "interval calibration not reloaded (learnt afresh): {}",
                    crate::refit::error_chain(&e)
                ),
            }
            let model = match p.load_model() {
                Ok(v) => Some(v),
                Err(e) => {
                    tracing::warn!("no model reloaded: {}", crate::refit::error_chain(&e));
                    None
                }
            };
            let models_from = p
                .appearance
                .load(&p.data_dir, model, &mut p.samples, &mut p.drops);
            if let (Some(v), Some(from)) = (model, models_from) {
                if v >= from {
                    // the model's featurizer was unreadable: take a model of the one reloaded
                    tracing::warn!(
                        version = v,
                        "model snapshot does not fit the texton featurizer reloaded"
                    );
                    p.training.forget_model();
                    let n = p.samples.len();
                    if let Err(e) = p.training.load(&p.data_dir, n, Some(from)) {
                        tracing::warn!(
                            "no model of the reloaded featurizer: {}; training afresh",
                            crate::refit::error_chain(&e)
                        );
                    }
                }
            }
        }
        Ok(p)
    }

    /// The slip intervals' calibration (pairs, coverage so far, levels).
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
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
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The model used for prediction, if any.
    pub fn model(&self) -> Option<Arc<SlipModel>> {
        self.training.model.clone()
    }

    /// The appearance featurizer, once fit.
    pub fn featurizer(&self) -> Option<Arc<Featurizer>> {
        self.appearance.featurizer.clone()
    }

    /// Noise of look-ahead views against training patches, per 1 m range band, learnt so far.
    pub fn view_noise(&self) -> &ViewNoise {
        &self.view_noise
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
        let t = &self.training;
        Status {
            n_frames: self.n_frames,
            n_samples: self.samples.len() as u64,
            n_cells: self.cells.len() as u64,
            model_version: t.model_version,
            n_trainings: t.n_trainings,
            training_active: t.active(),
            paused: t.paused,
            drops: self.drops.counts().clone(),
            log_likelihood: t
                .model
                .as_ref()
                .map(|m| m.summary().log_likelihood)
                .unwrap_or(0.0),
            n_iters: t
                .model
                .as_ref()
                .map(|m| m.summary().n_iters as u32)
                .unwrap_or(0),
            last_training_s: t.last_training_s,
            last_training_stamp_ns: t.last_training_stamp_ns,
            stamp_ns: self.newest_stamp_ns.max(0),
            feature_kind: self.appearance.kind_name().to_string(),
            interval_pairs: self.calibration.n_pairs(),
            interval_coverage_pct: self.calibration.coverage_pct(),
            interval_width_pct: self.calibration.mean_width_pct(),
        }
    }

    /// Pauses or resumes training (`~/pause_training`); prediction goes on with the current model.
    pub fn set_training_paused(&mut self, paused: bool) {
        self.training.paused = paused;
    }

    /// Writes the current model as a snapshot; returns its path (`~/save_model`).
    pub fn save_model(&self) -> Result<PathBuf> {
        self.training.save(&self.data_dir)
    }

    /// Loads the newest model snapshot of the data directory (`~/load_model`); returns its version.
    pub fn load_model(&mut self) -> Result<u32> {
        self.training.load(&self.data_dir, self.samples.len(), None)
    }

    /// Forgets everything learnt (`~/reset`): samples (and the log), model, cell map.
    pub fn reset(&mut self) -> Result<()> {
        self.training.abandon()?;
        self.samples.clear();
        self.log.clear()?;
        self.appearance.clear_samples(&self.data_dir)?;
        self.training.forget_model();
        self.view_noise.forget(&self.data_dir)?;
        self.calibration.forget(&self.data_dir)?;
        self.reset_map();
        Ok(())
    }

    fn reset_map(&mut self) {
        self.sync.clear();
        self.terrain.clear();
        self.cells.clear();
        self.traversal.clear(&self.params);
    }

    /// Counts a drop decided outside the pipeline (e.g. an undecodable message in the node).
    pub fn count_drop(&mut self, reason: DropReason) {
        self.drops.count(reason);
    }

    /// Blocks until any running training finishes and swaps its model in (end of a replay).
    pub fn flush_training(&mut self) -> Vec<Output> {
        let mut out = Vec::new();
        if self.training.active() {
            let (params, dir) = (&self.params, &self.data_dir);
            let newest = self.newest_stamp_ns;
            self.training
                .finish_blocking(newest, params, dir, &mut self.drops, &mut out);
            self.install_refit();
        }
        out
    }

    /// Installs the texton refit that came with the model just swapped in, if any.
    fn install_refit(&mut self) {
        if let Some(r) = self.training.take_refit() {
            let (params, drops) = (&self.params, &mut self.drops);
            self.appearance
                .install_refit(r, &mut self.samples, &mut self.cells, params, drops);
        }
    }

    /// Records a sample made outside the message path (tools and tests) as if its cell had
    /// been traversed: id and feature kind set, features computed from `patch` with the current
    /// featurizer, then logged, stored (texton) and trained on like any sample.
    #[doc(hidden)]
    pub fn record_external_sample(
        &mut self,
        mut sample: Sample,
        patch: crate::input::Picture,
    ) -> Vec<Output> {
        let mut out = Vec::new();
        sample.id = self.samples.len() as u64;
        sample.feature_kind = self.appearance.kind_name().to_string();
        if let Some(f) = self.appearance.featurizer.as_ref() {
            match f.transform(picture_ref(&patch)) {
                Ok(v) => sample.features = v,
                Err(_) => self.drops.count(DropReason::FeatureFailed),
            }
        }
        self.newest_stamp_ns = self.newest_stamp_ns.max(sample.stamp_ns);
        self.record_sample(sample, Some(Arc::new(patch)), &mut out);
        out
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
            self.drops.count(DropReason::ClockJumpBackwards);
            if self.training.busy() {
                let newest = self.newest_stamp_ns;
                let (params, dir) = (&self.params, &self.data_dir);
                self.training
                    .finish_blocking(newest, params, dir, &mut self.drops, &mut out);
            }
            self.reset_map();
            self.newest_stamp_ns = stamp_ns;
        }
        self.newest_stamp_ns = self.newest_stamp_ns.max(stamp_ns);
        let newest = self.newest_stamp_ns;
        let (params, dir) = (&self.params, &self.data_dir);
        self.training
            .poll(stamp_ns, newest, params, dir, &mut self.drops, &mut out);
        self.install_refit();
        let (tf, params, drops) = (&mut self.tf, &self.params, &mut self.drops);
        if let Some((s, vo)) = self.sync.accept(input, tf, params, drops) {
            self.on_vo(s, &vo, &mut out);
        }
        self.process_ready_frames(&mut out);
        out
    }

    /// Slip and samples, per VO message (already buffered).
    fn on_vo(&mut self, stamp_ns: i64, vo: &OdomSample, out: &mut Vec<Output>) {
        let tol_ns = (self.params.sync_tolerance_s * 1e9) as i64;
        let Some((_, wheel)) = self.sync.wheel.nearest(stamp_ns, tol_ns) else {
            self.drops.count(DropReason::NoOdometry);
            return;
        };
        let v_cmd_mps = wheel.forward_speed_mps;
        let pos = vo.odom_from_base.translation.vector;
        let Some(cell) = self.grid.cell_of(&Point2::new(pos.x, pos.y)) else {
            self.drops.count(DropReason::NonFinite);
            return;
        };
        let yaw_rad = heading_rad(&vo.odom_from_base.rotation);
        self.heading_rad = yaw_rad;
        let motion = Motion {
            cell,
            yaw_rad,
            v_cmd_mps,
            v_act_mps: vo.forward_speed_mps,
        };
        let (params, drops) = (&self.params, &mut self.drops);
        let Some(tr) = self.traversal.step(stamp_ns, &motion, params, drops) else {
            return;
        };
        let c = tr.slip.cell;
        self.appearance
            .ensure_features(&mut self.cells, c, params, drops);
        let id = self.samples.len() as u64;
        let kind = self.appearance.kind_name();
        let made = traversal::make_sample(
            &tr,
            self.cells.get(c),
            &self.grid,
            params,
            kind,
            id,
            stamp_ns,
        );
        let crop = self.appearance.sample_crop(&self.cells, c);
        match made {
            Ok(sample) => {
                if let Some(info) = self.cells.get_mut(c) {
                    self.view_noise.record_cell(info, &sample.features);
                    let tests = std::mem::take(&mut info.band_tests);
                    if !tests.is_empty() {
                        let dir = &self.data_dir;
                        let (id, t, z) = (sample.id, sample.stamp_ns, sample.slip_pct);
                        if let Err(e) = self.calibration.record(dir, id, t, &tests, z) {
                            self.drops.add_named("calibration_write_failed", 1);
                            tracing::warn!(
                                "calibration pair not saved: {}",
                                crate::refit::error_chain(&e)
                            );
                        }
                    }
                }
                self.record_sample(sample, crop, out)
            }
            Err(r) => self.drops.count(r),
        }
    }

    /// Counts, logs, publishes and keeps a new sample; re-trains when due.
    fn record_sample(
        &mut self,
        sample: Sample,
        crop: Option<Arc<crate::input::Picture>>,
        out: &mut Vec<Output>,
    ) {
        if let Some(c) = self.cells.get_mut(sample.cell) {
            c.n_samples += 1;
        }
        let msg = output::sample_msg(&sample, &self.params.odom_frame);
        if let Err(e) = self.log.append(&msg) {
            // counted in the status and /diagnostics; the sample stays in memory and in the log's
            // queue, written first when the disk takes samples again
            self.drops.add_named("sample_log_write_failed", 1);
            tracing::error!(
                "sample {} not logged yet ({} kept in memory until the disk takes them): {}",
                sample.id,
                self.log.pending(),
                crate::refit::error_chain(&e)
            );
        }
        out.push(Output::sample(&self.params, msg));
        let stamp_ns = sample.stamp_ns;
        let dir = &self.data_dir;
        self.appearance
            .on_sample(dir, &sample, crop.as_deref(), &mut self.drops);
        self.samples.push(sample);
        // texton refit (crate::refit): samples made during a refit job first catch up
        self.appearance
            .catch_up_samples(dir, &mut self.samples, &mut self.drops);
        let ready = self.appearance.ready_for_training();
        let plan = if self.training.active() {
            None
        } else {
            let (samples, cells, params) = (&self.samples, &self.cells, &self.params);
            self.appearance.refit_plan(dir, samples, cells, params)
        };
        let refit = plan.is_some();
        let submitted =
            self.training
                .maybe_trigger(&self.samples, ready, &self.params, stamp_ns, plan);
        if submitted && refit {
            self.appearance.refit_submitted();
        }
        if submitted && self.view_noise.n_pairs() > 0 {
            if let Err(e) = self.view_noise.save(&self.data_dir) {
                self.drops.add_named("view_noise_write_failed", 1);
                tracing::warn!("view noise not saved: {}", crate::refit::error_chain(&e));
            }
        }
    }

    /// Processes every frame the buffers can pair, publishing the maps after each.
    fn process_ready_frames(&mut self, out: &mut Vec<Output>) {
        while let Some(f) = self.sync.next_frame(&self.params, &mut self.drops) {
            match self.process_frame(&f) {
                Ok(()) => {
                    self.n_frames += 1;
                    self.publish_maps(f.stamp_ns, out);
                }
                Err(r) => self.drops.count(r),
            }
        }
    }

    /// One synchronised stereo frame through the stages: pose, terrain, patches, prediction.
    fn process_frame(&mut self, f: &SyncedFrame) -> std::result::Result<(), DropReason> {
        let tol_ns = (self.params.sync_tolerance_s * 1e9) as i64;
        let (camera, baseline_m) = self.sync.camera(&f.left)?;
        let base_from_optical = self
            .tf
            .lookup(&self.params.base_frame, &f.left.frame_id)
            .ok_or(DropReason::UnknownFrame)?;
        let odom_from_base = tf::odom_from_base_at(&self.sync.vo, f.stamp_ns, tol_ns)
            .ok_or(DropReason::NoOdometry)?;
        let attitude = self
            .sync
            .attitude_at(f.stamp_ns, tol_ns)
            .unwrap_or(odom_from_base.rotation);
        let odom_from_level_base =
            self.terrain
                .level_base(&odom_from_base, &attitude, self.params.height_from_tilt);
        self.heading_rad = heading_rad(&odom_from_base.rotation);
        let pose = FramePose {
            stamp_ns: f.stamp_ns,
            camera,
            base_from_optical,
            odom_from_base,
            odom_from_level_base,
        };
        let (points, noise) = self
            .terrain
            .points_in_odom(f, &pose, baseline_m, &self.params)?;
        let robot = odom_from_base.translation.vector;
        let robot_xy = Point2::new(robot.x, robot.y);
        let (params, drops) = (&self.params, &mut self.drops);
        self.terrain.add_points(
            &points,
            noise,
            &robot_xy,
            &mut self.cells,
            self.n_frames,
            params,
        );
        self.appearance
            .take_patches(&f.left, &pose, &mut self.cells, params, drops);
        let (cells, samples) = (&mut self.cells, &mut self.samples);
        self.appearance
            .maybe_fit(cells, samples, params, &self.data_dir, drops);
        let model = self.training.model.as_ref();
        let noise = (&self.view_noise, &mut self.blurred);
        let scales = (self.calibration.scales(), params.cost_quantile > 0.0);
        let at = (robot_xy, self.heading_rad);
        crate::prediction::predict_cells(&mut self.cells, model, noise, scales, at, drops);
        Ok(())
    }

    fn publish_maps(&mut self, stamp_ns: i64, out: &mut Vec<Output>) {
        let Some(win) = self.window() else { return };
        out.extend(output::maps(
            &self.params,
            &win,
            &self.cells,
            self.training.model.is_some(),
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
