//! Traversal (DESIGN.md section 4): per VO message, slip from commanded (wheel) vs actual (VO)
//! forward speed in the cell under base_link; leaving a cell with enough measurements closes
//! its traverse, which becomes a [`Sample`] with the cell's patch features and its slope along
//! the mean traverse heading.

use nalgebra::{Point2, Rotation2};
use slipmap_geometry::grid::{CellGrid, CellIdx};
use slipmap_geometry::slip::{CellSlip, SlipMeter, SlipParams};
use slipmap_geometry::slope::PlaneFit;

use crate::error::{PipelineError, Result};
use crate::input::DropReason;
use crate::params::Params;
use crate::sample::Sample;
use crate::state::{CellInfo, Drops};

/// The running state of one traversal of a cell by base_link.
#[derive(Debug, Clone)]
struct Traverse {
    cell: CellIdx,
    sum_cos: f64,
    sum_sin: f64,
    slips_pct: Vec<f64>,
}

/// A closed traverse of a cell with at least `min_slip_measurements` measurements.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CellTraverse {
    /// Slip measured over the cell.
    pub slip: CellSlip,
    /// Mean heading while inside the cell (rad; the current heading when not tracked).
    pub heading_rad: f64,
    /// Standard deviation of the instantaneous slips inside the cell (%).
    pub slip_std_pct: f64,
}

/// base_link at one VO message.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Motion {
    /// Cell under base_link.
    pub cell: CellIdx,
    /// Heading (rad).
    pub yaw_rad: f64,
    /// Commanded forward speed (m/s, wheel odometry).
    pub v_cmd_mps: f64,
    /// Actual forward speed (m/s, VO).
    pub v_act_mps: f64,
}

/// The slip meter and the traverses of the current and previous cell.
pub(crate) struct Traversal {
    meter: SlipMeter,
    traverse: Option<Traverse>,
    last_traverse: Option<Traverse>,
    /// Cell under base_link at the latest VO message.
    robot_cell: Option<CellIdx>,
}

fn slip_params(params: &Params) -> SlipParams {
    SlipParams {
        min_speed_mps: params.min_speed_mps,
        min_slip_pct: -params.slip_clip_pct,
        max_slip_pct: params.slip_clip_pct,
        ..SlipParams::default()
    }
}

impl Traversal {
    /// A meter with the slip parameters of `params` and no traverse.
    pub fn new(params: &Params) -> Result<Self> {
        let meter =
            SlipMeter::new(slip_params(params)).map_err(|source| PipelineError::Geometry {
                field: "min_speed_mps",
                rule: "valid slip parameters",
                source,
            })?;
        Ok(Self {
            meter,
            traverse: None,
            last_traverse: None,
            robot_cell: None,
        })
    }

    /// Forgets the traverses and restarts the meter (a map reset).
    pub fn clear(&mut self, params: &Params) {
        self.traverse = None;
        self.last_traverse = None;
        self.robot_cell = None;
        if let Ok(m) = SlipMeter::new(slip_params(params)) {
            self.meter = m;
        }
    }

    /// One VO message at `stamp_ns` (see [`Motion`]). Returns the traverse of the cell the
    /// robot just left, if it has enough slip measurements (else it is counted as
    /// `cell_few_measurements`).
    pub fn step(
        &mut self,
        stamp_ns: i64,
        m: &Motion,
        params: &Params,
        drops: &mut Drops,
    ) -> Option<CellTraverse> {
        let Motion {
            cell,
            yaw_rad,
            v_cmd_mps,
            v_act_mps,
        } = *m;
        self.robot_cell = Some(cell);
        let new_cell = self.traverse.as_ref().is_none_or(|t| t.cell != cell);
        if new_cell {
            self.last_traverse = self.traverse.take();
            self.traverse = Some(Traverse {
                cell,
                sum_cos: 0.0,
                sum_sin: 0.0,
                slips_pct: Vec::new(),
            });
        }
        if let Some(t) = self.traverse.as_mut() {
            t.sum_cos += yaw_rad.cos();
            t.sum_sin += yaw_rad.sin();
            if v_cmd_mps.abs() >= params.min_speed_mps {
                if let Some(s) = slipmap_geometry::slip::slip_pct(v_cmd_mps, v_act_mps) {
                    t.slips_pct
                        .push(s.clamp(-params.slip_clip_pct, params.slip_clip_pct));
                }
            }
        }
        let cs = self.meter.push(stamp_ns, cell, v_cmd_mps, v_act_mps)?;
        let trav = self.last_traverse.take().filter(|t| t.cell == cs.cell);
        if (cs.n_intervals as i64) < params.min_slip_measurements {
            drops.count(DropReason::CellFewMeasurements);
            return None;
        }
        let heading_rad = trav
            .as_ref()
            .map(|t| t.sum_sin.atan2(t.sum_cos))
            .unwrap_or(yaw_rad);
        let slip_std_pct = trav
            .as_ref()
            .map(|t| {
                let n = t.slips_pct.len().max(1) as f64;
                let m = t.slips_pct.iter().sum::<f64>() / n;
                (t.slips_pct.iter().map(|s| (s - m) * (s - m)).sum::<f64>() / n).sqrt()
            })
            .unwrap_or(0.0);
        Some(CellTraverse {
            slip: cs,
            heading_rad,
            slip_std_pct,
        })
    }
}

