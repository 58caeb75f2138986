//! Seeded k-means (k-means++ initialisation, Lloyd iterations, parallel assignment) on f32 rows.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Squared Euclidean distance.
pub(crate) fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Index and squared distance of the nearest centre.
pub(crate) fn nearest(x: &[f32], centres: &[f32], d: usize) -> (usize, f32) {
    let mut best = (0usize, f32::INFINITY);
    for (j, c) in centres.chunks_exact(d).enumerate() {
        let v = dist2(x, c);
        if v < best.1 {
            best = (j, v);
        }
    }
    best
}

/// k-means of `n x d` row-major `data` into `k` centres (row-major `k x d`). Requires n >= k.
pub(crate) fn kmeans(data: &[f32], d: usize, k: usize, iters: usize, seed: u64) -> Vec<f32> {
    let n = data.len() / d;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let row = |i: usize| &data[i * d..(i + 1) * d];
    // k-means++
    let mut centres: Vec<f32> = Vec::with_capacity(k * d);
    centres.extend_from_slice(row(rng.gen_range(0..n)));
    let mut dmin: Vec<f32> = (0..n)
        .into_par_iter()
        .map(|i| dist2(row(i), &centres[0..d]))
        .collect();
    while centres.len() < k * d {
        let total: f64 = dmin.iter().map(|&v| f64::from(v)).sum();
        let pick = if total > 0.0 {
            let mut u = rng.gen::<f64>() * total;
            let mut idx = n - 1;
            for (i, &v) in dmin.iter().enumerate() {
                u -= f64::from(v);
                if u <= 0.0 {
                    idx = i;
                    break;
                }
            }
            idx
        } else {
            rng.gen_range(0..n)
        };
        let c0 = centres.len();
        centres.extend_from_slice(row(pick));
        let newc = centres[c0..c0 + d].to_vec();
        dmin.par_iter_mut()
            .enumerate()
            .for_each(|(i, m)| *m = m.min(dist2(row(i), &newc)));
    }
    // Lloyd
    let mut assign = vec![usize::MAX; n];
    for _ in 0..iters {
        let new_assign: Vec<(usize, f32)> = (0..n)
            .into_par_iter()
            .map(|i| nearest(row(i), &centres, d))
            .collect();
        let changed = new_assign
            .iter()
            .zip(&assign)
            .filter(|(a, b)| a.0 != **b)
            .count();
        let mut sums = vec![0.0f64; k * d];
        let mut counts = vec![0usize; k];
        for (i, &(j, _)) in new_assign.iter().enumerate() {
            counts[j] += 1;
            for (s, v) in sums[j * d..(j + 1) * d].iter_mut().zip(row(i)) {
                *s += f64::from(*v);
            }
            assign[i] = j;
        }
        for j in 0..k {
            if counts[j] > 0 {
                for t in 0..d {
                    centres[j * d + t] = (sums[j * d + t] / counts[j] as f64) as f32;
                }
            } else {
                // empty cluster: move it to the point farthest from its centre
                let far = new_assign
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1 .1.total_cmp(&b.1 .1))
                    .map(|(i, _)| i)
                    .unwrap_or(0);
                centres[j * d..(j + 1) * d].copy_from_slice(row(far));
            }
        }
        if changed == 0 {
            break;
        }
    }
    centres
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_three_blobs_deterministically() {
        let mut data = Vec::new();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for c in [[0.0f32, 0.0], [10.0, 0.0], [0.0, 10.0]] {
            for _ in 0..100 {
                data.push(c[0] + rng.gen_range(-1.0..1.0));
                data.push(c[1] + rng.gen_range(-1.0..1.0));
            }
        }
        let a = kmeans(&data, 2, 3, 50, 3);
        let b = kmeans(&data, 2, 3, 50, 3);
        assert_eq!(a, b);
        let mut cs: Vec<(f32, f32)> = a.chunks(2).map(|c| (c[0], c[1])).collect();
        cs.sort_by(|x, y| (x.0 + 2.0 * x.1).total_cmp(&(y.0 + 2.0 * y.1)));
        let want = [(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)];
        for (c, w) in cs.iter().zip(want) {
            assert!(
                (c.0 - w.0).abs() < 0.3 && (c.1 - w.1).abs() < 0.3,
                "{c:?} vs {w:?}"
            );
        }
    }
}
