//! Texton featurizer refit (`features: texton` only; issue 11 item 3).
//!
//! The first texton featurizer is fit in the message path on the first `featurizer_fit_patches`
//! banked crops (`patches.rs`). If those show one terrain, later terrains crowd together,
//! so the featurizer is re-fit as the sample log grows, on the trainer thread:
//!
//! - **Rule** ([`refit_due`]): a refit is due when the stored sample patches number at least
//!   [`REFIT_GROWTH`] (2) times the base of the current featurizer: the banked crops of the first
//!   fit (`featurizer_fit_patches`), else the stored patches when the previous refit was planned.
//!   With the defaults: refits at 300, 600, 1200, ... samples. A refit that fails is retried after
//!   [`REFIT_RETRY_SAMPLES`] more samples.
//! - **Fit set** ([`fit_selection`]): every readable stored patch, or, above
//!   [`REFIT_MAX_FIT_PATCHES`], that many spread evenly over the sample order (deterministic);
//!   the texton dictionary's k-means is seeded with `seed`.
//! - **Job**: fit, write `featurizer/featurizer-NNNNNN.json`, re-embed every stored sample's
//!   patch (and the crops of the cells in the window), train on the re-embedded features. When
//!   the job is taken, the manifest is committed *before* the model snapshot, then the new
//!   featurizer, the samples' features and the model are swapped in at once. Cells whose crop
//!   changed during the job, and samples made during it, are re-embedded a few per frame
//!   ([`CATCH_UP_PER_CALL`]); training waits until the samples are done.
//!
//! Files in `data_dir` (texton only): `patches/sample-NNNNNNNN.patch` (each sample's crop,
//! [`crate::persist::write_patch`]); `featurizer/featurizer-NNNNNN.json` (version, fit size, base
//! and the featurizer); `featurizer/manifest.json` (the committed versions, each with the first
//! model version trained on it). A restart takes the newest committed featurizer whose first
//! model version is at most the newest model snapshot's (so a crash between the two files never
//! pairs a model with the wrong featurizer) and recomputes every texton sample's features from its
//! patch: the same bits, because the featurizer in use is always the one parsed back from its
//! file. An unreadable patch is counted (`patch_missing`, `patch_corrupt`), logged and skipped:
//! its sample keeps the features it was logged with.

mod history;
pub mod store;

pub use history::{
    commit_entry, error_chain, featurizer_path, load_featurizer, read_manifest, save_featurizer,
    select_entry, FeaturizerEntry, Manifest, RefitError, FEATURIZER_DIR, LEGACY_FEATURIZER_FILE,
    MANIFEST_FILE,
};

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use slipmap_geometry::grid::{CellIdx, CellMap};
use slipmap_learn::SlipModel;
use slipmap_vision::{FeatureKind, Featurizer, FeaturizerParams, PatchRef};

use crate::error::PipelineError;
use crate::input::Picture;
use crate::lookahead::picture_ref;
use crate::params::Params;
use crate::persist;
use crate::refit::store::PatchFileError;
use crate::sample::Sample;
use crate::state::{CellInfo, Drops};
use crate::trainer::JobFn;

/// Growth factor of the stored patches (over the current featurizer's base) that triggers a refit.
pub const REFIT_GROWTH: usize = 2;
/// Most stored patches a refit fits on (patches; the Isomap fit is about O(n^2)).
pub const REFIT_MAX_FIT_PATCHES: usize = 2000;
/// New samples after a failed refit before it is tried again (samples).
pub const REFIT_RETRY_SAMPLES: usize = 50;
/// Stale samples and stale cells re-embedded per frame or sample after a refit swap (each).
pub const CATCH_UP_PER_CALL: usize = 4;
/// Feature kind name of the samples this module re-embeds.
const TEXTON: &str = "texton";

/// Is a refit due with `n_patches` stored patches and a featurizer of base `base_n` (patches)?
pub fn refit_due(n_patches: usize, base_n: usize) -> bool {
    base_n > 0 && n_patches >= REFIT_GROWTH.saturating_mul(base_n)
}

/// Indices (into the `n` readable stored patches, sample order) a refit fits on.
pub fn fit_selection(n: usize) -> Vec<usize> {
    if n <= REFIT_MAX_FIT_PATCHES {
        (0..n).collect()
    } else {
        (0..REFIT_MAX_FIT_PATCHES)
            .map(|i| i * n / REFIT_MAX_FIT_PATCHES)
            .collect()
    }
}

