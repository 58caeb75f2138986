//! The class count by cross-validated slip prediction ([`ClassSelection::SlipCv`]).
//!
//! The product predicts slip from appearance and slope; terrains only need telling apart when
//! they slip differently. So each candidate K is judged by what the model does with it: the
//! samples are cut into [`CV_FOLDS`] contiguous blocks (the log is in driving order, so a block is
//! a stretch of the drive and its neighbouring cells are not in the training part), the paper's
//! EM with K classes is fitted on the other blocks, and the absolute error of its predicted slip
//! (posterior mean from features and slope only, as the costmap uses it) is taken on the block.
//! The smallest K whose per-sample errors are not worse than the best K's by more than one
//! standard error of the paired difference wins (the one-standard-error rule: a split must earn
//! its parameters on held-out slip). BIC, by contrast, rewards any extra Gaussian that fits the
//! (non-Gaussian) appearance better, whether or not the terrains slip differently.

use rayon::prelude::*;

use crate::dataset::SlipDataset;
use crate::error::{LearnError, Result};
use crate::params::{ClassCount, SlipEmParams};

/// Number of contiguous blocks the samples are cut into.
pub const CV_FOLDS: usize = 5;
/// Fewest samples for a cross-validation (below it the smallest candidate K is used).
pub const CV_MIN_SAMPLES: usize = 4 * CV_FOLDS;

/// The outcome of the selection.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CvChoice {
    /// The chosen class count.
    pub k: usize,
    /// Cross-validated slip MAE (%) per candidate K that could be fitted on every fold.
    pub table: Vec<(usize, f64)>,
}

/// Absolute slip errors (%) of the K-class paper EM on every sample when its block is held out;
/// `None` when a fold cannot be fitted with K classes.
fn cv_errors(p: &SlipEmParams, ds: &SlipDataset, k: usize) -> Option<Vec<f64>> {
    let n = ds.len();
    let mut fold_p = p.clone();
    fold_p.classes = ClassCount::Fixed(k);
    fold_p.sub_components = 1;
    fold_p.warm_start = None;
    fold_p.init_labels = None;
    let mut err = vec![0.0; n];
    for f in 0..CV_FOLDS {
        let (lo, hi) = (f * n / CV_FOLDS, (f + 1) * n / CV_FOLDS);
        let train: Vec<usize> = (0..lo).chain(hi..n).collect();
        let train = ds.subset(&train);
        let model = fold_p.fit(&train).ok()?;
        for (i, e) in err.iter_mut().enumerate().take(hi).skip(lo) {
            let pred = model.predict(ds.features_of(i), ds.slope_deg()[i]).ok()?;
            *e = (pred.slip_mean_pct - ds.slip_pct()[i]).abs();
        }
    }
    Some(err)
}

/// Chooses K in `min..=max` by time-blocked cross-validation of the slip prediction (module docs).
pub(crate) fn choose_k(
    p: &SlipEmParams,
    ds: &SlipDataset,
    min: usize,
    max: usize,
) -> Result<CvChoice> {
    let n = ds.len();
    if n < CV_MIN_SAMPLES {
        return Ok(CvChoice {
            k: min,
            table: Vec::new(),
        });
    }
    let errors: Vec<(usize, Vec<f64>)> = (min..=max)
        .into_par_iter()
        .filter_map(|k| cv_errors(p, ds, k).map(|e| (k, e)))
        .collect();
    let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len() as f64;
    let (_, best) = errors
        .iter()
        .min_by(|a, b| mean(&a.1).total_cmp(&mean(&b.1)))
        .ok_or(LearnError::TooFewSamples {
            n_samples: n,
            n_classes: min,
        })?;
    let k = errors
        .iter()
        .find(|(_, e)| {
            let d: Vec<f64> = e.iter().zip(best).map(|(a, b)| a - b).collect();
            let m = mean(&d);
            let var = d.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1) as f64;
            m <= (var / n as f64).sqrt()
        })
        .map_or(min, |(k, _)| *k);
    Ok(CvChoice {
        k,
        table: errors.iter().map(|(k, e)| (*k, mean(e))).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::SlipEm;

    /// Two terrains with the same look-alike appearance split in two Gaussian blobs each, and
    /// slip curves that differ only between the terrains.
    fn table(n: usize, curves_differ: bool) -> SlipDataset {
        let (mut f, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
        let mut state = 12345u64;
        let mut unif = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / (1u64 << 53) as f64
        };
        for i in 0..n {
            let terrain = i % 2;
            let blob = (i / 2) % 2;
            let centre = [terrain as f64 * 6.0, blob as f64 * 6.0];
            f.push(centre[0] + unif() - 0.5);
            f.push(centre[1] + unif() - 0.5);
            let s = unif() * 20.0 - 5.0;
            let gain = if curves_differ && terrain == 1 {
                2.0
            } else {
                0.5
            };
            y.push(s);
            z.push(gain * s + (unif() - 0.5) * 2.0);
        }
        SlipDataset::new(2, f, y, z).unwrap()
    }

    #[test]
    fn cv_keeps_the_terrains_that_slip_differently_and_no_more() {
        let p = SlipEm::params(1).seed(3);
        let c = choose_k(&p, &table(200, true), 1, 4).unwrap();
        // four Gaussian blobs, two slip curves: BIC would take 4 classes; slip needs 2
        assert_eq!(c.k, 2, "{:?}", c.table);
        assert_eq!(c.table.len(), 4);
        let mae = |k: usize| c.table.iter().find(|t| t.0 == k).unwrap().1;
        assert!(mae(1) > 2.0 * mae(2), "{:?}", c.table);
        // BIC on the same samples pays for every blob
        let bic = p
            .clone()
            .sub_components(1)
            .classes(ClassCount::Auto { min: 1, max: 4 })
            .fit(&table(200, true))
            .unwrap();
        assert_eq!(bic.n_classes(), 4, "{:?}", bic.summary().bic_by_classes);
        // the same blobs when every terrain slips alike: one curve is enough
        let c = choose_k(&p, &table(200, false), 1, 4).unwrap();
        assert_eq!(c.k, 1, "{:?}", c.table);
    }

    #[test]
    fn too_few_samples_take_the_smallest_candidate() {
        let p = SlipEm::params(1);
        let c = choose_k(&p, &table(CV_MIN_SAMPLES - 1, true), 2, 4).unwrap();
        assert_eq!((c.k, c.table.len()), (2, 0));
    }
}
