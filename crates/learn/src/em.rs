//! The EM of paper Fig. 4 and its two baselines (Table I), with the robustness the paper asks
//! for: k-means++ restarts (parallel, deterministic by seed), covariance and variance floors,
//! optional uniform outlier component, BIC choice of K, warm start. The joint (automatic) EM's
//! odd restarts start from k-means on the features plus each sample's slip residual at its
//! slope, so partitions that only the slip separates are among the starts; the best joint
//! log-likelihood still decides. With `sub_components > 1` the automatic scenario also searches
//! for its classes with appearance sub-mixtures (see `em/submix.rs`) and keeps the fit of lowest
//! BIC; the saved model is always one Gaussian and one slip curve per class.
//!
//! Per iteration one fused pass over the samples evaluates the E-step of the current model
//! (log domain, log-sum-exp) and accumulates the sufficient statistics of the M-step
//! (weighted sums of x, x x^T, G G^T, G z, z^2 per class), so an iteration costs one read of
//! the data (struct of arrays, precomputed design columns). The pass is split into FIXED chunks
//! of [`CHUNK`] samples processed by rayon and reduced in chunk order, so results do not depend
//! on the number of threads. Within a chunk the soft passes work on blocks of 64 samples: class
//! log-likelihoods, log-sum-exp (a branch-free exp accurate to a few ulp) and the monomial columns
//! are computed column-wise, and the weighted sums run as small register-tiled products into
//! fixed-width lane accumulators, so LLVM vectorises them without fast-math and the summation
//! order is fixed. Memory: O(N d + N p) for the data, O(N/CHUNK) for partial sums.
//!
//! M-step (matching shared/ref/em_ref.py): `N_j = sum_i L_ij + 1e-10`, `pi_j = N_j / N`,
//! weighted mean and covariance `+ cov_reg I`; `theta_j = (G^T W_j G + lambda_j I)^-1 G^T W_j z`
//! with `lambda_j = ridge * max(N_j, 1)` (or Lawson-Hanson NNLS on the same normal equations);
//! `sigma_j^2 = max(sum_i L_ij r_ij^2 / N_j, var_floor)`. With `curve_pool_samples = tau > 0`
//! the curves are partially pooled: `theta_j = (S_j + lambda_j I + tau S)^-1 (b_j + tau S theta)`
//! with `S` the mean per-sample Gram of all classes and `theta` their pooled fit, as if each
//! class also had `tau` samples on the pooled curve, spread over the pooled slopes; the constant
//! is projected out of `S` (`S - S e e^T S / e^T S e`), so a class keeps its own level and
//! borrows the shape. With the outlier component each
//! class's slip likelihood is `(1 - eps) N(z; G theta_j, sigma_j^2) + eps / (z_max - z_min)`,
//! and the slip statistics are weighted by the posterior inlier probability.

// Index loops mirror the matrix formulas of the numeric kernels.
#![allow(clippy::needless_range_loop)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::basis::Basis;
use crate::dataset::SlipDataset;
use crate::error::{LearnError, Result};
use crate::linalg::{cholesky_in_place, cholesky_solve, lower_inverse};
use crate::model::{OutlierModel, SlipModel, SlipTrend, TerrainClass, TrainingSummary};
use crate::nnls::nnls_gram;
use crate::params::{
    ClassCount, ClassSelection, Scenario, SlipEmParams, MAX_CLASSES, MAX_FEATURES,
};

mod cv;
mod pool;
mod submix;

/// Samples per chunk of a parallel pass (fixed, so sums do not depend on the thread count).
pub const CHUNK: usize = 2048;
const WEIGHT_EPS: f64 = 1e-10;
const LOG_2PI: f64 = 1.837_877_066_409_345_3;
const OUTLIER_MIN: f64 = 1e-6;
const OUTLIER_MAX: f64 = 0.5;

/// Samples prepared for EM: centred features, design rows, slips (struct of arrays).
pub(crate) struct Prepared {
    n: usize,
    d: usize,
    p: usize,
    x: Vec<f64>,
    shift: Vec<f64>,
    g: Vec<f64>,
    z: Vec<f64>,
    /// Feature columns: feature `a` of sample `i` at `xc[a * n + i]`.
    xc: Vec<f64>,
    /// Design columns: coefficient `a` of sample `i` at `gc[a * n + i]`.
    gc: Vec<f64>,
    log_uniform: f64,
    slip_min_pct: f64,
    slip_max_pct: f64,
}

impl Prepared {
    pub(crate) fn new(ds: &SlipDataset, basis: &Basis) -> Result<Self> {
        let n = ds.len();
        let d = ds.n_features();
        if n == 0 {
            return Err(LearnError::EmptyDataset);
        }
        if d == 0 || d > MAX_FEATURES {
            return Err(LearnError::Shape {
                what: format!("{d} features per sample; supported 1..={MAX_FEATURES}"),
            });
        }
        let p = basis.n_coefs();
        let mut shift = vec![0.0; d];
        for row in ds.features().chunks_exact(d) {
            for (s, v) in shift.iter_mut().zip(row) {
                *s += v;
            }
        }
        shift.iter_mut().for_each(|s| *s /= n as f64);
        let x: Vec<f64> = ds
            .features()
            .chunks_exact(d)
            .flat_map(|r| r.iter().zip(&shift).map(|(v, s)| v - s))
            .collect();
        let mut g = vec![0.0; n * p];
        for (row, y) in g.chunks_exact_mut(p).zip(ds.slope_deg()) {
            basis.row(*y, row);
        }
        let z = ds.slip_pct().to_vec();
        let mut xc = vec![0.0; n * d];
        for (i, row) in x.chunks_exact(d).enumerate() {
            for (a, v) in row.iter().enumerate() {
                xc[a * n + i] = *v;
            }
        }
        let mut gc = vec![0.0; n * p];
        for (i, row) in g.chunks_exact(p).enumerate() {
            for (a, v) in row.iter().enumerate() {
                gc[a * n + i] = *v;
            }
        }
        let lo = z.iter().fold(f64::INFINITY, |a, b| a.min(*b));
        let hi = z.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b));
        let (lo, hi) = if hi - lo < 1.0 {
            (lo - 0.5, lo + 0.5)
        } else {
            (lo, hi)
        };
        Ok(Prepared {
            n,
            d,
            p,
            x,
            shift,
            g,
            z,
            xc,
            gc,
            log_uniform: -(hi - lo).ln(),
            slip_min_pct: lo,
            slip_max_pct: hi,
        })
    }

    fn n_chunks(&self) -> usize {
        self.n.div_ceil(CHUNK)
    }
}

/// Model parameters in the centred feature frame (dynamic sizes).
#[derive(Clone, Debug)]
pub(crate) struct Params {
    k: usize,
    prior: Vec<f64>,
    mean: Vec<f64>,
    cov: Vec<f64>,
    theta: Vec<f64>,
    s2: Vec<f64>,
    outlier: Option<f64>,
}

/// Which E-step a pass runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Pass {
    /// Joint vision + slip responsibilities (automatic supervision).
    Joint,
    /// Vision-only responsibilities (unsupervised GMM).
    Vision,
    /// Responsibilities fixed to the given hard labels; slip statistics accumulated.
    /// `with_model`: use the current model for outlier weights and the log-likelihood.
    Fixed { with_model: bool },
}

/// Offsets into one chunk's flat statistics block.
#[derive(Clone, Copy, Debug)]
struct Layout {
    d: usize,
    p: usize,
    k: usize,
}

impl Layout {
    fn class_len(&self) -> usize {
        3 + self.d + self.d * self.d + self.p * self.p + self.p
    }
    fn len(&self) -> usize {
        2 + self.k * self.class_len()
    }
    fn class(&self, j: usize) -> usize {
        2 + j * self.class_len()
    }
}

