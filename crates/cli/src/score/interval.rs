//! Coverage of the grid map's slip interval (`slip_lo_pct`..`slip_hi_pct`) on the cells ahead:
//! for each known cell, the probability that the slip the rover would measure there falls in
//! the published interval, given the cell's true curve value at the true slope along the
//! rover's true heading and the world's measurement noise. The noise is the run's own: the
//! residuals (measured slip - true curve value at the true slope) of every sample the
//! rover made, which carry the simulator's slip noise, its outlier events and the VO error at
//! their true rates, with no model of them assumed.

use std::collections::BTreeMap;

use serde::Serialize;

use super::report::round3;

/// The measured-slip residuals of the run's samples (sorted, %).
#[derive(Debug, Clone, Default)]
pub struct NoiseModel {
    residuals_pct: Vec<f64>,
}

impl NoiseModel {
    /// From the residuals (measured - true curve, %) of the samples; non-finite ones dropped.
    pub fn new(mut residuals_pct: Vec<f64>) -> Self {
        residuals_pct.retain(|r| r.is_finite());
        residuals_pct.sort_by(f64::total_cmp);
        Self { residuals_pct }
    }

    /// Residuals known.
    pub fn n_residuals(&self) -> usize {
        self.residuals_pct.len()
    }

    /// Probability that `truth_pct + residual` lies in `[lo, hi]` (None without residuals).
    pub fn prob_inside(&self, truth_pct: f64, lo: f64, hi: f64) -> Option<f64> {
        let r = &self.residuals_pct;
        if r.is_empty() || lo.is_nan() || hi.is_nan() || lo > hi {
            return None;
        }
        let below_hi = r.partition_point(|x| truth_pct + x <= hi);
        let below_lo = r.partition_point(|x| truth_pct + x < lo);
        Some((below_hi - below_lo) as f64 / r.len() as f64)
    }
}

/// The cells ahead kept for the constant-width baseline: (true curve value, predicted mean).
#[derive(Debug, Clone, Default)]
pub struct BaselineCells(Vec<(f64, f64)>);

impl BaselineCells {
    /// Adds a cell: its unclamped true curve value and slipmap's mean prediction (%).
    pub fn add(&mut self, truth_pct: f64, mean_pct: f64) {
        if truth_pct.is_finite() && mean_pct.is_finite() {
            self.0.push((truth_pct, mean_pct));
        }
    }

    /// Mean coverage (%) of the band `mean +- half_width_pct` under `noise`.
    fn coverage_pct(&self, noise: &NoiseModel, half_width_pct: f64) -> Option<f64> {
        if self.0.is_empty() {
            return None;
        }
        let sum: f64 = self
            .0
            .iter()
            .filter_map(|(t, m)| noise.prob_inside(*t, m - half_width_pct, m + half_width_pct))
            .sum();
        Some(100.0 * sum / self.0.len() as f64)
    }

    /// The constant-width baseline: the coverage of `mean +- w / 2` for slipmap's own mean
    /// width `w`, and the width (points) a constant band needs for `target_pct` coverage
    /// (chosen with the truth: an oracle-calibrated constant band).
    pub fn baseline(
        &self,
        noise: &NoiseModel,
        mean_width_pct: Option<f64>,
        target_pct: f64,
    ) -> ConstantWidthBaseline {
        let same = mean_width_pct.and_then(|w| self.coverage_pct(noise, 0.5 * w));
        let mut needed = None;
        if self
            .coverage_pct(noise, 200.0)
            .is_some_and(|c| c >= target_pct)
        {
            let (mut lo, mut hi) = (0.0, 200.0);
            while hi - lo > 0.01 {
                let mid = 0.5 * (lo + hi);
                if self.coverage_pct(noise, mid).unwrap_or(0.0) < target_pct {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            needed = Some(2.0 * hi);
        }
        ConstantWidthBaseline {
            coverage_at_same_width_pct: round3(same),
            width_for_nominal_pct: round3(needed),
        }
    }
}

/// A band of one width around slipmap's mean prediction on every cell ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ConstantWidthBaseline {
    /// Its coverage (%) at slipmap's mean interval width.
    pub coverage_at_same_width_pct: Option<f64>,
    /// Its width (points) at the nominal coverage (chosen with the truth).
    pub width_for_nominal_pct: Option<f64>,
}

/// Running sums of interval coverage.
#[derive(Debug, Clone, Copy, Default)]
pub struct IntervalAcc {
    cells: u64,
    prob_sum: f64,
    width_sum_pct: f64,
}

impl IntervalAcc {
    /// Adds one cell: its coverage probability and interval width (points).
    pub fn add(&mut self, prob: f64, width_pct: f64) {
        self.cells += 1;
        self.prob_sum += prob;
        self.width_sum_pct += width_pct;
    }

