//! Appearance of the cells: the training patch of each cell (seen nearest `patch_best_range_m`
//! ahead within `patch_min_range_m..patch_max_range_m`) and, for the ground features, the
//! look-ahead view of every cell in view up to `max_range_m` ([`crate::lookahead`]).
//!
//! `features: auto` (the default) resolves at the first image: `ground_colour` for colour
//! encodings, `ground` for grey ones. Ground features and `rg` need no fit and are computed
//! from the ground-rectified cell (ground) or the image crop (rg); the texton featurizer is first
//! fit in the message path on the first `featurizer_fit_patches` banked crops, then re-fit on the
//! trainer thread as the sample log grows ([`crate::refit`], which also stores each texton
//! sample's crop and the featurizer versions in `data_dir`). Texton cells keep their crop so a
//! refit can re-embed them.

use std::path::Path;
use std::sync::Arc;

use image::{GrayImage, RgbImage};
use nalgebra::Point2;
use slipmap_geometry::grid::{CellIdx, CellMap};
use slipmap_geometry::patch::{cell_patch, BestPatch, PatchObservation, PatchParams, PixelBox};
use slipmap_vision::{FeatureKind, Featurizer, PatchRef};

use crate::error::Result;
use crate::input::{DropReason, ImageFrame, Picture};
pub use crate::lookahead::picture_ref;
use crate::lookahead::{self, CellView, ViewFrame};
use crate::params::Params;
use crate::refit::{self, RefitOutput, RefitPlan, TextonRefit};
use crate::sample::Sample;
use crate::state::{CellInfo, Drops, FramePose, PatchInfo};
use crate::view_noise;

/// The featurizer (once fit) and the crops banked to fit it.
pub(crate) struct Appearance {
    /// The featurizer: from the start (or the first image, `auto`) with the kinds that need no
    /// fit, once fit (or reloaded) with `texton`.
    pub featurizer: Option<Arc<Featurizer>>,
    /// The feature kind in use; `None` while `auto` waits for the first image.
    kind: Option<FeatureKind>,
    /// Texton crops collected for the featurizer fit.
    bank: Vec<Arc<Picture>>,
    /// Refit state (`texton` only; `None` for the fixed kinds, which store nothing).
    refit: Option<TextonRefit>,
}

impl Appearance {
    /// Kinds that need no fit are ready at once; `texton` waits for the fit and `auto` for the
    /// first image. `params` must be checked (`features` one of [`crate::params::FEATURE_CHOICES`]).
    pub fn new(params: &Params) -> Self {
        let kind = params.features.parse::<FeatureKind>().ok();
        let featurizer = kind.and_then(|k| Featurizer::fixed(k).ok()).map(Arc::new);
        let refit = (kind == Some(FeatureKind::Texton)).then(TextonRefit::default);
        Self {
            featurizer,
            kind,
            bank: Vec::new(),
            refit,
        }
    }

