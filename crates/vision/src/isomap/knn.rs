//! Exact k nearest neighbours of the training points: blocks laid out for vectorised distance
//! scans, and their lazily built cache.

use std::cmp::Ordering;

/// k nearest rows of `pts` (n x d) to `x`, excluding index `skip`, sorted by distance
/// (brute force; the reference for [`PointBlocks::knn`]).
#[cfg(test)]
pub(super) fn knn(
    pts: &[f64],
    d: usize,
    x: &[f64],
    k: usize,
    skip: Option<usize>,
) -> Vec<(f64, usize)> {
    let mut all: Vec<(f64, usize)> = pts
        .chunks_exact(d)
        .enumerate()
        .filter(|(j, _)| Some(*j) != skip)
        .map(|(j, p)| {
            (
                p.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum::<f64>(),
                j,
            )
        })
        .collect();
    let k = k.min(all.len());
    if k < all.len() {
        all.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(k);
    }
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    all.into_iter().map(|(d2, j)| (d2.sqrt(), j)).collect()
}

/// Training points per block of the vectorised distance scan.
pub(super) const PB: usize = 8;

/// Points re-laid out for vectorised distance scans: blocks of [`PB`] points, each block
/// dimension-major (`d x PB`, padding lanes zero), with every point's squared norm.
/// [`PointBlocks::knn`] returns exactly what a per-point scan summing the squared coordinate
/// differences in coordinate order returns (the brute-force `knn`).
#[derive(Debug, Clone)]
pub(super) struct PointBlocks {
    pub(super) n: usize,
    pub(super) d: usize,
    pub(super) blocks: Vec<f64>,
    /// Squared norm of every point.
    pub(super) norm2: Vec<f64>,
    /// Largest norm.
    pub(super) max_norm: f64,
}

impl PointBlocks {
    /// Blocks of the row-major `n x d` points `flat`.
    pub(super) fn new(flat: &[f64], d: usize) -> Self {
        let n = flat.len() / d.max(1);
        let mut blocks = vec![0.0; n.div_ceil(PB) * d * PB];
        let mut norm2 = Vec::with_capacity(n);
        for (j, p) in flat.chunks_exact(d.max(1)).enumerate() {
            let (b, l) = (j / PB, j % PB);
            for (t, &v) in p.iter().enumerate() {
                blocks[(b * d + t) * PB + l] = v;
            }
            norm2.push(p.iter().map(|v| v * v).sum::<f64>());
        }
        let max_norm = norm2.iter().fold(0.0f64, |a, &v| a.max(v)).sqrt();
        PointBlocks {
            n,
            d,
            blocks,
            norm2,
            max_norm,
        }
    }

    /// k nearest points to `x`, excluding index `skip`, sorted by (distance, index); returns
    /// (distance, index) pairs. `flat` is the row-major copy of the points.
    ///
    /// Screens all points with |x|^2 + |p|^2 - 2 x.p (one multiply-add per coordinate), then
    /// recomputes the exact squared distance, summed in coordinate order, of every point within
    /// a rounding-error bound of the k-th screened value and ranks those: the same set, order
    /// and distances as the brute-force scan.
    pub(super) fn knn(
        &self,
        flat: &[f64],
        x: &[f64],
        k: usize,
        skip: Option<usize>,
    ) -> Vec<(f64, usize)> {
        if k == 0 || self.d == 0 {
            return Vec::new();
        }
        let mut screened = [Vec::new()];
        self.screen([x], &mut screened);
        self.select(flat, x, &screened[0], k, skip)
    }

    /// [`PointBlocks::knn`] of two points at once (one sweep over the blocks serves both).
    pub(super) fn knn_pair(
        &self,
        flat: &[f64],
        xs: [&[f64]; 2],
        k: usize,
    ) -> [Vec<(f64, usize)>; 2] {
        if k == 0 || self.d == 0 {
            return [Vec::new(), Vec::new()];
        }
        let mut screened = [Vec::new(), Vec::new()];
        self.screen(xs, &mut screened);
        [
            self.select(flat, xs[0], &screened[0], k, None),
            self.select(flat, xs[1], &screened[1], k, None),
        ]
    }

