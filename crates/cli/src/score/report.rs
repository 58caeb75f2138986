//! The costmap score as it goes into report.json (`costmap`) and `slipmap score --json`, and
//! its printed table.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::metrics::ErrorStats;
use super::wedge::Wedge;

fn round(x: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (x * f).round() / f
}

/// Rounds to 3 decimals (the report's precision).
pub fn round3(x: Option<f64>) -> Option<f64> {
    x.map(|v| round(v, 3))
}

/// MAE, bias and RMSE (%) over some cells; null without cells.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Mean absolute error (percentage points).
    pub mae_pct: Option<f64>,
    /// Mean of predicted - true (percentage points).
    pub bias_pct: Option<f64>,
    /// Root mean square error (percentage points).
    pub rmse_pct: Option<f64>,
    /// Cells compared.
    pub cells: u64,
}

impl From<&ErrorStats> for Stats {
    fn from(s: &ErrorStats) -> Self {
        Self {
            mae_pct: round3(s.mae()),
            bias_pct: round3(s.bias()),
            rmse_pct: round3(s.rmse()),
            cells: s.n(),
        }
    }
}

/// The prediction on the cells ahead.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AheadScore {
    /// Errors of the known cells ahead.
    #[serde(flatten)]
    pub stats: Stats,
    /// 100 * known cells ahead / seen cells ahead, summed over the costmaps.
    pub coverage_pct: Option<f64>,
    /// Cells ahead that had been in the camera's view, summed over the costmaps.
    pub seen_cells: u64,
    /// Mean known cells ahead per scored costmap.
    pub known_cells_per_costmap: Option<f64>,
    /// Mean seen cells ahead per scored costmap.
    pub seen_cells_per_costmap: Option<f64>,
    /// Known cells ahead that had never been in view by the truth (VO drift, edge of view).
    pub known_cells_never_seen: u64,
    /// Why the seen cells ahead that are unknown in the costmap are unknown, summed over the
    /// costmaps (from the grid map published with each costmap).
    pub unknown_seen: UnknownSeen,
    /// The same by horizontal range from base_link, 1 m bands from 1 m.
    pub unknown_seen_by_range: Vec<UnknownBand>,
}

/// [`UnknownSeen`] of one range band ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UnknownBand {
    /// Near edge (m).
    pub min_m: f64,
    /// Far edge (m).
    pub max_m: f64,
    /// Seen cells ahead in the band, summed over the costmaps.
    pub seen_cells: u64,
    /// Why those left unknown are.
    #[serde(flatten)]
    pub unknown: UnknownSeen,
}

/// Seen cells ahead left unknown by the costmap, by what the grid map of the same stamp says.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct UnknownSeen {
    /// Outside the costmap's extent.
    pub outside_costmap: u64,
    /// No grid map with the costmap's stamp and layout.
    pub no_grid_map: u64,
    /// The grid map has no slope for the cell (no plane fit: too few stereo points, occluded).
    pub no_slope: u64,
    /// A slope but no predicted slip (no features, no model yet, or a failed prediction).
    pub no_prediction: u64,
    /// A predicted slip the costmap leaves out (beyond `max_extrapolation_deg`).
    pub masked: u64,
}

impl UnknownSeen {
    /// The counts of `self` and `o` added.
    pub fn plus(self, o: &UnknownSeen) -> UnknownSeen {
        UnknownSeen {
            outside_costmap: self.outside_costmap + o.outside_costmap,
            no_grid_map: self.no_grid_map + o.no_grid_map,
            no_slope: self.no_slope + o.no_slope,
            no_prediction: self.no_prediction + o.no_prediction,
            masked: self.masked + o.masked,
        }
    }
}

/// A baseline on all known cells (flattened) and on the known cells ahead.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BaselineScore {
    /// On every known cell.
    #[serde(flatten)]
    pub all: Stats,
    /// On the known cells ahead.
    pub ahead: Stats,
}

/// The two truth-derived baselines, on the cells the costmap knows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Baselines {
    /// Mean over terrains of the true curves at the true slope.
    pub terrain_blind: BaselineScore,
    /// Always 0 %.
    pub constant_0: BaselineScore,
}

