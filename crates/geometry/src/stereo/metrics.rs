//! Middlebury-style disparity evaluation.
//!
//! Over every pixel with finite ground truth ("all" mask): `bad_X_pct` is the percentage whose
//! estimate is invalid OR off by more than X px (invalid counts as bad, as the Middlebury v3
//! tables do for sparse results); `avg_err_px` is the mean absolute error over pixels where both
//! estimate and ground truth are valid; `density_pct` is the percentage of ground-truth pixels
//! with a valid estimate.

use serde::{Deserialize, Serialize};

use crate::error::{GeometryError, Result};
use crate::stereo::DisparityMap;

/// Disparity error figures against ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StereoMetrics {
    /// Percentage of GT pixels invalid or with error > 1 px.
    pub bad_1_pct: f64,
    /// Percentage of GT pixels invalid or with error > 2 px.
    pub bad_2_pct: f64,
    /// Percentage of GT pixels invalid or with error > 4 px.
    pub bad_4_pct: f64,
    /// Mean absolute error (px) over pixels valid in both maps.
    pub avg_err_px: f64,
    /// Percentage of GT pixels with a valid estimate.
    pub density_pct: f64,
    /// Number of pixels with ground truth.
    pub n_gt: usize,
}

/// Evaluates an estimate against ground truth of the same size (GT `NaN` = unknown).
pub fn evaluate(estimate: &DisparityMap, ground_truth: &DisparityMap) -> Result<StereoMetrics> {
    if estimate.width() != ground_truth.width() || estimate.height() != ground_truth.height() {
        return Err(GeometryError::MapSizeMismatch {
            a_w: estimate.width(),
            a_h: estimate.height(),
            b_w: ground_truth.width(),
            b_h: ground_truth.height(),
        });
    }
    let (mut n_gt, mut n_valid, mut b1, mut b2, mut b4) = (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut sum_err = 0.0f64;
    for (e, g) in estimate.as_slice().iter().zip(ground_truth.as_slice()) {
        if !g.is_finite() {
            continue;
        }
        n_gt += 1;
        if !e.is_finite() {
            b1 += 1;
            b2 += 1;
            b4 += 1;
            continue;
        }
        n_valid += 1;
        let err = f64::from((e - g).abs());
        sum_err += err;
        b1 += usize::from(err > 1.0);
        b2 += usize::from(err > 2.0);
        b4 += usize::from(err > 4.0);
    }
    let pct = |k: usize| {
        if n_gt == 0 {
            0.0
        } else {
            100.0 * k as f64 / n_gt as f64
        }
    };
    Ok(StereoMetrics {
        bad_1_pct: pct(b1),
        bad_2_pct: pct(b2),
        bad_4_pct: pct(b4),
        avg_err_px: if n_valid == 0 {
            f64::NAN
        } else {
            sum_err / n_valid as f64
        },
        density_pct: pct(n_valid),
        n_gt,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_counts_as_bad() {
        let gt = DisparityMap::from_vec(5, 1, vec![10.0, 10.0, 10.0, 10.0, f32::INFINITY]).unwrap();
        let est = DisparityMap::from_vec(5, 1, vec![10.5, 11.5, 13.0, f32::NAN, 1.0]).unwrap();
        let m = evaluate(&est, &gt).unwrap();
        assert_eq!(m.n_gt, 4);
        assert!((m.bad_1_pct - 75.0).abs() < 1e-9);
        assert!((m.bad_2_pct - 50.0).abs() < 1e-9);
        assert!((m.bad_4_pct - 25.0).abs() < 1e-9);
        assert!((m.avg_err_px - 5.0 / 3.0).abs() < 1e-9);
        assert!((m.density_pct - 75.0).abs() < 1e-9);
        assert!(evaluate(&DisparityMap::invalid(2, 2), &gt).is_err());
    }
}