/// Featurizer parameters of every texton fit (the first and the refits), seeded with `seed`.
pub fn texton_params(seed: u64) -> FeaturizerParams {
    let mut fp = FeaturizerParams::new(FeatureKind::Texton);
    fp.texton.seed = seed;
    fp
}

/// Features of a stored sample's patch with `f`; the error names the drop counter.
fn embed_stored(data_dir: &Path, s: &Sample, f: &Featurizer) -> Result<Vec<f64>, &'static str> {
    let p = persist::read_patch(data_dir, s.id, s.stamp_ns).map_err(|e| report_patch(&e))?;
    embed(f, picture_ref(&p)).ok_or("patch_feature_failed")
}

fn embed(f: &Featurizer, p: PatchRef<'_>) -> Option<Vec<f64>> {
    f.transform(p)
        .ok()
        .filter(|v| v.iter().all(|x| x.is_finite()))
}

fn report_patch(e: &PatchFileError) -> &'static str {
    tracing::debug!("{}", error_chain(e));
    e.counter()
}

/// One sample's training columns: features, slope (deg), slip (%).
type Column = (Vec<f64>, f64, f64);

/// A refit planned in the message path and run on the trainer thread ([`refit_job`]).
pub(crate) struct RefitPlan {
    data_dir: PathBuf,
    version: u32,
    base_n: usize,
    seed: u64,
    /// Per sample: its (id, stamp) when it is a texton sample (its patch is read by the job).
    keys: Vec<Option<(u64, i64)>>,
    /// Per sample: logged features, slope (deg), slip (%).
    old: Vec<Column>,
    /// The crops of the window's cells at plan time.
    cells: Vec<(CellIdx, Arc<Picture>)>,
}

/// What a refit job hands back with its model.
#[derive(Debug)]
pub(crate) struct RefitOutput {
    /// The new version (its first model version is set when committed).
    pub entry: FeaturizerEntry,
    /// The new featurizer (parsed back from its file).
    pub featurizer: Arc<Featurizer>,
    /// Re-embedded features per planned sample (`None`: patch unusable, logged features kept).
    sample_features: Vec<Option<Vec<f64>>>,
    /// Re-embedded features of the planned cells' crops.
    cell_features: Vec<(CellIdx, Arc<Picture>, Option<Vec<f64>>)>,
    /// Drop counter of every unusable patch.
    bad: Vec<&'static str>,
}

/// The result of a training job: the model and, for a refit, the featurizer it goes with.
#[derive(Debug)]
pub(crate) struct Trained {
    /// The trained model.
    pub model: SlipModel,
    /// The refit this model was trained after, if any.
    pub refit: Option<RefitOutput>,
}

impl RefitPlan {
    /// Fits, saves and re-embeds (trainer thread).
    fn run(self) -> Result<(RefitOutput, Vec<Column>), RefitError> {
        let dir = &self.data_dir;
        let read: Vec<Result<Picture, &'static str>> = self
            .keys
            .par_iter()
            .map(|k| match k {
                Some((id, stamp)) => {
                    persist::read_patch(dir, *id, *stamp).map_err(|e| report_patch(&e))
                }
                None => Err(""),
            })
            .collect();
        let ok: Vec<&Picture> = read.iter().filter_map(|r| r.as_ref().ok()).collect();
        if ok.is_empty() {
            return Err(RefitError::NoPatches);
        }
        let refs: Vec<PatchRef<'_>> = fit_selection(ok.len())
            .into_iter()
            .map(|i| picture_ref(ok[i]))
            .collect();
        let fitted = texton_params(self.seed)
            .fit(&refs)
            .map_err(|source| RefitError::Fit {
                n: refs.len(),
                source,
            })?;
        let entry = FeaturizerEntry {
            version: self.version,
            fit_size: refs.len(),
            base_n: self.base_n,
            first_model_version: 0,
        };
        let f = save_featurizer(dir, &entry, &fitted)?;
        let mut bad = Vec::new();
        let sample_features: Vec<Option<Vec<f64>>> = read
            .par_iter()
            .map(|r| r.as_ref().ok().and_then(|p| embed(&f, picture_ref(p))))
            .collect();
        for (r, s) in read.iter().zip(&sample_features) {
            match (r, s) {
                (Err(name), _) if !name.is_empty() => bad.push(*name),
                (Ok(_), None) => bad.push("patch_feature_failed"),
                _ => {}
            }
        }
        let cell_features = self
            .cells
            .par_iter()
            .map(|(c, p)| (*c, p.clone(), embed(&f, picture_ref(p))))
            .collect();
        let columns = self
            .old
            .into_iter()
            .zip(&sample_features)
            .map(|((old, slope, slip), new)| (new.clone().unwrap_or(old), slope, slip))
            .collect();
        let out = RefitOutput {
            entry,
            featurizer: Arc::new(f),
            sample_features,
            cell_features,
            bad,
        };
        Ok((out, columns))
    }
}