/// One terrain class's cells ahead.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassAhead {
    /// Errors of its known cells ahead.
    #[serde(flatten)]
    pub stats: Stats,
    /// Its cells ahead seen by the camera, summed over the costmaps.
    pub seen_cells: u64,
    /// 100 * its known cells ahead / its seen cells ahead.
    pub coverage_pct: Option<f64>,
    /// MAE of the terrain-blind baseline on its known cells ahead.
    pub terrain_blind_mae_pct: Option<f64>,
    /// The human-supervised baseline's errors on its known cells ahead that have it.
    pub supervised: Stats,
    /// Errors of its known cells ahead by the learnt class the costmap's grid map gave them
    /// (class id as a string; empty without a `terrain_class` layer): which learnt classes this
    /// terrain is taken for, and what each costs.
    pub by_learnt_class: BTreeMap<String, Stats>,
}

/// One terrain class (by the truth grid).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassScore {
    /// Class id in the truth grid.
    pub class_id: u8,
    /// Its cells ahead.
    pub ahead: ClassAhead,
    /// All its known cells.
    pub all: Stats,
}

/// What happened to the costmap messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CostmapCounts {
    /// Costmaps given to the scorer.
    pub read: u64,
    /// Costmaps scored.
    pub scored: u64,
    /// Skipped: stamp before the first or after the last true pose.
    pub skipped_outside_pose_range: u64,
    /// Skipped: the nearest true pose is more than 0.5 s away.
    pub skipped_pose_gap: u64,
    /// Skipped: stamp earlier than the previous costmap's.
    pub skipped_out_of_order: u64,
    /// Skipped: resolution other than the scorer's cell size, or data size not width x height.
    pub skipped_bad_geometry: u64,
    /// Scored without registration: the robot's own pose was missing at the stamp.
    pub unregistered: u64,
}

/// How far the robot's own odometry was from the truth at the scored costmaps' stamps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct PoseDrift {
    /// How the costmaps were registered: `robot` (through the robot's own pose) or `odom`
    /// (the robot's odom frame taken as the true one).
    pub registration: &'static str,
    /// Mean horizontal distance (m).
    pub mean_m: Option<f64>,
    /// Largest horizontal distance (m).
    pub max_m: Option<f64>,
    /// Largest yaw difference (deg, either sign).
    pub max_yaw_deg: Option<f64>,
}

/// What happened to the left images (the camera-view bookkeeping).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ImageCounts {
    /// Image stamps up to the last scored costmap.
    pub read: u64,
    /// Images whose view was added to the seen cells.
    pub used: u64,
    /// Skipped: no true pose (outside the pose range or a gap).
    pub skipped_no_pose: u64,
}

/// Known cells left out of every metric, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CellSkips {
    /// The prediction is NaN (or an occupancy value outside -1..100).
    pub nan_prediction: u64,
    /// The cell centre is outside the truth grid.
    pub outside_truth_grid: u64,
    /// A truth layer is NaN at the cell.
    pub nan_truth: u64,
    /// The truth class has no curve.
    pub unknown_class: u64,
}

/// The whole costmap score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CostmapScore {
    /// What was scored: the /slipmap/costmap occupancy values.
    pub prediction: &'static str,
    /// Errors over all known cells of all costmaps.
    #[serde(flatten)]
    pub all: Stats,
    /// On the cells ahead.
    pub ahead: AheadScore,
    /// The baselines on the same cells.
    pub baselines: Baselines,
    /// MAE ahead / terrain-blind MAE ahead (below 1: vision helps).
    pub mae_ratio_to_terrain_blind_ahead: Option<f64>,
    /// Where the error ahead comes from (range bands, slope error, slope-only error).
    pub ahead_breakdown: super::breakdown::BreakdownScore,
    /// The robot's odometry against the truth, and how the costmaps were registered.
    pub pose_drift: PoseDrift,
    /// Samples labelled with their true terrain for the human-supervised baseline.
    pub supervised_samples: u64,
    /// Samples left out of it (cell outside the truth grid or of unknown terrain).
    pub supervised_samples_unlabelled: u64,
    /// Coverage of the grid map's slip interval on the cells ahead, against the run's own
    /// measured-slip noise (crate::score::interval).
    pub interval: super::interval::IntervalScore,
    /// Per terrain name (truth curves).
    pub per_class: BTreeMap<String, ClassScore>,
    /// Costmap counts.
    pub costmaps: CostmapCounts,
    /// Image counts.
    pub images: ImageCounts,
    /// Known cells skipped.
    pub cells_skipped: CellSkips,
    /// The ahead region.
    pub wedge: Wedge,
    /// Farthest horizontal range (m) at which a cell counts as seen.
    pub view_max_range_m: f64,
    /// Cell side (m).
    pub cell_m: f64,
}

