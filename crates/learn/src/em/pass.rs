//! The fused pass of one EM iteration: the E-step of the current model over fixed chunks of
//! samples (rayon, reduced in chunk order) and the M-step's sufficient statistics per class.

use super::{Params, Prepared, CHUNK, LOG_2PI};
use crate::error::{LearnError, Result};
use crate::linalg::{cholesky_in_place, lower_inverse};
use crate::params::{MAX_CLASSES, MAX_FEATURES};
use rayon::prelude::*;
use soft::chunk_soft;

mod soft;

/// Which E-step a pass runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Pass {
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
pub(super) struct Layout {
    pub(super) d: usize,
    pub(super) p: usize,
    pub(super) k: usize,
}

impl Layout {
    pub(super) fn class_len(&self) -> usize {
        3 + self.d + self.d * self.d + self.p * self.p + self.p
    }
    pub(super) fn len(&self) -> usize {
        2 + self.k * self.class_len()
    }
    pub(super) fn class(&self, j: usize) -> usize {
        2 + j * self.class_len()
    }
}

/// Reduced statistics of one pass.
pub(super) struct Stats {
    pub(super) lay: Layout,
    pub(super) v: Vec<f64>,
}

impl Stats {
    pub(super) fn ll(&self) -> f64 {
        self.v[0]
    }
    pub(super) fn out_sum(&self) -> f64 {
        self.v[1]
    }
    /// (sw, swq, sx, sxx, sgg, sgz, szz) of class j.
    #[allow(clippy::type_complexity)]
    pub(super) fn class(&self, j: usize) -> (f64, f64, &[f64], &[f64], &[f64], &[f64], f64) {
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
pub(super) struct KClass<const D: usize, const P: usize> {
    pub(super) log_norm: f64,
    pub(super) linv: [[f64; D]; D],
    pub(super) mu: [f64; D],
    pub(super) theta: [f64; P],
    pub(super) slip_norm: f64,
    pub(super) half_inv_s2: f64,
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

pub(super) const MV_MAX: usize = 1 + MAX_FEATURES + MAX_FEATURES * (MAX_FEATURES + 1) / 2;
pub(super) const MS_MAX: usize =
    2 + crate::basis::MAX_COEFS + crate::basis::MAX_COEFS * (crate::basis::MAX_COEFS + 1) / 2;

/// Per-sample monomials whose weighted sums are the M-step's sufficient statistics:
/// vision `[1, x_a, x_a x_b (a <= b)]`, slip `[1, z^2, g_a z, g_a g_b (a <= b)]`.
/// Accumulating `w * h` over a fixed-length contiguous array vectorises.
#[inline(always)]
pub(super) fn monomials<const D: usize, const P: usize>(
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
pub(super) fn write_class<const D: usize, const P: usize>(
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
pub(super) fn kernel<const D: usize, const P: usize>(
    params: &Params,
) -> Result<[KClass<D, P>; MAX_CLASSES]> {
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
pub(super) fn vision_term<const D: usize, const P: usize>(c: &KClass<D, P>, x: &[f64; D]) -> f64 {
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
pub(super) fn slip_term<const D: usize, const P: usize>(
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

/// Runs one pass and reduces the chunk statistics in chunk order.
pub(super) fn run_pass(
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