/// The training job of a refit: the refit, then a cold training on the re-embedded features.
pub(crate) fn refit_job(plan: RefitPlan, params: &Params) -> JobFn<Trained> {
    let params = params.clone();
    Box::new(move || {
        let version = plan.version;
        let to_err = |e: RefitError| {
            let reason = error_chain(&e);
            tracing::warn!(version, "featurizer refit failed: {reason}");
            PipelineError::Training { reason }
        };
        let (out, columns) = plan.run().map_err(to_err)?;
        let d = out.featurizer.dim();
        let mut feats = Vec::with_capacity(columns.len() * d);
        let (mut slope, mut slip) = (Vec::new(), Vec::new());
        for (f, s, p) in columns {
            if f.len() == d && f.iter().all(|v| v.is_finite()) {
                feats.extend_from_slice(&f);
                slope.push(s);
                slip.push(p);
            }
        }
        let model = crate::training::train_model(&params, d, feats, slope, slip, None)
            .map_err(|source| to_err(RefitError::Train { source }))?;
        tracing::info!(
            version,
            fit_size = out.entry.fit_size,
            n = out.sample_features.len(),
            "texton featurizer refit"
        );
        Ok(Trained {
            model,
            refit: Some(out),
        })
    })
}

/// Commits a refit's featurizer version (first trained model `model_version`) to the manifest;
/// called when its job is taken, before the model snapshot is written.
pub(crate) fn commit(
    data_dir: &Path,
    out: &mut RefitOutput,
    model_version: u32,
) -> Result<(), RefitError> {
    out.entry.first_model_version = model_version;
    commit_entry(data_dir, out.entry)
}

/// The refit state of a texton pipeline.
#[derive(Debug, Default)]
pub(crate) struct TextonRefit {
    /// The current featurizer's version, once one exists.
    pub entry: Option<FeaturizerEntry>,
    /// Highest version seen in the manifest or made (the next is one more).
    max_version: u32,
    /// Readable stored sample patches.
    pub n_patches: usize,
    /// Stored patches when the last refit job was submitted (retry backoff).
    last_attempt_n: Option<usize>,
    /// Samples made during a refit job, to re-embed with the new featurizer.
    stale_samples: VecDeque<usize>,
    /// Cells whose crop changed during a refit job, to re-embed.
    stale_cells: VecDeque<CellIdx>,
}