    /// Screening values |x|^2 + |p|^2 - 2 x.p of every point (padding lanes +inf), for each
    /// of the `Q` queries. Requires `d > 0`.
    pub(super) fn screen<const Q: usize>(&self, xs: [&[f64]; Q], out: &mut [Vec<f64>; Q]) {
        let d = self.d;
        let len = self.blocks.len() / d;
        for o in out.iter_mut() {
            o.clear();
            o.resize(len, f64::INFINITY);
        }
        let xx: [f64; Q] = std::array::from_fn(|q| xs[q].iter().map(|v| v * v).sum());
        for (b, (blk, nrm)) in self
            .blocks
            .chunks_exact(d * PB)
            .zip(self.norm2.chunks(PB))
            .enumerate()
        {
            let dots: [[f64; PB]; Q] = if Q == 1 {
                // two accumulator sets (even and odd coordinates) for instruction-level
                // parallelism
                let x = xs[0];
                let mut a0 = [0.0f64; PB];
                let mut a1 = [0.0f64; PB];
                let cols = blk.chunks_exact(2 * PB);
                let last = cols.remainder();
                let xp = x.chunks_exact(2);
                let xlast = xp.remainder();
                for (c2, xt) in cols.zip(xp) {
                    let (c0, c1) = c2.split_at(PB);
                    for l in 0..PB {
                        a0[l] += c0[l] * xt[0];
                        a1[l] += c1[l] * xt[1];
                    }
                }
                if let Some(&xt) = xlast.first() {
                    for (a, &c) in a0.iter_mut().zip(last) {
                        *a += c * xt;
                    }
                }
                std::array::from_fn(|_| std::array::from_fn(|l| a0[l] + a1[l]))
            } else {
                let mut acc = [[0.0f64; PB]; Q];
                for (t, col) in blk.chunks_exact(PB).enumerate() {
                    for (aq, x) in acc.iter_mut().zip(&xs) {
                        let xt = x[t];
                        for (a, &c) in aq.iter_mut().zip(col) {
                            *a += c * xt;
                        }
                    }
                }
                acc
            };
            for q in 0..Q {
                for (l, &p2) in nrm.iter().enumerate() {
                    out[q][b * PB + l] = xx[q] + p2 - 2.0 * dots[q][l];
                }
            }
        }
    }

    /// The k nearest points to `x` from its screening values (see [`PointBlocks::knn`]).
    pub(super) fn select(
        &self,
        flat: &[f64],
        x: &[f64],
        screened: &[f64],
        k: usize,
        skip: Option<usize>,
    ) -> Vec<(f64, usize)> {
        let d = self.d;
        let valid = |j: usize| j < self.n && Some(j) != skip;
        let xx: f64 = x.iter().map(|v| v * v).sum();
        // every term of the screening and of the exact distance is at most (|x| + |p|)^2 in
        // magnitude; if that could overflow, rank by exact distances only
        let scale = (xx.sqrt() + self.max_norm).powi(2);
        if !(4.0 * scale).is_finite() {
            return self.knn_exact(x, k, skip);
        }
        // |screened - exact| <= c (d + 4) eps (|x| + |p|)^2 for a small c; take c = 8
        let bound = 8.0 * (d + 4) as f64 * f64::EPSILON * scale;
        // k-th smallest screened value among the valid points
        let mut top: Vec<f64> = Vec::with_capacity(k + 1);
        for (j, &v) in screened.iter().enumerate().take(self.n) {
            if !valid(j) || (top.len() == k && v >= top[k - 1]) {
                continue;
            }
            if top.len() == k {
                top.pop();
            }
            let pos = top.partition_point(|&e| e <= v);
            top.insert(pos, v);
        }
        let n_valid = (0..self.n).filter(|&j| valid(j)).count();
        let thr = if top.len() == k {
            top[k - 1] + 2.0 * bound
        } else {
            f64::INFINITY
        };
        let mut cand: Vec<(f64, usize)> = screened
            .iter()
            .enumerate()
            .take(self.n)
            .filter(|&(j, &v)| valid(j) && v <= thr)
            .map(|(j, _)| {
                let p = &flat[j * d..(j + 1) * d];
                (
                    p.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum::<f64>(),
                    j,
                )
            })
            .collect();
        if cand.len() < k.min(n_valid) {
            return self.knn_exact(x, k, skip);
        }
        cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cand.truncate(k);
        cand.iter_mut().for_each(|e| e.0 = e.0.sqrt());
        cand
    }

    /// [`PointBlocks::knn`] by exact distances of every point (the fallback when the screening
    /// bound is not finite).
    pub(super) fn knn_exact(&self, x: &[f64], k: usize, skip: Option<usize>) -> Vec<(f64, usize)> {
        // sorted by (squared distance, index); points come in index order, so a new point
        // goes after every kept one with an equal distance
        let mut best: Vec<(f64, usize)> = Vec::with_capacity(k + 1);
        if k == 0 || self.d == 0 {
            return best;
        }
        for (b, blk) in self.blocks.chunks_exact(self.d * PB).enumerate() {
            let mut acc = [-0.0f64; PB];
            for (col, &xt) in blk.chunks_exact(PB).zip(x) {
                for (a, &p) in acc.iter_mut().zip(col) {
                    let df = p - xt;
                    *a += df * df;
                }
            }
            for (l, &v) in acc.iter().enumerate() {
                let j = b * PB + l;
                if j >= self.n || Some(j) == skip {
                    continue;
                }
                if best.len() == k {
                    if best[k - 1].0.total_cmp(&v) != Ordering::Greater {
                        continue;
                    }
                    best.pop();
                }
                let pos = best.partition_point(|e| e.0.total_cmp(&v) != Ordering::Greater);
                best.insert(pos, (v, j));
            }
        }
        best.iter_mut().for_each(|e| e.0 = e.0.sqrt());
        best
    }
}

/// Lazily built [`PointBlocks`] of the training points: not serialised, and ignored by
/// equality (it is a pure function of the points).
#[derive(Clone, Default)]
pub(super) struct BlockCache(pub(super) std::sync::OnceLock<PointBlocks>);

impl std::fmt::Debug for BlockCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BlockCache")
    }
}

impl PartialEq for BlockCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}
