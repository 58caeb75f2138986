//! The bounded training set (DESIGN.md section 1): which samples a retrain fits once the sample
//! log has grown past `max_train_samples`.
//!
//! The default training (K by BIC over 1..`max_classes`, the appearance class search, restarts)
//! costs about linearly in the samples it sees, so a node that retrains on the whole log every
//! 20 samples falls behind after about half an hour of driving. Past the bound a retrain fits:
//! - the newest half of the bound, every one (the terrain the robot is on and about to see);
//! - the other half from the older samples, stratified by (class, slope band): the class the
//!   current model gives the sample from its appearance and slope (all one stratum before the
//!   first model), the slope in 2.5 deg bands. The budget is shared by water-filling, so a
//!   stratum smaller than its share (a rare terrain, the few steep climbs a curve needs) is kept
//!   whole and the common ones are thinned evenly in time.
//!
//! The sample log itself keeps every sample; only the fit is bounded. The choice runs on the
//! trainer thread ([`crate::train_dataset`], every retrain and the texton refit's) and
//! is deterministic: the same log and model give the same subset.

use std::collections::BTreeMap;

use slipmap_learn::{SlipDataset, SlipModel};

/// Width of a slope band of the stratification (deg).
pub const SLOPE_BAND_DEG: f64 = 2.5;

/// Indices (ascending) of the samples a retrain fits: all of them when there are at most `max`
/// (or `max` is 0), else the newest `max / 2` and `max - max / 2` older ones stratified by the
/// class `model` gives each and its slope band.
pub fn training_subset(ds: &SlipDataset, max: usize, model: Option<&SlipModel>) -> Vec<usize> {
    let n = ds.len();
    if max == 0 || n <= max {
        return (0..n).collect();
    }
    let recent = max / 2;
    let older = n - recent;
    let budget = max - recent;
    let mut strata: BTreeMap<(usize, i64), Vec<usize>> = BTreeMap::new();
    let model = model.filter(|m| m.n_features() == ds.n_features());
    for (i, &slope_deg) in ds.slope_deg()[..older].iter().enumerate() {
        let class = model
            .and_then(|m| m.predict(ds.features_of(i), slope_deg).ok())
            .map_or(0, |p| p.class);
        let band = (slope_deg / SLOPE_BAND_DEG).floor() as i64;
        strata.entry((class, band)).or_default().push(i);
    }
    let sizes: Vec<usize> = strata.values().map(Vec::len).collect();
    let quotas = water_fill(&sizes, budget);
    let mut out = Vec::with_capacity(max);
    for (members, q) in strata.values().zip(quotas) {
        out.extend(evenly(members, q));
    }
    out.extend(older..n);
    out.sort_unstable();
    out
}

/// Splits `budget` over groups of `sizes`: each gets `min(size, level)`, the level as high as
/// the budget allows, the remainder one each to the largest groups still below their size.
fn water_fill(sizes: &[usize], budget: usize) -> Vec<usize> {
    let total: usize = sizes.iter().sum();
    if total <= budget {
        return sizes.to_vec();
    }
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| (sizes[i], i));
    let mut quotas = vec![0; sizes.len()];
    let mut left = budget;
    let mut groups_left = sizes.len();
    let mut level = 0;
    for &i in &order {
        let share = left / groups_left;
        if sizes[i] <= share {
            quotas[i] = sizes[i];
            left -= sizes[i];
            groups_left -= 1;
        } else {
            level = share;
            break;
        }
    }
    // every remaining group is larger than the level
    for &i in order.iter().rev() {
        if quotas[i] == 0 && sizes[i] > 0 {
            quotas[i] = level;
            left -= level;
        }
    }
    for &i in order.iter().rev() {
        if left == 0 {
            break;
        }
        if quotas[i] < sizes[i] {
            quotas[i] += 1;
            left -= 1;
        }
    }
    quotas
}

/// `q` members spread evenly over `members` (in their order): the one at the middle of each of
/// `q` equal runs.
fn evenly(members: &[usize], q: usize) -> impl Iterator<Item = usize> + '_ {
    let m = members.len();
    (0..q.min(m)).map(move |k| members[((2 * k + 1) * m) / (2 * q)])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(slope_deg: Vec<f64>) -> SlipDataset {
        let n = slope_deg.len();
        SlipDataset::new(1, vec![0.0; n], slope_deg, vec![0.0; n]).unwrap()
    }

    #[test]
    fn water_filling_keeps_small_groups_whole_and_spends_the_budget_exactly() {
        assert_eq!(water_fill(&[3, 100, 50], 60), vec![3, 29, 28]);
        assert_eq!(water_fill(&[3, 4], 60), vec![3, 4]);
        assert_eq!(water_fill(&[10, 10, 10], 7), vec![2, 2, 3]);
        let q = water_fill(&[1, 2, 500, 7, 900, 0], 100);
        assert_eq!(q.iter().sum::<usize>(), 100);
        assert_eq!((q[0], q[1], q[3], q[5]), (1, 2, 7, 0));
        assert!(q[2].abs_diff(q[4]) <= 1);
    }

    #[test]
    fn a_long_log_keeps_the_recent_half_and_every_rare_slope() {
        // 10 000 samples on gentle slopes, 40 steep climbs (20-22 deg) early in the log
        let samples = log((0..10_000)
            .map(|i| {
                let steep = (1000..1040).contains(&i);
                if steep {
                    20.0 + (i % 2) as f64
                } else {
                    (i % 7) as f64 - 3.0
                }
            })
            .collect());
        let all = training_subset(&samples, 0, None);
        assert_eq!(all.len(), 10_000);
        let short = samples.subset(&(0..1500).collect::<Vec<_>>());
        assert_eq!(training_subset(&short, 2000, None).len(), 1500);
        let sub = training_subset(&samples, 2000, None);
        assert_eq!(sub.len(), 2000);
        assert!(sub.windows(2).all(|w| w[0] < w[1]), "ascending, no repeats");
        assert!(
            (9000..10_000).all(|i| sub.binary_search(&i).is_ok()),
            "the newest 1000"
        );
        assert!(
            (1000..1040).all(|i| sub.binary_search(&i).is_ok()),
            "every steep climb"
        );
        // the common slopes are thinned evenly in time: each tenth of the old log contributes
        let old: Vec<usize> = sub.iter().copied().filter(|&i| i < 9000).collect();
        for k in 0..9 {
            let in_tenth = old.iter().filter(|&&i| i / 1000 == k).count();
            assert!((90..=150).contains(&in_tenth), "tenth {k}: {in_tenth}");
        }
        // deterministic
        assert_eq!(sub, training_subset(&samples, 2000, None));
    }
}
