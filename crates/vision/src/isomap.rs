//! Isomap (Tenenbaum, de Silva, Langford 2000) with landmarks and out-of-sample embedding
//! (de Silva and Tenenbaum 2003, landmark MDS triangulation).
//!
//! Fit: exact k-NN graph (Euclidean, symmetrised); disconnected components are joined by their
//! shortest inter-component edges; geodesic distances by Dijkstra from every landmark in
//! parallel (all points are landmarks in full Isomap); classical MDS of the landmark geodesic
//! distances (top eigenvectors by subspace iteration, or a dense symmetric eigen solver for small
//! sizes); every training point, and later any new point, is placed by distance-based
//! triangulation against the landmarks. For a new point, its geodesic distance to a landmark is
//! the shortest path through one of its k nearest training points.
//!
//! Files: `isomap/knn.rs` the exact k-NN scans, `isomap/geodesic.rs` the graph and its
//! shortest paths; this one the parameters, the fit, MDS and the out-of-sample embedding.

use nalgebra::{DMatrix, SymmetricEigen};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, VisionError};

mod geodesic;
mod knn;

use geodesic::Graph;
use knn::{BlockCache, PointBlocks};

/// How many landmarks Isomap uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Landmarks {
    /// Full Isomap up to 1500 points, 300 landmarks above.
    Auto,
    /// Every point is a landmark (full Isomap).
    All,
    /// This many landmarks, drawn uniformly by the seed (at most the number of points).
    Count(usize),
}

/// Output dimension of the embedding.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Components {
    /// A fixed dimension.
    Fixed(usize),
    /// Smallest dimension (up to the cap) whose residual variance 1 - R^2 between geodesic and
    /// embedded landmark distances is below 0.05, or improves by less than 0.01 on the next.
    Auto {
        /// Largest dimension tried.
        max: usize,
    },
}

/// Isomap parameters (defaults: 10 neighbours, 2 components, automatic landmarks, seed 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IsomapParams {
    /// Neighbours per point in the k-NN graph.
    pub n_neighbors: usize,
    /// Output dimension.
    pub n_components: Components,
    /// Landmark policy.
    pub landmarks: Landmarks,
    /// Seed for landmark choice and the eigen solver's start.
    pub seed: u64,
}

impl Default for IsomapParams {
    fn default() -> Self {
        IsomapParams {
            n_neighbors: 10,
            n_components: Components::Fixed(2),
            landmarks: Landmarks::Auto,
            seed: 7,
        }
    }
}

impl IsomapParams {
    /// Checks the parameters, naming the first bad field.
    pub fn check(&self) -> Result<()> {
        if self.n_neighbors == 0 {
            return Err(VisionError::InvalidParam {
                field: "n_neighbors",
                value: "0".into(),
                rule: ">= 1",
            });
        }
        match self.n_components {
            Components::Fixed(0) | Components::Auto { max: 0 } => {
                return Err(VisionError::InvalidParam {
                    field: "n_components",
                    value: "0".into(),
                    rule: ">= 1",
                })
            }
            _ => {}
        }
        if let Landmarks::Count(m) = self.landmarks {
            if m < 3 {
                return Err(VisionError::InvalidParam {
                    field: "landmarks",
                    value: m.to_string(),
                    rule: ">= 3",
                });
            }
        }
        Ok(())
    }

    /// Fits Isomap to `points` (each a vector of the same length).
    ///
    /// ```
    /// use slipmap_vision::IsomapParams;
    /// // points on a quarter circle of radius 10: Isomap unrolls them onto a line
    /// let pts: Vec<Vec<f64>> = (0..60).map(|i| {
    ///     let a = i as f64 * std::f64::consts::FRAC_PI_2 / 59.0;
    ///     vec![10.0 * a.cos(), 10.0 * a.sin()]
    /// }).collect();
    /// let iso = IsomapParams { n_neighbors: 4, ..Default::default() }.fit(&pts).unwrap();
    /// let y = iso.embedding();
    /// let span = (y[0][0] - y[59][0]).abs();
    /// assert!((span - 10.0 * std::f64::consts::FRAC_PI_2).abs() < 0.2);
    /// let new = iso.transform(&[10.0 * 0.3f64.cos(), 10.0 * 0.3f64.sin()]).unwrap();
    /// assert_eq!(new.len(), 2);
    /// ```
    pub fn fit(&self, points: &[Vec<f64>]) -> Result<Isomap> {
        Isomap::fit(self, points)
    }
}

