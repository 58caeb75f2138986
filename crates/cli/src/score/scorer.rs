//! The walk in stamp order: images mark the cells in view, each costmap's known cells are
//! compared with their true slip (module doc of `score` has the definitions).

use std::collections::BTreeMap;

use super::breakdown::{AheadCell, Breakdown};
use super::cells::CellRow;
use super::interval::{BaselineCells, IntervalAcc, IntervalScore, NoiseModel};
use super::metrics::{percent, ratio, ErrorStats};
use super::register::{drift, Planar};
use super::report::{
    round3, BaselineScore, Baselines, CellSkips, ClassAhead, ClassScore, CostmapCounts,
    CostmapScore, ImageCounts, PoseDrift, Stats, UnknownBand, UnknownSeen,
};
use super::supervised::{LabelledSample, SupervisedCurves};
use super::truth::{heading_rad, CellMiss, Truth};
use super::view::{CameraView, SeenCells};
use super::wedge::Wedge;

/// Lowest slip (%) a costmap cell can hold.
pub const COSTMAP_MIN_PCT: f64 = 0.0;
/// Highest slip (%) a costmap cell can hold.
pub const COSTMAP_MAX_PCT: f64 = 100.0;

/// One costmap as a grid of predictions (no message types).
#[derive(Debug, Clone, PartialEq)]
pub struct CostmapFrame {
    /// Header stamp (ns).
    pub stamp_ns: i64,
    /// Odom x (m) of the (0, 0) cell's outer corner (OccupancyGrid `info.origin`).
    pub origin_x_m: f64,
    /// Odom y (m) of that corner.
    pub origin_y_m: f64,
    /// Yaw of the origin pose (rad).
    pub yaw_rad: f64,
    /// Cell side (m).
    pub cell_m: f64,
    /// Cells per row (along the grid's x).
    pub width: usize,
    /// Rows (along the grid's y).
    pub height: usize,
    /// Predicted slip (%) per cell, row-major from the origin; `None` = unknown.
    pub slip_pct: Vec<Option<f64>>,
    /// slipmap's slope along the heading (deg) per cell, same layout (the grid map's
    /// `slope_deg` layer); empty when the outputs have no grid map for this stamp.
    pub slope_deg: Vec<Option<f64>>,
    /// slipmap's learnt class per cell, same layout (the grid map's `terrain_class` layer);
    /// empty when the outputs have no grid map for this stamp.
    pub learnt_class: Vec<Option<u8>>,
    /// slipmap's predicted slip (%) per cell before the costmap's masking, same layout (the
    /// grid map's `slip_mean_pct` layer); empty when the outputs have no grid map for this stamp.
    pub grid_slip_pct: Vec<Option<f64>>,
    /// slipmap's slip interval `[lo, hi]` (%) per cell, same layout (the grid map's
    /// `slip_lo_pct` and `slip_hi_pct` layers); empty without them.
    pub interval_pct: Vec<Option<[f64; 2]>>,
}

impl CostmapFrame {
    /// An occupancy value as a prediction: -1 unknown, 0..100 the slip %, anything else NaN.
    pub fn occupancy_slip_pct(v: i8) -> Option<f64> {
        match v {
            -1 => None,
            0..=100 => Some(f64::from(v)),
            _ => Some(f64::NAN),
        }
    }

    /// Row-major index of the cell holding the odom point (x, y) (m), if inside the grid.
    pub fn index_of(&self, x_m: f64, y_m: f64) -> Option<usize> {
        let (dx, dy) = (x_m - self.origin_x_m, y_m - self.origin_y_m);
        let (s, c) = self.yaw_rad.sin_cos();
        let (gx, gy) = (c * dx + s * dy, -s * dx + c * dy);
        let (col, row) = ((gx / self.cell_m).floor(), (gy / self.cell_m).floor());
        (col >= 0.0 && row >= 0.0 && col < self.width as f64 && row < self.height as f64)
            .then(|| row as usize * self.width + col as usize)
    }