    /// Name of the feature kind in use (`auto` until the first image resolves it).
    pub fn kind_name(&self) -> &'static str {
        self.kind.map(FeatureKind::name).unwrap_or("auto")
    }

    /// Resolves `features: auto` from the first image: colour encodings get `ground_colour`,
    /// grey ones `ground`. A no-op once resolved.
    pub fn resolve(&mut self, picture: &Picture) {
        if self.kind.is_some() {
            return;
        }
        let kind = match picture {
            Picture::Rgb(_) => FeatureKind::GroundColour,
            Picture::Gray(_) => FeatureKind::Ground,
        };
        tracing::info!(
            features = kind.name(),
            "features: auto chose from the camera encoding"
        );
        self.kind = Some(kind);
        self.featurizer = Featurizer::fixed(kind).ok().map(Arc::new);
    }

    fn is_ground(&self) -> bool {
        matches!(
            self.kind,
            Some(FeatureKind::Ground | FeatureKind::GroundColour)
        )
    }

    /// Reloads the texton featurizer of model version `model` and recomputes the reloaded
    /// texton samples' features from their stored patches ([`TextonRefit::load`]); a no-op
    /// otherwise. Returns the first model version that does not fit the featurizer reloaded
    /// (when the model's own could not be read).
    pub fn load(
        &mut self,
        data_dir: &Path,
        model: Option<u32>,
        samples: &mut [Sample],
        drops: &mut Drops,
    ) -> Option<u32> {
        let r = self.refit.as_mut()?;
        let (f, models_from) = r.load(data_dir, model, samples, drops);
        if let Some(f) = f {
            self.featurizer = Some(Arc::new(f));
        }
        models_from
    }

    /// The crop of a cell's training patch a texton sample stores (`None` for the other kinds).
    pub fn sample_crop(&self, cells: &CellMap<CellInfo>, c: CellIdx) -> Option<Arc<Picture>> {
        self.refit.as_ref()?;
        cells.get(c)?.patch.best()?.1.crop.clone()
    }

    /// Stores a new texton sample's crop (`data_dir/patches`); a no-op for the other kinds.
    pub fn on_sample(
        &mut self,
        data_dir: &Path,
        s: &Sample,
        crop: Option<&Picture>,
        drops: &mut Drops,
    ) {
        match (self.refit.as_mut(), crop) {
            (Some(r), Some(crop)) => r.store(data_dir, s, crop, drops),
            (Some(_), None) => drops.add_named("patch_missing", 1),
            _ => {}
        }
    }

    /// A texton refit plan when the refit rule says so ([`crate::refit::refit_due`]).
    pub fn refit_plan(
        &self,
        data_dir: &Path,
        samples: &[Sample],
        cells: &CellMap<CellInfo>,
        params: &Params,
    ) -> Option<RefitPlan> {
        self.refit
            .as_ref()?
            .plan(data_dir, samples, cells, params.seed as u64)
    }

    /// The refit plan was submitted to the trainer.
    pub fn refit_submitted(&mut self) {
        if let Some(r) = self.refit.as_mut() {
            r.submitted();
        }
    }

    /// Swaps in a refit taken with its model: featurizer, samples' and cells' features.
    pub fn install_refit(
        &mut self,
        out: RefitOutput,
        samples: &mut [Sample],
        cells: &mut CellMap<CellInfo>,
        params: &Params,
        drops: &mut Drops,
    ) {
        if let Some(r) = self.refit.as_mut() {
            let f = r.install(out, samples, cells, params.patch_best_range_m, drops);
            self.featurizer = Some(f);
        }
    }

    /// Re-embeds a few samples made during a refit job with the new featurizer.
    pub fn catch_up_samples(&mut self, data_dir: &Path, samples: &mut [Sample], drops: &mut Drops) {
        if let (Some(r), Some(f)) = (self.refit.as_mut(), self.featurizer.as_ref()) {
            r.catch_up_samples(data_dir, f, samples, drops);
        }
    }

    /// Training may start: the featurizer exists and no sample awaits re-embedding.
    pub fn ready_for_training(&self) -> bool {
        self.featurizer.is_some() && !self.refit.as_ref().is_some_and(TextonRefit::samples_stale)
    }

    /// Forgets the stored texton patches (`~/reset`); a no-op for the other kinds.
    pub fn clear_samples(&mut self, data_dir: &Path) -> Result<()> {
        match self.refit.as_mut() {
            Some(r) => r.clear(data_dir),
            None => Ok(()),
        }
    }

    /// Offers every cell with a plane within reach of the robot the patch this frame sees of it
    /// (`patch_min_range_m`..`patch_max_range_m` ahead); a patch nearer `patch_best_range_m`
    /// than the cell's best is cropped, kept and featurized.
    pub fn take_patches(
        &mut self,
        left: &ImageFrame,
        pose: &FramePose,
        cells: &mut CellMap<CellInfo>,
        params: &Params,
        drops: &mut Drops,
    ) {
        self.resolve(&left.picture);
        if self.is_ground() {
            self.take_ground_views(left, pose, cells, params, drops);
            return;
        }
        let grid = *cells.grid();
        let robot = pose.odom_from_base.translation.vector;
        let robot_xy = Point2::new(robot.x, robot.y);
        let patch_params = PatchParams {
            min_ahead_m: params.patch_min_range_m,
            max_ahead_m: params.patch_max_range_m,
            target_ahead_m: params.patch_best_range_m,
            ..PatchParams::default()
        };
        let reach = (params.patch_max_range_m / params.cell_m).ceil() as i32 + 1;
        let Some(rc) = grid.cell_of(&robot_xy) else {
            return;
        };
        for ix in rc.ix - reach..=rc.ix + reach {
            for iy in rc.iy - reach..=rc.iy + reach {
                let c = CellIdx::new(ix, iy);
                let Some(info) = cells.get(c) else {
                    continue;
                };
                let Some(plane) = info.plane else { continue };
                let centre = grid.centre(c);
                let gz = plane.centroid.z
                    + plane.gradient().x * (centre.x - plane.centroid.x)
                    + plane.gradient().y * (centre.y - plane.centroid.y);
                let Some(obs) = cell_patch(
                    &grid,
                    c,
                    gz,
                    &pose.odom_from_level_base,
                    &pose.base_from_optical,
                    &pose.camera,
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
                    observed_stamp_ns: pose.stamp_ns,
                    ahead_m: obs.ahead_m,
                    banked: false,
                };
                if let Some(info) = cells.get_mut(c) {
                    info.patch.offer(obs, patch_info);
                }
                self.ensure_features(cells, c, params, drops);
            }
        }
    }

    /// Ground features: every cell with a plane within `max_range_m` is rectified when this view
    /// is nearer `patch_best_range_m` than its best so far (by [`crate::lookahead::VIEW_REFRESH_M`]);
    /// inside the `patch_min_range_m..patch_max_range_m` band a view nearer `patch_best_range_m`
    /// than the training patch becomes the training patch.
    fn take_ground_views(
        &mut self,
        left: &ImageFrame,
        pose: &FramePose,
        cells: &mut CellMap<CellInfo>,
        params: &Params,
        drops: &mut Drops,
    ) {
        let Some(featurizer) = self.featurizer.clone() else {
            return;
        };
        let Some(mut frame) = ViewFrame::new(&left.picture, pose, params.max_range_m) else {
            return;
        };
        let grid = *cells.grid();
        let robot = pose.odom_from_level_base.translation.vector;
        let reach = (params.max_range_m / params.cell_m).ceil() as i32 + 1;
        let Some(rc) = grid.cell_of(&Point2::new(robot.x, robot.y)) else {
            return;
        };
        let best_m = params.patch_best_range_m;
        let max_r2 = params.max_range_m * params.max_range_m;
        for ix in rc.ix - reach..=rc.ix + reach {
            for iy in rc.iy - reach..=rc.iy + reach {
                let c = CellIdx::new(ix, iy);
                let centre = grid.centre(c);
                let (dx, dy) = (centre.x - robot.x, centre.y - robot.y);
                if dx * dx + dy * dy > max_r2 {
                    continue;
                }
                let Some(info) = cells.get(c) else { continue };
                let Some(plane) = info.plane else { continue };
                let range_m = dx.hypot(dy);
                let for_view = lookahead::improves(info.view.as_ref(), range_m, best_m);
                let in_band = |ahead: f64| {
                    ahead >= params.patch_min_range_m && ahead <= params.patch_max_range_m
                };
                // cheap pre-check of the training band on the horizontal range
                let maybe_train = range_m <= 1.5 * params.patch_max_range_m;
                if !for_view && !maybe_train {
                    continue;
                }
                // the training test needs only the centre: the lattice is built for cells in use
                let Some(at) = frame.range(&grid, c, &plane) else {
                    continue;
                };
                let for_train = in_band(at.ahead_m) && info.patch.would_keep(at.ahead_m);
                if !(for_view || for_train) {
                    continue;
                }
                let Some(r) = frame.rectify(&grid, c, &plane) else {
                    continue;
                };
                let features = match frame.features(&r, &featurizer) {
                    Ok(f) => f,
                    Err(_) => {
                        drops.count(DropReason::FeatureFailed);
                        continue;
                    }
                };
                let Some(info) = cells.get_mut(c) else {
                    continue;
                };
                if for_train {
                    let obs = PatchObservation {
                        cell: c,
                        pixel_box: lattice_box(&r.boxes),
                        ahead_m: r.ahead_m,
                    };
                    info.patch.offer(
                        obs,
                        PatchInfo {
                            features: Some(features.clone()),
                            crop: None,
                            observed_stamp_ns: frame.stamp_ns(),
                            ahead_m: r.ahead_m,
                            banked: false,
                        },
                    );
                }
                if for_view {
                    let view = CellView {
                        features,
                        range_m,
                        ahead_m: r.ahead_m,
                        observed_stamp_ns: frame.stamp_ns(),
                    };
                    let band = view_noise::band_of(range_m);
                    if info
                        .band_views
                        .iter()
                        .all(|v| view_noise::band_of(v.range_m) != band)
                    {
                        info.band_views.push(view.clone());
                    }
                    info.view = Some(view);
                }
            }
        }
    }

    /// Computes a cell's patch features if the featurizer allows; banks texton crops until fit.
    /// A patch whose features fail (or are not finite) is dropped (`feature_failed`).
    pub fn ensure_features(
        &mut self,
        cells: &mut CellMap<CellInfo>,
        c: CellIdx,
        params: &Params,
        drops: &mut Drops,
    ) {
        let feat = self.featurizer.clone();
        let target = params.patch_best_range_m;
        let Some(info) = cells.get_mut(c) else {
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
                    if self.refit.is_none() {
                        p.crop = None; // texton keeps it for the sample's patch and refits
                    }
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
            drops.count(DropReason::FeatureFailed);
        }
        if let Some(b) = bank {
            if self.bank.len() < params.featurizer_fit_patches as usize {
                self.bank.push(b);
            }
        }
    }

    /// Fits the texton featurizer once enough patches are banked, saves it, then computes the
    /// pending features of every cell; a failed fit keeps the newer half of the bank. After a
    /// refit, re-embeds a few stale cells and samples per frame.
    pub fn maybe_fit(
        &mut self,
        cells: &mut CellMap<CellInfo>,
        samples: &mut [Sample],
        params: &Params,
        data_dir: &Path,
        drops: &mut Drops,
    ) {
        if self.featurizer.is_some() {
            let stale = self.refit.as_mut().map(TextonRefit::take_stale_cells);
            for c in stale.unwrap_or_default() {
                self.ensure_features(cells, c, params, drops);
            }
            self.catch_up_samples(data_dir, samples, drops);
            return;
        }
        if self.bank.len() < params.featurizer_fit_patches as usize {
            return;
        }
        let fp = refit::texton_params(params.seed as u64);
        let refs: Vec<PatchRef<'_>> = self.bank.iter().map(|p| picture_ref(p)).collect();
        match fp.fit(&refs) {
            Ok(f) => {
                tracing::info!(n = refs.len(), dim = f.dim(), "texton featurizer fit");
                let n = refs.len();
                let f = match self.refit.as_mut() {
                    Some(r) => r.first_fit(data_dir, f, n),
                    None => f,
                };
                self.featurizer = Some(Arc::new(f));
                self.bank.clear();
                let keys: Vec<CellIdx> = cells.iter().map(|(k, _)| *k).collect();
                for k in keys {
                    self.ensure_features(cells, k, params, drops);
                }
            }
            Err(e) => {
                tracing::warn!("texton featurizer fit failed ({e}); collecting more patches");
                self.bank.drain(..self.bank.len() / 2);
            }
        }
    }
}

/// The pixel bounding box of a rectified cell's lattice (for the sample's patch record).
fn lattice_box(boxes: &[Option<[f32; 4]>]) -> PixelBox {
    let mut b = [f32::INFINITY, f32::INFINITY, 0.0f32, 0.0f32];
    for x in boxes.iter().flatten() {
        b[0] = b[0].min(x[0]);
        b[1] = b[1].min(x[1]);
        b[2] = b[2].max(x[2]);
        b[3] = b[3].max(x[3]);
    }
    let (u0, v0) = (b[0].max(0.0).floor() as u32, b[1].max(0.0).floor() as u32);
    PixelBox {
        u_min: u0,
        v_min: v0,
        u_max: (b[2].ceil() as u32).max(u0),
        v_max: (b[3].ceil() as u32).max(v0),
    }
}

/// Crops a pixel box out of a picture.
pub fn crop_picture(p: &Picture, b: &PixelBox) -> Picture {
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
