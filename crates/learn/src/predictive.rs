//! The predictive distribution of the slip (%) the rover would measure on one cell: a mixture
//! over terrain classes of Gaussians (each class's curve value, with its residual noise, its
//! curve-coefficient uncertainty at that slope and a spread that grows beyond the slopes the
//! class was driven on), plus the uniform outlier component. Its quantiles give the interval
//! layers of the grid map (issue 15); its CDF at a measured slip is the probability integral
//! transform the pipeline calibrates the intervals with.

use crate::params::MAX_CLASSES;

/// Slip distribution of one query (appearance, slope): `sum_j w_j N(mean_j, sd_j^2)` mixed
/// with a uniform outlier over `[outlier_min_pct, outlier_max_pct]` of weight `outlier_weight`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipDistribution {
    n: usize,
    weight: [f64; MAX_CLASSES],
    mean_pct: [f64; MAX_CLASSES],
    sd_pct: [f64; MAX_CLASSES],
    outlier_weight: f64,
    outlier_min_pct: f64,
    outlier_max_pct: f64,
}

impl Default for SlipDistribution {
    /// A point mass at 0 % slip (no component).
    fn default() -> Self {
        SlipDistribution {
            n: 0,
            weight: [0.0; MAX_CLASSES],
            mean_pct: [0.0; MAX_CLASSES],
            sd_pct: [0.0; MAX_CLASSES],
            outlier_weight: 0.0,
            outlier_min_pct: 0.0,
            outlier_max_pct: 0.0,
        }
    }
}

/// Standard normal CDF, from the complementary error function of Numerical Recipes (`erfcc`,
/// fractional error below 1.2e-7 everywhere).
pub fn normal_cdf(z: f64) -> f64 {
    let x = -z / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * x.abs());
    let poly = -1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * (-x * x + poly).exp();
    let erfc = if x >= 0.0 { erfc } else { 2.0 - erfc };
    0.5 * erfc
}

impl SlipDistribution {
    /// A mixture of Gaussian components `(weight, mean %, sd %)` (weights renormalised to sum to
    /// `1 - outlier_weight`; at most `MAX_CLASSES`, the rest ignored) and a uniform outlier
    /// component of weight `outlier_weight` over `outlier_range_pct`.
    pub fn new(
        components: impl IntoIterator<Item = (f64, f64, f64)>,
        outlier_weight: f64,
        outlier_range_pct: [f64; 2],
    ) -> Self {
        let mut d = SlipDistribution::default();
        for (w, m, s) in components.into_iter().take(MAX_CLASSES) {
            if !(w > 0.0 && m.is_finite() && s.is_finite()) {
                continue;
            }
            d.weight[d.n] = w;
            d.mean_pct[d.n] = m;
            d.sd_pct[d.n] = s.max(1e-6);
            d.n += 1;
        }
        let [lo, hi] = outlier_range_pct;
        let ow = if lo.is_finite() && hi.is_finite() && hi > lo && d.n > 0 {
            outlier_weight.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let total: f64 = d.weight[..d.n].iter().sum();
        for w in &mut d.weight[..d.n] {
            *w *= (1.0 - ow) / total;
        }
        d.outlier_weight = ow;
        d.outlier_min_pct = if ow > 0.0 { lo } else { 0.0 };
        d.outlier_max_pct = if ow > 0.0 { hi } else { 0.0 };
        d
    }

    /// Number of Gaussian components.
    pub fn n_components(&self) -> usize {
        self.n
    }

    /// Mean slip (%) of the distribution.
    pub fn mean_pct(&self) -> f64 {
        let g: f64 = (0..self.n).map(|j| self.weight[j] * self.mean_pct[j]).sum();
        g + self.outlier_weight * 0.5 * (self.outlier_min_pct + self.outlier_max_pct)
    }

    /// Probability that the measured slip is at most `slip_pct`.
    pub fn cdf(&self, slip_pct: f64) -> f64 {
        if self.n == 0 {
            return if slip_pct >= 0.0 { 1.0 } else { 0.0 };
        }
        let mut p = 0.0;
        for j in 0..self.n {
            p += self.weight[j] * normal_cdf((slip_pct - self.mean_pct[j]) / self.sd_pct[j]);
        }
        if self.outlier_weight > 0.0 {
            let (lo, hi) = (self.outlier_min_pct, self.outlier_max_pct);
            p += self.outlier_weight * ((slip_pct - lo) / (hi - lo)).clamp(0.0, 1.0);
        }
        p.clamp(0.0, 1.0)
    }

    /// The slip (%) at which the CDF reaches `p` (0..1), to 1e-3 points; the support's ends
    /// (8 sd beyond the outermost components) for `p` at or beyond 0 and 1. Newton steps from
    /// the moment-matched Gaussian's quantile, kept inside a shrinking bracket (bisection when a
    /// step would leave it), so a few CDF evaluations suffice.
    pub fn quantile(&self, p: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let (mut m1, mut m2, mut wsum) = (0.0, 0.0, 0.0);
        for j in 0..self.n {
            let (w, m, s) = (self.weight[j], self.mean_pct[j], self.sd_pct[j]);
            lo = lo.min(m - 8.0 * s);
            hi = hi.max(m + 8.0 * s);
            m1 += w * m;
            m2 += w * (s * s + m * m);
            wsum += w;
        }
        if self.outlier_weight > 0.0 {
            lo = lo.min(self.outlier_min_pct);
            hi = hi.max(self.outlier_max_pct);
        }
        if p.is_nan() || p <= 0.0 {
            return lo;
        }
        if p >= 1.0 {
            return hi;
        }
        let mean = m1 / wsum;
        let sd = (m2 / wsum - mean * mean).max(1e-12).sqrt();
        let mut x = (mean + sd * probit(p)).clamp(lo, hi);
        for _ in 0..60 {
            let (f, dens) = self.cdf_pdf(x);
            if f < p {
                lo = x;
            } else {
                hi = x;
            }
            let newton = x - (f - p) / dens;
            let next = if dens > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if (next - x).abs() < 1e-3 || hi - lo < 1e-3 {
                return next;
            }
            x = next;
        }
        x
    }

    /// CDF and density at `slip_pct` (at least one component).
    fn cdf_pdf(&self, slip_pct: f64) -> (f64, f64) {
        const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
        let (mut f, mut dens) = (0.0, 0.0);
        for j in 0..self.n {
            let z = (slip_pct - self.mean_pct[j]) / self.sd_pct[j];
            f += self.weight[j] * normal_cdf(z);
            dens += self.weight[j] * INV_SQRT_2PI * (-0.5 * z * z).exp() / self.sd_pct[j];
        }
        if self.outlier_weight > 0.0 {
            let (lo, hi) = (self.outlier_min_pct, self.outlier_max_pct);
            f += self.outlier_weight * ((slip_pct - lo) / (hi - lo)).clamp(0.0, 1.0);
            if slip_pct > lo && slip_pct < hi {
                dens += self.outlier_weight / (hi - lo);
            }
        }
        (f, dens)
    }

    /// The central interval `[lo, hi]` (%) holding `coverage` (0..1) of the probability.
    pub fn interval_pct(&self, coverage: f64) -> [f64; 2] {
        let tail = 0.5 * (1.0 - coverage.clamp(0.0, 1.0));
        [self.quantile(tail), self.quantile(1.0 - tail)]
    }
}

/// Inverse of the standard normal CDF (Acklam's rational approximation, relative error below
/// 1.2e-9); infinite at 0 and 1.
pub fn probit(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    }
}