    /// Odom centre (m) of the cell at row-major index `i`.
    pub fn centre_of(&self, i: usize) -> (f64, f64) {
        let (col, row) = (i % self.width.max(1), i / self.width.max(1));
        let (gx, gy) = (
            (col as f64 + 0.5) * self.cell_m,
            (row as f64 + 0.5) * self.cell_m,
        );
        let (s, c) = self.yaw_rad.sin_cos();
        (
            self.origin_x_m + c * gx - s * gy,
            self.origin_y_m + s * gx + c * gy,
        )
    }
}

/// Counts the seen cell at odom (x, y) in `u` when the costmap leaves it unknown, by reason.
pub(super) fn count_unknown(f: &CostmapFrame, x: f64, y: f64, u: &mut UnknownSeen) {
    let Some(i) = f.index_of(x, y) else {
        u.outside_costmap += 1;
        return;
    };
    if f.slip_pct.get(i).copied().flatten().is_some() {
        return;
    }
    let n = f.slip_pct.len();
    if f.slope_deg.len() != n || f.grid_slip_pct.len() != n {
        u.no_grid_map += 1;
    } else if f.slope_deg[i].is_none() {
        u.no_slope += 1;
    } else if f.grid_slip_pct[i].is_none() {
        u.no_prediction += 1;
    } else {
        u.masked += 1;
    }
}

#[derive(Debug, Clone, Default)]
struct ClassAcc {
    all: ErrorStats,
    ahead: ErrorStats,
    blind_ahead: ErrorStats,
    supervised_ahead: ErrorStats,
    seen_ahead: u64,
    /// Errors ahead by the learnt class the costmap gave the cell.
    by_learnt: BTreeMap<u8, ErrorStats>,
}

#[derive(Debug, Clone, Default)]
struct Acc {
    all: ErrorStats,
    ahead: ErrorStats,
    blind_all: ErrorStats,
    blind_ahead: ErrorStats,
    zero_all: ErrorStats,
    zero_ahead: ErrorStats,
    seen_ahead: u64,
    known_ahead_never_seen: u64,
    /// Seen cells and unknown reasons per 1 m range band (band b: b..b+1 m); their sum is the
    /// report's total.
    unknown_by_range: Vec<(u64, UnknownSeen)>,
    classes: BTreeMap<u8, ClassAcc>,
    breakdown: Breakdown,
    supervised_samples: u64,
    supervised_samples_unlabelled: u64,
    interval_ahead: IntervalAcc,
    interval_by_class: BTreeMap<u8, IntervalAcc>,
    interval_baseline: BaselineCells,
    drift_sum_m: f64,
    drift_n: u64,
    drift_max_m: f64,
    drift_max_yaw_deg: f64,
    costmaps: CostmapCounts,
    images: ImageCounts,
    cells: CellSkips,
}

/// Scores costmaps fed in stamp order against the truth.
#[derive(Debug, Clone)]
pub struct Scorer {
    truth: Truth,
    view: CameraView,
    wedge: Wedge,
    cell_m: f64,
    image_stamps_ns: Vec<i64>,
    next_image: usize,
    seen: SeenCells,
    last_stamp_ns: Option<i64>,
    first_stamp_ns: Option<i64>,
    supervised: Option<SupervisedCurves>,
    /// The same baseline as the robot could have had it: refit on the samples collected so far
    /// (stamp of the newest sample used, curves), in stamp order.
    supervised_online: Vec<(i64, SupervisedCurves)>,
    cell_rows: Option<Vec<CellRow>>,
    /// Measured-slip residuals of the run's samples, for the interval's coverage.
    noise: NoiseModel,
    acc: Acc,
}

impl Scorer {
    /// A scorer for costmaps of `cell_m` cells; `image_stamps_ns` are the left images' stamps.
    pub fn new(
        truth: Truth,
        view: CameraView,
        mut image_stamps_ns: Vec<i64>,
        cell_m: f64,
        wedge: Wedge,
    ) -> Self {
        image_stamps_ns.sort_unstable();
        let mut acc = Acc::default();
        for c in truth.curves.iter() {
            acc.classes.insert(c.class_id, ClassAcc::default());
        }
        Self {
            truth,
            view,
            wedge,
            cell_m,
            image_stamps_ns,
            next_image: 0,
            seen: SeenCells::new(cell_m),
            last_stamp_ns: None,
            first_stamp_ns: None,
            supervised: None,
            supervised_online: Vec::new(),
            cell_rows: None,
            noise: NoiseModel::default(),
            acc,
        }
    }

