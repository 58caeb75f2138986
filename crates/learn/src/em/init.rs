//! Starts for EM: k-means++ on scaled features (with the slip residual column for the
//! slip-aware starts), vision-only argmax labels, per-restart RNG streams.

use super::{kernel, vision_term, Params, Prepared, CHUNK};
use crate::error::{LearnError, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Hard vision-only class of every sample (argmax_j log pi_j + log N(x; mu_j, Sigma_j)).
pub(super) fn vision_argmax(prep: &Prepared, params: &Params) -> Result<Vec<usize>> {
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
pub(super) fn scaled_features(prep: &Prepared) -> Vec<f64> {
    scaled_features_and_ll_shift(prep).0
}

/// [`scaled_features`] and what turns a log-likelihood of them into one of the features as
/// given: the log-Jacobian of the scaling, `n * sum_a ln(factor_a)` (nats). Without it the
/// sub-mixture search and the paper's EM would be compared in different units.
pub(super) fn scaled_features_and_ll_shift(prep: &Prepared) -> (Vec<f64>, f64) {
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
pub(super) fn slip_aware_labels(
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
pub(super) fn slip_residuals(prep: &Prepared, slope_deg: &[f64]) -> Vec<f64> {
    let (res, mad) = slope_median_residuals(prep, slope_deg);
    res.iter().map(|r| (r / mad).clamp(-5.0, 5.0)).collect()
}

/// Raw slip residual (%) of every sample against the median slip of the `2h + 1` samples
/// nearest in slope (deg), h = clamp(n / 20, 5, 50), and their robust scale (1.4826 MAD, %).
pub(super) fn slope_median_residuals(prep: &Prepared, slope_deg: &[f64]) -> (Vec<f64>, f64) {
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
pub(super) fn kmeans_core(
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
pub(super) fn restart_rng(seed: u64, restart: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(restart as u64 + 1);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::Basis;
    use crate::dataset::SlipDataset;

    use super::super::Prepared;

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
}