fn fmt(v: Option<f64>, signed: bool) -> String {
    match (v, signed) {
        (Some(x), true) => format!("{x:+.2}"),
        (Some(x), false) => format!("{x:.2}"),
        (None, _) => "n/a".into(),
    }
}

impl CostmapScore {
    /// As JSON (the `costmap` object of report.json).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// The compact printed table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let w = &self.wedge;
        let _ = writeln!(
            s,
            "costmap vs truth ({} costmaps scored of {}; ahead = {}-{} m, +-{} deg):",
            self.costmaps.scored, self.costmaps.read, w.min_m, w.max_m, w.half_angle_deg
        );
        let _ = writeln!(
            s,
            "  {:<15} {:>9} {:>8} {:>8} {:>8} {:>10}",
            "ahead", "MAE %", "bias %", "RMSE %", "cells", "coverage %"
        );
        let a = &self.ahead;
        let _ = writeln!(
            s,
            "  {:<15} {:>9} {:>8} {:>8} {:>8} {:>10}",
            "slipmap",
            fmt(a.stats.mae_pct, false),
            fmt(a.stats.bias_pct, true),
            fmt(a.stats.rmse_pct, false),
            a.stats.cells,
            fmt(a.coverage_pct, false)
        );
        for (name, b) in [
            ("terrain-blind", &self.baselines.terrain_blind),
            ("constant 0", &self.baselines.constant_0),
        ] {
            let _ = writeln!(
                s,
                "  {:<15} {:>9} {:>8} {:>8}",
                name,
                fmt(b.ahead.mae_pct, false),
                fmt(b.ahead.bias_pct, true),
                fmt(b.ahead.rmse_pct, false)
            );
        }
        let _ = writeln!(
            s,
            "  MAE / terrain-blind: {}   known / seen cells ahead per costmap: {} / {}",
            self.mae_ratio_to_terrain_blind_ahead
                .map(|r| format!("{r:.3}"))
                .unwrap_or_else(|| "n/a".into()),
            fmt(a.known_cells_per_costmap, false),
            fmt(a.seen_cells_per_costmap, false)
        );
        for (name, c) in &self.per_class {
            let _ = writeln!(
                s,
                "  {:<15} {:>9} {:>8} {:>8} {:>8} {:>10}",
                name,
                fmt(c.ahead.stats.mae_pct, false),
                fmt(c.ahead.stats.bias_pct, true),
                fmt(c.ahead.stats.rmse_pct, false),
                c.ahead.stats.cells,
                fmt(c.ahead.coverage_pct, false)
            );
        }
        let _ = writeln!(
            s,
            "  all known cells: MAE {} %, bias {} %, {} cells (terrain-blind {}, constant 0 {})",
            fmt(self.all.mae_pct, false),
            fmt(self.all.bias_pct, true),
            self.all.cells,
            fmt(self.baselines.terrain_blind.all.mae_pct, false),
            fmt(self.baselines.constant_0.all.mae_pct, false)
        );
        let iv = &self.interval;
        let _ = writeln!(
            s,
            "  slip interval ahead: covers {} % of what the rover would measure, mean width {} points ({} cells; noise of {} samples)",
            fmt(iv.ahead.coverage_pct, false),
            fmt(iv.ahead.mean_width_pct, false),
            iv.ahead.cells,
            iv.noise_samples
        );
        let b = &iv.baseline_constant_width;
        let _ = writeln!(
            s,
            "  constant-width band around the mean on the same cells: covers {} % at that width; needs {} points for 90 %",
            fmt(b.coverage_at_same_width_pct, false),
            fmt(b.width_for_nominal_pct, false)
        );
        let d = &self.pose_drift;
        let _ = writeln!(
            s,
            "  registered through the robot's pose: {}; odometry drift mean {} m, max {} m, yaw max {} deg",
            if d.registration == "robot" { "yes" } else { "no (no odom -> base_link on /tf)" },
            fmt(d.mean_m, false),
            fmt(d.max_m, false),
            fmt(d.max_yaw_deg, true)
        );
        let b = &self.ahead_breakdown;
        let bands: Vec<String> = b
            .by_range
            .iter()
            .map(|r| {
                format!(
                    "{}-{} m {} (blind {}, slope rms {})",
                    r.min_m,
                    r.max_m,
                    fmt(r.stats.mae_pct, false),
                    fmt(r.terrain_blind_mae_pct, false),
                    fmt(r.slope_error_deg.rms_deg, false)
                )
            })
            .collect();
        if !bands.is_empty() {
            let _ = writeln!(s, "  MAE ahead by range: {}", bands.join("; "));
        }
        let sbands: Vec<String> = b
            .by_true_slope
            .iter()
            .map(|r| {
                format!(
                    "{}..{} deg {} (blind {}, {} cells)",
                    r.min_deg,
                    r.max_deg,
                    fmt(r.stats.mae_pct, false),
                    fmt(r.terrain_blind_mae_pct, false),
                    r.stats.cells
                )
            })
            .collect();
        if !sbands.is_empty() {
            let _ = writeln!(s, "  MAE ahead by true slope: {}", sbands.join("; "));
        }
        let bbands: Vec<String> = b
            .by_bearing
            .iter()
            .map(|r| {
                format!(
                    "{}-{} deg {} (blind {}, supervised {}, {} cells)",
                    r.min_deg,
                    r.max_deg,
                    fmt(r.stats.mae_pct, false),
                    fmt(r.terrain_blind_mae_pct, false),
                    fmt(r.supervised_mae_pct, false),
                    r.stats.cells
                )
            })
            .collect();
        if !bbands.is_empty() {
            let _ = writeln!(
                s,
                "  MAE ahead by bearing off the heading: {}",
                bbands.join("; ")
            );
        }
        let tbands: Vec<String> = b
            .by_time
            .iter()
            .map(|r| {
                format!(
                    "{}-{} s {} (blind {}, supervised {})",
                    r.min_s,
                    r.max_s,
                    fmt(r.stats.mae_pct, false),
                    fmt(r.terrain_blind_mae_pct, false),
                    fmt(r.supervised_mae_pct, false),
                )
            })
            .collect();
        if !tbands.is_empty() {
            let _ = writeln!(s, "  MAE ahead by time: {}", tbands.join("; "));
        }
        if b.slope_error_deg.cells > 0 {
            let _ = writeln!(
                s,
                "  slope ahead: bias {} deg, RMS {} deg; a perfect terrain model at these slopes: MAE {} (slipmap {} on the same cells)",
                fmt(b.slope_error_deg.bias_deg, true),
                fmt(b.slope_error_deg.rms_deg, false),
                fmt(b.perfect_model_at_predicted_slope.mae_pct, false),
                fmt(b.slipmap_on_cells_with_slope.mae_pct, false)
            );
        }
        if b.supervised_at_predicted_slope.cells > 0 {
            let _ = writeln!(
                s,
                "  human-supervised baseline (a curve per true terrain from the run's {} samples, at these slopes): MAE {} (slipmap {} on the same {} cells); online, from the samples before each costmap: {} (slipmap {} on {} cells)",
                self.supervised_samples,
                fmt(b.supervised_at_predicted_slope.mae_pct, false),
                fmt(b.slipmap_on_cells_with_supervised.mae_pct, false),
                b.supervised_at_predicted_slope.cells,
                fmt(b.supervised_online_at_predicted_slope.mae_pct, false),
                fmt(b.slipmap_on_cells_with_supervised_online.mae_pct, false),
                b.supervised_online_at_predicted_slope.cells
            );
        }
        let skipped = self.costmaps.skipped_outside_pose_range
            + self.costmaps.skipped_pose_gap
            + self.costmaps.skipped_out_of_order
            + self.costmaps.skipped_bad_geometry;
        let c = &self.cells_skipped;
        let cells = c.nan_prediction + c.outside_truth_grid + c.nan_truth + c.unknown_class;
        if skipped > 0 || cells > 0 {
            let _ = writeln!(
                s,
                "  skipped: {skipped} costmaps, {cells} known cells (see report `costmap.costmaps`, `costmap.cells_skipped`)"
            );
        }
        s
    }
}
