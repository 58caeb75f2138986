//! Appearance sub-mixtures: how the automatic scenario finds its terrain classes when one
//! Gaussian per class does not fit the appearance (`sub_components > 1`).
//!
//! Real terrain rarely forms one Gaussian in feature space: crops of one photo, one lighting or
//! one patch of ground form tight clumps, and an Isomap embedding bends a class along an arc.
//! The joint EM of paper Fig. 4 with one Gaussian per class then spends its likelihood on
//! fitting that shape, and its best optimum splits terrains where vision says so, not where the
//! slip does. Here each class's appearance is a mixture of `M` Gaussians that share the class's
//! slip curve, so the slip decides which appearance clumps belong together:
//!
//! 1. k-means cuts the standardised features into `K M` appearance clumps;
//! 2. a search assigns clumps to classes by their slip: from random assignments, each class's
//!    slip curve is fitted (ridge least squares on the basis) and every clump moves to the class
//!    whose curve explains its samples best (squared residual in robust sigma units, capped at
//!    3 sigma so outliers do not decide), until nothing moves; the cheapest distinct
//!    assignments are kept;
//! 3. from each kept assignment (and the warm-start model's classes, if any), the joint EM with
//!    `M` Gaussians per class, one slip curve per class and the uniform outlier component runs
//!    to convergence; the best joint log-likelihood wins;
//! 4. its class posteriors (appearance and slip) give each training sample a hard class.
//!
//! The caller then fits the paper's model (one Gaussian and one slip curve per class) to those
//! mechanically supervised labels, exactly as the supervised scenario fits human labels, so the
//! saved model and prediction are the paper's.

use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{
    argmax, kmeans_core, restart_rng, scaled_features_and_ll_shift, slope_median_residuals,
    Prepared, OUTLIER_MAX, OUTLIER_MIN,
};
use crate::error::{LearnError, Result};
use crate::linalg::{cholesky_in_place, cholesky_solve, lower_inverse};
use crate::params::SlipEmParams;

/// Covariance regulariser of a sub-component on standardised features (unit variance per axis).
const SUB_COV_REG: f64 = 1e-3;
/// Squared residual cap (robust sigma units) of the clump-assignment cost.
const COST_CAP: f64 = 9.0;
/// Independent clump cuttings (k-means of the appearance) searched.
const CUTTINGS: usize = 4;
/// Distinct cheapest assignments kept per cutting for the full EM.
const KEPT_PER_CUTTING: usize = 4;
/// Iteration cap of one assignment descent.
const ASSIGN_ITERS: usize = 40;

/// Largest number of samples the search runs on (an even subsample of bigger sets; the winner
/// is then refined by EM on every sample).
const SEARCH_MAX_SAMPLES: usize = 1000;
/// Iteration cap of a candidate's EM during the search.
const SEARCH_EM_ITERS: usize = 50;
/// Per-sample log-likelihood gain that ends a candidate's EM during the search (the winner is
/// then refined with the parameters' `tol`).
const SEARCH_TOL: f64 = 1e-4;

/// The samples the search works on: standardised features, design rows, slips.
struct Data {
    n: usize,
    d: usize,
    p: usize,
    x: Vec<f64>,
    g: Vec<f64>,
    z: Vec<f64>,
    log_uniform: f64,
}

impl Data {
    /// Every `step`-th sample of `prep` (standardised features `scaled`).
    fn every(prep: &Prepared, scaled: &[f64], step: usize) -> Data {
        let (d, p) = (prep.d, prep.p);
        let idx: Vec<usize> = (0..prep.n).step_by(step.max(1)).collect();
        Data {
            n: idx.len(),
            d,
            p,
            x: idx
                .iter()
                .flat_map(|i| scaled[i * d..(i + 1) * d].iter().copied())
                .collect(),
            g: idx
                .iter()
                .flat_map(|i| prep.g[i * p..(i + 1) * p].iter().copied())
                .collect(),
            z: idx.iter().map(|i| prep.z[*i]).collect(),
            log_uniform: prep.log_uniform,
        }
    }
}