/// Reduced statistics of one pass.
struct Stats {
    lay: Layout,
    v: Vec<f64>,
}

impl Stats {
    fn ll(&self) -> f64 {
        self.v[0]
    }
    fn out_sum(&self) -> f64 {
        self.v[1]
    }
    /// (sw, swq, sx, sxx, sgg, sgz, szz) of class j.
    #[allow(clippy::type_complexity)]
    fn class(&self, j: usize) -> (f64, f64, &[f64], &[f64], &[f64], &[f64], f64) {
        let (d, p) = (self.lay.d, self.lay.p);
        let o = self.lay.class(j);
        let b = &self.v[o..o + self.lay.class_len()];
        let sx = &b[2..2 + d];
        let sxx = &b[2 + d..2 + d + d * d];
        let sgg = &b[2 + d + d * d..2 + d + d * d + p * p];
        let sgz = &b[2 + d + d * d + p * p..2 + d + d * d + p * p + p];
        (b[0], b[1], sx, sxx, sgg, sgz, b[2 + d + d * d + p * p + p])
    }
}

#[derive(Clone, Copy)]
struct KClass<const D: usize, const P: usize> {
    log_norm: f64,
    linv: [[f64; D]; D],
    mu: [f64; D],
    theta: [f64; P],
    slip_norm: f64,
    half_inv_s2: f64,
}

impl<const D: usize, const P: usize> KClass<D, P> {
    const ZERO: Self = KClass {
        log_norm: 0.0,
        linv: [[0.0; D]; D],
        mu: [0.0; D],
        theta: [0.0; P],
        slip_norm: 0.0,
        half_inv_s2: 0.0,
    };
}

const MV_MAX: usize = 1 + MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2;
const MS_MAX: usize =
    2 + crate::basis::MAX_COEFS + crate::basis::MAX_COEFS * (crate::basis::MAX_COEFS + 1) / 2;

/// Per-sample monomials whose weighted sums are the M-step's sufficient statistics:
/// vision `[1, x_a, x_a x_b (a <= b)]`, slip `[1, z^2, g_a z, g_a g_b (a <= b)]`.
/// Accumulating `w * h` over a fixed-length contiguous array vectorises.
#[inline(always)]
fn monomials<const D: usize, const P: usize>(
    x: &[f64; D],
    g: &[f64; P],
    z: f64,
    hv: &mut [f64; MV_MAX],
    hs: &mut [f64; MS_MAX],
    slip: bool,
) {
    hv[0] = 1.0;
    let mut o = 1;
    for a in 0..D {
        hv[o] = x[a];
        o += 1;
    }
    for a in 0..D {
        for b in a..D {
            hv[o] = x[a] * x[b];
            o += 1;
        }
    }
    if slip {
        hs[0] = 1.0;
        hs[1] = z * z;
        let mut o = 2;
        for a in 0..P {
            hs[o] = g[a] * z;
            o += 1;
        }
        for a in 0..P {
            for b in a..P {
                hs[o] = g[a] * g[b];
                o += 1;
            }
        }
    }
}

#[inline(always)]
fn axpy_v<const D: usize>(acc: &mut [f64; MV_MAX], w: f64, h: &[f64; MV_MAX]) {
    let m = 1 + D + D * (D + 1) / 2;
    for (a, v) in acc[..m].iter_mut().zip(&h[..m]) {
        *a += w * v;
    }
}

#[inline(always)]
fn axpy_s<const P: usize>(acc: &mut [f64; MS_MAX], w: f64, h: &[f64; MS_MAX]) {
    let m = 2 + P + P * (P + 1) / 2;
    for (a, v) in acc[..m].iter_mut().zip(&h[..m]) {
        *a += w * v;
    }
}

/// Writes one class's accumulated monomials in the flat [`Stats`] layout.
fn write_class<const D: usize, const P: usize>(
    av: &[f64; MV_MAX],
    as_: &[f64; MS_MAX],
    out: &mut [f64],
) {
    out[0] = av[0];
    out[1] = as_[0];
    let mut o = 2;
    out[o..o + D].copy_from_slice(&av[1..1 + D]);
    o += D;
    let mut h = 1 + D;
    for a in 0..D {
        for b in a..D {
            out[o + a * D + b] = av[h];
            out[o + b * D + a] = av[h];
            h += 1;
        }
    }
    o += D * D;
    let sgg = o;
    let mut h = 2 + P;
    for a in 0..P {
        for b in a..P {
            out[sgg + a * P + b] = as_[h];
            out[sgg + b * P + a] = as_[h];
            h += 1;
        }
    }
    o += P * P;
    out[o..o + P].copy_from_slice(&as_[2..2 + P]);
    out[o + P] = as_[1];
}

/// Per-class constants of one pass (Cholesky of each covariance, log normalisers).
fn kernel<const D: usize, const P: usize>(params: &Params) -> Result<[KClass<D, P>; MAX_CLASSES]> {
    let mut out = [KClass::<D, P>::ZERO; MAX_CLASSES];
    let mut l = [0.0; MAX_FEATURES * MAX_FEATURES];
    let mut li = [0.0; MAX_FEATURES * MAX_FEATURES];
    for (j, kc) in out.iter_mut().enumerate().take(params.k) {
        let l = &mut l[..D * D];
        let li = &mut li[..D * D];
        l.copy_from_slice(&params.cov[j * D * D..(j + 1) * D * D]);
        if !cholesky_in_place(l, D) {
            return Err(LearnError::DegenerateClass {
                class: j,
                weight: params.prior[j],
            });
        }
        let logdet: f64 = 2.0 * (0..D).map(|i| l[i * D + i].ln()).sum::<f64>();
        lower_inverse(l, D, li);
        for a in 0..D {
            for b in 0..D {
                kc.linv[a][b] = li[a * D + b];
            }
            kc.mu[a] = params.mean[j * D + a];
        }
        kc.theta.copy_from_slice(&params.theta[j * P..(j + 1) * P]);
        kc.log_norm = params.prior[j].ln() - 0.5 * (D as f64 * LOG_2PI + logdet);
        kc.slip_norm = -0.5 * (LOG_2PI + params.s2[j].ln());
        kc.half_inv_s2 = 0.5 / params.s2[j];
    }
    Ok(out)
}

#[inline(always)]
fn vision_term<const D: usize, const P: usize>(c: &KClass<D, P>, x: &[f64; D]) -> f64 {
    let mut dx = [0.0; D];
    for a in 0..D {
        dx[a] = x[a] - c.mu[a];
    }
    let mut maha = 0.0;
    for a in 0..D {
        let mut s = 0.0;
        for b in 0..=a {
            s += c.linv[a][b] * dx[b];
        }
        maha += s * s;
    }
    c.log_norm - 0.5 * maha
}

/// Slip log-likelihood and inlier probability of one class.
#[inline(always)]
fn slip_term<const D: usize, const P: usize>(
    c: &KClass<D, P>,
    g: &[f64; P],
    z: f64,
    outlier: Option<(f64, f64)>,
) -> (f64, f64) {
    let mut pred = 0.0;
    for a in 0..P {
        pred += g[a] * c.theta[a];
    }
    let r = z - pred;
    let ls = c.slip_norm - c.half_inv_s2 * r * r;
    match outlier {
        None => (ls, 1.0),
        Some((log_in, log_out)) => {
            let a = log_in + ls;
            let (hi, lo) = if a > log_out {
                (a, log_out)
            } else {
                (log_out, a)
            };
            let l = hi + (lo - hi).exp().ln_1p();
            (l, (a - l).exp())
        }
    }
}