    /// Keeps every known cell as a [`CellRow`] (see [`Scorer::cell_rows`]).
    pub fn record_cells(&mut self) {
        self.cell_rows.get_or_insert_with(Vec::new);
    }

    /// The known cells recorded since [`Scorer::record_cells`].
    pub fn cell_rows(&self) -> &[CellRow] {
        self.cell_rows.as_deref().unwrap_or_default()
    }

    /// The transform of the robot's odom frame to the true one at `stamp_ns`, given the true
    /// pose then (identity without the robot's poses; `None` when they miss the stamp).
    fn registration(&self, stamp_ns: i64, truth: &nalgebra::Isometry3<f64>) -> Option<Planar> {
        match &self.truth.robot_poses {
            None => Some(Planar::IDENTITY),
            Some(track) => track
                .nearest(stamp_ns)
                .ok()
                .map(|est| Planar::between(est, truth)),
        }
    }

    /// Fits the human-supervised baseline (one curve per true terrain, see
    /// [`SupervisedCurves`]) on the run's samples, given as (stamp (ns), cell centre x, y in
    /// the robot's odom (m), slope (deg), measured slip (%)); each is registered like a costmap
    /// at its stamp and labelled with the truth grid's terrain there (samples without a pose,
    /// outside the grid or on unknown terrain are left out). Call before the costmaps.
    ///
    /// Also fits its online version on the schedule the node trains on: the first
    /// `schedule.0` samples, then every `schedule.1` more (no training latency); each costmap
    /// reads the newest fit whose samples all precede it.
    pub fn fit_supervised(
        &mut self,
        samples: &[(i64, f64, f64, f64, f64)],
        params: &slipmap_learn::SlipEmParams,
        schedule: (usize, usize),
    ) {
        let mut samples = samples.to_vec();
        samples.sort_by_key(|s| s.0);
        // The noise of what the rover measures: each sample's slip against its terrain's true
        // curve at the true slope along the true heading when it left the cell.
        let residuals = samples
            .iter()
            .filter_map(|&(stamp_ns, x, y, _, slip_pct)| {
                let truth = *self.truth.poses.nearest(stamp_ns).ok()?;
                let (x, y) = self.registration(stamp_ns, &truth)?.apply(x, y);
                let c = self.truth.grid.cell(x, y).ok()?;
                let curve = self.truth.curves.get(c.class_id)?;
                Some(slip_pct - curve.slip_at(c.slope_along_deg(heading_rad(&truth))))
            })
            .collect();
        self.noise = NoiseModel::new(residuals);
        let labelled: Vec<(i64, LabelledSample)> = samples
            .iter()
            .filter_map(|&(stamp_ns, x, y, slope_deg, slip_pct)| {
                let truth = *self.truth.poses.nearest(stamp_ns).ok()?;
                let (x, y) = self.registration(stamp_ns, &truth)?.apply(x, y);
                let c = self.truth.grid.cell(x, y).ok()?;
                self.truth.curves.get(c.class_id)?;
                Some((
                    stamp_ns,
                    LabelledSample {
                        class_id: c.class_id,
                        slope_deg,
                        slip_pct,
                    },
                ))
            })
            .collect();
        self.acc.supervised_samples = labelled.len() as u64;
        self.acc.supervised_samples_unlabelled = (samples.len() - labelled.len()) as u64;
        let only: Vec<LabelledSample> = labelled.iter().map(|s| s.1).collect();
        self.supervised = SupervisedCurves::fit(&only, params);
        let (first, every) = (schedule.0.max(1), schedule.1.max(1));
        self.supervised_online = (first..=only.len())
            .step_by(every)
            .filter_map(|n| {
                Some((
                    labelled[n - 1].0,
                    SupervisedCurves::fit(&only[..n], params)?,
                ))
            })
            .collect();
    }

