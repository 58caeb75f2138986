//! Scores of paper Table I: classification error after the best one-to-one matching of learnt
//! classes to true labels (Hungarian algorithm), and slip errors (mean absolute, RMS; percent).

// Index loops mirror the matrix formulas of the numeric kernels.
#![allow(clippy::needless_range_loop)]

/// Optimal assignment for a square cost matrix (row-major n x n), minimising the total cost
/// (Hungarian / Kuhn-Munkres with potentials, O(n^3)). Returns `col_of_row`.
pub fn hungarian(cost: &[f64], n: usize) -> Vec<usize> {
    // 1-based potentials formulation (e-maxx).
    let inf = f64::INFINITY;
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut p = vec![0usize; n + 1];
    let mut way = vec![0usize; n + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = inf;
            let mut j1 = 0;
            for j in 1..=n {
                if !used[j] {
                    let cur = cost[(i0 - 1) * n + (j - 1)] - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut col_of_row = vec![0; n];
    for j in 1..=n {
        if p[j] > 0 {
            col_of_row[p[j] - 1] = j - 1;
        }
    }
    col_of_row
}

/// Classification error (%) after the best one-to-one matching of predicted classes to true
/// labels; labels may be any values (they are renumbered densely first, so a stray label such
/// as `usize::MAX` costs neither an overflow nor a huge matrix); `n_classes` is kept for
/// callers and does not change the result (unused classes match nothing).
pub fn matched_class_error_pct(truth: &[usize], predicted: &[usize], n_classes: usize) -> f64 {
    let _ = n_classes;
    let n = truth.len().min(predicted.len());
    if n == 0 {
        return 0.0;
    }
    let (truth, predicted) = (&truth[..n], &predicted[..n]);
    let dense = |v: &[usize]| -> (Vec<usize>, usize) {
        let mut ids = std::collections::BTreeMap::new();
        let out = v
            .iter()
            .map(|x| {
                let next = ids.len();
                *ids.entry(*x).or_insert(next)
            })
            .collect();
        (out, ids.len())
    };
    let (t_ids, kt) = dense(truth);
    let (p_ids, kp) = dense(predicted);
    let k = kt.max(kp).max(1);
    let mut conf = vec![0.0; k * k];
    for (t, p) in t_ids.iter().zip(&p_ids) {
        conf[t * k + p] += 1.0;
    }
    let cost: Vec<f64> = conf.iter().map(|c| -c).collect();
    let assign = hungarian(&cost, k);
    let matched: f64 = (0..k).map(|t| conf[t * k + assign[t]]).sum();
    100.0 * (1.0 - matched / n as f64)
}

/// Plain classification error (%) (labels compared as they are).
pub fn class_error_pct(truth: &[usize], predicted: &[usize]) -> f64 {
    let n = truth.len().min(predicted.len());
    if n == 0 {
        return 0.0;
    }
    100.0 * truth.iter().zip(predicted).filter(|(t, p)| t != p).count() as f64 / n as f64
}

/// Mean absolute slip error (percentage points).
pub fn slip_mae_pct(truth_pct: &[f64], predicted_pct: &[f64]) -> f64 {
    let n = truth_pct.len().min(predicted_pct.len());
    if n == 0 {
        return 0.0;
    }
    truth_pct
        .iter()
        .zip(predicted_pct)
        .map(|(t, p)| (t - p).abs())
        .sum::<f64>()
        / n as f64
}

/// Root-mean-square slip error (percentage points).
pub fn slip_rmse_pct(truth_pct: &[f64], predicted_pct: &[f64]) -> f64 {
    let n = truth_pct.len().min(predicted_pct.len());
    if n == 0 {
        return 0.0;
    }
    (truth_pct
        .iter()
        .zip(predicted_pct)
        .map(|(t, p)| (t - p) * (t - p))
        .sum::<f64>()
        / n as f64)
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn permutations(n: usize) -> Vec<Vec<usize>> {
        if n == 0 {
            return vec![vec![]];
        }
        let mut out = Vec::new();
        for p in permutations(n - 1) {
            for pos in 0..=p.len() {
                let mut q = p.clone();
                q.insert(pos, n - 1);
                out.push(q);
            }
        }
        out
    }

    #[test]
    fn hungarian_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for trial in 0..200 {
            let n = 1 + trial % 6;
            let cost: Vec<f64> = (0..n * n).map(|_| rng.gen_range(0..20) as f64).collect();
            let a = hungarian(&cost, n);
            let total: f64 = (0..n).map(|i| cost[i * n + a[i]]).sum();
            let best = permutations(n)
                .iter()
                .map(|p| (0..n).map(|i| cost[i * n + p[i]]).sum::<f64>())
                .fold(f64::INFINITY, f64::min);
            assert_eq!(total, best, "trial {trial}");
            let mut seen = a.clone();
            seen.sort();
            assert_eq!(seen, (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn matched_error_ignores_label_permutation() {
        let truth = [0, 0, 1, 1, 2, 2, 2];
        let pred = [2, 2, 0, 0, 1, 1, 0];
        let e = matched_class_error_pct(&truth, &pred, 3);
        assert!((e - 100.0 / 7.0).abs() < 1e-12);
        assert!((class_error_pct(&truth, &pred) - 100.0).abs() < 1e-12);
    }

    #[test]
    fn matched_error_takes_any_label_values() {
        // Stray labels (a failed prediction marked usize::MAX, a corrupt class of 1e9) neither
        // overflow nor allocate a matrix of their size; the error is that of the dense labels.
        let truth = [0, 0, 1, 1_000_000_000, usize::MAX];
        let pred = [usize::MAX, usize::MAX, 7, 7, 3];
        let e = matched_class_error_pct(&truth, &pred, 2);
        // best matching: 0 -> MAX (2 right), 1 or 1e9 -> 7 (1 right), MAX -> 3 (1 right)
        assert!((e - 20.0).abs() < 1e-12, "{e}");
        let dense = matched_class_error_pct(&[0, 0, 1, 2, 3], &[0, 0, 1, 1, 2], 4);
        assert!((e - dense).abs() < 1e-12);
        assert_eq!(
            matched_class_error_pct(&[usize::MAX], &[usize::MAX], usize::MAX),
            0.0
        );
        assert_eq!(matched_class_error_pct(&[], &[1], 3), 0.0);
        assert_eq!(class_error_pct(&[usize::MAX, 1], &[usize::MAX, 2]), 50.0);
    }

    #[test]
    fn matched_error_equals_the_padded_confusion_matrix_form() {
        // The former form: a confusion matrix of side max(label + 1, n_classes).
        fn padded(truth: &[usize], pred: &[usize], n_classes: usize) -> f64 {
            let n = truth.len().min(pred.len());
            let k = truth.iter().chain(pred).map(|v| v + 1).max().unwrap_or(1);
            let k = k.max(n_classes);
            let mut conf = vec![0.0; k * k];
            for (t, p) in truth.iter().zip(pred) {
                conf[t * k + p] += 1.0;
            }
            let cost: Vec<f64> = conf.iter().map(|c| -c).collect();
            let a = hungarian(&cost, k);
            100.0 * (1.0 - (0..k).map(|t| conf[t * k + a[t]]).sum::<f64>() / n as f64)
        }
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for trial in 0..300 {
            let n = 1 + trial % 40;
            let kt = 1 + trial % 5;
            let kp = 1 + trial % 7;
            let truth: Vec<usize> = (0..n).map(|_| rng.gen_range(0..kt)).collect();
            let pred: Vec<usize> = (0..n).map(|_| rng.gen_range(0..kp)).collect();
            let k = kt.max(kp) + trial % 3;
            let (a, b) = (
                matched_class_error_pct(&truth, &pred, k),
                padded(&truth, &pred, k),
            );
            assert!((a - b).abs() < 1e-9, "trial {trial}: {a} vs {b}");
        }
    }

    #[test]
    fn slip_errors() {
        assert!((slip_mae_pct(&[1.0, 2.0], &[2.0, 0.0]) - 1.5).abs() < 1e-12);
        assert!((slip_rmse_pct(&[1.0, 2.0], &[2.0, 0.0]) - (2.5f64).sqrt()).abs() < 1e-12);
    }
}
