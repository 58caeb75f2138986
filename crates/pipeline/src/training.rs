//! Training (DESIGN.md sections 4-5): when to re-train (sample count, stamp time), the job handed
//! to the background [`Trainer`], taking its outcome (polled live; at the due stamp with
//! `deterministic_training`), swapping the model in, and the model snapshots.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use slipmap_learn::{ClassCount, Scenario, SlipDataset, SlipEm, SlipModel};

use crate::error::{PipelineError, Result};
use crate::output::Output;
use crate::params::Params;
use crate::persist;
use crate::refit::{RefitOutput, RefitPlan, Trained};
use crate::sample::Sample;
use crate::state::Drops;
use crate::trainer::{JobFn, JobInfo, TrainOutcome, Trainer};

/// A pending deterministic model swap.
#[derive(Debug, Clone, Copy)]
struct PendingSwap {
    due_stamp_ns: i64,
}

/// The model in use, the trainer and the training bookkeeping.
pub(crate) struct Training {
    /// The model used for prediction, if any.
    pub model: Option<Arc<SlipModel>>,
    /// Version of `model` (0 = none).
    pub model_version: u32,
    /// Samples the latest trigger trained on (new samples are counted from it).
    model_n_samples: usize,
    trainer: Trainer<Trained>,
    pending: Option<PendingSwap>,
    /// A texton refit swapped in with the latest model, for the pipeline to install.
    refit_ready: Option<RefitOutput>,
    last_trigger_stamp_ns: Option<i64>,
    /// Training is paused (`~/pause_training`).
    pub paused: bool,
    /// Completed trainings (this run).
    pub n_trainings: u32,
    /// Wall time of the last training (s; 0 in deterministic mode).
    pub last_training_s: f64,
    /// Stamp at which the current model was swapped in (ns).
    pub last_training_stamp_ns: i64,
}

impl Training {
    /// No model yet; the trainer's pool gets `trainer_threads` threads.
    pub fn new(params: &Params) -> Result<Self> {
        Ok(Self {
            model: None,
            model_version: 0,
            model_n_samples: 0,
            trainer: Trainer::new(params.trainer_threads as usize, params.trainer_nice as i32)?,
            pending: None,
            refit_ready: None,
            last_trigger_stamp_ns: None,
            paused: false,
            n_trainings: 0,
            last_training_s: 0.0,
            last_training_stamp_ns: 0,
        })
    }

    /// A training job is running.
    pub fn active(&self) -> bool {
        self.trainer.in_flight().is_some()
    }

    /// A training job is running or a deterministic swap is pending.
    pub fn busy(&self) -> bool {
        self.pending.is_some() || self.active()
    }

    /// Waits for a running job and discards it (`~/reset`).
    pub fn abandon(&mut self) -> Result<()> {
        if self.active() {
            let _ = self.trainer.wait()?;
        }
        self.pending = None;
        Ok(())
    }

    /// Forgets the model and the trigger bookkeeping (`~/reset`).
    pub fn forget_model(&mut self) {
        self.model = None;
        self.model_version = 0;
        self.model_n_samples = 0;
        self.last_trigger_stamp_ns = None;
    }

    /// Writes the current model as a snapshot; returns its path.
    pub fn save(&self, data_dir: &Path) -> Result<PathBuf> {
        let model = self.model.as_ref().ok_or_else(|| PipelineError::Training {
            reason: "no model trained yet".into(),
        })?;
        let text = snapshot_json(model, self.model_version, self.model_n_samples)?;
        persist::write_model_snapshot(data_dir, self.model_version, &text)
    }