/// A fitted Isomap: training points, landmark geodesics and the triangulation map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Isomap {
    /// Parameters used.
    pub params: IsomapParams,
    /// Input dimension.
    pub dim_in: usize,
    /// Output dimension.
    pub dim_out: usize,
    /// Training points, row-major `n x dim_in`.
    points: Vec<f64>,
    /// Landmark indices into the training points.
    pub landmark_idx: Vec<usize>,
    /// Geodesic distances to the landmarks, point-major `n x n_landmarks`.
    geodesic: Vec<f64>,
    /// Triangulation map `dim_out x n_landmarks` (eigenvectors / sqrt(eigenvalue)).
    pinv: Vec<f64>,
    /// Mean over landmarks of squared landmark-landmark geodesic distance, per landmark.
    mean_sq: Vec<f64>,
    /// MDS eigenvalues kept.
    pub eigenvalues: Vec<f64>,
    /// Edges added to join disconnected k-NN components.
    pub bridges_added: usize,
    /// Embedding of the training points, row-major `n x dim_out`.
    embedding: Vec<f64>,
    /// Per-axis output shift and scale `(mean, std)` set by [`Isomap::standardize_output`]
    /// (empty: raw MDS coordinates).
    #[serde(default)]
    out_affine: Vec<(f64, f64)>,
    /// Training points laid out for the k-NN scan (built on first use).
    #[serde(skip)]
    blocks: BlockCache,
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Top `k` eigenpairs (largest algebraic) of a symmetric matrix, eigenvalues descending.
fn top_eigen(b: &DMatrix<f64>, k: usize, seed: u64) -> Result<(Vec<f64>, DMatrix<f64>)> {
    let m = b.nrows();
    if m <= 300 || k + 10 >= m {
        let e = SymmetricEigen::new(b.clone());
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
        let vals = order.iter().take(k).map(|&i| e.eigenvalues[i]).collect();
        let vecs = DMatrix::from_fn(m, k, |r, c| e.eigenvectors[(r, order[c])]);
        return Ok((vals, vecs));
    }
    // subspace iteration with Rayleigh-Ritz, block p = k + 10
    let p = k + 10;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut v = DMatrix::from_fn(m, p, |_, _| StandardNormal.sample(&mut rng));
    v = v.qr().q();
    let max_iters = 1000;
    let mut residual = f64::INFINITY;
    for _ in 0..max_iters {
        let w = b * &v;
        let h = v.transpose() * &w;
        let e = SymmetricEigen::new(h);
        let mut order: Vec<usize> = (0..p).collect();
        order.sort_by(|&i, &j| e.eigenvalues[j].total_cmp(&e.eigenvalues[i]));
        let rot = DMatrix::from_fn(p, p, |r, c| e.eigenvectors[(r, order[c])]);
        let ritz_v = &v * &rot;
        let ritz_w = &w * &rot;
        let vals: Vec<f64> = order.iter().map(|&i| e.eigenvalues[i]).collect();
        let scale = vals.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
        residual = (0..k)
            .map(|c| (ritz_w.column(c) - ritz_v.column(c) * vals[c]).norm() / scale)
            .fold(0.0, f64::max);
        if residual < 1e-9 {
            let vecs = ritz_v.columns(0, k).into_owned();
            return Ok((vals[..k].to_vec(), vecs));
        }
        v = ritz_w.qr().q();
    }
    Err(VisionError::NoConvergence {
        iters: max_iters,
        residual,
    })
}