/// Outcome of the sub-mixture search.
pub(crate) struct SubmixFit {
    /// Hard class of every training sample.
    pub labels: Vec<usize>,
    /// Joint log-likelihood of the winning sub-mixture model.
    pub ll: f64,
    /// EM iterations of the winner.
    pub n_iters: usize,
    /// Whether the winner converged within `max_iters`.
    pub converged: bool,
    /// Per-iteration log-likelihood of the winner.
    pub trace: Vec<f64>,
    /// Candidates that ran the full EM.
    pub n_candidates: usize,
    /// Index of the winner among them.
    pub best_candidate: usize,
}

/// What the searches for every component count share: standardised features, the robust
/// slip scale and the warm-start model's classes.
pub(crate) struct SearchInput {
    /// Standardised `n x d` features.
    scaled: Vec<f64>,
    /// Added to a log-likelihood of `scaled` to make it one of the features as given (nats).
    pub(crate) ll_to_given: f64,
    /// 1 / sigma^2 of slip against the slope-neighbour median (robust sigma, %).
    inv_s2: f64,
    /// An additional start: the warm-start model's class of every sample.
    extra: Option<Vec<usize>>,
}

impl SearchInput {
    /// Computes the shared input of the samples `prep` (slopes `slope_deg`).
    pub(crate) fn new(prep: &Prepared, slope_deg: &[f64], extra: Option<Vec<usize>>) -> Self {
        let (_, sigma) = slope_median_residuals(prep, slope_deg);
        let (scaled, ll_to_given) = scaled_features_and_ll_shift(prep);
        SearchInput {
            scaled,
            ll_to_given,
            inv_s2: 1.0 / sigma.max(1e-3).powi(2),
            extra,
        }
    }
}

/// Runs the search of the module docs for `k` classes of `m` appearance components each.
pub(crate) fn fit_labels(
    prep: &Prepared,
    input: &SearchInput,
    p: &SlipEmParams,
    k: usize,
    m: usize,
) -> Result<SubmixFit> {
    let scaled = &input.scaled;
    let step = prep.n.div_ceil(SEARCH_MAX_SAMPLES);
    let data = Data::every(prep, scaled, step);
    let (n, d) = (data.n, data.d);
    let q = k * m;
    let inv_s2 = input.inv_s2;
    let starts_per_cutting = (3 * p.n_restarts).max(6);
    let mut candidates: Vec<Vec<usize>> = Vec::new();
    for cut in 0..CUTTINGS {
        let mut rng = restart_rng(p.seed ^ CUT_SALT, 10_000 + cut);
        let clump = kmeans_core(&data.x, n, d, q, p.kmeans_iters, &mut rng);
        let stats = ClumpStats::new(&data, &clump, q);
        let assigns: Vec<(f64, Vec<usize>)> = (0..starts_per_cutting)
            .into_par_iter()
            .map(|s| {
                let mut rng = restart_rng(p.seed, 20_000 + cut * 1000 + s);
                assign_descent(&data, &clump, &stats, k, inv_s2, p.ridge, &mut rng)
            })
            .collect();
        let mut sorted: Vec<&(f64, Vec<usize>)> = assigns.iter().collect();
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut kept: Vec<&Vec<usize>> = Vec::new();
        for (_, a) in sorted {
            if kept.len() == KEPT_PER_CUTTING {
                break;
            }
            if !kept.contains(&a) {
                kept.push(a);
            }
        }
        for a in kept {
            candidates.push(clump.iter().map(|c| a[*c]).collect());
        }
    }
    if let Some(e) = &input.extra {
        candidates.push(e.iter().copied().step_by(step).collect());
    }
    let search_iters = p.max_iters.min(SEARCH_EM_ITERS);
    let runs: Vec<Result<SubRun>> = candidates
        .par_iter()
        .enumerate()
        .map(|(i, labels)| {
            let mut rng = restart_rng(p.seed, 30_000 + i);
            let sub = sub_labels(&data, labels, k, m, p.kmeans_iters, &mut rng);
            sub_em(&data, p, k, m, &sub, search_iters, p.tol.max(SEARCH_TOL))
        })
        .collect();
    let n_candidates = runs.len();
    let mut best: Option<(usize, SubRun)> = None;
    let mut first_err = None;
    for (i, r) in runs.into_iter().enumerate() {
        match r {
            Ok(run) if run.ll.is_finite() => {
                if best.as_ref().is_none_or(|(_, b)| run.ll > b.ll) {
                    best = Some((i, run));
                }
            }
            Ok(_) => {}
            Err(e) => {
                first_err.get_or_insert(e);
            }
        }
    }
    let (best_candidate, mut run) = best.ok_or_else(|| LearnError::AllRestartsFailed {
        restarts: n_candidates,
        first: first_err.map_or_else(
            || "non-finite log-likelihood".to_string(),
            |e| e.to_string(),
        ),
    })?;
    // the winner's EM on every sample: its components label the full set, then EM refines
    // to the parameters' tolerance
    let full = if step > 1 {
        Data::every(prep, scaled, 1)
    } else {
        data
    };
    let init = component_labels(&full, &run.params, k, m);
    run = sub_em(&full, p, k, m, &init, p.max_iters, p.tol)?;
    Ok(SubmixFit {
        labels: run.labels,
        ll: run.ll,
        n_iters: run.n_iters,
        converged: run.converged,
        trace: run.trace,
        n_candidates,
        best_candidate,
    })
}