    /// Adds the view of every image up to and including `stamp_ns`.
    fn advance_images(&mut self, stamp_ns: i64) {
        while let Some(&t) = self.image_stamps_ns.get(self.next_image) {
            if t > stamp_ns {
                break;
            }
            self.next_image += 1;
            self.acc.images.read += 1;
            match self.truth.poses.nearest(t) {
                Ok(pose) => {
                    let pose = *pose;
                    self.seen.observe(&self.view, &pose, &self.truth.grid);
                    self.acc.images.used += 1;
                }
                Err(_) => self.acc.images.skipped_no_pose += 1,
            }
        }
    }

    /// Scores one costmap (costmaps must come in non-decreasing stamp order; earlier ones are
    /// skipped and counted).
    pub fn add_costmap(&mut self, f: &CostmapFrame) {
        let a = &mut self.acc;
        a.costmaps.read += 1;
        if self.last_stamp_ns.is_some_and(|t| f.stamp_ns < t) {
            a.costmaps.skipped_out_of_order += 1;
            return;
        }
        if (f.cell_m - self.cell_m).abs() > 1e-6 || f.slip_pct.len() != f.width * f.height {
            a.costmaps.skipped_bad_geometry += 1;
            return;
        }
        self.last_stamp_ns = Some(f.stamp_ns);
        self.advance_images(f.stamp_ns);
        let pose = match self.truth.poses.nearest(f.stamp_ns) {
            Ok(p) => *p,
            Err(super::truth::PoseMiss::OutsideRange) => {
                self.acc.costmaps.skipped_outside_pose_range += 1;
                return;
            }
            Err(super::truth::PoseMiss::Gap) => {
                self.acc.costmaps.skipped_pose_gap += 1;
                return;
            }
        };
        let reg = match self.registration(f.stamp_ns, &pose) {
            Some(r) => r,
            None => {
                self.acc.costmaps.unregistered += 1;
                Planar::IDENTITY
            }
        };
        if let Some(est) = self
            .truth
            .robot_poses
            .as_ref()
            .and_then(|t| t.nearest(f.stamp_ns).ok())
        {
            let (d, yaw) = drift(est, &pose);
            let a = &mut self.acc;
            a.drift_sum_m += d;
            a.drift_n += 1;
            a.drift_max_m = a.drift_max_m.max(d);
            if yaw.abs() > a.drift_max_yaw_deg.abs() {
                a.drift_max_yaw_deg = yaw;
            }
        }
        let first_ns = *self.first_stamp_ns.get_or_insert(f.stamp_ns);
        let elapsed_s = (f.stamp_ns - first_ns) as f64 * 1e-9;
        let heading = heading_rad(&pose);
        let base = (pose.translation.x, pose.translation.y);
        let (truth, wedge, seen) = (&self.truth, &self.wedge, &self.seen);
        let supervised = self.supervised.as_ref();
        let online = self
            .supervised_online
            .iter()
            .take_while(|(t, _)| *t <= f.stamp_ns)
            .last()
            .map(|(_, c)| c);
        let cell_rows = &mut self.cell_rows;
        let noise = &self.noise;
        let a = &mut self.acc;
        a.costmaps.scored += 1;
        for (i, v) in f.slip_pct.iter().enumerate() {
            let Some(pred) = *v else { continue };
            if !pred.is_finite() {
                a.cells.nan_prediction += 1;
                continue;
            }
            let (cx, cy) = f.centre_of(i);
            let (x, y) = reg.apply(cx, cy);
            let cell = match truth.grid.cell(x, y) {
                Ok(c) => c,
                Err(CellMiss::OutsideGrid) => {
                    a.cells.outside_truth_grid += 1;
                    continue;
                }
                Err(CellMiss::NanTruth) => {
                    a.cells.nan_truth += 1;
                    continue;
                }
                Err(CellMiss::UnknownClass) => {
                    a.cells.unknown_class += 1;
                    continue;
                }
            };
            let Some(curve) = truth.curves.get(cell.class_id) else {
                a.cells.unknown_class += 1;
                continue;
            };
            let slope = cell.slope_along_deg(heading);
            // A costmap holds 0..100 %: the truth and the terrain-blind prediction are read
            // through the same range (a downhill negative slip costs nothing).
            let t = curve.slip_at(slope).clamp(COSTMAP_MIN_PCT, COSTMAP_MAX_PCT);
            let blind = truth
                .curves
                .terrain_blind_at(slope)
                .clamp(COSTMAP_MIN_PCT, COSTMAP_MAX_PCT);
            let class = a.classes.entry(cell.class_id).or_default();
            a.all.add_pair(pred, t);
            a.blind_all.add_pair(blind, t);
            a.zero_all.add_pair(0.0, t);
            class.all.add_pair(pred, t);
            let ahead = wedge.contains(base, heading, x, y);
            let pred_slope = f.slope_deg.get(i).copied().flatten();
            let supervised_pct = pred_slope.and_then(|p| {
                supervised?
                    .slip_pct(cell.class_id, p)
                    .map(|v| v.clamp(COSTMAP_MIN_PCT, COSTMAP_MAX_PCT))
            });
            let bearing = (y - base.1).atan2(x - base.0) - heading;
            let bearing_deg = bearing.sin().atan2(bearing.cos()).to_degrees();
            let range_m = (x - base.0).hypot(y - base.1);
            if let Some(rows) = cell_rows.as_mut() {
                rows.push(CellRow {
                    stamp_ns: f.stamp_ns,
                    x_m: x,
                    y_m: y,
                    ahead,
                    range_m,
                    bearing_deg,
                    class_id: cell.class_id,
                    learnt_class: f.learnt_class.get(i).copied().flatten(),
                    true_slope_deg: slope,
                    slope_deg: pred_slope,
                    predicted_pct: pred,
                    truth_pct: t,
                    blind_pct: blind,
                    supervised_pct,
                });
            }
            if ahead {
                a.ahead.add_pair(pred, t);
                a.blind_ahead.add_pair(blind, t);
                a.zero_ahead.add_pair(0.0, t);
                class.ahead.add_pair(pred, t);
                class.blind_ahead.add_pair(blind, t);
                if let Some(k) = f.learnt_class.get(i).copied().flatten() {
                    class.by_learnt.entry(k).or_default().add_pair(pred, t);
                }
                let online_pct = pred_slope.and_then(|p| {
                    online?
                        .slip_pct(cell.class_id, p)
                        .map(|v| v.clamp(COSTMAP_MIN_PCT, COSTMAP_MAX_PCT))
                });
                let slope_pair = pred_slope.map(|p| {
                    let at = curve.slip_at(p).clamp(COSTMAP_MIN_PCT, COSTMAP_MAX_PCT);
                    (p, slope, at)
                });
                if let Some(s) = supervised_pct {
                    class.supervised_ahead.add_pair(s, t);
                }
                let interval = f.interval_pct.get(i).copied().flatten();
                if let Some([lo, hi]) = interval {
                    let raw = curve.slip_at(slope);
                    if let Some(p) = noise.prob_inside(raw, lo, hi) {
                        a.interval_ahead.add(p, hi - lo);
                        let k = a.interval_by_class.entry(cell.class_id).or_default();
                        k.add(p, hi - lo);
                        let mean = f.grid_slip_pct.get(i).copied().flatten().unwrap_or(pred);
                        a.interval_baseline.add(raw, mean);
                    }
                }
                a.breakdown.add(&AheadCell {
                    range_m,
                    bearing_deg,
                    elapsed_s,
                    predicted_pct: pred,
                    truth_pct: t,
                    true_slope_deg: slope,
                    blind_pct: blind,
                    slope: slope_pair,
                    supervised_pct,
                    supervised_online_pct: online_pct,
                });
                if !seen.contains(seen.cell_of(x, y)) {
                    a.known_ahead_never_seen += 1;
                }
            }
        }
        for (idx, (x, y)) in wedge.cells(base, heading, self.cell_m) {
            if !seen.contains(idx) {
                continue;
            }
            a.seen_ahead += 1;
            let band = (x - base.0).hypot(y - base.1).floor().max(0.0) as usize;
            if a.unknown_by_range.len() <= band {
                a.unknown_by_range
                    .resize(band + 1, (0, UnknownSeen::default()));
            }
            a.unknown_by_range[band].0 += 1;
            let (cx, cy) = reg.invert(x, y);
            count_unknown(f, cx, cy, &mut a.unknown_by_range[band].1);
            if let Ok(c) = truth.grid.cell(x, y) {
                if let Some(k) = a.classes.get_mut(&c.class_id) {
                    k.seen_ahead += 1;
                }
            }
        }
    }