#[allow(clippy::too_many_arguments)]
/// Hard-label pass over one chunk (rows `x`, `g`, `z`): statistics of the labelled classes;
/// `with_model`: also the log-likelihood and outlier weights of the current model.
fn chunk_fixed<const D: usize, const P: usize>(
    x: &[f64],
    g: &[f64],
    z: &[f64],
    labels: Option<&[usize]>,
    classes: &[KClass<D, P>],
    with_model: bool,
    accumulate_slip: bool,
    outlier: Option<(f64, f64)>,
    out: &mut [f64],
    lay: Layout,
) {
    let k = classes.len();
    let mut accv = [[0.0; MV_MAX]; MAX_CLASSES];
    let mut accs = [[0.0; MS_MAX]; MAX_CLASSES];
    let mut hv = [0.0; MV_MAX];
    let mut hs = [0.0; MS_MAX];
    let mut ll = 0.0;
    let mut out_sum = 0.0;
    for (i, ((xs, gs), &zi)) in x.chunks_exact(D).zip(g.chunks_exact(P)).zip(z).enumerate() {
        let mut xi = [0.0; D];
        xi.copy_from_slice(xs);
        let mut gi = [0.0; P];
        gi.copy_from_slice(gs);
        monomials(&xi, &gi, zi, &mut hv, &mut hs, accumulate_slip);
        let j = labels.map_or(0, |l| l[i]);
        let mut qj = 1.0;
        if with_model {
            let lv = vision_term(&classes[j], &xi);
            let (ls, qq) = slip_term(&classes[j], &gi, zi, outlier);
            ll += lv + ls;
            qj = qq;
        }
        axpy_v::<D>(&mut accv[j], 1.0, &hv);
        if accumulate_slip {
            axpy_s::<P>(&mut accs[j], qj, &hs);
            out_sum += 1.0 - qj;
        }
    }
    out[0] = ll;
    out[1] = out_sum;
    for j in 0..k {
        let o = lay.class(j);
        write_class::<D, P>(&accv[j], &accs[j], &mut out[o..o + lay.class_len()]);
    }
}

/// Samples per block of the soft pass (the E-step and the statistics run over a block's
/// columns, so the loops vectorise).
const BLOCK: usize = 64;
/// Independent partial sums per statistic (fixed, so results are deterministic).
const LANES: usize = 4;
/// Statistic slots per class: vision monomials then slip monomials.
const NSTAT: usize = MV_MAX + MS_MAX;

/// `exp(x)` for `x <= 0` (the log-sum-exp terms): Cody-Waite reduction by `ln 2` and the
/// Taylor polynomial to degree 12 on `|r| <= ln(2) / 2` (truncation < 2e-16 relative, so the
/// result is within a few ulp of `f64::exp`); 0 below -708 (where `exp` is subnormal); NaN propagates.
/// Branch-free arithmetic, so loops over it vectorise (no fast-math needed).
#[inline(always)]
fn exp_nonpos(x: f64) -> f64 {
    // 1.5 * 2^52: adding it rounds to an integer (held in the low mantissa bits).
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    // fdlibm's split of ln 2: `n * LN2_HI` is exact for |n| < 2^11.
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const LOW: f64 = -708.0;
    let xc = if x < LOW { LOW } else { x };
    let t = xc * std::f64::consts::LOG2_E + SHIFT;
    let nf = t - SHIFT;
    let r = (xc - nf * LN2_HI) - nf * LN2_LO;
    let mut q = 1.0 / 479_001_600.0;
    q = q * r + 1.0 / 39_916_800.0;
    q = q * r + 1.0 / 3_628_800.0;
    q = q * r + 1.0 / 362_880.0;
    q = q * r + 1.0 / 40_320.0;
    q = q * r + 1.0 / 5_040.0;
    q = q * r + 1.0 / 720.0;
    q = q * r + 1.0 / 120.0;
    q = q * r + 1.0 / 24.0;
    q = q * r + 1.0 / 6.0;
    q = q * r + 0.5;
    q = q * r + 1.0;
    q = q * r + 1.0;
    let n = (t.to_bits() as i64).wrapping_sub(SHIFT.to_bits() as i64);
    let scale = f64::from_bits((n.wrapping_add(1023) as u64) << 52);
    let y = q * scale;
    if x < LOW {
        0.0
    } else {
        y
    }
}

/// Rows of the block monomial table (two spare rows for the 3 x 3 tiles of [`gemm_lanes`]).
const HROWS: usize = NSTAT + 2;

/// `acc[j][t0 + t] += sum_i w[j][i] h[t0 + t][i]` for `j < k`, `t < m`, in tiles of 3 classes
/// x 3 statistics x [`LANES`] samples (operands stay in registers; fixed summation order).
#[inline(always)]
fn gemm_lanes(
    acc: &mut [[[f64; LANES]; NSTAT]; MAX_CLASSES],
    w: &[[f64; BLOCK]; MAX_CLASSES],
    h: &[[f64; BLOCK]; HROWS],
    k: usize,
    t0: usize,
    m: usize,
) {
    for jg in (0..k).step_by(3) {
        let wr = [&w[jg], &w[jg + 1], &w[jg + 2]];
        for tg in (0..m).step_by(3) {
            let t = t0 + tg;
            let hr = [&h[t], &h[t + 1], &h[t + 2]];
            let mut a = [[[0.0; LANES]; 3]; 3];
            for c in 0..BLOCK / LANES {
                for jj in 0..3 {
                    for tt in 0..3 {
                        for l in 0..LANES {
                            a[jj][tt][l] += wr[jj][c * LANES + l] * hr[tt][c * LANES + l];
                        }
                    }
                }
            }
            for jj in 0..3 {
                for tt in 0..3 {
                    if jg + jj < k && tg + tt < m {
                        let dst = &mut acc[jg + jj][t + tt];
                        for l in 0..LANES {
                            dst[l] += a[jj][tt][l];
                        }
                    }
                }
            }
        }
    }
}

/// A block of zeros (padding columns).
const ZERO_BLOCK: [f64; BLOCK] = [0.0; BLOCK];

/// Samples `start..start + bl` of one column as a block: borrowed when full, else copied
/// into `buf` and zero-padded.
#[inline(always)]
fn block_col<'a>(
    col: &'a [f64],
    start: usize,
    bl: usize,
    buf: &'a mut [f64; BLOCK],
) -> &'a [f64; BLOCK] {
    let src = &col[start..start + bl];
    match <&[f64; BLOCK]>::try_from(src) {
        Ok(r) => r,
        Err(_) => {
            buf[..bl].copy_from_slice(src);
            buf[bl..].iter_mut().for_each(|v| *v = 0.0);
            buf
        }
    }
}

