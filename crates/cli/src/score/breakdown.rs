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
/// Width (deg) of one bearing band ahead (absolute angle off the true heading).
pub const BEARING_BAND_DEG: f64 = 15.0;
/// Width (s) of one time band: the costmaps' stamps since the first scored costmap.
pub const TIME_BAND_S: f64 = 30.0;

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

/// One band of absolute bearing off the true heading: on the path (0-15 deg) or beside it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BearingBand {
    /// Lower edge (deg).
    pub min_deg: f64,
    /// Upper edge (deg).
    pub max_deg: f64,
    /// slipmap's errors on the band's known cells ahead.
    #[serde(flatten)]
    pub stats: Stats,
    /// Terrain-blind MAE on the same cells.
    pub terrain_blind_mae_pct: Option<f64>,
    /// The human-supervised baseline's MAE on the band's cells that have it.
    pub supervised_mae_pct: Option<f64>,
}

/// The cells ahead of the costmaps of one time band: how the error falls as the robot learns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimeBand {
    /// Start (s since the first scored costmap).
    pub min_s: f64,
    /// End (s).
    pub max_s: f64,
    /// slipmap's errors on the band's known cells ahead.
    #[serde(flatten)]
    pub stats: Stats,
    /// Terrain-blind MAE on the same cells.
    pub terrain_blind_mae_pct: Option<f64>,
    /// The human-supervised baseline's MAE (curves from the whole run's samples) on the band's
    /// cells that have it.
    pub supervised_mae_pct: Option<f64>,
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
    /// By absolute bearing off the true heading, [`BEARING_BAND_DEG`] bands.
    pub by_bearing: Vec<BearingBand>,
    /// By the costmap's time since the first scored costmap, [`TIME_BAND_S`] bands.
    pub by_time: Vec<TimeBand>,
    /// Slope error on the known cells ahead that have a predicted slope.
    pub slope_error_deg: SlopeError,
    /// MAE of the true curve of the true terrain at the predicted slope (clamped 0..100)
    /// against the truth: the part of the error that slope alone explains.
    pub perfect_model_at_predicted_slope: Stats,
    /// slipmap's errors on the same cells (those with a predicted slope).
    pub slipmap_on_cells_with_slope: Stats,
    /// The paper's human-supervised baseline: a curve per true terrain fit on the run's own
    /// samples with their true labels, read at the predicted slope and the cell's true terrain
    /// (clamped 0..100), on the cells ahead whose terrain has such a curve.
    pub supervised_at_predicted_slope: Stats,
    /// slipmap's errors on the cells of `supervised_at_predicted_slope`.
    pub slipmap_on_cells_with_supervised: Stats,
    /// The same baseline online: its curves refit on the samples collected before each
    /// costmap, on the node's training schedule (what the robot could have known then).
    pub supervised_online_at_predicted_slope: Stats,
    /// slipmap's errors on the cells of `supervised_online_at_predicted_slope`.
    pub slipmap_on_cells_with_supervised_online: Stats,
}

/// Running sums of the breakdown.
#[derive(Debug, Clone, Default)]
pub struct Breakdown {
    bands: Vec<(ErrorStats, ErrorStats, ErrorStats)>,
    slope_bands: BTreeMap<i64, (ErrorStats, ErrorStats)>,
    bearing_bands: BTreeMap<i64, BandAcc>,
    time_bands: BTreeMap<i64, BandAcc>,
    slope: ErrorStats,
    perfect: ErrorStats,
    with_slope: ErrorStats,
    supervised: ErrorStats,
    with_supervised: ErrorStats,
    online: ErrorStats,
    with_online: ErrorStats,
}

/// Running sums of one bearing or time band: slipmap, terrain-blind, human-supervised.
#[derive(Debug, Clone, Default)]
struct BandAcc {
    slipmap: ErrorStats,
    blind: ErrorStats,
    supervised: ErrorStats,
}

impl BandAcc {
    fn add(&mut self, c: &AheadCell) {
        self.slipmap.add_pair(c.predicted_pct, c.truth_pct);
        self.blind.add_pair(c.blind_pct, c.truth_pct);
        if let Some(s) = c.supervised_pct {
            self.supervised.add_pair(s, c.truth_pct);
        }
    }
}

/// The bands of `width` as (lower edge, upper edge, slipmap's stats, terrain-blind MAE,
/// supervised MAE).
fn band_rows(
    bands: &BTreeMap<i64, BandAcc>,
    width: f64,
) -> impl Iterator<Item = (f64, f64, Stats, Option<f64>, Option<f64>)> + '_ {
    bands.iter().map(move |(k, b)| {
        (
            *k as f64 * width,
            (*k + 1) as f64 * width,
            Stats::from(&b.slipmap),
            round3(b.blind.mae()),
            round3(b.supervised.mae()),
        )
    })
}