    /// The score so far.
    pub fn finish(&self) -> CostmapScore {
        let a = &self.acc;
        let n_maps = a.costmaps.scored;
        let per_map = |n: u64| (n_maps > 0).then(|| n as f64 / n_maps as f64);
        let mut per_class = BTreeMap::new();
        for c in self.truth.curves.iter() {
            let k = a.classes.get(&c.class_id).cloned().unwrap_or_default();
            let name = if per_class.contains_key(&c.name) {
                format!("{}_{}", c.name, c.class_id)
            } else {
                c.name.clone()
            };
            per_class.insert(
                name,
                ClassScore {
                    class_id: c.class_id,
                    ahead: ClassAhead {
                        stats: Stats::from(&k.ahead),
                        seen_cells: k.seen_ahead,
                        coverage_pct: round3(percent(k.ahead.n(), k.seen_ahead)),
                        terrain_blind_mae_pct: round3(k.blind_ahead.mae()),
                        supervised: Stats::from(&k.supervised_ahead),
                        by_learnt_class: k
                            .by_learnt
                            .iter()
                            .map(|(c, e)| (c.to_string(), Stats::from(e)))
                            .collect(),
                    },
                    all: Stats::from(&k.all),
                },
            );
        }
        let baseline = |all: &ErrorStats, ahead: &ErrorStats| BaselineScore {
            all: Stats::from(all),
            ahead: Stats::from(ahead),
        };
        CostmapScore {
            prediction: "costmap",
            all: Stats::from(&a.all),
            ahead: super::report::AheadScore {
                stats: Stats::from(&a.ahead),
                coverage_pct: round3(percent(a.ahead.n(), a.seen_ahead)),
                seen_cells: a.seen_ahead,
                known_cells_per_costmap: round3(per_map(a.ahead.n())),
                seen_cells_per_costmap: round3(per_map(a.seen_ahead)),
                known_cells_never_seen: a.known_ahead_never_seen,
                unknown_seen: a
                    .unknown_by_range
                    .iter()
                    .fold(UnknownSeen::default(), |t, (_, u)| t.plus(u)),
                unknown_seen_by_range: a
                    .unknown_by_range
                    .iter()
                    .enumerate()
                    .filter(|(_, (n, _))| *n > 0)
                    .map(|(b, (n, u))| UnknownBand {
                        min_m: b as f64,
                        max_m: b as f64 + 1.0,
                        seen_cells: *n,
                        unknown: *u,
                    })
                    .collect(),
            },
            baselines: Baselines {
                terrain_blind: baseline(&a.blind_all, &a.blind_ahead),
                constant_0: baseline(&a.zero_all, &a.zero_ahead),
            },
            mae_ratio_to_terrain_blind_ahead: ratio(a.ahead.mae(), a.blind_ahead.mae())
                .map(|r| (r * 1e4).round() / 1e4),
            ahead_breakdown: a.breakdown.finish(),
            pose_drift: PoseDrift {
                registration: if self.truth.robot_poses.is_some() {
                    "robot"
                } else {
                    "odom"
                },
                mean_m: round3((a.drift_n > 0).then(|| a.drift_sum_m / a.drift_n as f64)),
                max_m: round3((a.drift_n > 0).then_some(a.drift_max_m)),
                max_yaw_deg: round3((a.drift_n > 0).then_some(a.drift_max_yaw_deg)),
            },
            supervised_samples: a.supervised_samples,
            supervised_samples_unlabelled: a.supervised_samples_unlabelled,
            interval: IntervalScore::new(
                &a.interval_ahead,
                &a.interval_by_class,
                |k| {
                    self.truth
                        .curves
                        .get(k)
                        .map_or_else(|| k.to_string(), |c| c.name.clone())
                },
                (&self.noise, &a.interval_baseline),
            ),
            per_class,
            costmaps: a.costmaps,
            images: a.images,
            cells_skipped: a.cells,
            wedge: self.wedge,
            view_max_range_m: self.view.max_range_m,
            cell_m: self.cell_m,
        }
    }
}
