//! The M-step: priors, Gaussians and slip curves (ridge, NNLS or partially pooled) from the
//! pass statistics.

use super::{Params, Prepared, Stats, OUTLIER_MAX, OUTLIER_MIN, WEIGHT_EPS};
use crate::dataset::SlipDataset;
use crate::error::{LearnError, Result};
use crate::linalg::{cholesky_in_place, cholesky_solve};
use crate::model::SlipModel;
use crate::nnls::nnls_gram;
use crate::params::SlipEmParams;

/// Settings the M-step needs.
pub(super) struct MCfg {
    pub(super) ridge: f64,
    pub(super) pool: f64,
    pub(super) cov_reg: f64,
    pub(super) var_floor: f64,
    pub(super) nonneg: bool,
}

impl MCfg {
    pub(super) fn of(p: &SlipEmParams) -> MCfg {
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
pub(super) fn argmax(n: usize, v: impl Fn(usize) -> f64) -> usize {
    (0..n).fold(0, |b, j| if v(j) > v(b) { j } else { b })
}

/// The class of sample `i` of `ds`: `given[i]` when labels are given, else the argmax of
/// `model`'s joint posterior (vision and slip), with `post` (n_classes slots) as scratch.
pub(super) fn hard_class(
    model: &SlipModel,
    ds: &SlipDataset,
    i: usize,
    given: Option<&[usize]>,
    post: &mut [f64],
) -> Result<usize> {
    if let Some(l) = given {
        return Ok(l[i]);
    }
    let (slope, slip) = (ds.slope_deg()[i], ds.slip_pct()[i]);
    model.responsibilities(ds.features_of(i), slope, slip, post)?;
    Ok(argmax(model.n_classes(), |j| post[j]))
}

pub(super) fn m_step(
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