impl TextonRefit {
    /// Reloads the featurizer that model version `model` was trained with (an older readable
    /// one when its file is damaged) and recomputes every texton sample's features from its
    /// stored patch; unusable patches are counted and logged, their samples keep their logged
    /// features. Returns the featurizer and, when it is not the model's, the first model version
    /// that does not fit it (0: none does).
    pub fn load(
        &mut self,
        data_dir: &Path,
        model: Option<u32>,
        samples: &mut [Sample],
        drops: &mut Drops,
    ) -> (Option<Featurizer>, Option<u32>) {
        if let Ok(Some(m)) = read_manifest(data_dir) {
            self.max_version = m.entries.iter().map(|e| e.version).max().unwrap_or(0);
        }
        let (loaded, models_from) = match load_featurizer(data_dir, model) {
            Ok(Some(l)) => (Some((l.entry, l.featurizer)), l.models_from),
            Ok(None) => (None, None),
            Err(e) => {
                tracing::error!("texton featurizer not reloaded: {}", error_chain(&e));
                (None, Some(0))
            }
        };
        let idx: Vec<usize> = (0..samples.len())
            .filter(|&i| samples[i].feature_kind == TEXTON)
            .collect();
        let results: Vec<Result<Option<Vec<f64>>, &'static str>> = idx
            .par_iter()
            .map(|&i| match &loaded {
                Some((_, f)) => embed_stored(data_dir, &samples[i], f).map(Some),
                None => persist::read_patch(data_dir, samples[i].id, samples[i].stamp_ns)
                    .map(|_| None)
                    .map_err(|e| report_patch(&e)),
            })
            .collect();
        let mut n_bad = 0u64;
        for (&i, r) in idx.iter().zip(results) {
            match r {
                Ok(f) => {
                    self.n_patches += 1;
                    if let Some(f) = f {
                        samples[i].features = f;
                    }
                }
                Err(name) => {
                    n_bad += 1;
                    drops.add_named(name, 1);
                }
            }
        }
        if n_bad > 0 {
            tracing::warn!(
                n_bad,
                n = idx.len(),
                "stored patches unusable: those samples keep their logged features"
            );
        }
        let Some((entry, f)) = loaded else {
            return (None, models_from);
        };
        self.max_version = self.max_version.max(entry.version);
        tracing::info!(
            version = entry.version,
            fit_size = entry.fit_size,
            n_patches = self.n_patches,
            "texton featurizer reloaded"
        );
        self.entry = Some(entry);
        (Some(f), models_from)
    }

    /// Records the first fit (message path, on `n_bank` banked crops): saves it as the next
    /// version, commits it, and returns the featurizer as parsed back.
    pub fn first_fit(&mut self, data_dir: &Path, f: Featurizer, n_bank: usize) -> Featurizer {
        // versions of an earlier run (`load_on_start: false`) are never overwritten
        let on_disk = read_manifest(data_dir).ok().flatten();
        let on_disk = on_disk.and_then(|m| m.entries.iter().map(|e| e.version).max());
        let entry = FeaturizerEntry {
            version: self.max_version.max(on_disk.unwrap_or(0)) + 1,
            fit_size: n_bank,
            base_n: n_bank,
            first_model_version: 0,
        };
        self.max_version = entry.version;
        self.entry = Some(entry);
        match save_featurizer(data_dir, &entry, &f)
            .and_then(|g| commit_entry(data_dir, entry).map(|()| g))
        {
            Ok(g) => g,
            Err(e) => {
                tracing::error!("texton featurizer not saved: {}", error_chain(&e));
                f
            }
        }
    }

    /// Stores a new sample's patch (counted in the refit rule); a failed write is logged and
    /// counted as `patch_write_failed`.
    pub fn store(&mut self, data_dir: &Path, s: &Sample, crop: &Picture, drops: &mut Drops) {
        match persist::write_patch(data_dir, s.id, s.stamp_ns, crop) {
            Ok(_) => self.n_patches += 1,
            Err(e) => {
                tracing::error!(id = s.id, "sample patch not stored: {e}");
                drops.add_named("patch_write_failed", 1);
            }
        }
    }

    /// A refit plan when [`refit_due`] (and not within [`REFIT_RETRY_SAMPLES`] of the last try).
    pub fn plan(
        &self,
        data_dir: &Path,
        samples: &[Sample],
        cells: &CellMap<CellInfo>,
        seed: u64,
    ) -> Option<RefitPlan> {
        let entry = self.entry?;
        if !refit_due(self.n_patches, entry.base_n) || !self.stale_samples.is_empty() {
            return None;
        }
        if self
            .last_attempt_n
            .is_some_and(|a| self.n_patches < a + REFIT_RETRY_SAMPLES)
        {
            return None;
        }
        let keys = samples
            .iter()
            .map(|s| (s.feature_kind == TEXTON).then_some((s.id, s.stamp_ns)))
            .collect();
        let old = samples
            .iter()
            .map(|s| (s.features.clone(), s.slope_deg, s.slip_pct))
            .collect();
        let cells = cells
            .iter()
            .filter_map(|(c, i)| {
                i.patch
                    .best()
                    .and_then(|(_, p)| p.crop.clone())
                    .map(|p| (*c, p))
            })
            .collect();
        Some(RefitPlan {
            data_dir: data_dir.to_path_buf(),
            version: self.max_version + 1,
            base_n: self.n_patches,
            seed,
            keys,
            old,
            cells,
        })
    }