/// One known cell ahead.
#[derive(Debug, Clone, Copy)]
pub struct AheadCell {
    /// Horizontal range from base_link (m).
    pub range_m: f64,
    /// Bearing off the true heading (deg, either side).
    pub bearing_deg: f64,
    /// The costmap's stamp since the first scored costmap (s).
    pub elapsed_s: f64,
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
    /// The human-supervised baseline's slip (%) at the predicted slope, if it has one.
    pub supervised_pct: Option<f64>,
    /// Its online version's slip (%), if it has one yet.
    pub supervised_online_pct: Option<f64>,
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
        if c.bearing_deg.is_finite() {
            let k = (c.bearing_deg.abs() / BEARING_BAND_DEG).floor() as i64;
            self.bearing_bands.entry(k).or_default().add(c);
        }
        if c.elapsed_s.is_finite() {
            let k = (c.elapsed_s / TIME_BAND_S).floor().max(0.0) as i64;
            self.time_bands.entry(k).or_default().add(c);
        }
        if let Some((pred_deg, true_deg, at_pred)) = c.slope {
            b.2.add_pair(pred_deg, true_deg);
            self.slope.add_pair(pred_deg, true_deg);
            self.perfect.add_pair(at_pred, c.truth_pct);
            self.with_slope.add_pair(c.predicted_pct, c.truth_pct);
        }
        if let Some(s) = c.supervised_pct {
            self.supervised.add_pair(s, c.truth_pct);
            self.with_supervised.add_pair(c.predicted_pct, c.truth_pct);
        }
        if let Some(s) = c.supervised_online_pct {
            self.online.add_pair(s, c.truth_pct);
            self.with_online.add_pair(c.predicted_pct, c.truth_pct);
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
        let by_bearing = band_rows(&self.bearing_bands, BEARING_BAND_DEG)
            .map(|(lo, hi, stats, blind, sup)| BearingBand {
                min_deg: lo,
                max_deg: hi,
                stats,
                terrain_blind_mae_pct: blind,
                supervised_mae_pct: sup,
            })
            .collect();
        let by_time = band_rows(&self.time_bands, TIME_BAND_S)
            .map(|(lo, hi, stats, blind, sup)| TimeBand {
                min_s: lo,
                max_s: hi,
                stats,
                terrain_blind_mae_pct: blind,
                supervised_mae_pct: sup,
            })
            .collect();
        BreakdownScore {
            by_range,
            by_true_slope,
            by_bearing,
            by_time,
            slope_error_deg: SlopeError::from(&self.slope),
            perfect_model_at_predicted_slope: Stats::from(&self.perfect),
            slipmap_on_cells_with_slope: Stats::from(&self.with_slope),
            supervised_at_predicted_slope: Stats::from(&self.supervised),
            slipmap_on_cells_with_supervised: Stats::from(&self.with_supervised),
            supervised_online_at_predicted_slope: Stats::from(&self.online),
            slipmap_on_cells_with_supervised_online: Stats::from(&self.with_online),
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
            bearing_deg: -20.0,
            elapsed_s: 10.0,
            predicted_pct: 10.0,
            truth_pct: 8.0,
            true_slope_deg: 3.0,
            blind_pct: 7.0,
            slope: Some((4.0, 3.0, 9.0)),
            supervised_pct: Some(12.0),
            supervised_online_pct: Some(7.0),
        });
        // 1.9 m without a slope; 4.2 m with one.
        b.add(&AheadCell {
            range_m: 1.9,
            bearing_deg: 5.0,
            elapsed_s: 12.0,
            predicted_pct: 5.0,
            truth_pct: 8.0,
            true_slope_deg: -2.0,
            blind_pct: 8.0,
            slope: None,
            supervised_pct: None,
            supervised_online_pct: None,
        });
        b.add(&AheadCell {
            range_m: 4.2,
            bearing_deg: 29.0,
            elapsed_s: 95.0,
            predicted_pct: 20.0,
            truth_pct: 30.0,
            true_slope_deg: 3.0,
            blind_pct: 25.0,
            slope: Some((1.0, 3.0, 24.0)),
            supervised_pct: None,
            supervised_online_pct: None,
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
        // The supervised baseline only on the cell that has it: 12 vs 8; slipmap 10 vs 8.
        assert_eq!(s.supervised_at_predicted_slope.mae_pct, Some(4.0));
        assert_eq!(s.supervised_at_predicted_slope.cells, 1);
        assert_eq!(s.slipmap_on_cells_with_supervised.mae_pct, Some(2.0));
        assert_eq!(s.supervised_online_at_predicted_slope.mae_pct, Some(1.0));
        assert_eq!(s.slipmap_on_cells_with_supervised_online.cells, 1);
        let sb: Vec<(f64, u64, Option<f64>)> = s
            .by_true_slope
            .iter()
            .map(|b| (b.min_deg, b.stats.cells, b.stats.mae_pct))
            .collect();
        assert_eq!(sb, vec![(-5.0, 1, Some(3.0)), (0.0, 2, Some(6.0))]);
        // Bearings -20 and 29 deg share the 15-30 band (errors 2 and 10); 5 deg is on the path.
        let bb: Vec<(f64, u64, Option<f64>, Option<f64>)> = s
            .by_bearing
            .iter()
            .map(|b| {
                (
                    b.min_deg,
                    b.stats.cells,
                    b.stats.mae_pct,
                    b.supervised_mae_pct,
                )
            })
            .collect();
        assert_eq!(
            bb,
            vec![(0.0, 1, Some(3.0), None), (15.0, 2, Some(6.0), Some(4.0))]
        );
        // 10 and 12 s in the first 30 s (errors 2 and 3), 95 s in the fourth band.
        let tb: Vec<(f64, u64, Option<f64>)> = s
            .by_time
            .iter()
            .map(|b| (b.min_s, b.stats.cells, b.stats.mae_pct))
            .collect();
        assert_eq!(tb, vec![(0.0, 2, Some(2.5)), (90.0, 1, Some(10.0))]);
    }
}
