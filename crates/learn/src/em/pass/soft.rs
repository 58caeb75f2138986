//! The soft (posterior-weighted) pass over one chunk, in blocks of 64 samples: class
//! log-likelihoods, log-sum-exp and the weighted monomial sums as register-tiled products.

use super::{slip_term, write_class, KClass, Layout, Prepared, MS_MAX, MV_MAX};
use crate::params::{MAX_CLASSES, MAX_FEATURES};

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
pub(super) fn chunk_soft<const D: usize, const P: usize>(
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

#[cfg(test)]
mod tests {
    use super::*;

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