/// Soft (Joint or Vision) pass over one chunk `lo..hi` of the samples: per block of
/// [`BLOCK`] samples, the class log-likelihoods, log-sum-exp responsibilities and the
/// monomial columns, then the weighted sums in lane accumulators.
#[allow(clippy::too_many_arguments)]
fn chunk_soft<const D: usize, const P: usize>(
    prep: &Prepared,
    lo: usize,
    hi: usize,
    classes: &[KClass<D, P>],
    joint: bool,
    accumulate_slip: bool,
    outlier: Option<(f64, f64)>,
    out: &mut [f64],
    lay: Layout,
) {
    let n = prep.n;
    let k = classes.len();
    let mv = 1 + D + D * (D + 1) / 2;
    let ms = 2 + P + P * (P + 1) / 2;
    let mut acc = [[[0.0; LANES]; NSTAT]; MAX_CLASSES];
    let mut ll_lanes = [0.0; LANES];
    let mut out_lanes = [0.0; LANES];
    let mut ll_log = 0.0;
    let mut xb = [[0.0; BLOCK]; MAX_FEATURES];
    let mut gb = [[0.0; BLOCK]; crate::basis::MAX_COEFS];
    let mut zb = [0.0; BLOCK];
    let mut lj = [[0.0; BLOCK]; MAX_CLASSES];
    let mut qj = [[1.0; BLOCK]; MAX_CLASSES];
    let mut wq = [[0.0; BLOCK]; MAX_CLASSES];
    let mut h = [[0.0; BLOCK]; HROWS];
    let mut start = lo;
    while start < hi {
        let bl = (hi - start).min(BLOCK);
        let mut xr: [&[f64; BLOCK]; MAX_FEATURES] = [&ZERO_BLOCK; MAX_FEATURES];
        for (a, (r, buf)) in xr.iter_mut().zip(xb.iter_mut()).enumerate().take(D) {
            *r = block_col(&prep.xc[a * n..(a + 1) * n], start, bl, buf);
        }
        let mut gr: [&[f64; BLOCK]; crate::basis::MAX_COEFS] =
            [&ZERO_BLOCK; crate::basis::MAX_COEFS];
        let mut zr: &[f64; BLOCK] = &ZERO_BLOCK;
        if joint || accumulate_slip {
            for (a, (r, buf)) in gr.iter_mut().zip(gb.iter_mut()).enumerate().take(P) {
                *r = block_col(&prep.gc[a * n..(a + 1) * n], start, bl, buf);
            }
            zr = block_col(&prep.z, start, bl, &mut zb);
        }
        // E-step: log pi_j N(x; mu_j, Sigma_j) [+ slip term] per class.
        for (j, c) in classes.iter().enumerate() {
            let row = &mut lj[j];
            for i in 0..BLOCK {
                let mut maha = 0.0;
                for a in 0..D {
                    let mut s = 0.0;
                    for b in 0..=a {
                        s += c.linv[a][b] * (xr[b][i] - c.mu[b]);
                    }
                    maha += s * s;
                }
                row[i] = c.log_norm - 0.5 * maha;
            }
            if !joint {
                continue;
            }
            match outlier {
                None => {
                    for i in 0..BLOCK {
                        let mut pred = 0.0;
                        for a in 0..P {
                            pred += gr[a][i] * c.theta[a];
                        }
                        let r = zr[i] - pred;
                        row[i] += c.slip_norm - c.half_inv_s2 * r * r;
                    }
                }
                Some(_) => {
                    for i in 0..BLOCK {
                        let mut g = [0.0; P];
                        for a in 0..P {
                            g[a] = gr[a][i];
                        }
                        let (ls, q) = slip_term(c, &g, zr[i], outlier);
                        row[i] += ls;
                        qj[j][i] = q;
                    }
                }
            }
        }
        // Responsibilities by log-sum-exp; log-likelihood as sum of max + log of products.
        let mut m = [f64::NEG_INFINITY; BLOCK];
        for row in lj.iter().take(k) {
            for i in 0..BLOCK {
                m[i] = m[i].max(row[i]);
            }
        }
        let mut s = [0.0; BLOCK];
        for row in lj.iter_mut().take(k) {
            for i in 0..BLOCK {
                let e = exp_nonpos(row[i] - m[i]);
                row[i] = e;
                s[i] += e;
            }
        }
        for i in bl..BLOCK {
            m[i] = 0.0;
            s[i] = 1.0;
        }
        let mut prod = [1.0; LANES];
        for (mc, sc) in m.chunks_exact(LANES).zip(s.chunks_exact(LANES)) {
            for l in 0..LANES {
                ll_lanes[l] += mc[l];
                prod[l] *= sc[l];
            }
        }
        ll_log += prod.iter().product::<f64>().ln();
        let mut inv = [0.0; BLOCK];
        for i in 0..BLOCK {
            inv[i] = if i < bl { 1.0 / s[i] } else { 0.0 };
        }
        for row in lj.iter_mut().take(k) {
            for i in 0..BLOCK {
                row[i] *= inv[i];
            }
        }
        // Monomial columns: vision [1, x_a, x_a x_b], slip [1, z^2, g_a z, g_a g_b].
        h[0] = [1.0; BLOCK];
        let mut o = 1;
        for a in 0..D {
            h[o] = *xr[a];
            o += 1;
        }
        for a in 0..D {
            for b in a..D {
                for i in 0..BLOCK {
                    h[o][i] = xr[a][i] * xr[b][i];
                }
                o += 1;
            }
        }
        gemm_lanes(&mut acc, &lj, &h, k, 0, mv);
        if !accumulate_slip {
            start += bl;
            continue;
        }
        let hs = &mut h[MV_MAX..];
        hs[0] = [1.0; BLOCK];
        for i in 0..BLOCK {
            hs[1][i] = zr[i] * zr[i];
        }
        let mut o = 2;
        for a in 0..P {
            for i in 0..BLOCK {
                hs[o][i] = gr[a][i] * zr[i];
            }
            o += 1;
        }
        for a in 0..P {
            for b in a..P {
                for i in 0..BLOCK {
                    hs[o][i] = gr[a][i] * gr[b][i];
                }
                o += 1;
            }
        }
        let slip_w = if outlier.is_some() && joint {
            for j in 0..k {
                for i in 0..BLOCK {
                    wq[j][i] = lj[j][i] * qj[j][i];
                }
                for (rc, qc) in lj[j].chunks_exact(LANES).zip(wq[j].chunks_exact(LANES)) {
                    for l in 0..LANES {
                        out_lanes[l] += rc[l] - qc[l];
                    }
                }
            }
            &wq
        } else {
            &lj
        };
        gemm_lanes(&mut acc, slip_w, &h, k, MV_MAX, ms);
        start += bl;
    }
    let sum_lanes = |v: &[f64; LANES]| v.iter().fold(0.0, |a, b| a + b);
    out[0] = sum_lanes(&ll_lanes) + ll_log;
    out[1] = sum_lanes(&out_lanes);
    let mut av = [0.0; MV_MAX];
    let mut as_ = [0.0; MS_MAX];
    for j in 0..k {
        for t in 0..mv {
            av[t] = sum_lanes(&acc[j][t]);
        }
        for t in 0..ms {
            as_[t] = sum_lanes(&acc[j][MV_MAX + t]);
        }
        let o = lay.class(j);
        write_class::<D, P>(&av, &as_, &mut out[o..o + lay.class_len()]);
    }
}

fn pass_generic<const D: usize, const P: usize>(
    prep: &Prepared,
    params: &Params,
    pass: Pass,
    labels: Option<&[usize]>,
    accumulate_slip: bool,
    ws: &mut [f64],
) -> Result<()> {
    let lay = Layout {
        d: D,
        p: P,
        k: params.k,
    };
    let classes_arr = if pass == (Pass::Fixed { with_model: false }) {
        [KClass::<D, P>::ZERO; MAX_CLASSES]
    } else {
        kernel::<D, P>(params)?
    };
    let classes = &classes_arr[..params.k];
    let outlier = params
        .outlier
        .map(|e| ((1.0 - e).ln(), e.ln() + prep.log_uniform));
    let use_outlier = if pass == Pass::Vision { None } else { outlier };
    ws.par_chunks_mut(lay.len())
        .enumerate()
        .for_each(|(c, out)| {
            let lo = c * CHUNK;
            let hi = (lo + CHUNK).min(prep.n);
            if pass == Pass::Joint || pass == Pass::Vision {
                chunk_soft::<D, P>(
                    prep,
                    lo,
                    hi,
                    classes,
                    pass == Pass::Joint,
                    accumulate_slip,
                    use_outlier,
                    out,
                    lay,
                );
                return;
            }
            chunk_fixed::<D, P>(
                &prep.x[lo * D..hi * D],
                &prep.g[lo * P..hi * P],
                &prep.z[lo..hi],
                labels.map(|l| &l[lo..hi]),
                classes,
                pass == (Pass::Fixed { with_model: true }),
                accumulate_slip,
                use_outlier,
                out,
                lay,
            );
        });
    Ok(())
}