impl Isomap {
    fn fit(params: &IsomapParams, points: &[Vec<f64>]) -> Result<Self> {
        params.check()?;
        let n = points.len();
        if n == 0 {
            return Err(VisionError::EmptyTraining {
                what: "no points for Isomap",
            });
        }
        let d = points[0].len();
        for (i, p) in points.iter().enumerate() {
            if p.len() != d {
                return Err(VisionError::DimMismatch {
                    expected: d,
                    got: p.len(),
                });
            }
            if p.iter().any(|v| !v.is_finite()) {
                return Err(VisionError::NonFinite { index: i });
            }
        }
        let k = params.n_neighbors;
        let max_out = match params.n_components {
            Components::Fixed(c) => c,
            Components::Auto { max } => max,
        };
        if n <= k || n <= max_out {
            return Err(VisionError::TooFewPoints {
                n_points: n,
                n_neighbors: k,
            });
        }
        let flat: Vec<f64> = points.iter().flatten().copied().collect();
        // k-NN graph
        let blocks = PointBlocks::new(&flat, d);
        let nbrs: Vec<Vec<(f64, usize)>> = (0..n)
            .into_par_iter()
            .map(|i| blocks.knn(&flat, &flat[i * d..(i + 1) * d], k, Some(i)))
            .collect();
        let mut g = Graph {
            adj: vec![Vec::with_capacity(2 * k); n],
        };
        for (i, nb) in nbrs.iter().enumerate() {
            for &(w, j) in nb {
                g.add_edge(i, j, w);
            }
        }
        // join components by their shortest inter-component edges
        let mut bridges = 0;
        loop {
            let (nc, comp) = g.components();
            if nc <= 1 {
                break;
            }
            let mut sizes = vec![0usize; nc];
            comp.iter().for_each(|&c| sizes[c] += 1);
            let small = (0..nc).min_by_key(|&c| (sizes[c], c)).unwrap_or(0);
            let members: Vec<usize> = (0..n).filter(|&i| comp[i] == small).collect();
            let best = members
                .par_iter()
                .map(|&i| {
                    let xi = &flat[i * d..(i + 1) * d];
                    (0..n)
                        .filter(|&j| comp[j] != small)
                        .map(|j| (dist(xi, &flat[j * d..(j + 1) * d]), i, j))
                        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)))
                })
                .flatten()
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
            match best {
                Some((w, i, j)) => {
                    g.add_edge(i, j, w);
                    bridges += 1;
                }
                None => break,
            }
        }
        // landmarks
        let m = match params.landmarks {
            Landmarks::All => n,
            Landmarks::Auto => {
                if n <= 1500 {
                    n
                } else {
                    300
                }
            }
            Landmarks::Count(c) => c.min(n),
        };
        let landmark_idx: Vec<usize> = if m == n {
            (0..n).collect()
        } else {
            let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
            let mut idx = rand::seq::index::sample(&mut rng, n, m).into_vec();
            idx.sort_unstable();
            idx
        };
        let geo_rows: Vec<Vec<f64>> = landmark_idx.par_iter().map(|&l| g.dijkstra(l)).collect();
        // point-major (n x m): out-of-sample reads whole rows of its neighbours, cache-friendly
        let mut geodesic = vec![0.0; n * m];
        for (a, r) in geo_rows.iter().enumerate() {
            for (j, v) in r.iter().enumerate() {
                geodesic[j * m + a] = *v;
            }
        }
        // classical MDS of landmark squared geodesics
        let sq = DMatrix::from_fn(m, m, |a, b| {
            let v = geo_rows[a][landmark_idx[b]];
            v * v
        });
        let row_mean: Vec<f64> = (0..m).map(|a| sq.row(a).sum() / m as f64).collect();
        let all_mean = row_mean.iter().sum::<f64>() / m as f64;
        let bmat = DMatrix::from_fn(m, m, |a, b| {
            -0.5 * (sq[(a, b)] - row_mean[a] - row_mean[b] + all_mean)
        });
        let (vals, vecs) = top_eigen(&bmat, max_out, params.seed)?;
        let positive = vals
            .iter()
            .take_while(|v| **v > 1e-9 * vals[0].abs().max(1e-300))
            .count();
        if positive < max_out {
            if let Components::Fixed(_) = params.n_components {
                return Err(VisionError::Degenerate {
                    positive,
                    wanted: max_out,
                });
            }
        }
        let usable = positive.min(max_out).max(1);
        let dim_out = match params.n_components {
            Components::Fixed(c) => c,
            Components::Auto { .. } => choose_dim(&sq, &vals, &vecs, usable),
        };
        let mut pinv = vec![0.0; dim_out * m];
        for c in 0..dim_out {
            let s = 1.0 / vals[c].sqrt();
            for a in 0..m {
                pinv[c * m + a] = vecs[(a, c)] * s;
            }
        }
        let mut iso = Isomap {
            params: params.clone(),
            dim_in: d,
            dim_out,
            points: flat,
            landmark_idx,
            geodesic,
            pinv,
            mean_sq: row_mean,
            eigenvalues: vals[..dim_out].to_vec(),
            bridges_added: bridges,
            embedding: Vec::new(),
            out_affine: Vec::new(),
            blocks: BlockCache(blocks.into()),
        };
        let emb: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|j| iso.triangulate(&iso.geodesic[j * m..(j + 1) * m]))
            .collect();
        iso.embedding = emb.into_iter().flatten().collect();
        Ok(iso)
    }

    /// Number of training points.
    pub fn n_points(&self) -> usize {
        self.points.len() / self.dim_in.max(1)
    }

    /// Embedding of the training points (one `dim_out` vector per point, input order).
    pub fn embedding(&self) -> Vec<Vec<f64>> {
        self.embedding
            .chunks_exact(self.dim_out)
            .map(<[f64]>::to_vec)
            .collect()
    }

    fn triangulate(&self, dist_to_landmarks: &[f64]) -> Vec<f64> {
        let m = self.landmark_idx.len();
        let dl = &dist_to_landmarks[..m];
        let ms = &self.mean_sq[..m];
        // y_c = -0.5 sum_a pinv[c, a] (dl_a^2 - mean_sq_a), summed in landmark order; two
        // components per sweep so their (sequential) sums overlap
        let mut sums = vec![-0.0f64; self.dim_out];
        let mut c = 0;
        while c < self.dim_out {
            let p0 = &self.pinv[c * m..(c + 1) * m];
            if c + 1 < self.dim_out {
                let p1 = &self.pinv[(c + 1) * m..(c + 2) * m];
                let (mut s0, mut s1) = (-0.0f64, -0.0f64);
                for a in 0..m {
                    let q = dl[a] * dl[a] - ms[a];
                    s0 += p0[a] * q;
                    s1 += p1[a] * q;
                }
                sums[c] = s0;
                sums[c + 1] = s1;
                c += 2;
            } else {
                sums[c] = (0..m).map(|a| p0[a] * (dl[a] * dl[a] - ms[a])).sum::<f64>();
                c += 1;
            }
        }
        sums.iter()
            .enumerate()
            .map(|(c, &s)| {
                let y = -0.5 * s;
                match self.out_affine.get(c) {
                    Some(&(mean, std)) => (y - mean) / std,
                    None => y,
                }
            })
            .collect()
    }

    /// Standardises every output axis to zero mean and unit variance over the training
    /// embedding; [`Isomap::transform`] applies the same shift and scale out of sample.
    /// MDS axes are uncorrelated, so this whitens the training embedding. Idempotent.
    pub fn standardize_output(&mut self) {
        if !self.out_affine.is_empty() {
            return;
        }
        let d = self.dim_out;
        let n = (self.embedding.len() / d.max(1)).max(1) as f64;
        let affine: Vec<(f64, f64)> = (0..d)
            .map(|c| {
                let col = self.embedding.iter().skip(c).step_by(d);
                let mean = col.clone().sum::<f64>() / n;
                let var = col.map(|v| (v - mean).powi(2)).sum::<f64>() / n;
                (mean, var.sqrt().max(1e-12))
            })
            .collect();
        for row in self.embedding.chunks_exact_mut(d.max(1)) {
            for (v, &(mean, std)) in row.iter_mut().zip(&affine) {
                *v = (*v - mean) / std;
            }
        }
        self.out_affine = affine;
    }

    fn check_point(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.dim_in {
            return Err(VisionError::DimMismatch {
                expected: self.dim_in,
                got: x.len(),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(VisionError::NonFinite { index: 0 });
        }
        Ok(())
    }

    fn point_blocks(&self) -> &PointBlocks {
        self.blocks
            .0
            .get_or_init(|| PointBlocks::new(&self.points, self.dim_in))
    }

    /// Embedding of a new point from its nearest training points (distance, index).
    fn embed_from_neighbours(&self, nb: &[(f64, usize)]) -> Vec<f64> {
        let m = self.landmark_idx.len();
        let mut dl = vec![f64::INFINITY; m];
        for &(e, j) in nb {
            let row = &self.geodesic[j * m..(j + 1) * m];
            // = d.min(e + g): d starts at +inf and never becomes NaN
            dl.iter_mut().zip(row).for_each(|(d, g)| {
                let v = e + g;
                *d = if v < *d { v } else { *d };
            });
        }
        self.triangulate(&dl)
    }

    /// Embeds a new point without refitting (landmark triangulation through its k nearest
    /// training points).
    pub fn transform(&self, x: &[f64]) -> Result<Vec<f64>> {
        self.check_point(x)?;
        let nb = self
            .point_blocks()
            .knn(&self.points, x, self.params.n_neighbors, None);
        Ok(self.embed_from_neighbours(&nb))
    }

    /// Embeds many new points in parallel (the same result as [`Isomap::transform`] of each;
    /// the first bad point's error).
    pub fn transform_batch(&self, xs: &[Vec<f64>]) -> Result<Vec<Vec<f64>>> {
        for x in xs {
            self.check_point(x)?;
        }
        let blocks = self.point_blocks();
        let k = self.params.n_neighbors;
        let out: Vec<Vec<Vec<f64>>> = xs
            .par_chunks(2)
            .map(|pair| match pair {
                [a, b] => blocks
                    .knn_pair(&self.points, [a, b], k)
                    .iter()
                    .map(|nb| self.embed_from_neighbours(nb))
                    .collect(),
                _ => pair
                    .iter()
                    .map(|x| self.embed_from_neighbours(&blocks.knn(&self.points, x, k, None)))
                    .collect(),
            })
            .collect();
        Ok(out.into_iter().flatten().collect())
    }
}

/// Residual-variance choice of the dimension (Tenenbaum et al.): 1 - R^2 between landmark
/// geodesic distances and embedded distances.
fn choose_dim(sq: &DMatrix<f64>, vals: &[f64], vecs: &DMatrix<f64>, max: usize) -> usize {
    let m = sq.nrows();
    let mut prev = f64::INFINITY;
    for dim in 1..=max {
        let (mut sx, mut sy, mut sxx, mut syy, mut sxy, mut cnt) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for a in 0..m {
            for b in (a + 1)..m {
                let gd = sq[(a, b)].sqrt();
                let ed = (0..dim)
                    .map(|c| (vecs[(a, c)] - vecs[(b, c)]).powi(2) * vals[c])
                    .sum::<f64>()
                    .sqrt();
                sx += gd;
                sy += ed;
                sxx += gd * gd;
                syy += ed * ed;
                sxy += gd * ed;
                cnt += 1.0;
            }
        }
        let cov = sxy / cnt - sx * sy / (cnt * cnt);
        let r2 = cov * cov
            / ((sxx / cnt - (sx / cnt).powi(2)) * (syy / cnt - (sy / cnt).powi(2))).max(1e-300);
        let resid = 1.0 - r2;
        if resid < 0.05 || prev - resid < 0.01 {
            return if prev - resid < 0.01 && dim > 1 {
                dim - 1
            } else {
                dim
            };
        }
        prev = resid;
    }
    max
}

#[cfg(test)]
mod tests {
    use super::knn::knn;
    use super::*;
    use rand::Rng;

    /// Swiss roll as in shared/ref/bench_ref.py (3-D, no embedding): returns points and arc length.
    pub(crate) fn swiss_roll(n: usize, seed: u64, noise: f64) -> (Vec<Vec<f64>>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pts = Vec::new();
        let mut arc = Vec::new();
        for _ in 0..n {
            let t = 1.5 * std::f64::consts::PI * (1.0 + 2.0 * rng.gen::<f64>());
            let h = 21.0 * rng.gen::<f64>();
            let nz = |r: &mut ChaCha8Rng| {
                let v: f64 = StandardNormal.sample(r);
                noise * v
            };
            pts.push(vec![
                t * t.cos() + nz(&mut rng),
                h + nz(&mut rng),
                t * t.sin() + nz(&mut rng),
            ]);
            // arc length of the spiral r = t: 0.5 (t sqrt(1+t^2) + asinh t)
            arc.push(0.5 * (t * (1.0 + t * t).sqrt() + t.asinh()));
        }
        (pts, arc)
    }

    fn ranks(v: &[f64]) -> Vec<f64> {
        let mut idx: Vec<usize> = (0..v.len()).collect();
        idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
        let mut r = vec![0.0; v.len()];
        for (k, &i) in idx.iter().enumerate() {
            r[i] = k as f64;
        }
        r
    }

    pub(crate) fn spearman(a: &[f64], b: &[f64]) -> f64 {
        let (ra, rb) = (ranks(a), ranks(b));
        let n = a.len() as f64;
        let ma = ra.iter().sum::<f64>() / n;
        let mb = rb.iter().sum::<f64>() / n;
        let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = rb.iter().map(|x| (x - mb).powi(2)).sum();
        cov / (va * vb).sqrt()
    }

    /// Best |Spearman| of ground truth against any single embedding axis.
    fn best_axis_rank(emb: &[Vec<f64>], truth: &[f64]) -> f64 {
        (0..emb[0].len())
            .map(|c| {
                let col: Vec<f64> = emb.iter().map(|e| e[c]).collect();
                spearman(&col, truth).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn swiss_roll_is_unrolled() {
        let (pts, arc) = swiss_roll(800, 1, 0.0);
        let iso = IsomapParams::default().fit(&pts).unwrap();
        assert_eq!(iso.landmark_idx.len(), 800);
        let emb = iso.embedding();
        let rho = best_axis_rank(&emb, &arc);
        assert!(rho > 0.99, "Spearman {rho}");
    }

    /// Least-squares affine map from `a` to `b` (2-D rows), applied to `x`.
    fn affine_fit(a: &[Vec<f64>], b: &[Vec<f64>]) -> impl Fn(&[f64]) -> Vec<f64> {
        let n = a.len();
        let x = DMatrix::from_fn(n, 3, |i, j| if j < 2 { a[i][j] } else { 1.0 });
        let y = DMatrix::from_fn(n, 2, |i, j| b[i][j]);
        let xt = x.transpose();
        let coef = (&xt * &x).try_inverse().unwrap() * xt * y;
        move |p: &[f64]| {
            (0..2)
                .map(|c| p[0] * coef[(0, c)] + p[1] * coef[(1, c)] + coef[(2, c)])
                .collect()
        }
    }

    fn spread(e: &[Vec<f64>]) -> f64 {
        let n = e.len() as f64;
        let m0 = e.iter().map(|v| v[0]).sum::<f64>() / n;
        let m1 = e.iter().map(|v| v[1]).sum::<f64>() / n;
        (e.iter()
            .map(|v| (v[0] - m0).powi(2) + (v[1] - m1).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    }

    #[test]
    fn standardized_output_is_unit_variance_and_consistent_out_of_sample() {
        let (pts, _) = swiss_roll(400, 3, 0.0);
        let (train, test) = pts.split_at(350);
        let params = IsomapParams {
            n_neighbors: 8,
            ..Default::default()
        };
        let raw = params.fit(train).unwrap();
        let mut std_iso = raw.clone();
        std_iso.standardize_output();
        let before = std_iso.clone();
        std_iso.standardize_output(); // idempotent
        assert_eq!(before, std_iso);
        let (er, es) = (raw.embedding(), std_iso.embedding());
        let n = es.len() as f64;
        let mut affine = Vec::new();
        for c in 0..2 {
            let m = es.iter().map(|e| e[c]).sum::<f64>() / n;
            let v = es.iter().map(|e| (e[c] - m).powi(2)).sum::<f64>() / n;
            assert!(
                m.abs() < 1e-9 && (v - 1.0).abs() < 1e-9,
                "axis {c}: {m} {v}"
            );
            let mr = er.iter().map(|e| e[c]).sum::<f64>() / n;
            let sr = (er.iter().map(|e| (e[c] - mr).powi(2)).sum::<f64>() / n).sqrt();
            assert!(sr > 1.0, "raw axis {c} spread {sr}");
            affine.push((mr, sr));
        }
        // new points get exactly the training shift and scale
        for x in test {
            let (yr, ys) = (raw.transform(x).unwrap(), std_iso.transform(x).unwrap());
            for c in 0..2 {
                let want = (yr[c] - affine[c].0) / affine[c].1;
                assert!((ys[c] - want).abs() < 1e-9, "{ys:?} vs {yr:?}");
            }
        }
        // and survive serialisation (JSON floats round-trip to the last bit or so)
        let back: Isomap = serde_json::from_str(&serde_json::to_string(&std_iso).unwrap()).unwrap();
        let (a, b) = (
            back.transform(&test[0]).unwrap(),
            std_iso.transform(&test[0]).unwrap(),
        );
        assert!(
            a.iter().zip(&b).all(|(u, v)| (u - v).abs() < 1e-9),
            "{a:?} vs {b:?}"
        );
    }

    #[test]
    fn out_of_sample_matches_full_fit() {
        // 1000 points with k = 8: dense enough that no k-NN edge short-circuits two layers
        // (checked against sklearn Isomap on the same law: second eigenvalue ~ n * var(height))
        let (pts, _) = swiss_roll(1000, 2, 0.0);
        let params = IsomapParams {
            n_neighbors: 8,
            ..Default::default()
        };
        let (train, test) = pts.split_at(900);
        let full = params.fit(&pts).unwrap().embedding();
        let iso = params.fit(train).unwrap();
        let emb_tr = iso.embedding();
        let map = affine_fit(&emb_tr, &full[..900]);
        let s = spread(&full);
        let mut worst = 0.0f64;
        let mut mean = 0.0;
        for (i, x) in test.iter().enumerate() {
            let y = map(&iso.transform(x).unwrap());
            let f = &full[900 + i];
            let e = ((y[0] - f[0]).powi(2) + (y[1] - f[1]).powi(2)).sqrt() / s;
            worst = worst.max(e);
            mean += e / test.len() as f64;
        }
        // the two fits themselves differ slightly (different graphs): the training points'
        // residual after the same affine alignment is the yardstick for "small"
        let tr_res = emb_tr
            .iter()
            .zip(&full[..900])
            .map(|(a, b)| {
                let y = map(a);
                ((y[0] - b[0]).powi(2) + (y[1] - b[1]).powi(2)).sqrt() / s
            })
            .sum::<f64>()
            / 900.0;
        eprintln!(
            "out-of-sample mean {mean:.4} worst {worst:.4}, train residual {tr_res:.4} (x spread)"
        );
        assert!(mean < 0.04, "mean relative error {mean}");
        assert!(
            mean < 1.5 * tr_res + 0.005,
            "mean {mean} vs train residual {tr_res}"
        );
        assert!(worst < 0.12, "worst relative error {worst}");
        // a training point transformed as new lands on its own embedding
        let y = iso.transform(&train[5]).unwrap();
        assert!((y[0] - emb_tr[5][0]).abs() < 1e-6 * s && (y[1] - emb_tr[5][1]).abs() < 1e-6 * s);
    }

    #[test]
    fn landmark_isomap_agrees_with_full() {
        let (pts, arc) = swiss_roll(1200, 3, 0.0);
        let full = IsomapParams {
            landmarks: Landmarks::All,
            ..Default::default()
        }
        .fit(&pts)
        .unwrap();
        let lm = IsomapParams {
            landmarks: Landmarks::Count(150),
            ..Default::default()
        }
        .fit(&pts)
        .unwrap();
        assert_eq!(lm.landmark_idx.len(), 150);
        let (ef, el) = (full.embedding(), lm.embedding());
        let map = affine_fit(&el, &ef);
        let s = spread(&ef);
        let mean = el
            .iter()
            .zip(&ef)
            .map(|(a, b)| {
                let y = map(a);
                ((y[0] - b[0]).powi(2) + (y[1] - b[1]).powi(2)).sqrt()
            })
            .sum::<f64>()
            / ef.len() as f64
            / s;
        assert!(mean < 0.03, "landmark vs full mean relative error {mean}");
        assert!(best_axis_rank(&el, &arc) > 0.99);
        // large N goes landmark automatically
        let (big, _) = swiss_roll(1600, 4, 0.0);
        let auto = IsomapParams::default().fit(&big).unwrap();
        assert_eq!(auto.landmark_idx.len(), 300);
    }

    #[test]
    fn blocked_knn_equals_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for (n, d, k) in [
            (1usize, 3usize, 1usize),
            (7, 2, 3),
            (8, 5, 8),
            (9, 5, 20),
            (61, 90, 10),
            (200, 7, 15),
        ] {
            // coarse values so that exact distance ties occur
            let mut flat: Vec<f64> = (0..n * d)
                .map(|_| f64::from(rng.gen_range(-3i32..3)))
                .collect();
            if n > 4 {
                let p0 = flat[..d].to_vec();
                flat[2 * d..3 * d].copy_from_slice(&p0);
            }
            // the same points far from the origin with tiny spreads (screening cannot separate
            // them: the exact pass decides) and huge (the screen overflows: exact fallback)
            let shifted: Vec<f64> = flat.iter().map(|v| 1.0e3 + 1.0e-9 * v).collect();
            let huge: Vec<f64> = flat.iter().map(|v| 1.0e160 * v).collect();
            check_knn(&shifted, d, k, &mut rng, 1.0e3, 1.0e-9);
            check_knn(&huge, d, k, &mut rng, 0.0, 1.0e160);
            check_knn(&flat, d, k, &mut rng, 0.0, 1.0);
        }
    }

    /// Blocked k-NN (screened and exact) equals brute force on `flat`, for points of it (left
    /// out) and for random queries `base + scale * U(-3, 3)`.
    fn check_knn(flat: &[f64], d: usize, k: usize, rng: &mut ChaCha8Rng, base: f64, scale: f64) {
        let n = flat.len() / d;
        let blocks = PointBlocks::new(flat, d);
        for i in 0..40 {
            let (x, skip): (Vec<f64>, Option<usize>) = if i % 3 == 0 && n > 0 {
                let j = i % n;
                (flat[j * d..(j + 1) * d].to_vec(), Some(j))
            } else {
                (
                    (0..d)
                        .map(|_| base + scale * rng.gen_range(-3.0..3.0))
                        .collect(),
                    None,
                )
            };
            let want = knn(flat, d, &x, k, skip);
            let mut gots = vec![blocks.knn(flat, &x, k, skip), blocks.knn_exact(&x, k, skip)];
            if skip.is_none() {
                // the paired sweep: both queries as if alone
                let [p0, p1] = blocks.knn_pair(flat, [&flat[..d], &x], k);
                assert_eq!(p0, knn(flat, d, &flat[..d], k, None));
                gots.push(p1);
            }
            for got in gots {
                assert_eq!(want.len(), got.len(), "n {n} d {d} k {k}");
                for (w, g) in want.iter().zip(&got) {
                    assert_eq!(w.1, g.1, "n {n} d {d} k {k}");
                    assert_eq!(w.0.to_bits(), g.0.to_bits(), "n {n} d {d} k {k}");
                }
            }
        }
    }

    #[test]
    fn disconnected_graph_is_joined() {
        // two far clusters on a line: k=3 graph has two components
        let mut pts: Vec<Vec<f64>> = (0..20).map(|i| vec![i as f64, 0.0]).collect();
        pts.extend((0..20).map(|i| vec![100.0 + i as f64, 0.0]));
        let iso = IsomapParams {
            n_neighbors: 3,
            n_components: Components::Fixed(1),
            ..Default::default()
        }
        .fit(&pts)
        .unwrap();
        assert_eq!(iso.bridges_added, 1);
        let e = iso.embedding();
        // order along the line is preserved, and the gap is the bridge length 81
        assert!(((e[39][0] - e[0][0]).abs() - 119.0).abs() < 1e-6);
    }

    #[test]
    fn auto_dimension_picks_two_for_a_plane() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let pts: Vec<Vec<f64>> = (0..300)
            .map(|_| vec![rng.gen_range(0.0..10.0), rng.gen_range(0.0..10.0), 0.0])
            .collect();
        let iso = IsomapParams {
            n_components: Components::Auto { max: 5 },
            ..Default::default()
        }
        .fit(&pts)
        .unwrap();
        assert_eq!(iso.dim_out, 2);
    }

    #[test]
    fn bad_input_is_rejected() {
        let p = IsomapParams {
            n_neighbors: 0,
            ..Default::default()
        };
        assert!(matches!(
            p.check(),
            Err(VisionError::InvalidParam {
                field: "n_neighbors",
                ..
            })
        ));
        let p = IsomapParams {
            n_components: Components::Fixed(0),
            ..Default::default()
        };
        assert!(matches!(
            p.check(),
            Err(VisionError::InvalidParam {
                field: "n_components",
                ..
            })
        ));
        let p = IsomapParams {
            landmarks: Landmarks::Count(1),
            ..Default::default()
        };
        assert!(p.check().is_err());
        let few: Vec<Vec<f64>> = (0..5).map(|i| vec![i as f64]).collect();
        assert!(matches!(
            IsomapParams::default().fit(&few),
            Err(VisionError::TooFewPoints { .. })
        ));
        let mut pts: Vec<Vec<f64>> = (0..30).map(|i| vec![i as f64, 1.0]).collect();
        pts[3][1] = f64::NAN;
        assert!(matches!(
            IsomapParams::default().fit(&pts),
            Err(VisionError::NonFinite { index: 3 })
        ));
        pts[3] = vec![1.0];
        assert!(matches!(
            IsomapParams::default().fit(&pts),
            Err(VisionError::DimMismatch { .. })
        ));
        assert!(IsomapParams::default().fit(&[]).is_err());
        let ok: Vec<Vec<f64>> = (0..30).map(|i| vec![i as f64, (i * i) as f64]).collect();
        let iso = IsomapParams::default().fit(&ok).unwrap();
        assert!(iso.transform(&[1.0]).is_err());
        assert!(iso.transform(&[1.0, f64::INFINITY]).is_err());
    }
}
