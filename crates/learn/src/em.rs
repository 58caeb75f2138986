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
//!
//! Files: this one prepares the samples, runs the EM loop and builds the model; `em/pass.rs`
//! (with `em/pass/soft.rs`) is the fused E-step/statistics pass, `em/mstep.rs` the M-step,
//! `em/init.rs` the k-means and label starts, `em/select.rs` one class count's fit and the
//! choice of K, `em/submix.rs` the appearance sub-mixtures, `em/cv.rs` the held-out K choice,
//! `em/pool.rs` the final-curve pooling, `em/curve_cov.rs` the curves' coefficient covariance.

// Index loops mirror the matrix formulas of the numeric kernels.
#![allow(clippy::needless_range_loop)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::basis::Basis;
use crate::dataset::SlipDataset;
use crate::error::{LearnError, Result};
use crate::linalg::{cholesky_in_place, cholesky_solve};
use crate::model::{OutlierModel, SlipModel, SlipTrend, TerrainClass, TrainingSummary};
use crate::params::{SlipEmParams, MAX_FEATURES};
use init::{
    kmeans_core, restart_rng, scaled_features, scaled_features_and_ll_shift, slip_aware_labels,
    slip_residuals, slope_median_residuals, vision_argmax,
};
use mstep::{argmax, hard_class, m_step, MCfg};
use pass::{kernel, run_pass, vision_term, Pass, Stats};
use select::fit_classes;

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

mod curve_cov;
mod cv;
mod init;
mod mstep;
mod pass;
mod pool;
mod select;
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
            curve_cov_pct2: None,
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
    for i in 0..ds.len() {
        let j = hard_class(&model, ds, i, assign, &mut post)?;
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
/// sample (the prepared design rows), all weighted alike, read over the samples' slopes and past
/// them at the mean rate of their least-squares line; `None` when the fit is singular.
/// (Down-weighting outliers by their posterior is not done: it was not measured.) It depends on
/// the samples only, so it is fit once per training, not per candidate.
fn fit_trend(prep: &Prepared, ridge: f64, ds: &SlipDataset) -> Option<SlipTrend> {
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
        slope_range_deg: slope_span_deg(ds.slope_deg()),
        rate_pct_per_deg: mean_rate_pct_per_deg(ds.slope_deg(), ds.slip_pct()),
    };
    trend.theta.iter().all(|v| v.is_finite()).then_some(trend)
}

/// Gradient (slip % per deg) of the least-squares line through all samples, floored at 0 (slip
/// does not fall as a climb steepens); 0 when the slopes do not spread. The columns are a data
/// set's, of one length and finite.
fn mean_rate_pct_per_deg(slope_deg: &[f64], slip_pct: &[f64]) -> f64 {
    let n = slope_deg.len().max(1) as f64;
    let ms = slope_deg.iter().sum::<f64>() / n;
    let mz = slip_pct.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (s, z) in slope_deg.iter().zip(slip_pct) {
        sxy += (s - ms) * (z - mz);
        sxx += (s - ms) * (s - ms);
    }
    if sxx > 1e-9 {
        (sxy / sxx).max(0.0)
    } else {
        0.0
    }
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
        model.set_trend(fit_trend(&prep, p.ridge, ds))?;
    }
    let covs = curve_cov::curve_covs(p, ds, &model)?;
    model.set_curve_covs(covs);
    Ok(model)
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
