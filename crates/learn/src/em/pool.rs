//! Partial pooling of the final slip curves (`final_curve_pool_samples`).
//!
//! The classes are found with the paper's independent curves, so the joint EM can still tell
//! look-alike terrains apart by their slip. Then every class's curve is refit once on its own
//! samples (hard joint-posterior labels, the given labels in the supervised scenario; slip
//! statistics weighted by the inlier probability) as
//! if it also had `final_curve_pool_samples` samples on the pooled shape of all classes, keeping
//! its own level (the M-step's pooling, `curve_pool_samples`, applied to this one fit only). A
//! class driven on 10 samples borrows most of its shape; one driven on 300 keeps its own.

use super::{hard_class, m_step, params_from_model, run_pass, MCfg, Pass, Prepared};
use crate::dataset::SlipDataset;
use crate::error::Result;
use crate::model::SlipModel;
use crate::params::{Scenario, SlipEmParams};

/// Fewest hard-labelled samples a class needs for its curve to be refit (fewer: kept as fit).
const MIN_CLASS_SAMPLES: usize = 2;

/// Refits the curves of `model` (trained on `ds`) with the final pooling; a degenerate refit
/// leaves the model as it was (logged).
pub(super) fn pool_final_curves(
    prep: &Prepared,
    p: &SlipEmParams,
    ds: &SlipDataset,
    model: &mut SlipModel,
) -> Result<()> {
    let k = model.n_classes();
    if k < 2 || p.final_curve_pool_samples <= 0.0 {
        return Ok(());
    }
    let mut post = vec![0.0; k];
    let mut labels = Vec::with_capacity(ds.len());
    let mut counts = vec![0usize; k];
    let given = ds.labels().filter(|_| p.scenario == Scenario::Supervised);
    for i in 0..ds.len() {
        // The supervised scenario's classes are its labels; the others' the joint posterior's.
        let j = hard_class(model, ds, i, given, &mut post)?;
        if j >= k {
            return Ok(());
        }
        counts[j] += 1;
        labels.push(j);
    }
    let outlier = model.outlier().map(|o| o.weight);
    let params = params_from_model(prep, model, outlier)?;
    let mut ws = Vec::new();
    let st = run_pass(
        prep,
        &params,
        Pass::Fixed { with_model: true },
        Some(&labels),
        true,
        &mut ws,
    )?;
    let mut cfg = MCfg::of(p);
    cfg.pool = p.final_curve_pool_samples;
    let pooled = match m_step(prep, &st, &cfg, true, params.outlier) {
        Ok(v) => v,
        Err(e) => {
            tracing::debug!("final curve pooling skipped: {e}");
            return Ok(());
        }
    };
    let pp = prep.p;
    let mut theta = params.theta.clone();
    let mut s2 = params.s2.clone();
    for j in (0..k).filter(|j| counts[*j] >= MIN_CLASS_SAMPLES) {
        theta[j * pp..(j + 1) * pp].copy_from_slice(&pooled.theta[j * pp..(j + 1) * pp]);
        s2[j] = pooled.s2[j];
    }
    model.set_class_curves(&theta, &s2)
}
