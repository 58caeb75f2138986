//! Where the error ahead comes from: the known cells ahead by range band, and, when the outputs
//! carry the grid map's `slope_deg` layer, the slope error and the error a perfect terrain model
//! would make with slipmap's slopes (the true curve of the true terrain read at the predicted
//! slope), which splits the MAE into a slope part and an appearance/curve part.

use std::collections::BTreeMap;

use serde::Serialize;

use super::metrics::ErrorStats;
use super::report::{round3, Stats};

/// Width (m) of one range band ahead.
pub const RANGE_BAND_M: f64 = 1.0;
/// Width (deg) of one true-slope band ahead.
pub const SLOPE_BAND_DEG: f64 = 5.0;

/// One range band of the cells ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RangeBand {
    /// Near edge (m, horizontal distance from base_link).
    pub min_m: f64,
    /// Far edge (m).
    pub max_m: f64,
    /// slipmap's errors in the band.
    #[serde(flatten)]
    pub stats: Stats,
    /// Terrain-blind MAE on the same cells.
    pub terrain_blind_mae_pct: Option<f64>,
    /// Slope error (predicted - true, deg) on the band's cells with a slope.
    pub slope_error_deg: SlopeError,
}

/// One band of true slope along the heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SlopeBand {
    /// Lower edge (deg).
    pub min_deg: f64,
    /// Upper edge (deg).
    pub max_deg: f64,
    /// slipmap's errors on the band's known cells ahead.
    #[serde(flatten)]
    pub stats: Stats,
    /// Terrain-blind MAE on the same cells.
    pub terrain_blind_mae_pct: Option<f64>,
}

/// Predicted minus true slope along the heading (deg).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SlopeError {
    /// Mean (deg).
    pub bias_deg: Option<f64>,
    /// Root mean square (deg).
    pub rms_deg: Option<f64>,
    /// Cells with a predicted slope.
    pub cells: u64,
}

impl From<&ErrorStats> for SlopeError {
    fn from(s: &ErrorStats) -> Self {
        Self {
            bias_deg: round3(s.bias()),
            rms_deg: round3(s.rmse()),
            cells: s.n(),
        }
    }
}

/// The breakdown of the error ahead (report.json `costmap.ahead_breakdown`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BreakdownScore {
    /// By horizontal range from base_link, [`RANGE_BAND_M`] bands over the ahead wedge.
    pub by_range: Vec<RangeBand>,
    /// By true slope along the heading, [`SLOPE_BAND_DEG`] bands.
    pub by_true_slope: Vec<SlopeBand>,
    /// Slope error on the known cells ahead that have a predicted slope.
    pub slope_error_deg: SlopeError,
    /// MAE of the true curve of the true terrain at the predicted slope (clamped 0..100)
    /// against the truth: the part of the error that slope alone explains.
    pub perfect_model_at_predicted_slope: Stats,
    /// slipmap's errors on the same cells (those with a predicted slope).
    pub slipmap_on_cells_with_slope: Stats,
}

/// Running sums of the breakdown.
#[derive(Debug, Clone, Default)]
pub struct Breakdown {
    bands: Vec<(ErrorStats, ErrorStats, ErrorStats)>,
    slope_bands: BTreeMap<i64, (ErrorStats, ErrorStats)>,
    slope: ErrorStats,
    perfect: ErrorStats,
    with_slope: ErrorStats,
}

/// One known cell ahead.
#[derive(Debug, Clone, Copy)]
pub struct AheadCell {
    /// Horizontal range from base_link (m).
    pub range_m: f64,
    /// slipmap's slip (%).
    pub predicted_pct: f64,
    /// True slip (%).
    pub truth_pct: f64,
    /// True slope along the heading (deg).
    pub true_slope_deg: f64,
    /// Terrain-blind slip (%).
    pub blind_pct: f64,
    /// slipmap's slope along the heading (deg) and the true curve's slip there (%), if known.
    pub slope: Option<(f64, f64, f64)>,
}