/// Upper quantile of the chi-square distribution with `dof` degrees of freedom at `z` standard
/// normal deviates (Wilson-Hilferty).
pub(crate) fn chi2_quantile(dof: usize, z: f64) -> f64 {
    let k = dof.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_normal_cdf_matches_tabulated_values() {
        for (z, want) in [
            (0.0, 0.5),
            (1.0, 0.841_344_746),
            (1.644_853_627, 0.95),
            (-1.959_963_985, 0.025),
            (3.0, 0.998_650_102),
        ] {
            assert!(
                (normal_cdf(z) - want).abs() < 2e-7,
                "{z}: {}",
                normal_cdf(z)
            );
        }
    }

    #[test]
    fn probit_inverts_the_normal_cdf() {
        for p in [1e-6, 0.001, 0.02, 0.05, 0.3, 0.5, 0.8, 0.975, 0.999_9] {
            assert!(
                (normal_cdf(probit(p)) - p).abs() < 1e-6 * p.max(1e-2),
                "{p}"
            );
        }
        assert!((probit(0.975) - 1.959_964).abs() < 1e-6);
    }

    #[test]
    fn a_single_gaussian_has_the_gaussian_interval() {
        let d = SlipDistribution::new([(1.0, 10.0, 2.0)], 0.0, [0.0, 0.0]);
        let [lo, hi] = d.interval_pct(0.9);
        assert!((lo - (10.0 - 1.644_853_6 * 2.0)).abs() < 2e-3, "{lo}");
        assert!((hi - (10.0 + 1.644_853_6 * 2.0)).abs() < 2e-3, "{hi}");
        assert!((d.cdf(10.0) - 0.5).abs() < 1e-7);
        assert!((d.mean_pct() - 10.0).abs() < 1e-12);
    }

    #[test]
    fn the_mixture_and_the_outlier_widen_the_interval() {
        let one = SlipDistribution::new([(1.0, 10.0, 2.0)], 0.0, [0.0, 0.0]);
        let two = SlipDistribution::new([(0.5, 10.0, 2.0), (0.5, 30.0, 2.0)], 0.0, [0.0, 0.0]);
        let out = SlipDistribution::new([(1.0, 10.0, 2.0)], 0.2, [0.0, 100.0]);
        let w = |d: &SlipDistribution| {
            let [lo, hi] = d.interval_pct(0.9);
            hi - lo
        };
        assert!(w(&two) > w(&one) + 15.0, "{} {}", w(&two), w(&one));
        assert!(w(&out) > w(&one) + 5.0, "{} {}", w(&out), w(&one));
        // The weights are renormalised around the outlier's share.
        assert!((out.cdf(1000.0) - 1.0).abs() < 1e-12);
        assert!((out.cdf(-1000.0)).abs() < 1e-12);
        for p in [0.001, 0.05, 0.3, 0.5, 0.9, 0.99] {
            for d in [&one, &two, &out] {
                let q = d.quantile(p);
                assert!((d.cdf(q) - p).abs() < 1e-3, "{p}: {q} {}", d.cdf(q));
            }
        }
    }

    #[test]
    fn chi2_quantiles_are_close_to_tables() {
        // 99.9 % points (z = 3.090): 10.83 (1 dof), 13.82 (2), 20.52 (5).
        for (k, want) in [(1, 10.83), (2, 13.82), (5, 20.52)] {
            let q = chi2_quantile(k, 3.090_232);
            assert!((q - want).abs() / want < 0.06, "{k}: {q}");
        }
    }
}