    /// Loads the newest readable snapshot of `data_dir` below version `below` (any when `None`),
    /// trained on at most `n_samples_known` of the samples; returns its version. A snapshot that
    /// cannot be read or parsed (corrupt, cut short by a failing disk) is skipped with a warning
    /// and the one before it is used.
    pub fn load(
        &mut self,
        data_dir: &Path,
        n_samples_known: usize,
        below: Option<u32>,
    ) -> Result<u32> {
        let files = persist::model_snapshots(data_dir)?;
        let mut last_err = None;
        let eligible = files
            .into_iter()
            .rev()
            .filter(|(version, _)| below.is_none_or(|b| *version < b));
        for (version, path) in eligible {
            let parsed = persist::read_model_snapshot(&path).and_then(|text| {
                parse_snapshot(&text).map_err(|source| PipelineError::Snapshot {
                    path: path.display().to_string(),
                    source,
                })
            });
            let (model, n_samples) = match parsed {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!(
                        "skipping model snapshot {}: {}",
                        path.display(),
                        crate::refit::error_chain(&e)
                    );
                    last_err = Some(e);
                    continue;
                }
            };
            self.model = Some(Arc::new(model));
            self.model_version = version;
            self.model_n_samples = n_samples.min(n_samples_known);
            tracing::info!(
                version,
                n_samples,
                "loaded model snapshot {}",
                path.display()
            );
            return Ok(version);
        }
        Err(last_err.unwrap_or_else(|| PipelineError::Model {
            path: data_dir.join("models").display().to_string(),
            reason: "no snapshot".into(),
        }))
    }

    /// The texton refit that came with the model just swapped in, if any (taken once).
    pub fn take_refit(&mut self) -> Option<RefitOutput> {
        self.refit_ready.take()
    }

    /// Starts a training on `samples` when due: at least `min_train_samples`, and no model yet,
    /// `retrain_every_samples` new samples, `retrain_period_s` of stamp time since the last
    /// trigger with a new sample, or a texton `refit` plan ([`crate::refit`]). Not while paused,
    /// before the featurizer exists, or while a job runs (the next sample re-checks). Returns
    /// whether a job was submitted.
    pub fn maybe_trigger(
        &mut self,
        samples: &[Sample],
        featurizer_ready: bool,
        params: &Params,
        stamp_ns: i64,
        refit: Option<RefitPlan>,
    ) -> bool {
        if self.paused || !featurizer_ready {
            return false;
        }
        let n = samples.len();
        if n < params.min_train_samples as usize {
            return false;
        }
        let new = n.saturating_sub(self.model_n_samples);
        let by_count = self.model.is_none() || new >= params.retrain_every_samples as usize;
        let by_time = new > 0
            && self
                .last_trigger_stamp_ns
                .is_some_and(|t| stamp_ns - t >= (params.retrain_period_s * 1e9) as i64);
        if !(by_count || by_time || refit.is_some()) {
            return false;
        }
        if self.active() {
            return false; // the next sample re-checks
        }
        let job = match refit {
            Some(plan) => crate::refit::refit_job(plan, params),
            None => {
                let warm = self.model.as_ref().map(|m| (**m).clone());
                let job = training_job(samples, params, warm);
                Box::new(move || job().map(|model| Trained { model, refit: None }))
            }
        };
        match self.trainer.submit(stamp_ns, n, job) {
            Ok(Some(_)) => {
                self.last_trigger_stamp_ns = Some(stamp_ns);
                self.model_n_samples = n; // samples counted from this trigger on
                if params.deterministic_training {
                    self.pending = Some(PendingSwap {
                        due_stamp_ns: stamp_ns + (params.train_latency_s * 1e9) as i64,
                    });
                }
                true
            }
            Ok(None) => false,
            Err(e) => {
                tracing::error!("cannot start training: {}", crate::refit::error_chain(&e));
                false
            }
        }
    }

    /// Polls (live) or, at its due stamp, waits for (deterministic) the running training job.
    pub fn poll(
        &mut self,
        stamp_ns: i64,
        newest_stamp_ns: i64,
        params: &Params,
        data_dir: &Path,
        drops: &mut Drops,
        out: &mut Vec<Output>,
    ) {
        if params.deterministic_training {
            if let Some(p) = self.pending {
                if stamp_ns >= p.due_stamp_ns {
                    self.finish_blocking(newest_stamp_ns, params, data_dir, drops, out);
                }
            }
        } else if let Some(o) = self.trainer.try_take() {
            self.apply_outcome(o, stamp_ns, params, data_dir, drops, out);
        }
    }

    /// Waits for the running job (if any) and swaps its model in at `newest_stamp_ns`.
    pub fn finish_blocking(
        &mut self,
        newest_stamp_ns: i64,
        params: &Params,
        data_dir: &Path,
        drops: &mut Drops,
        out: &mut Vec<Output>,
    ) {
        self.pending = None;
        match self.trainer.wait() {
            Ok(Some(o)) => {
                let stamp = newest_stamp_ns.max(0);
                self.apply_outcome(o, stamp, params, data_dir, drops, out)
            }
            Ok(None) => {}
            Err(e) => tracing::error!("{}", crate::refit::error_chain(&e)),
        }
    }

    fn apply_outcome(
        &mut self,
        o: TrainOutcome<Trained>,
        stamp_ns: i64,
        params: &Params,
        data_dir: &Path,
        drops: &mut Drops,
        out: &mut Vec<Output>,
    ) {
        let JobInfo { n_samples, .. } = o.info;
        match o.result {
            Ok(Trained { model, mut refit }) => {
                // a refit's featurizer is committed before the model snapshot (crate::refit)
                if let Some(r) = refit.as_mut() {
                    if let Err(e) = crate::refit::commit(data_dir, r, self.model_version + 1) {
                        let e = crate::refit::error_chain(&e);
                        tracing::error!(n_samples, "refit not committed, model dropped: {e}");
                        drops.add_named("training_failed", 1);
                        return;
                    }
                }
                self.refit_ready = refit;
                self.model_version += 1;
                self.n_trainings += 1;
                self.last_training_s = if params.deterministic_training {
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
                            persist::write_model_snapshot(data_dir, self.model_version, &text)
                        {
                            tracing::error!(
                                "model snapshot not written: {}",
                                crate::refit::error_chain(&e)
                            );
                        }
                    }
                    Err(e) => tracing::error!(
                        "model snapshot not written: {}",
                        crate::refit::error_chain(&e)
                    ),
                }
                out.push(Output::model(
                    params,
                    &model,
                    self.model_version,
                    n_samples,
                    stamp_ns,
                ));
            }
            Err(e) => {
                tracing::warn!(
                    n_samples,
                    "training failed: {}",
                    crate::refit::error_chain(&e)
                );
                drops.add_named("training_failed", 1);
            }
        }
    }
}