    fn stats(&self) -> IntervalStats {
        let n = self.cells as f64;
        IntervalStats {
            coverage_pct: round3((self.cells > 0).then(|| 100.0 * self.prob_sum / n)),
            mean_width_pct: round3((self.cells > 0).then(|| self.width_sum_pct / n)),
            cells: self.cells,
        }
    }
}

/// Coverage of the interval over some cells.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IntervalStats {
    /// Mean probability (%) that the measured slip falls in the interval.
    pub coverage_pct: Option<f64>,
    /// Mean width of the interval (points).
    pub mean_width_pct: Option<f64>,
    /// Cells with an interval.
    pub cells: u64,
}

/// The interval's coverage ahead: all cells and per true terrain.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IntervalScore {
    /// Cells 1-6 m ahead.
    #[serde(flatten)]
    pub ahead: IntervalStats,
    /// Per terrain name.
    pub per_class: BTreeMap<String, IntervalStats>,
    /// Sample residuals the noise model was built from.
    pub noise_samples: usize,
    /// The constant-width band around the mean prediction on the same cells (nominal 90 %).
    pub baseline_constant_width: ConstantWidthBaseline,
}

impl IntervalScore {
    /// From the accumulators (per class id, named by `name_of`).
    pub fn new(
        ahead: &IntervalAcc,
        per_class: &BTreeMap<u8, IntervalAcc>,
        name_of: impl Fn(u8) -> String,
        (noise, cells): (&NoiseModel, &BaselineCells),
    ) -> Self {
        let stats = ahead.stats();
        Self {
            baseline_constant_width: cells.baseline(noise, stats.mean_width_pct, 90.0),
            ahead: stats,
            per_class: per_class
                .iter()
                .map(|(k, a)| (name_of(*k), a.stats()))
                .collect(),
            noise_samples: noise.n_residuals(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_counts_the_residuals_that_land_inside() {
        let n = NoiseModel::new(vec![-2.0, -1.0, 0.0, 1.0, 2.0, f64::NAN]);
        assert_eq!(n.n_residuals(), 5);
        assert_eq!(n.prob_inside(10.0, 9.0, 11.0), Some(0.6));
        assert_eq!(n.prob_inside(10.0, 0.0, 100.0), Some(1.0));
        assert_eq!(n.prob_inside(10.0, 12.5, 20.0), Some(0.0));
        assert_eq!(n.prob_inside(10.0, 11.0, 9.0), None);
        assert_eq!(NoiseModel::default().prob_inside(1.0, 0.0, 2.0), None);
        let mut a = IntervalAcc::default();
        a.add(1.0, 4.0);
        a.add(0.5, 6.0);
        let s = a.stats();
        assert_eq!(s.coverage_pct, Some(75.0));
        assert_eq!(s.mean_width_pct, Some(5.0));
        // residuals uniform on -2..2 (41 of them): a constant band needs width ~3.6 for 90 %
        let n = NoiseModel::new((0..=40).map(|i| -2.0 + 0.1 * f64::from(i)).collect());
        let mut cells = BaselineCells::default();
        cells.add(10.0, 10.0);
        cells.add(20.0, 20.0);
        let b = cells.baseline(&n, Some(2.02), 90.0);
        assert!(
            (b.width_for_nominal_pct.unwrap() - 3.6).abs() < 0.15,
            "{b:?}"
        );
        assert!(
            (b.coverage_at_same_width_pct.unwrap() - 51.2).abs() < 0.5,
            "{b:?}"
        );
    }
}