macro_rules! dispatch_p {
    ($d:literal, $p:expr, $f:ident, ($($a:expr),*)) => {
        match $p {
            1 => $f::<$d, 1>($($a),*),
            2 => $f::<$d, 2>($($a),*),
            3 => $f::<$d, 3>($($a),*),
            4 => $f::<$d, 4>($($a),*),
            5 => $f::<$d, 5>($($a),*),
            6 => $f::<$d, 6>($($a),*),
            7 => $f::<$d, 7>($($a),*),
            8 => $f::<$d, 8>($($a),*),
            p => Err(LearnError::Shape { what: format!("{p} curve coefficients unsupported") }),
        }
    };
}

macro_rules! dispatch {
    ($d:expr, $p:expr, $f:ident, ($($a:expr),*)) => {
        match $d {
            1 => dispatch_p!(1, $p, $f, ($($a),*)),
            2 => dispatch_p!(2, $p, $f, ($($a),*)),
            3 => dispatch_p!(3, $p, $f, ($($a),*)),
            4 => dispatch_p!(4, $p, $f, ($($a),*)),
            5 => dispatch_p!(5, $p, $f, ($($a),*)),
            6 => dispatch_p!(6, $p, $f, ($($a),*)),
            d => Err(LearnError::Shape { what: format!("{d} features unsupported") }),
        }
    };
}

/// Runs one pass and reduces the chunk statistics in chunk order.
fn run_pass(
    prep: &Prepared,
    params: &Params,
    pass: Pass,
    labels: Option<&[usize]>,
    accumulate_slip: bool,
    ws: &mut Vec<f64>,
) -> Result<Stats> {
    let lay = Layout {
        d: prep.d,
        p: prep.p,
        k: params.k,
    };
    ws.resize(lay.len() * prep.n_chunks(), 0.0);
    dispatch!(
        prep.d,
        prep.p,
        pass_generic,
        (
            prep,
            params,
            pass,
            labels,
            accumulate_slip,
            ws.as_mut_slice()
        )
    )?;
    let mut v = vec![0.0; lay.len()];
    for chunk in ws.chunks_exact(lay.len()) {
        for (t, c) in v.iter_mut().zip(chunk) {
            *t += c;
        }
    }
    Ok(Stats { lay, v })
}

/// Settings the M-step needs.
struct MCfg {
    ridge: f64,
    pool: f64,
    cov_reg: f64,
    var_floor: f64,
    nonneg: bool,
}

impl MCfg {
    fn of(p: &SlipEmParams) -> MCfg {
        MCfg {
            ridge: p.ridge,
            pool: p.curve_pool_samples,
            cov_reg: p.cov_reg,
            var_floor: p.var_floor_pct2,
            nonneg: p.nonneg,
        }
    }
}

/// Index of the largest of `n` values `v(i)` (the first on ties).
fn argmax(n: usize, v: impl Fn(usize) -> f64) -> usize {
    (0..n).fold(0, |b, j| if v(j) > v(b) { j } else { b })
}

fn m_step(
    prep: &Prepared,
    st: &Stats,
    cfg: &MCfg,
    fit_slip: bool,
    outlier: Option<f64>,
) -> Result<Params> {
    let (d, p, k) = (prep.d, prep.p, st.lay.k);
    let n = prep.n as f64;
    let mut params = Params {
        k,
        prior: vec![0.0; k],
        mean: vec![0.0; k * d],
        cov: vec![0.0; k * d * d],
        theta: vec![0.0; k * p],
        s2: vec![1.0; k],
        outlier,
    };
    let mut a = [0.0; 64];
    let mut b = [0.0; 8];
    let (pool_gram, pool_prior) = if fit_slip && k > 1 {
        pooled_prior(st, p, cfg.pool, cfg.ridge).unwrap_or(([0.0; 64], [0.0; 8]))
    } else {
        ([0.0; 64], [0.0; 8])
    };
    for j in 0..k {
        let (sw, swq, sx, sxx, sgg, sgz, szz) = st.class(j);
        let nk = sw + WEIGHT_EPS;
        params.prior[j] = nk / n;
        let mean = &mut params.mean[j * d..(j + 1) * d];
        for (m, s) in mean.iter_mut().zip(sx) {
            *m = s / nk;
        }
        let f = 2.0 * nk - sw;
        for r in 0..d {
            for c in 0..d {
                let v = (sxx[r * d + c] - f * mean[r] * mean[c]) / nk
                    + if r == c { cfg.cov_reg } else { 0.0 };
                params.cov[j * d * d + r * d + c] = v;
            }
        }
        if !fit_slip {
            continue;
        }
        let nks = swq + WEIGHT_EPS;
        let lam = cfg.ridge * nks.max(1.0);
        let a = &mut a[..p * p];
        a.copy_from_slice(sgg);
        for i in 0..p {
            a[i * p + i] += lam;
        }
        let mut sgz_pooled = [0.0; 8];
        for i in 0..p * p {
            a[i] += pool_gram[i];
        }
        for i in 0..p {
            sgz_pooled[i] = sgz[i] + pool_prior[i];
        }
        let sgz_fit = &sgz_pooled[..p];
        let theta = &mut params.theta[j * p..(j + 1) * p];
        if cfg.nonneg {
            let x = nnls_gram(a, sgz_fit, p, 50 * p).ok_or(LearnError::DegenerateClass {
                class: j,
                weight: nks,
            })?;
            theta.copy_from_slice(&x);
        } else {
            let b = &mut b[..p];
            b.copy_from_slice(sgz_fit);
            if !cholesky_in_place(a, p) {
                return Err(LearnError::DegenerateClass {
                    class: j,
                    weight: nks,
                });
            }
            cholesky_solve(a, p, b);
            theta.copy_from_slice(b);
        }
        // sum w r^2 = szz - 2 theta.sgz + theta^T sgg theta
        let mut quad = 0.0;
        for r in 0..p {
            let mut s = 0.0;
            for c in 0..p {
                s += sgg[r * p + c] * theta[c];
            }
            quad += theta[r] * (s - 2.0 * sgz[r]);
        }
        let rss = szz + quad;
        params.s2[j] = (rss / nks).max(cfg.var_floor);
        if !params.s2[j].is_finite() || theta.iter().any(|t| !t.is_finite()) {
            return Err(LearnError::DegenerateClass {
                class: j,
                weight: nks,
            });
        }
    }
    if let Some(e) = outlier {
        let frac = if st.out_sum() > 0.0 {
            st.out_sum() / n
        } else {
            e
        };
        params.outlier = Some(frac.clamp(OUTLIER_MIN, OUTLIER_MAX));
    }
    Ok(params)
}

/// Partial pooling of the slip curves: the prior precision `P` (p x p) and `P theta_pool` that
/// make each class's curve fit as if it also had `tau` samples on the pooled curve, spread over
/// the pooled slopes (`tau` times the mean pooled Gram), with the constant (the last
/// coefficient) projected out so each class keeps its own level. `None` when `tau` is 0 or the
/// pooled fit is degenerate.
fn pooled_prior(st: &Stats, p: usize, tau: f64, ridge: f64) -> Option<([f64; 64], [f64; 8])> {
    if tau <= 0.0 {
        return None;
    }
    let mut gram = [0.0; 64];
    let mut gz = [0.0; 8];
    let mut nw = 0.0;
    for j in 0..st.lay.k {
        let (_, swq, _, _, sgg, sgz, _) = st.class(j);
        nw += swq;
        for i in 0..p * p {
            gram[i] += sgg[i];
        }
        for i in 0..p {
            gz[i] += sgz[i];
        }
    }
    let mut a = gram;
    for i in 0..p {
        a[i * p + i] += ridge * nw.max(1.0);
    }
    if !(nw > 1.0 && cholesky_in_place(&mut a[..p * p], p)) {
        return None;
    }
    let mut theta_pool = gz;
    cholesky_solve(&a[..p * p], p, &mut theta_pool[..p]);
    for v in gram[..p * p].iter_mut() {
        *v *= tau / nw;
    }
    // The penalty is minimised over a shift of the pooled curve's constant: S - S e e^T S / e^T S e.
    let e = p - 1;
    let see = gram[e * p + e];
    if see > 0.0 {
        let mut col = [0.0; 8];
        for r in 0..p {
            col[r] = gram[r * p + e];
        }
        for r in 0..p {
            for c in 0..p {
                gram[r * p + c] -= col[r] * col[c] / see;
            }
        }
    }
    let mut prior = [0.0; 8];
    for r in 0..p {
        prior[r] = (0..p).map(|c| gram[r * p + c] * theta_pool[c]).sum();
    }
    Some((gram, prior))
}