    /// The plan was submitted to the trainer.
    pub fn submitted(&mut self) {
        self.last_attempt_n = Some(self.n_patches);
    }

    /// Swaps a committed refit in: the samples' and cells' features (cells whose crop changed
    /// since the plan, and samples made since, become stale); returns the new featurizer.
    pub fn install(
        &mut self,
        out: RefitOutput,
        samples: &mut [Sample],
        cells: &mut CellMap<CellInfo>,
        target_m: f64,
        drops: &mut Drops,
    ) -> Arc<Featurizer> {
        for name in &out.bad {
            drops.add_named(name, 1);
        }
        let n = out.sample_features.len();
        for (s, f) in samples.iter_mut().zip(out.sample_features) {
            if let Some(f) = f {
                s.features = f;
            }
        }
        self.stale_samples = (n..samples.len())
            .filter(|&i| samples[i].feature_kind == TEXTON)
            .collect();
        let fresh: HashMap<CellIdx, (Arc<Picture>, Option<Vec<f64>>)> = out
            .cell_features
            .into_iter()
            .map(|(c, p, f)| (c, (p, f)))
            .collect();
        self.stale_cells.clear();
        let keys: Vec<CellIdx> = cells.iter().map(|(k, _)| *k).collect();
        for k in keys {
            let Some(info) = cells.get_mut(k) else {
                continue;
            };
            let Some((obs, mut p)) = info.patch.take() else {
                continue;
            };
            let Some(crop) = p.crop.clone() else {
                info.patch.offer(obs, p);
                continue;
            };
            p.features = match fresh.get(&k) {
                Some((q, f)) if Arc::ptr_eq(q, &crop) && f.is_some() => f.clone(),
                _ => {
                    self.stale_cells.push_back(k);
                    None
                }
            };
            info.patch = slipmap_geometry::patch::BestPatch::new(target_m);
            info.patch.offer(obs, p);
        }
        self.max_version = self.max_version.max(out.entry.version);
        self.entry = Some(out.entry);
        self.last_attempt_n = None;
        tracing::info!(
            version = out.entry.version,
            stale_samples = self.stale_samples.len(),
            stale_cells = self.stale_cells.len(),
            "texton featurizer swapped in with its model"
        );
        out.featurizer
    }

    /// Re-embeds up to [`CATCH_UP_PER_CALL`] stale samples from their stored patches.
    pub fn catch_up_samples(
        &mut self,
        data_dir: &Path,
        f: &Featurizer,
        samples: &mut [Sample],
        drops: &mut Drops,
    ) {
        for _ in 0..CATCH_UP_PER_CALL {
            let Some(i) = self.stale_samples.pop_front() else {
                break;
            };
            let Some(s) = samples.get_mut(i) else {
                continue;
            };
            match embed_stored(data_dir, s, f) {
                Ok(v) => s.features = v,
                Err(name) => drops.add_named(name, 1),
            }
        }
    }

    /// Up to [`CATCH_UP_PER_CALL`] stale cells to re-embed.
    pub fn take_stale_cells(&mut self) -> Vec<CellIdx> {
        let k = self.stale_cells.len().min(CATCH_UP_PER_CALL);
        self.stale_cells.drain(..k).collect()
    }

    /// Samples are waiting for re-embedding (training waits for them).
    pub fn samples_stale(&self) -> bool {
        !self.stale_samples.is_empty()
    }

    /// Forgets the stored patches (`~/reset`); the featurizer stays.
    pub fn clear(&mut self, data_dir: &Path) -> crate::error::Result<()> {
        self.n_patches = 0;
        self.last_attempt_n = None;
        self.stale_samples.clear();
        self.stale_cells.clear();
        persist::clear_patches(data_dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rule_doubles_and_selection_is_capped_and_spread() {
        assert!(!refit_due(299, 150));
        assert!(refit_due(300, 150));
        assert!(!refit_due(10_000, 0));
        assert_eq!(fit_selection(5), vec![0, 1, 2, 3, 4]);
        let s = fit_selection(5000);
        assert_eq!(s.len(), REFIT_MAX_FIT_PATCHES);
        assert_eq!((s[0], s[1], *s.last().unwrap_or(&0)), (0, 2, 4997));
    }
}