/// The training job on `samples`: the columns of every sample with the first sample's feature
/// dimension and finite features, warm-started from `warm`.
fn training_job(samples: &[Sample], params: &Params, warm: Option<SlipModel>) -> JobFn<SlipModel> {
    let d = samples.first().map(|s| s.features.len()).unwrap_or(0);
    let mut feats = Vec::with_capacity(samples.len() * d);
    let mut slope = Vec::with_capacity(samples.len());
    let mut slip = Vec::with_capacity(samples.len());
    for s in samples {
        if s.features.len() == d && s.features.iter().all(|v| v.is_finite()) {
            feats.extend_from_slice(&s.features);
            slope.push(s.slope_deg);
            slip.push(s.slip_pct);
        }
    }
    let params = params.clone();
    Box::new(move || train_model(&params, d, feats, slope, slip, warm))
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
    p.class_selection = params.class_selection.parse().unwrap_or_default();
    p.scenario = scenario;
    p.max_iters = params.em_max_iters as usize;
    p.n_restarts = params.em_restarts as usize;
    p.sub_components = params.em_sub_components as usize;
    p.seed = params.seed as u64;
    p.nonneg = params.nonneg_theta;
    p.basis.scaling.offset_deg = params.curve_slope_offset_deg;
    p.basis.scaling.scale_deg = params.curve_slope_scale_deg;
    p.ridge = params.curve_ridge;
    p.curve_pool_samples = params.curve_pool_samples;
    p.final_curve_pool_samples = params.final_curve_pool_samples;
    p.curve_trend = params.curve_trend;
    p
}