/// The sample of a closed traverse, numbered `id` and made at `stamp_ns`: the cell's best patch
/// features and its slopes along the traverse heading. Fails when the cell is unknown or has no
/// plane, patch or features (yet).
pub(crate) fn make_sample(
    tr: &CellTraverse,
    info: Option<&CellInfo>,
    grid: &CellGrid,
    params: &Params,
    feature_kind: &str,
    id: u64,
    stamp_ns: i64,
) -> std::result::Result<Sample, DropReason> {
    let cs = &tr.slip;
    let info = info.ok_or(DropReason::CellWithoutPatch)?;
    let plane = info.plane.ok_or(DropReason::CellWithoutSlope)?;
    // The training patch: the one nearest `patch_best_range_m` in the paper's 1-2 m band, else
    // (rigs that never see the ground that close) the cell's look-ahead view nearest it, whose
    // ground features are comparable across ranges.
    let (features, observed_stamp_ns, patch_range_m) = match info.patch.best() {
        Some((obs, p)) if p.features.is_some() => (
            p.features.clone().unwrap_or_default(),
            p.observed_stamp_ns,
            obs.ahead_m,
        ),
        _ => {
            let v = info.view.as_ref().ok_or(DropReason::CellWithoutPatch)?;
            (v.features.clone(), v.observed_stamp_ns, v.ahead_m)
        }
    };
    let (lon, lat) = plane.slopes_deg(tr.heading_rad);
    let centre = grid.centre(cs.cell);
    log_sample_plane(id, &plane, &centre, tr.heading_rad, lon);
    Ok(Sample {
        id,
        stamp_ns,
        cell: cs.cell,
        cell_centre_m: centre,
        cell_m: params.cell_m,
        feature_kind: feature_kind.to_string(),
        features,
        slope_deg: lon,
        lateral_slope_deg: lat,
        slip_pct: cs.slip_pct,
        slip_std_pct: tr.slip_std_pct,
        n_slip_measurements: cs.n_intervals as u32,
        observed_stamp_ns,
        patch_range_m,
        traverse_start_ns: cs.enter_stamp_ns,
        traverse_end_ns: cs.exit_stamp_ns,
    })
}

/// Debug log (`slipmap::sample`) of the plane a sample's slope was read from: its points,
/// inliers, inlier RMS (m) and centroid offset from the cell centre along and across the
/// traverse heading. Nothing is computed unless that target is enabled at debug level.
fn log_sample_plane(
    id: u64,
    plane: &PlaneFit,
    centre: &Point2<f64>,
    heading_rad: f64,
    slope_deg: f64,
) {
    if !tracing::enabled!(target: "slipmap::sample", tracing::Level::DEBUG) {
        return;
    }
    let offset = Rotation2::new(-heading_rad) * (plane.centroid.xy() - centre);
    tracing::debug!(
        target: "slipmap::sample",
        sample = id,
        slope_deg,
        heading_deg = heading_rad.to_degrees(),
        plane_points = plane.n_points,
        plane_inliers = plane.n_inliers,
        plane_rms_m = plane.rms_residual_m,
        centroid_ahead_m = offset.x,
        centroid_left_m = offset.y,
        "sample's plane"
    );
}