/// Result of one EM run.
#[derive(Clone, Debug)]
pub(crate) struct EmRun {
    params: Params,
    ll: f64,
    n_iters: usize,
    converged: bool,
    trace: Vec<f64>,
}

/// EM loop from initial parameters: {E-step, stop if the per-sample log-likelihood gained
/// less than `tol`, M-step}, at most `max_iters` times (as shared/ref/em_ref.py `em`).
fn em_loop(
    prep: &Prepared,
    p: &SlipEmParams,
    cfg: &MCfg,
    mut params: Params,
    pass: Pass,
    labels: Option<&[usize]>,
    ws: &mut Vec<f64>,
) -> Result<EmRun> {
    let fit_slip = pass != Pass::Vision;
    let mut prev = f64::NEG_INFINITY;
    let mut trace = Vec::with_capacity(p.max_iters.min(10_000));
    let mut ll = f64::NEG_INFINITY;
    let mut converged = false;
    let mut it = 0;
    while it < p.max_iters {
        it += 1;
        let st = run_pass(prep, &params, pass, labels, fit_slip, ws)?;
        ll = st.ll();
        trace.push(ll);
        if !ll.is_finite() {
            return Err(LearnError::DegenerateClass {
                class: 0,
                weight: 0.0,
            });
        }
        if ll / prep.n as f64 - prev < p.tol {
            converged = true;
            break;
        }
        prev = ll / prep.n as f64;
        params = m_step(prep, &st, cfg, fit_slip, params.outlier)?;
    }
    Ok(EmRun {
        params,
        ll,
        n_iters: it,
        converged,
        trace,
    })
}

/// Parameters from hard labels (one M-step).
fn from_labels(
    prep: &Prepared,
    cfg: &MCfg,
    k: usize,
    labels: &[usize],
    fit_slip: bool,
    outlier: Option<f64>,
    ws: &mut Vec<f64>,
) -> Result<Params> {
    let dummy = Params {
        k,
        prior: vec![1.0 / k as f64; k],
        mean: vec![],
        cov: vec![],
        theta: vec![],
        s2: vec![],
        outlier: None,
    };
    let st = run_pass(
        prep,
        &dummy,
        Pass::Fixed { with_model: false },
        Some(labels),
        fit_slip,
        ws,
    )?;
    m_step(prep, &st, cfg, fit_slip, outlier)
}

/// EM with fixed hard labels: one M-step, then (outlier component on) re-weighting of slip
/// outliers until the log-likelihood settles.
fn fit_fixed(
    prep: &Prepared,
    p: &SlipEmParams,
    cfg: &MCfg,
    k: usize,
    labels: &[usize],
    ws: &mut Vec<f64>,
) -> Result<EmRun> {
    let outlier = p.outlier.then_some(p.outlier_init_frac);
    let params = from_labels(prep, cfg, k, labels, true, outlier, ws)?;
    if outlier.is_none() {
        return Ok(EmRun {
            params,
            ll: f64::NAN,
            n_iters: 1,
            converged: true,
            trace: vec![],
        });
    }
    em_loop(
        prep,
        p,
        cfg,
        params,
        Pass::Fixed { with_model: true },
        Some(labels),
        ws,
    )
}

/// Hard vision-only class of every sample (argmax_j log pi_j + log N(x; mu_j, Sigma_j)).
fn vision_argmax(prep: &Prepared, params: &Params) -> Result<Vec<usize>> {
    fn go<const D: usize, const P: usize>(prep: &Prepared, params: &Params) -> Result<Vec<usize>> {
        let classes = kernel::<D, P>(params)?;
        let classes = &classes[..params.k];
        Ok(prep
            .x
            .par_chunks(D * CHUNK)
            .flat_map_iter(|xs| {
                xs.chunks_exact(D).map(|s| {
                    let mut x = [0.0; D];
                    x.copy_from_slice(s);
                    let mut best = (0, f64::NEG_INFINITY);
                    for (j, c) in classes.iter().enumerate() {
                        let l = vision_term(c, &x);
                        if l > best.1 {
                            best = (j, l);
                        }
                    }
                    best.0
                })
            })
            .collect())
    }
    dispatch!(prep.d, prep.p, go, (prep, params))
}

/// Per feature column, the factor that scales it to unit RMS (1 for a constant column).
fn unit_rms_factors(prep: &Prepared) -> Vec<f64> {
    let (n, d) = (prep.n, prep.d);
    let mut scale = vec![0.0; d];
    for row in prep.x.chunks_exact(d) {
        for (s, v) in scale.iter_mut().zip(row) {
            *s += v * v;
        }
    }
    scale
        .iter()
        .map(|s| {
            if *s > 0.0 {
                1.0 / (s / n as f64).sqrt()
            } else {
                1.0
            }
        })
        .collect()
}

/// Features scaled to unit RMS per column (row-major `n x d`).
fn scaled_features(prep: &Prepared) -> Vec<f64> {
    scaled_features_and_ll_shift(prep).0
}

/// [`scaled_features`] and what turns a log-likelihood of them into one of the features as
/// given: the log-Jacobian of the scaling, `n * sum_a ln(factor_a)` (nats). Without it the
/// sub-mixture search and the paper's EM would be compared in different units.
fn scaled_features_and_ll_shift(prep: &Prepared) -> (Vec<f64>, f64) {
    let inv = unit_rms_factors(prep);
    let scaled = prep
        .x
        .chunks_exact(prep.d)
        .flat_map(|r| r.iter().zip(&inv).map(|(v, s)| v * s))
        .collect();
    (
        scaled,
        prep.n as f64 * inv.iter().map(|f| f.ln()).sum::<f64>(),
    )
}

/// Slip-aware k-means start for the joint EM: standardised features plus `weight` times each
/// sample's slip residual against the running median slip of its slope neighbours (the samples
/// nearest in slope), in MAD units clamped to +-5. Samples that slip more than terrain at
/// their slope usually does start apart from those that slip less, even where they look alike.
/// `scaled` is [`scaled_features`] of the `n x d` samples.
fn slip_aware_labels(
    scaled: &[f64],
    (n, d): (usize, usize),
    residual: &[f64],
    weight: f64,
    k: usize,
    iters: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    let mut aug = Vec::with_capacity(n * (d + 1));
    for (row, r) in scaled.chunks_exact(d).zip(residual) {
        aug.extend_from_slice(row);
        aug.push(weight * r);
    }
    kmeans_core(&aug, n, d + 1, k, iters, rng)
}

/// Slip residual of every sample (MAD units, clamped to +-5) against the median slip of the
/// `2h + 1` samples nearest in slope (deg), h = clamp(n / 20, 5, 50).
fn slip_residuals(prep: &Prepared, slope_deg: &[f64]) -> Vec<f64> {
    let (res, mad) = slope_median_residuals(prep, slope_deg);
    res.iter().map(|r| (r / mad).clamp(-5.0, 5.0)).collect()
}