impl Breakdown {
    /// Adds one known cell ahead; `slope` is (predicted slope, true slope, true curve at the
    /// predicted slope).
    pub fn add(&mut self, c: &AheadCell) {
        let band = (c.range_m / RANGE_BAND_M).floor().max(0.0) as usize;
        if self.bands.len() <= band {
            self.bands.resize(band + 1, Default::default());
        }
        let b = &mut self.bands[band];
        b.0.add_pair(c.predicted_pct, c.truth_pct);
        b.1.add_pair(c.blind_pct, c.truth_pct);
        if c.true_slope_deg.is_finite() {
            let k = (c.true_slope_deg / SLOPE_BAND_DEG).floor() as i64;
            let sb = self.slope_bands.entry(k).or_default();
            sb.0.add_pair(c.predicted_pct, c.truth_pct);
            sb.1.add_pair(c.blind_pct, c.truth_pct);
        }
        if let Some((pred_deg, true_deg, at_pred)) = c.slope {
            b.2.add_pair(pred_deg, true_deg);
            self.slope.add_pair(pred_deg, true_deg);
            self.perfect.add_pair(at_pred, c.truth_pct);
            self.with_slope.add_pair(c.predicted_pct, c.truth_pct);
        }
    }

    /// The report.
    pub fn finish(&self) -> BreakdownScore {
        let by_range = self
            .bands
            .iter()
            .enumerate()
            .filter(|(_, b)| b.0.n() > 0)
            .map(|(i, b)| RangeBand {
                min_m: i as f64 * RANGE_BAND_M,
                max_m: (i + 1) as f64 * RANGE_BAND_M,
                stats: Stats::from(&b.0),
                terrain_blind_mae_pct: round3(b.1.mae()),
                slope_error_deg: SlopeError::from(&b.2),
            })
            .collect();
        let by_true_slope = self
            .slope_bands
            .iter()
            .map(|(k, b)| SlopeBand {
                min_deg: *k as f64 * SLOPE_BAND_DEG,
                max_deg: (*k + 1) as f64 * SLOPE_BAND_DEG,
                stats: Stats::from(&b.0),
                terrain_blind_mae_pct: round3(b.1.mae()),
            })
            .collect();
        BreakdownScore {
            by_range,
            by_true_slope,
            slope_error_deg: SlopeError::from(&self.slope),
            perfect_model_at_predicted_slope: Stats::from(&self.perfect),
            slipmap_on_cells_with_slope: Stats::from(&self.with_slope),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_and_the_slope_split() {
        let mut b = Breakdown::default();
        // 1.5 m: prediction 10 vs truth 8, slope 4 vs 3 deg, true curve at 4 deg = 9.
        b.add(&AheadCell {
            range_m: 1.5,
            predicted_pct: 10.0,
            truth_pct: 8.0,
            true_slope_deg: 3.0,
            blind_pct: 7.0,
            slope: Some((4.0, 3.0, 9.0)),
        });
        // 1.9 m without a slope; 4.2 m with one.
        b.add(&AheadCell {
            range_m: 1.9,
            predicted_pct: 5.0,
            truth_pct: 8.0,
            true_slope_deg: -2.0,
            blind_pct: 8.0,
            slope: None,
        });
        b.add(&AheadCell {
            range_m: 4.2,
            predicted_pct: 20.0,
            truth_pct: 30.0,
            true_slope_deg: 3.0,
            blind_pct: 25.0,
            slope: Some((1.0, 3.0, 24.0)),
        });
        let s = b.finish();
        assert_eq!(s.by_range.len(), 2);
        let near = &s.by_range[0];
        assert_eq!((near.min_m, near.max_m, near.stats.cells), (1.0, 2.0, 2));
        assert_eq!(near.stats.mae_pct, Some(2.5));
        assert_eq!(near.terrain_blind_mae_pct, Some(0.5));
        assert_eq!(near.slope_error_deg.cells, 1);
        assert_eq!(s.by_range[1].min_m, 4.0);
        assert_eq!(s.slope_error_deg.bias_deg, Some(-0.5));
        assert_eq!(s.slope_error_deg.rms_deg, Some(1.581));
        assert_eq!(s.perfect_model_at_predicted_slope.mae_pct, Some(3.5));
        assert_eq!(s.slipmap_on_cells_with_slope.mae_pct, Some(6.0));
        assert_eq!(s.slipmap_on_cells_with_slope.cells, 2);
        let sb: Vec<(f64, u64, Option<f64>)> = s
            .by_true_slope
            .iter()
            .map(|b| (b.min_deg, b.stats.cells, b.stats.mae_pct))
            .collect();
        assert_eq!(sb, vec![(-5.0, 1, Some(3.0)), (0.0, 2, Some(6.0))]);
    }
}
