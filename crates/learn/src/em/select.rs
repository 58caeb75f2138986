//! One class count fitted (restarts, sub-mixture search, warm starts) and the choice of K by BIC
//! or by held-out slip error.

use super::{
    argmax, cv, em_loop, fit_fixed, from_labels, kmeans_core, params_from_model, restart_rng,
    scaled_features, slip_aware_labels, slip_residuals, submix, to_model, vision_argmax, EmRun,
    Init, MCfg, Pass, Prepared, SLIP_START_WEIGHTS,
};
use crate::dataset::SlipDataset;
use crate::error::{LearnError, Result};
use crate::model::{SlipModel, TrainingSummary};
use crate::params::{ClassCount, ClassSelection, Scenario, SlipEmParams};
use rayon::prelude::*;

/// Number of free parameters (for BIC) with `m` appearance components per class.
fn n_free_params(k: usize, m: usize, d: usize, p: usize, slip: bool, outlier: bool) -> usize {
    let c = k * m;
    (c - 1)
        + c * d
        + c * d * (d + 1) / 2
        + if slip { k * (p + 1) } else { 0 }
        + usize::from(outlier)
}

/// Trains one scenario with a fixed class count; returns the model, its training
/// log-likelihood and free-parameter count. The automatic scenario with `sub_components > 1`
/// and `k >= 2` also runs the sub-mixture search for 2..=M components per class and keeps the
/// fit of lowest BIC (one Gaussian per class wins where the appearance really is Gaussian).
fn fit_k(
    prep: &Prepared,
    p: &SlipEmParams,
    ds: &SlipDataset,
    k: usize,
) -> Result<(SlipModel, f64, usize)> {
    let automatic = p.scenario == Scenario::Automatic;
    let np = |m: usize| n_free_params(k, m, prep.d, prep.p, automatic, automatic && p.outlier);
    let ln_n = (prep.n as f64).ln();
    let m_max = sub_components(p, prep.n, k);
    let paper = fit_k_paper(prep, p, ds, k).map(|(model, ll)| (model, ll, 1));
    // The search labels classes: with one class there is nothing to label, and its likelihood
    // would reward an appearance density (M Gaussians) that the saved model (one) does not have.
    if !automatic || m_max <= 1 || k < 2 || p.init_labels.is_some() {
        return paper.map(|(mut model, ll, _)| {
            model.summary_mut().appearance_components = 1;
            model.summary_mut().fit_bic = -2.0 * ll + np(1) as f64 * ln_n;
            (model, ll, np(1))
        });
    }
    let cfg = MCfg::of(p);
    let mut best: Option<(f64, SlipModel, f64, usize)> = None;
    let mut first_err = None;
    // what every component count's search shares: computed once
    let input = submix::SearchInput::new(prep, ds.slope_deg(), warm_labels(p, ds, k)?);
    let fits =
        std::iter::once(paper).chain(component_counts(m_max).into_iter().map(|m| {
            fit_submix(prep, p, ds, k, m, &cfg, &input).map(|(model, ll)| (model, ll, m))
        }));
    for fit in fits {
        match fit {
            Ok((model, ll, m)) if ll.is_finite() => {
                let bic = -2.0 * ll + np(m) as f64 * ln_n;
                if best.as_ref().is_none_or(|b| bic < b.0) {
                    best = Some((bic, model, ll, m));
                }
            }
            Ok(_) => {}
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    match best {
        Some((bic, mut model, ll, m)) => {
            model.summary_mut().appearance_components = m;
            model.summary_mut().fit_bic = bic;
            Ok((model, ll, np(m)))
        }
        None => Err(first_err.unwrap_or(LearnError::AllRestartsFailed {
            restarts: m_max,
            first: "non-finite log-likelihood".into(),
        })),
    }
}

/// Component counts per class the sub-mixture search tries: 2, 4, 8, ... below `m_max`, and
/// `m_max` itself.
fn component_counts(m_max: usize) -> Vec<usize> {
    let mut out: Vec<usize> = std::iter::successors(Some(2usize), |m| Some(m * 2))
        .take_while(|m| *m < m_max)
        .collect();
    if m_max >= 2 {
        out.push(m_max);
    }
    out
}

/// Trains one scenario with a fixed class count by the paper's EM (one Gaussian per class).
fn fit_k_paper(
    prep: &Prepared,
    p: &SlipEmParams,
    ds: &SlipDataset,
    k: usize,
) -> Result<(SlipModel, f64)> {
    if prep.n < k {
        return Err(LearnError::TooFewSamples {
            n_samples: prep.n,
            n_classes: k,
        });
    }
    let cfg = MCfg::of(p);
    let outlier = p.outlier.then_some(p.outlier_init_frac);
    let mut summary = TrainingSummary {
        scenario: p.scenario,
        n_samples: prep.n,
        seed: p.seed,
        ..Default::default()
    };
    let check_labels = |labels: &[usize]| -> Result<()> {
        if labels.len() != prep.n {
            return Err(LearnError::Shape {
                what: format!("{} labels for {} samples", labels.len(), prep.n),
            });
        }
        match labels.iter().position(|l| *l >= k) {
            Some(i) => Err(LearnError::LabelOutOfRange {
                label: labels[i],
                index: i,
                n_classes: k,
            }),
            None => Ok(()),
        }
    };
    if p.scenario == Scenario::Supervised {
        let labels = ds.labels().ok_or(LearnError::MissingLabels)?;
        check_labels(labels)?;
        let mut ws = Vec::new();
        let run = fit_fixed(prep, p, &cfg, k, labels, &mut ws)?;
        summary.n_iters = run.n_iters;
        summary.converged = run.converged;
        summary.log_likelihood = run.ll;
        summary.log_likelihood_trace = run.trace;
        summary.outlier_frac = run.params.outlier;
        let ll = if run.ll.is_finite() {
            run.ll
        } else {
            f64::NEG_INFINITY
        };
        return Ok((
            to_model(prep, p, &run.params, summary, ds, Some(labels))?,
            ll,
        ));
    }
    let pass = if p.scenario == Scenario::Automatic {
        Pass::Joint
    } else {
        Pass::Vision
    };
    let fit_slip = pass == Pass::Joint;
    let em_outlier = if fit_slip { outlier } else { None };
    // Joint EM: odd restarts start from slip-aware k-means (see `slip_aware_labels`).
    let residual = fit_slip.then(|| slip_residuals(prep, ds.slope_deg()));
    let scaled = scaled_features(prep); // once for every k-means start
    let one_run = |init: Init<'_>| -> Result<EmRun> {
        let mut ws = Vec::new();
        let start = match init {
            Init::Labels(l) => from_labels(prep, &cfg, k, l, fit_slip, em_outlier, &mut ws)?,
            Init::Model(m) => params_from_model(prep, m, em_outlier)?,
            Init::Restart(r) => {
                let rng = &mut restart_rng(p.seed, r);
                let (xs, nd) = (&scaled, (prep.n, prep.d));
                let labels = match (&residual, r % 2) {
                    (Some(res), 1) => {
                        let w = SLIP_START_WEIGHTS[(r / 2) % SLIP_START_WEIGHTS.len()];
                        slip_aware_labels(xs, nd, res, w, k, p.kmeans_iters, rng)
                    }
                    _ => kmeans_core(xs, prep.n, prep.d, k, p.kmeans_iters, rng),
                };
                from_labels(prep, &cfg, k, &labels, fit_slip, em_outlier, &mut ws)?
            }
        };
        em_loop(prep, p, &cfg, start, pass, None, &mut ws)
    };
    let runs: Vec<Result<EmRun>> = if let Some(l) = &p.init_labels {
        check_labels(l)?;
        vec![one_run(Init::Labels(l))]
    } else if let Some(m) = &p.warm_start {
        if m.n_classes() != k {
            return Err(LearnError::WarmStartMismatch {
                what: format!(
                    "model has {} classes, parameters ask for {k}",
                    m.n_classes()
                ),
            });
        }
        vec![one_run(Init::Model(m))]
    } else {
        (0..p.n_restarts)
            .into_par_iter()
            .map(|r| one_run(Init::Restart(r)))
            .collect()
    };
    let n_runs = runs.len();
    let mut best: Option<(usize, EmRun)> = None;
    let mut first_err = None;
    let mut n_failed = 0;
    for (i, r) in runs.into_iter().enumerate() {
        match r {
            Ok(run) if run.ll.is_finite() => {
                if best.as_ref().is_none_or(|(_, b)| run.ll > b.ll) {
                    best = Some((i, run));
                }
            }
            Ok(_) => n_failed += 1,
            Err(e) => {
                n_failed += 1;
                first_err.get_or_insert(e);
            }
        }
    }
    if n_failed > 0 {
        tracing::debug!(
            n_failed,
            n_runs,
            "EM restarts failed (degenerate); kept the best of the rest"
        );
    }
    let (best_idx, best) = best.ok_or_else(|| LearnError::AllRestartsFailed {
        restarts: n_runs,
        first: first_err.map_or_else(
            || "non-finite log-likelihood".to_string(),
            |e| e.to_string(),
        ),
    })?;
    summary.n_restarts = n_runs;
    summary.best_restart = best_idx;
    summary.n_iters = best.n_iters;
    summary.converged = best.converged;
    summary.log_likelihood = best.ll;
    summary.log_likelihood_trace = best.trace.clone();
    let ll = best.ll;
    let mut params = best.params;
    let mut hard_vision = None;
    if pass == Pass::Vision {
        // Unsupervised: a slip curve per hard-assigned cluster.
        let hard = vision_argmax(prep, &params)?;
        let mut ws = Vec::new();
        let slip = fit_fixed(prep, p, &cfg, k, &hard, &mut ws)?;
        params.theta = slip.params.theta;
        params.s2 = slip.params.s2;
        params.outlier = slip.params.outlier;
        hard_vision = Some(hard);
    }
    summary.outlier_frac = params.outlier;
    Ok((
        to_model(prep, p, &params, summary, ds, hard_vision.as_deref())?,
        ll,
    ))
}

/// Appearance components per class the automatic scenario uses: `sub_components`, fewer when
/// the data set is small (at least 15 samples per component), 1 for the other scenarios.
pub(super) fn sub_components(p: &SlipEmParams, n: usize, k: usize) -> usize {
    if p.scenario != Scenario::Automatic {
        return 1;
    }
    p.sub_components.min(n / (15 * k.max(1))).max(1)
}

/// Joint-posterior class of every sample under the warm-start model (one more start of the
/// sub-mixture search), or `None` without one.
fn warm_labels(p: &SlipEmParams, ds: &SlipDataset, k: usize) -> Result<Option<Vec<usize>>> {
    let Some(model) = &p.warm_start else {
        return Ok(None);
    };
    if model.n_classes() != k {
        return Err(LearnError::WarmStartMismatch {
            what: format!(
                "model has {} classes, parameters ask for {k}",
                model.n_classes()
            ),
        });
    }
    let mut post = vec![0.0; k];
    let (slope, slip) = (ds.slope_deg(), ds.slip_pct());
    (0..ds.len())
        .map(|i| {
            model.responsibilities(ds.features_of(i), slope[i], slip[i], &mut post)?;
            Ok(argmax(k, |j| post[j]))
        })
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// Automatic supervision with appearance sub-mixtures (see [`submix`]): the search labels the
/// training samples, then the paper's model is fitted to those labels as to human ones.
fn fit_submix(
    prep: &Prepared,
    p: &SlipEmParams,
    ds: &SlipDataset,
    k: usize,
    m: usize,
    cfg: &MCfg,
    input: &submix::SearchInput,
) -> Result<(SlipModel, f64)> {
    let found = submix::fit_labels(prep, input, p, k, m)?;
    let mut ws = Vec::new();
    let run = fit_fixed(prep, p, cfg, k, &found.labels, &mut ws)?;
    let summary = TrainingSummary {
        scenario: p.scenario,
        n_samples: prep.n,
        seed: p.seed,
        n_restarts: found.n_candidates,
        best_restart: found.best_candidate,
        n_iters: found.n_iters,
        converged: found.converged,
        log_likelihood: found.ll,
        log_likelihood_trace: found.trace,
        outlier_frac: run.params.outlier,
        ..Default::default()
    };
    Ok((
        to_model(prep, p, &run.params, summary, ds, Some(&found.labels))?,
        found.ll + input.ll_to_given,
    ))
}

/// The model of [`fit`] before its trend: one class count, or the count of lowest BIC.
pub(super) fn fit_classes(
    prep: &Prepared,
    p: &SlipEmParams,
    ds: &SlipDataset,
) -> Result<SlipModel> {
    let label_k = || ds.labels().map(|l| l.iter().max().map_or(1, |m| m + 1));
    match p.classes {
        ClassCount::Fixed(k) => Ok(fit_k(prep, p, ds, k)?.0),
        ClassCount::Auto { min, max } => {
            if p.scenario == Scenario::Supervised {
                let k = label_k().ok_or(LearnError::MissingLabels)?;
                return Ok(fit_k(prep, p, ds, k)?.0);
            }
            if p.class_selection == ClassSelection::SlipCv {
                let choice = cv::choose_k(p, ds, min, max.min(prep.n))?;
                let mut model = fit_k(prep, p, ds, choice.k)?.0;
                model.summary_mut().cv_mae_by_classes = choice.table;
                return Ok(model);
            }
            let mut best: Option<(f64, SlipModel)> = None;
            let mut table = Vec::new();
            for k in min..=max.min(prep.n) {
                let (model, ll, np) = fit_k(prep, p, ds, k)?;
                let bic = -2.0 * ll + np as f64 * (prep.n as f64).ln();
                table.push((k, bic));
                if best.as_ref().is_none_or(|(b, _)| bic < *b) {
                    best = Some((bic, model));
                }
            }
            let (bic, mut model) = best.ok_or(LearnError::TooFewSamples {
                n_samples: prep.n,
                n_classes: min,
            })?;
            model.summary_mut().bic = Some(bic);
            model.summary_mut().bic_by_classes = table;
            Ok(model)
        }
    }
}