/// Raw slip residual (%) of every sample against the median slip of the `2h + 1` samples
/// nearest in slope (deg), h = clamp(n / 20, 5, 50), and their robust scale (1.4826 MAD, %).
fn slope_median_residuals(prep: &Prepared, slope_deg: &[f64]) -> (Vec<f64>, f64) {
    let n = prep.n;
    debug_assert_eq!(
        slope_deg.len(),
        n,
        "slopes of the data set `prep` was built from"
    );
    if n == 0 {
        return (Vec::new(), 1e-6);
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|a, b| slope_deg[*a].total_cmp(&slope_deg[*b]).then(a.cmp(b)));
    let h = (n / 20).clamp(5, 50);
    let mut res = vec![0.0; n];
    let mut win = Vec::with_capacity(2 * h + 1);
    for (pos, &i) in order.iter().enumerate() {
        let lo = pos.saturating_sub(h);
        let hi = (pos + h + 1).min(n);
        win.clear();
        win.extend(order[lo..hi].iter().map(|&j| prep.z[j]));
        win.sort_by(f64::total_cmp);
        res[i] = prep.z[i] - win[win.len() / 2];
    }
    let mut abs: Vec<f64> = res.iter().map(|r| r.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let mad = (1.4826 * abs[n / 2]).max(1e-6);
    (res, mad)
}

/// k-means++ seeding and Lloyd iterations on row-major `n x d` points (the k-means starts use
/// [`scaled_features`]); hard labels.
fn kmeans_core(
    xs: &[f64],
    n: usize,
    d: usize,
    k: usize,
    iters: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    let dist2 = |i: usize, c: &[f64]| -> f64 {
        xs[i * d..(i + 1) * d]
            .iter()
            .zip(c)
            .map(|(a, b)| (a - b) * (a - b))
            .sum()
    };
    let mut centres: Vec<f64> = Vec::with_capacity(k * d);
    let first = rng.gen_range(0..n);
    centres.extend_from_slice(&xs[first * d..(first + 1) * d]);
    let mut d2: Vec<f64> = (0..n).map(|i| dist2(i, &centres[0..d])).collect();
    for _ in 1..k {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let t = rng.gen::<f64>() * total;
            let mut acc = 0.0;
            let mut pick = n - 1;
            for (i, v) in d2.iter().enumerate() {
                acc += v;
                if acc > t {
                    pick = i;
                    break;
                }
            }
            pick
        } else {
            rng.gen_range(0..n)
        };
        let c0 = centres.len();
        centres.extend_from_slice(&xs[pick * d..(pick + 1) * d]);
        for (i, v) in d2.iter_mut().enumerate() {
            *v = v.min(dist2(i, &centres[c0..c0 + d]));
        }
    }
    let mut labels = vec![0usize; n];
    let mut sums = vec![0.0; k * d];
    let mut counts = vec![0usize; k];
    for _ in 0..iters {
        for (i, l) in labels.iter_mut().enumerate() {
            let mut best = (0, f64::INFINITY);
            for j in 0..k {
                let e = dist2(i, &centres[j * d..(j + 1) * d]);
                if e < best.1 {
                    best = (j, e);
                }
            }
            *l = best.0;
        }
        sums.iter_mut().for_each(|v| *v = 0.0);
        counts.iter_mut().for_each(|v| *v = 0);
        for (i, l) in labels.iter().enumerate() {
            counts[*l] += 1;
            for a in 0..d {
                sums[l * d + a] += xs[i * d + a];
            }
        }
        let mut moved = false;
        for j in 0..k {
            if counts[j] == 0 {
                continue;
            }
            for a in 0..d {
                let c = sums[j * d + a] / counts[j] as f64;
                if (c - centres[j * d + a]).abs() > 1e-8 * (1.0 + c.abs()) {
                    moved = true;
                }
                centres[j * d + a] = c;
            }
        }
        if !moved {
            break;
        }
    }
    labels
}

/// RNG of restart `restart` for seed `seed` (independent streams; no shared state).
fn restart_rng(seed: u64, restart: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(restart as u64 + 1);
    rng
}

fn params_from_model(prep: &Prepared, m: &SlipModel, outlier: Option<f64>) -> Result<Params> {
    let (d, p, k) = (prep.d, prep.p, m.n_classes());
    if m.n_features() != d {
        return Err(LearnError::WarmStartMismatch {
            what: format!("model has {} features, data {d}", m.n_features()),
        });
    }
    if m.basis().n_coefs() != p {
        return Err(LearnError::WarmStartMismatch {
            what: "model basis differs from the parameters' basis".into(),
        });
    }
    let mut params = Params {
        k,
        prior: vec![],
        mean: vec![],
        cov: vec![],
        theta: vec![],
        s2: vec![],
        outlier,
    };
    for c in m.classes() {
        params.prior.push(c.prior.max(1e-12));
        params
            .mean
            .extend(c.mean.iter().zip(&prep.shift).map(|(a, s)| a - s));
        params.cov.extend_from_slice(&c.cov);
        params.theta.extend_from_slice(&c.theta);
        params.s2.push(c.slip_var_pct2);
    }
    let s: f64 = params.prior.iter().sum();
    params.prior.iter_mut().for_each(|v| *v /= s);
    if let (Some(o), Some(_)) = (m.outlier(), outlier) {
        params.outlier = Some(o.weight.clamp(OUTLIER_MIN, OUTLIER_MAX));
    }
    Ok(params)
}

/// Builds the model; each class's curve is valid over the slopes (deg) of the training samples
/// assigned to it (`assign`, or the joint posterior's argmax when `None`).
fn to_model(
    prep: &Prepared,
    p: &SlipEmParams,
    params: &Params,
    summary: TrainingSummary,
    ds: &SlipDataset,
    assign: Option<&[usize]>,
) -> Result<SlipModel> {
    let (d, pp) = (prep.d, prep.p);
    let total: f64 = params.prior.iter().sum();
    let classes = (0..params.k)
        .map(|j| TerrainClass {
            prior: params.prior[j] / total,
            mean: params.mean[j * d..(j + 1) * d]
                .iter()
                .zip(&prep.shift)
                .map(|(m, s)| m + s)
                .collect(),
            cov: params.cov[j * d * d..(j + 1) * d * d].to_vec(),
            theta: params.theta[j * pp..(j + 1) * pp].to_vec(),
            slip_var_pct2: params.s2[j],
            slope_range_deg: None,
        })
        .collect();
    let outlier = params.outlier.map(|w| OutlierModel {
        weight: w,
        slip_min_pct: prep.slip_min_pct,
        slip_max_pct: prep.slip_max_pct,
    });
    let mut feature_spec = p.feature_spec.clone();
    if feature_spec.as_ref().is_some_and(|f| f.dim != d) {
        feature_spec = None;
    }
    let mut model = SlipModel::build(d, p.basis.clone(), classes, outlier, feature_spec, summary)?;
    let k = model.n_classes();
    let mut ranges = vec![[f64::INFINITY, f64::NEG_INFINITY]; k];
    let mut post = vec![0.0; k];
    let slope = ds.slope_deg();
    let slip = ds.slip_pct();
    for i in 0..ds.len() {
        let j = match assign {
            Some(a) => a[i],
            None => {
                model.responsibilities(ds.features_of(i), slope[i], slip[i], &mut post)?;
                argmax(k, |j| post[j])
            }
        };
        if let Some(r) = ranges.get_mut(j) {
            r[0] = r[0].min(slope[i]);
            r[1] = r[1].max(slope[i]);
        }
    }
    let all = slope_span_deg(slope);
    for r in &mut ranges {
        if r[0] > r[1] {
            *r = all;
        }
    }
    model.set_slope_ranges(&ranges);
    Ok(model)
}

/// `[min, max]` of the slopes (deg); `[inf, -inf]` when empty.
fn slope_span_deg(slope: &[f64]) -> [f64; 2] {
    slope
        .iter()
        .fold([f64::INFINITY, f64::NEG_INFINITY], |r, s| {
            [r[0].min(*s), r[1].max(*s)]
        })
}