/// Seed salt of the clump cuttings (keeps their streams apart from the restarts').
const CUT_SALT: u64 = 0x5ab_0001;

/// Per-clump slip normal equations: sum g g^T and sum g z over each clump's samples.
struct ClumpStats {
    gram: Vec<f64>,
    rhs: Vec<f64>,
    count: Vec<usize>,
}

impl ClumpStats {
    fn new(data: &Data, clump: &[usize], q: usize) -> ClumpStats {
        let pp = data.p;
        let mut st = ClumpStats {
            gram: vec![0.0; q * pp * pp],
            rhs: vec![0.0; q * pp],
            count: vec![0; q],
        };
        for (i, c) in clump.iter().enumerate() {
            let g = &data.g[i * pp..(i + 1) * pp];
            st.count[*c] += 1;
            for r in 0..pp {
                st.rhs[c * pp + r] += g[r] * data.z[i];
                for s in 0..pp {
                    st.gram[(c * pp + r) * pp + s] += g[r] * g[s];
                }
            }
        }
        st
    }
}

/// One descent of the clump-to-class assignment from a random start; (cost, assignment).
fn assign_descent(
    data: &Data,
    clump: &[usize],
    stats: &ClumpStats,
    k: usize,
    inv_s2: f64,
    ridge: f64,
    rng: &mut ChaCha8Rng,
) -> (f64, Vec<usize>) {
    use rand::Rng;
    let (pp, q) = (data.p, stats.count.len());
    let mut a: Vec<usize> = (0..q).map(|_| rng.gen_range(0..k)).collect();
    let mut cost = vec![0.0; q * k];
    let mut theta = vec![0.0; k * pp];
    for _ in 0..ASSIGN_ITERS {
        for j in 0..k {
            class_curve(stats, &a, j, ridge, pp, &mut theta[j * pp..(j + 1) * pp]);
        }
        cost.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..data.n {
            let g = &data.g[i * pp..(i + 1) * pp];
            for j in 0..k {
                let pred: f64 = g
                    .iter()
                    .zip(&theta[j * pp..(j + 1) * pp])
                    .map(|(a, b)| a * b)
                    .sum();
                let r = data.z[i] - pred;
                cost[clump[i] * k + j] += (r * r * inv_s2).min(COST_CAP);
            }
        }
        let mut next: Vec<usize> = (0..q).map(|c| argmax(k, |j| -cost[c * k + j])).collect();
        // every class keeps at least one clump: the cheapest move into an empty class
        for j in 0..k {
            if next.contains(&j) {
                continue;
            }
            let mut counts = vec![0usize; k];
            next.iter().for_each(|c| counts[*c] += 1);
            let pick = (0..q).filter(|c| counts[next[*c]] > 1).min_by(|x, y| {
                let dx = cost[x * k + j] - cost[x * k + next[*x]];
                let dy = cost[y * k + j] - cost[y * k + next[*y]];
                dx.total_cmp(&dy)
            });
            if let Some(c) = pick {
                next[c] = j;
            }
        }
        if next == a {
            break;
        }
        a = next;
    }
    let total = (0..q).map(|c| cost[c * k + a[c]]).sum();
    (total, a)
}

