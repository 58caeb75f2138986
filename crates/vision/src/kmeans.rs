//! Seeded k-means (k-means++ initialisation, Lloyd iterations, parallel assignment) on f32 rows.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Squared Euclidean distance.
pub(crate) fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Index and squared distance of the nearest centre (brute force; the reference for
/// [`CentreBlocks::nearest`]).
#[cfg(test)]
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

/// Centres per block of the vectorised nearest-centre search.
const LANES: usize = 16;

/// Centres re-laid out for a vectorised nearest-centre search: blocks of [`LANES`] centres, each
/// block dimension-major (`d x LANES`). [`CentreBlocks::nearest`] gives the same index and
/// distance, bit for bit, as the brute-force `nearest` (the first strict minimum of the
/// squared distances summed in coordinate order).
pub(crate) struct CentreBlocks {
    d: usize,
    k: usize,
    /// Centres, padding lanes +inf.
    blocks: Vec<f32>,
    /// -2 x centres, padding lanes 0.
    neg2: Vec<f32>,
    /// Squared norm per centre, padding lanes +inf (`n_blocks x LANES`).
    norm2: Vec<f32>,
    /// Row-major copy of the centres.
    rows: Vec<f32>,
    /// Largest centre norm.
    max_norm: f32,
}

impl CentreBlocks {
    /// Blocks of the row-major `k x d` `centres`.
    pub(crate) fn new(centres: &[f32], d: usize) -> Self {
        let k = centres.len() / d.max(1);
        let nb = k.div_ceil(LANES);
        let mut blocks = vec![f32::INFINITY; nb * d * LANES];
        let mut neg2 = vec![0.0f32; nb * d * LANES];
        let mut norm2 = vec![f32::INFINITY; nb * LANES];
        for (j, c) in centres.chunks_exact(d.max(1)).enumerate() {
            let (b, l) = (j / LANES, j % LANES);
            for (t, &v) in c.iter().enumerate() {
                blocks[(b * d + t) * LANES + l] = v;
                neg2[(b * d + t) * LANES + l] = -2.0 * v;
            }
            norm2[j] = c.iter().map(|v| v * v).sum();
        }
        let max_norm = norm2[..k].iter().fold(0.0f32, |a, &v| a.max(v)).sqrt();
        CentreBlocks {
            d,
            k,
            blocks,
            neg2,
            norm2,
            rows: centres[..k * d].to_vec(),
            max_norm,
        }
    }

    /// Index and squared distance of the nearest centre to `x` (length `d`).
    ///
    /// Screens every centre with |c|^2 - 2 x.c (one multiply-add per coordinate), keeping per
    /// lane the two smallest values; the exact squared distance is then computed for the lane
    /// minima within a rounding-error bound of the smallest value. When a lane holds two such
    /// values (a near tie) or the bound is not finite, it falls back to exact distances of
    /// every centre.
    pub(crate) fn nearest(&self, x: &[f32]) -> (usize, f32) {
        let d = self.d;
        if d == 0 || self.k == 0 {
            return (0, f32::INFINITY);
        }
        let xn = x.iter().map(|v| v * v).sum::<f32>().sqrt();
        // |screen + |x|^2 - exact| <= 3 (d + 2) (eps / 2) (|x| + |c|)^2 (to first order)
        let bound = 4.0 * (d + 4) as f32 * f32::EPSILON * (xn + self.max_norm).powi(2);
        if !bound.is_finite() {
            return self.nearest_exact(x);
        }
        let mut min1 = [f32::INFINITY; LANES];
        let mut min2 = [f32::INFINITY; LANES];
        // block numbers as f32 (exact below 2^24) so the selects vectorise with the compares
        let mut blk1 = [0.0f32; LANES];
        for (b, (blk, nrm)) in self
            .neg2
            .chunks_exact(d * LANES)
            .zip(self.norm2.chunks_exact(LANES))
            .enumerate()
        {
            let mut acc = [0.0f32; LANES];
            acc.copy_from_slice(nrm);
            for (col, &xt) in blk.chunks_exact(LANES).zip(x) {
                for (a, &c) in acc.iter_mut().zip(col) {
                    *a += xt * c;
                }
            }
            let bf = b as f32;
            // (minps / maxps idioms; no NaN here: a finite bound means finite x)
            for (((m1, m2), mb), &a) in min1
                .iter_mut()
                .zip(min2.iter_mut())
                .zip(blk1.iter_mut())
                .zip(&acc)
            {
                let hi = if a > *m1 { a } else { *m1 };
                *m2 = if hi < *m2 { hi } else { *m2 };
                // blend by bit mask (a select here is compiled to per-lane branches)
                let mask = u32::from(a < *m1).wrapping_neg();
                *mb = f32::from_bits((bf.to_bits() & mask) | (mb.to_bits() & !mask));
                *m1 = if a < *m1 { a } else { *m1 };
            }
        }
        let m = min1
            .iter()
            .fold(f32::INFINITY, |a, &v| if v < a { v } else { a });
        let thr = m + 2.0 * bound;
        if !thr.is_finite() || min2.iter().any(|&v| v <= thr) {
            return self.nearest_exact(x);
        }
        let mut best = (usize::MAX, f32::INFINITY);
        for l in 0..LANES {
            if min1[l] <= thr {
                let j = blk1[l] as usize * LANES + l;
                let e = dist2(x, &self.rows[j * d..(j + 1) * d]);
                if e < best.1 || (e == best.1 && j < best.0) {
                    best = (j, e);
                }
            }
        }
        if best.0 == usize::MAX {
            return self.nearest_exact(x);
        }
        best
    }

    /// [`CentreBlocks::nearest`] by the exact distance of every centre.
    fn nearest_exact(&self, x: &[f32]) -> (usize, f32) {
        if self.d == 0 {
            return (0, f32::INFINITY);
        }
        // per lane: smallest distance so far and the first block reaching it
        let mut vmin = [f32::INFINITY; LANES];
        // block numbers as f32 (exact below 2^24) so the selects vectorise with the compares
        let mut vblk = [0.0f32; LANES];
        for (b, blk) in self.blocks.chunks_exact(self.d * LANES).enumerate() {
            let mut acc = [-0.0f32; LANES];
            for (col, &xt) in blk.chunks_exact(LANES).zip(x) {
                for (a, &c) in acc.iter_mut().zip(col) {
                    let df = xt - c;
                    *a += df * df;
                }
            }
            let b = b as f32;
            for ((m, mb), &a) in vmin.iter_mut().zip(vblk.iter_mut()).zip(&acc) {
                let lt = a < *m;
                *m = if lt { a } else { *m };
                *mb = if lt { b } else { *mb };
            }
        }
        // the first strict minimum over all centres: the smallest index among the lanes
        // whose minimum is the overall minimum
        let best_v = vmin
            .iter()
            .fold(f32::INFINITY, |a, &v| if v < a { v } else { a });
        if best_v.is_nan() || best_v == f32::INFINITY {
            return (0, f32::INFINITY);
        }
        let mut best = usize::MAX;
        for (l, (&m, &mb)) in vmin.iter().zip(&vblk).enumerate() {
            if m == best_v {
                best = best.min(mb as usize * LANES + l);
            }
        }
        (best, best_v)
    }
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
        let blocks = CentreBlocks::new(&centres, d);
        let new_assign: Vec<(usize, f32)> = (0..n)
            .into_par_iter()
            .map(|i| blocks.nearest(row(i)))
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
    fn blocked_nearest_equals_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // (k, d, offset): an offset far larger than the spread makes screening useless (every
        // centre within the rounding bound), so the exact fallback decides
        for (k, d, off) in [
            (1usize, 1usize, 0.0f32),
            (3, 2, 0.0),
            (16, 10, 0.0),
            (17, 10, 0.0),
            (90, 10, 0.0),
            (90, 8, 0.0),
            (40, 3, 0.0),
            (90, 10, 1000.0),
        ] {
            let mut centres: Vec<f32> =
                (0..k * d).map(|_| off + rng.gen_range(-2.0..2.0)).collect();
            // duplicated centres (in another lane and in the same lane of the next block): the
            // first of equal minima wins in both searches; and a near tie
            if k > 4 {
                let c0 = centres[..d].to_vec();
                centres[3 * d..4 * d].copy_from_slice(&c0);
            }
            if k > 17 {
                let c0 = centres[..d].to_vec();
                centres[16 * d..17 * d].copy_from_slice(&c0);
                let c1 = centres[d..2 * d].to_vec();
                centres[17 * d..18 * d].copy_from_slice(&c1);
                centres[17 * d] += 1e-6;
            }
            let blocks = CentreBlocks::new(&centres, d);
            for i in 0..500 {
                let x: Vec<f32> = match i % 7 {
                    0 => centres[..d].to_vec(),
                    1 if k > 1 => centres[d..2 * d].to_vec(),
                    // (nearly) equidistant from centres 0 and 1
                    2 if k > 1 => (0..d)
                        .map(|t| 0.5 * (centres[t] + centres[d + t]))
                        .collect(),
                    _ => (0..d).map(|_| off + rng.gen_range(-3.0..3.0)).collect(),
                };
                let want = nearest(&x, &centres, d);
                for got in [blocks.nearest(&x), blocks.nearest_exact(&x)] {
                    assert_eq!(want.0, got.0, "k {k} d {d}");
                    assert_eq!(want.1.to_bits(), got.1.to_bits(), "k {k} d {d}");
                }
            }
        }
    }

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