/// The shared slip trend: the basis curve fit by (ridge) least squares on every training
/// sample (the prepared design rows), all weighted alike, read over `range_deg`; `None` when the
/// fit is singular. (Down-weighting outliers by their posterior is not done: it was not
/// measured.) It depends on the samples only, so it is fit once per training, not per candidate.
fn fit_trend(prep: &Prepared, ridge: f64, range_deg: [f64; 2]) -> Option<SlipTrend> {
    let p = prep.p;
    let (mut gram, mut gz) = ([0.0; 64], [0.0; 8]);
    for (row, z) in prep.g.chunks_exact(p).zip(&prep.z) {
        for r in 0..p {
            gz[r] += row[r] * z;
            for c in 0..p {
                gram[r * p + c] += row[r] * row[c];
            }
        }
    }
    let n = prep.n as f64;
    for r in 0..p {
        gram[r * p + r] += ridge.max(1e-9) * n.max(1.0);
    }
    if !(n > p as f64 && cholesky_in_place(&mut gram[..p * p], p)) {
        return None;
    }
    cholesky_solve(&gram[..p * p], p, &mut gz[..p]);
    let trend = SlipTrend {
        theta: gz[..p].to_vec(),
        slope_range_deg: range_deg,
    };
    trend.theta.iter().all(|v| v.is_finite()).then_some(trend)
}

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
fn sub_components(p: &SlipEmParams, n: usize, k: usize) -> usize {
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

/// Weights of the slip residual column in the slip-aware starts, cycled over odd restarts.
const SLIP_START_WEIGHTS: [f64; 3] = [1.0, 0.5, 2.0];

enum Init<'a> {
    Labels(&'a [usize]),
    Model(&'a SlipModel),
    Restart(usize),
}

/// Trains a model with checked parameters (see the module docs).
pub(crate) fn fit(p: &SlipEmParams, ds: &SlipDataset) -> Result<SlipModel> {
    let prep = Prepared::new(ds, &p.basis)?;
    let mut model = fit_classes(&prep, p, ds)?;
    if p.final_curve_pool_samples > 0.0 {
        pool::pool_final_curves(&prep, p, ds, &mut model)?;
    }
    if p.curve_trend {
        model.set_trend(fit_trend(&prep, p.ridge, slope_span_deg(ds.slope_deg())))?;
    }
    Ok(model)
}

/// The model of [`fit`] before its trend: one class count, or the count of lowest BIC.
fn fit_classes(prep: &Prepared, p: &SlipEmParams, ds: &SlipDataset) -> Result<SlipModel> {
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

/// Benchmark entry: the automatic EM from fixed hard labels for exactly `iters` iterations
/// (no convergence test), as shared/ref/time_em.py times it. Returns the final log-likelihood.
pub fn bench_em_fixed_iters(
    ds: &SlipDataset,
    init_labels: &[usize],
    n_classes: usize,
    iters: usize,
) -> Result<f64> {
    let p = SlipEmParams {
        max_iters: iters,
        tol: f64::NEG_INFINITY,
        init_labels: Some(init_labels.to_vec()),
        outlier: false,
        ..crate::params::SlipEm::params(n_classes)
    };
    let m = fit(&p.check()?.0, ds)?;
    Ok(m.summary().log_likelihood)
}

/// Hard labels 0..3 by terciles of the first feature (the fixed init of shared/ref/time_em.py).
pub fn tercile_labels(ds: &SlipDataset) -> Vec<usize> {
    let n = ds.len();
    let d = ds.n_features().max(1);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|a, b| ds.features()[a * d].total_cmp(&ds.features()[b * d]));
    let mut labels = vec![0; n];
    for (rank, i) in order.into_iter().enumerate() {
        labels[i] = (3 * rank) / n;
    }
    labels
}

/// Samples of the paper's Sec. II-D simulation (as shared/ref/sim_table1.py, own RNG): three
/// overlapping strips of mean normalised (R, G), slope U(-5, 25) deg, MER-like slip curves
/// (sand, soil, gravel), 3 % noise, 2 % outliers U(0, 100). Labels attached. For benches and tests.
pub fn simulate_table1(n: usize, seed: u64) -> SlipDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (s30, c30) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
    let mut feats = Vec::with_capacity(2 * n);
    let mut slope = Vec::with_capacity(n);
    let mut slip = Vec::with_capacity(n);
    let mut labels = Vec::with_capacity(n);
    let normal = |rng: &mut ChaCha8Rng| -> f64 {
        // Box-Muller
        let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
        let u2: f64 = rng.gen();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    for _ in 0..n {
        let j = rng.gen_range(0..3usize);
        let k = j as f64 - 1.0;
        let (a, b) = (0.04 * normal(&mut rng), 0.01 * normal(&mut rng));
        feats.push(0.37 - k * 0.024 * s30 + c30 * a - s30 * b);
        feats.push(0.33 + k * 0.024 * c30 + s30 * a + c30 * b);
        let s: f64 = rng.gen_range(-5.0..25.0);
        let truth = simulated_slip_pct(j, s);
        let z = if rng.gen::<f64>() < 0.02 {
            rng.gen_range(0.0..100.0)
        } else {
            truth + 3.0 * normal(&mut rng)
        };
        slope.push(s);
        slip.push(z);
        labels.push(j);
    }
    let ds = SlipDataset::new(2, feats, slope, slip).unwrap_or_default();
    ds.clone().with_labels(labels).unwrap_or(ds)
}

/// Noise-free slip (%) of the simulation's terrain `class` (0 sand, 1 soil, 2 gravel) at a slope.
pub fn simulated_slip_pct(class: usize, slope_deg: f64) -> f64 {
    match class {
        0 => 100.0 / (1.0 + (-(slope_deg - 12.0) / 3.0).exp()),
        1 => 60.0 / (1.0 + (-(slope_deg - 17.0) / 4.5).exp()),
        _ => 0.04 * slope_deg * slope_deg + 0.2 * slope_deg,
    }
}

#[cfg(test)]
mod kernel_tests {
    use super::*;

    #[test]
    fn slip_residuals_separate_terrains_that_slip_differently_at_the_same_slope() {
        // Two terrains on one slope range, same look: one slips 8 points more.
        let n = 200;
        let (mut slope, mut slip) = (Vec::new(), Vec::new());
        for i in 0..n {
            let s = -5.0 + 30.0 * (i as f64 * 0.618_033_988_7).fract();
            let extra = if i % 2 == 0 { 8.0 } else { 0.0 };
            let noise = 1.5 * ((i as f64 * 12.9898).sin() * 43_758.545_3).fract();
            slope.push(s);
            slip.push(0.5 * s + extra + noise);
        }
        let feats: Vec<f64> = (0..n).flat_map(|_| [0.5, 0.3]).collect();
        let ds = SlipDataset::new(2, feats, slope, slip).unwrap();
        let prep = Prepared::new(&ds, &Basis::default()).unwrap();
        let res = slip_residuals(&prep, ds.slope_deg());
        assert!(res.iter().all(|r| r.is_finite() && r.abs() <= 5.0));
        let agree = (0..n).filter(|i| (res[*i] > 0.0) == (i % 2 == 0)).count();
        assert!(
            agree >= n * 9 / 10,
            "{agree} of {n} residual signs follow the terrain"
        );
    }

    #[test]
    fn exp_nonpos_matches_std_exp() {
        let mut worst: f64 = 0.0;
        for i in 0..200_000 {
            let x = -(i as f64) * 0.003_539_7;
            let want = x.exp();
            let got = exp_nonpos(x);
            if x < -708.0 {
                assert!(got == 0.0 && want < 1e-307, "{x}: {got}");
                continue;
            }
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
        assert_eq!(exp_nonpos(0.0), 1.0);
        assert_eq!(exp_nonpos(-1000.0), 0.0);
        assert!(exp_nonpos(f64::NAN).is_nan());
        assert_eq!(exp_nonpos(f64::NEG_INFINITY), 0.0);
    }
}