/// Ridge least-squares slip curve of the clumps assigned to class `j`, written to `theta`
/// (zero curve when the class has too few samples to fit one).
fn class_curve(
    stats: &ClumpStats,
    a: &[usize],
    j: usize,
    ridge: f64,
    pp: usize,
    theta: &mut [f64],
) {
    let mut gram = [0.0; 64];
    let gram = &mut gram[..pp * pp];
    theta.iter_mut().for_each(|v| *v = 0.0);
    let mut nj = 0usize;
    for (c, cls) in a.iter().enumerate() {
        if *cls != j {
            continue;
        }
        nj += stats.count[c];
        for (g, s) in gram
            .iter_mut()
            .zip(&stats.gram[c * pp * pp..(c + 1) * pp * pp])
        {
            *g += s;
        }
        for (t, s) in theta.iter_mut().zip(&stats.rhs[c * pp..(c + 1) * pp]) {
            *t += s;
        }
    }
    let lam = ridge * (nj as f64).max(1.0);
    for r in 0..pp {
        gram[r * pp + r] += lam;
    }
    if nj < 2 * pp || !cholesky_in_place(gram, pp) {
        theta.iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    cholesky_solve(gram, pp, theta);
    if theta.iter().any(|v| !v.is_finite()) {
        theta.iter_mut().for_each(|v| *v = 0.0);
    }
}

/// Hard component (`class * m + s`) of every sample under sub-mixture parameters (appearance
/// and slip).
fn component_labels(data: &Data, sp: &SubParams, k: usize, m: usize) -> Vec<usize> {
    let mut lj = vec![0.0; k * m];
    let mut ls = vec![0.0; k];
    let mut lin = vec![0.0; k];
    (0..data.n)
        .map(|i| {
            log_joint_row(data, sp, i, k, m, &mut lj, &mut ls, &mut lin);
            argmax(k * m, |c| lj[c])
        })
        .collect()
}

/// Sub-component label `class * m + s` of every sample: k-means within each class.
fn sub_labels(
    data: &Data,
    labels: &[usize],
    k: usize,
    m: usize,
    iters: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<usize> {
    let d = data.d;
    let mut out = vec![0usize; labels.len()];
    for j in 0..k {
        let idx: Vec<usize> = (0..labels.len()).filter(|i| labels[*i] == j).collect();
        if idx.is_empty() {
            continue;
        }
        let mj = m.min(idx.len().div_ceil(2)).max(1);
        let xs: Vec<f64> = idx
            .iter()
            .flat_map(|i| data.x[i * d..(i + 1) * d].iter().copied())
            .collect();
        let sub = if mj > 1 {
            kmeans_core(&xs, idx.len(), d, mj, iters, rng)
        } else {
            vec![0; idx.len()]
        };
        for (i, s) in idx.iter().zip(sub) {
            out[*i] = j * m + s;
        }
    }
    out
}

/// One sub-mixture EM run.
struct SubRun {
    labels: Vec<usize>,
    params: SubParams,
    ll: f64,
    n_iters: usize,
    converged: bool,
    trace: Vec<f64>,
}

/// Parameters of the sub-mixture model (features standardised).
struct SubParams {
    /// log prior of component c = class * m + s.
    log_w: Vec<f64>,
    mean: Vec<f64>,
    /// Inverse lower Cholesky factor of each component's covariance.
    linv: Vec<f64>,
    log_norm: Vec<f64>,
    theta: Vec<f64>,
    s2: Vec<f64>,
    /// -0.5 ln(2 pi s2) per class.
    slip_norm: Vec<f64>,
    outlier: Option<f64>,
    /// ln(1 - outlier) and ln(outlier) + ln(uniform density).
    log_in_out: (f64, f64),
}

/// Log joint of sample `i` with every component into `lj` (slip terms per class in `ls`, the
/// posterior inlier probability per class in `lin`).
#[allow(clippy::too_many_arguments)]
fn log_joint_row(
    data: &Data,
    sp: &SubParams,
    i: usize,
    k: usize,
    m: usize,
    lj: &mut [f64],
    ls: &mut [f64],
    lin: &mut [f64],
) {
    let (d, pp) = (data.d, data.p);
    let x = &data.x[i * d..(i + 1) * d];
    let g = &data.g[i * pp..(i + 1) * pp];
    for j in 0..k {
        let pred: f64 = g
            .iter()
            .zip(&sp.theta[j * pp..(j + 1) * pp])
            .map(|(a, b)| a * b)
            .sum();
        let r = data.z[i] - pred;
        let gauss = sp.slip_norm[j] - 0.5 * r * r / sp.s2[j];
        match sp.outlier {
            Some(_) => {
                let a = sp.log_in_out.0 + gauss;
                let b = sp.log_in_out.1;
                let mx = a.max(b);
                let t = mx + ((a - mx).exp() + (b - mx).exp()).ln();
                ls[j] = t;
                lin[j] = (a - t).exp();
            }
            None => {
                ls[j] = gauss;
                lin[j] = 1.0;
            }
        }
    }
    for c in 0..k * m {
        lj[c] = sp.log_w[c] + log_gauss(x, sp, c, d) + ls[c / m];
    }
}

/// Joint EM of the sub-mixture model from hard component labels, at most `max_iters`
/// iterations; hard class labels from the final posteriors.
fn sub_em(
    data: &Data,
    p: &SlipEmParams,
    k: usize,
    m: usize,
    init: &[usize],
    max_iters: usize,
    tol: f64,
) -> Result<SubRun> {
    let n = data.n;
    let c_n = k * m;
    // responsibilities of components (n x c_n) and slip-inlier probabilities (n x k)
    let mut resp = vec![0.0; n * c_n];
    for (i, c) in init.iter().enumerate() {
        resp[i * c_n + c] = 1.0;
    }
    let mut inlier = vec![1.0; n * k];
    let mut outlier = p.outlier.then_some(p.outlier_init_frac);
    let mut prev = f64::NEG_INFINITY;
    let mut trace = Vec::new();
    let mut ll = f64::NEG_INFINITY;
    let mut converged = false;
    let mut it = 0;
    let mut lj = vec![0.0; c_n];
    let mut ls = vec![0.0; k];
    let mut lin = vec![0.0; k];
    let mut sp = sub_m_step(data, p, k, m, &resp, &inlier, outlier)?;
    while it < max_iters.max(1) {
        it += 1;
        // E-step
        ll = 0.0;
        let mut out_sum = 0.0;
        for i in 0..n {
            log_joint_row(data, &sp, i, k, m, &mut lj, &mut ls, &mut lin);
            let mx = lj.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b));
            let s: f64 = lj.iter().map(|v| (v - mx).exp()).sum();
            let lse = mx + s.ln();
            ll += lse;
            let row = &mut resp[i * c_n..(i + 1) * c_n];
            for c in 0..c_n {
                row[c] = (lj[c] - lse).exp();
            }
            for j in 0..k {
                inlier[i * k + j] = lin[j];
                let rj: f64 = row[j * m..(j + 1) * m].iter().sum();
                out_sum += rj * (1.0 - lin[j]);
            }
        }
        if let Some(e) = outlier.as_mut() {
            *e = (out_sum / n as f64).clamp(OUTLIER_MIN, OUTLIER_MAX);
        }
        if !ll.is_finite() {
            return Err(LearnError::DegenerateClass {
                class: 0,
                weight: 0.0,
            });
        }
        trace.push(ll);
        if ll / n as f64 - prev < tol {
            converged = true;
            break;
        }
        prev = ll / n as f64;
        sp = sub_m_step(data, p, k, m, &resp, &inlier, outlier)?;
    }
    let labels = (0..n)
        .map(|i| {
            let row = &resp[i * c_n..(i + 1) * c_n];
            argmax(k, |j| row[j * m..(j + 1) * m].iter().sum())
        })
        .collect();
    Ok(SubRun {
        labels,
        params: sp,
        ll,
        n_iters: it,
        converged,
        trace,
    })
}