/// One training run on the columns of a sample log ([`train_dataset`]).
pub(crate) fn train_model(
    params: &Params,
    d: usize,
    feats: Vec<f64>,
    slope: Vec<f64>,
    slip: Vec<f64>,
    warm: Option<SlipModel>,
) -> Result<SlipModel> {
    let ds =
        SlipDataset::new(d.max(1), feats, slope, slip).map_err(|source| PipelineError::Learn {
            step: "building the training set",
            source,
        })?;
    train_dataset(params, &ds, warm)
}

/// The node's training run on a sample log `log`: on at most `max_train_samples` of it
/// (crate::training_set, stratified by `warm`'s classes), a cold EM with restarts and, with a
/// fixed `n_classes`, an EM warm-started from `warm`; the lower BIC wins (a warm start alone can
/// stay in an early poor optimum).
pub fn train_dataset(
    params: &Params,
    log: &SlipDataset,
    warm: Option<SlipModel>,
) -> Result<SlipModel> {
    let max = params.max_train_samples.max(0) as usize;
    let chosen = crate::training_set::training_subset(log, max, warm.as_ref());
    let bounded = (chosen.len() < log.len()).then(|| {
        tracing::debug!(
            chosen = chosen.len(),
            of = log.len(),
            "training on a bounded subset of the sample log"
        );
        log.subset(&chosen)
    });
    let ds = bounded.as_ref().unwrap_or(log);
    let d = ds.n_features();
    let base = em_params(params, Scenario::Automatic);
    let cold = base.fit(ds).map_err(|source| PipelineError::Learn {
        step: "fitting the model",
        source,
    });
    let warm_fit = match (warm, params.n_classes) {
        (Some(m), k) if k > 0 && m.n_features() == d && m.n_classes() == k as usize => {
            base.clone().warm_start(Some(m)).fit(ds).ok()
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
    let m = model.to_json().map_err(|source| PipelineError::Learn {
        step: "writing the model as JSON",
        source,
    })?;
    let mv: serde_json::Value = serde_json::from_str(&m).map_err(|source| PipelineError::Json {
        step: "reading the model JSON back",
        source,
    })?;
    let v = serde_json::json!({"format": 1, "model_version": version, "n_samples": n_samples, "model": mv});
    serde_json::to_string_pretty(&v).map_err(|source| PipelineError::Json {
        step: "writing the snapshot",
        source,
    })
}

/// Parses a snapshot written by [`snapshot_json`] (or a bare learner model JSON).
fn parse_snapshot(text: &str) -> std::result::Result<(SlipModel, usize), crate::error::BoxError> {
    let v: serde_json::Value = serde_json::from_str(text)?;
    if let Some(m) = v.get("model") {
        let n = v.get("n_samples").and_then(|x| x.as_u64()).unwrap_or(0) as usize;
        let model = SlipModel::from_json(&m.to_string())?;
        Ok((model, n))
    } else {
        let model = SlipModel::from_json(text)?;
        let n = model.summary().n_samples;
        Ok((model, n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slipmap_learn::ClassSelection;

    #[test]
    fn em_params_choose_k_as_the_parameters_say() {
        let mut p = Params::default();
        let e = em_params(&p, Scenario::Automatic);
        assert_eq!(e.classes, ClassCount::Auto { min: 1, max: 6 });
        assert_eq!(e.class_selection, ClassSelection::Bic);
        p.class_selection = "slip_cv".into();
        p.max_classes = 4;
        let e = em_params(&p, Scenario::Automatic);
        assert_eq!(e.class_selection, ClassSelection::SlipCv);
        assert_eq!(e.classes, ClassCount::Auto { min: 1, max: 4 });
        p.n_classes = 3;
        let e = em_params(&p, Scenario::Automatic);
        assert_eq!(e.classes, ClassCount::Fixed(3));
    }
}