const LOG_2PI: f64 = super::LOG_2PI;

fn log_gauss(x: &[f64], sp: &SubParams, c: usize, d: usize) -> f64 {
    let mu = &sp.mean[c * d..(c + 1) * d];
    let l = &sp.linv[c * d * d..(c + 1) * d * d];
    let mut maha = 0.0;
    for r in 0..d {
        let mut s = 0.0;
        for a in 0..=r {
            s += l[r * d + a] * (x[a] - mu[a]);
        }
        maha += s * s;
    }
    sp.log_norm[c] - 0.5 * maha
}

/// M-step of the sub-mixture model: a Gaussian per component, a slip curve per class (samples
/// weighted by class responsibility times inlier probability).
fn sub_m_step(
    data: &Data,
    p: &SlipEmParams,
    k: usize,
    m: usize,
    resp: &[f64],
    inlier: &[f64],
    outlier: Option<f64>,
) -> Result<SubParams> {
    let (n, d, pp) = (data.n, data.d, data.p);
    let c_n = k * m;
    let mut sp = SubParams {
        log_w: vec![0.0; c_n],
        mean: vec![0.0; c_n * d],
        linv: vec![0.0; c_n * d * d],
        log_norm: vec![0.0; c_n],
        theta: vec![0.0; k * pp],
        s2: vec![1.0; k],
        slip_norm: vec![0.0; k],
        outlier,
        log_in_out: outlier.map_or((0.0, 0.0), |e| ((1.0 - e).ln(), e.ln() + data.log_uniform)),
    };
    let mut cov = vec![0.0; d * d];
    for c in 0..c_n {
        let mut w_sum = super::WEIGHT_EPS;
        let mean = &mut sp.mean[c * d..(c + 1) * d];
        for i in 0..n {
            let w = resp[i * c_n + c];
            w_sum += w;
            for a in 0..d {
                mean[a] += w * data.x[i * d + a];
            }
        }
        mean.iter_mut().for_each(|v| *v /= w_sum);
        cov.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let w = resp[i * c_n + c];
            if w == 0.0 {
                continue;
            }
            let x = &data.x[i * d..(i + 1) * d];
            for r in 0..d {
                for s in 0..=r {
                    cov[r * d + s] += w * (x[r] - mean[r]) * (x[s] - mean[s]);
                }
            }
        }
        for r in 0..d {
            for s in 0..=r {
                let v = cov[r * d + s] / w_sum + if r == s { SUB_COV_REG } else { 0.0 };
                cov[r * d + s] = v;
                cov[s * d + r] = v;
            }
        }
        if !cholesky_in_place(&mut cov, d) {
            return Err(LearnError::DegenerateClass {
                class: c / m,
                weight: w_sum,
            });
        }
        let logdet: f64 = (0..d).map(|r| cov[r * d + r].ln()).sum::<f64>() * 2.0;
        lower_inverse(&cov, d, &mut sp.linv[c * d * d..(c + 1) * d * d]);
        sp.log_norm[c] = -0.5 * (d as f64 * LOG_2PI + logdet);
        sp.log_w[c] = (w_sum / n as f64).ln();
    }
    let mut gram = vec![0.0; pp * pp];
    let mut rhs = vec![0.0; pp];
    for j in 0..k {
        gram.iter_mut().for_each(|v| *v = 0.0);
        rhs.iter_mut().for_each(|v| *v = 0.0);
        let mut w_sum = super::WEIGHT_EPS;
        let weight = |i: usize| -> f64 {
            let rj: f64 = resp[i * c_n + j * m..i * c_n + (j + 1) * m].iter().sum();
            rj * inlier[i * k + j]
        };
        for i in 0..n {
            let w = weight(i);
            if w == 0.0 {
                continue;
            }
            w_sum += w;
            let g = &data.g[i * pp..(i + 1) * pp];
            for r in 0..pp {
                rhs[r] += w * g[r] * data.z[i];
                for s in 0..pp {
                    gram[r * pp + s] += w * g[r] * g[s];
                }
            }
        }
        let lam = p.ridge * w_sum.max(1.0);
        for r in 0..pp {
            gram[r * pp + r] += lam;
        }
        if !cholesky_in_place(&mut gram, pp) {
            return Err(LearnError::DegenerateClass {
                class: j,
                weight: w_sum,
            });
        }
        let theta = &mut sp.theta[j * pp..(j + 1) * pp];
        theta.copy_from_slice(&rhs);
        cholesky_solve(&gram, pp, theta);
        let mut rss = 0.0;
        for i in 0..n {
            let g = &data.g[i * pp..(i + 1) * pp];
            let pred: f64 = g.iter().zip(theta.iter()).map(|(a, b)| a * b).sum();
            rss += weight(i) * (data.z[i] - pred).powi(2);
        }
        sp.s2[j] = (rss / w_sum).max(p.var_floor_pct2);
        sp.slip_norm[j] = -0.5 * (LOG_2PI + sp.s2[j].ln());
        if !sp.s2[j].is_finite() || theta.iter().any(|t| !t.is_finite()) {
            return Err(LearnError::DegenerateClass {
                class: j,
                weight: w_sum,
            });
        }
    }
    Ok(sp)
}
