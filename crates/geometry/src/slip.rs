//! Slip measurement (DESIGN.md §4): slip_pct = 100 (v_cmd - v_act) / v_cmd along base_link's
//! forward axis, with v_cmd the kinematic speed from wheel odometry and v_act the VO speed,
//! accumulated while base_link stays in one cell.
//!
//! Each accepted sample closes an interval `[previous stamp, stamp]` carrying that sample's
//! speeds; the cell's slip is distance-weighted: `100 (sum v_cmd dt - sum v_act dt) / sum v_cmd dt`.
//! Rejected input is counted by reason ([`DropCounts`]): non-finite speeds, duplicate or
//! out-of-order stamps, stale gaps (the interval is skipped, the stamp becomes the new start) and
//! low commanded speed. Implausible slips are clamped into range and flagged, not hidden.

use serde::{Deserialize, Serialize};

use crate::error::{check_param, Result};
use crate::grid::CellIdx;

/// Instantaneous slip (%) of a commanded and an actual forward speed (m/s); `None` when
/// `v_cmd_mps` is zero or either speed is non-finite.
pub fn slip_pct(v_cmd_mps: f64, v_act_mps: f64) -> Option<f64> {
    if !(v_cmd_mps.is_finite() && v_act_mps.is_finite()) || v_cmd_mps == 0.0 {
        return None;
    }
    Some(100.0 * (v_cmd_mps - v_act_mps) / v_cmd_mps)
}

/// Parameters of the slip meter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlipParams {
    /// Intervals with |v_cmd| below this speed (m/s) are rejected.
    pub min_speed_mps: f64,
    /// Gaps between samples longer than this (ns) are stale: the interval is rejected.
    pub max_gap_ns: i64,
    /// A cell needs at least this accepted time (ns) to give a sample.
    pub min_duration_ns: i64,
    /// Lower plausibility bound (%) of slip; lower values are clamped and flagged.
    pub min_slip_pct: f64,
    /// Upper plausibility bound (%) of slip; higher values are clamped and flagged.
    pub max_slip_pct: f64,
}

impl Default for SlipParams {
    fn default() -> Self {
        Self {
            min_speed_mps: 0.05,
            max_gap_ns: 500_000_000,
            min_duration_ns: 200_000_000,
            min_slip_pct: -100.0,
            max_slip_pct: 150.0,
        }
    }
}

impl SlipParams {
    /// Checks every field, naming the offending one.
    pub fn check(&self) -> Result<()> {
        check_param(
            self.min_speed_mps.is_finite() && self.min_speed_mps > 0.0,
            "min_speed_mps",
            self.min_speed_mps,
            "finite and > 0",
        )?;
        check_param(
            self.max_gap_ns > 0,
            "max_gap_ns",
            self.max_gap_ns as f64,
            "> 0",
        )?;
        check_param(
            self.min_duration_ns >= 0,
            "min_duration_ns",
            self.min_duration_ns as f64,
            ">= 0",
        )?;
        check_param(
            self.min_slip_pct.is_finite(),
            "min_slip_pct",
            self.min_slip_pct,
            "finite",
        )?;
        check_param(
            self.max_slip_pct.is_finite() && self.max_slip_pct > self.min_slip_pct,
            "max_slip_pct",
            self.max_slip_pct,
            "finite and > min_slip_pct",
        )?;
        Ok(())
    }
}

/// Why an odometry sample or interval was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DropReason {
    /// A speed was NaN or infinite.
    NonFinite,
    /// Same stamp as the previous sample.
    Duplicate,
    /// Stamp earlier than the previous sample.
    OutOfOrder,
    /// Gap to the previous sample above `max_gap_ns`.
    Stale,
    /// |v_cmd| below `min_speed_mps`.
    LowSpeed,
}

/// Counts of rejected samples/intervals by reason, and of clamped cell slips.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DropCounts {
    /// Non-finite speeds.
    pub non_finite: u64,
    /// Duplicate stamps.
    pub duplicate: u64,
    /// Out-of-order stamps.
    pub out_of_order: u64,
    /// Stale gaps.
    pub stale: u64,
    /// Low commanded speed.
    pub low_speed: u64,
    /// Cells left with too little accepted time for a sample.
    pub short_cells: u64,
    /// Cell slips outside the plausible range (clamped and flagged).
    pub clamped: u64,
}

impl DropCounts {
    fn bump(&mut self, r: DropReason) {
        match r {
            DropReason::NonFinite => self.non_finite += 1,
            DropReason::Duplicate => self.duplicate += 1,
            DropReason::OutOfOrder => self.out_of_order += 1,
            DropReason::Stale => self.stale += 1,
            DropReason::LowSpeed => self.low_speed += 1,
        }
    }
}

/// Slip measured over one traversed cell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CellSlip {
    /// The traversed cell.
    pub cell: CellIdx,
    /// Slip (%), clamped into the plausible range.
    pub slip_pct: f64,
    /// Slip before clamping (%).
    pub raw_slip_pct: f64,
    /// True when the raw slip was outside the plausible range.
    pub clamped: bool,
    /// Time-weighted mean commanded forward speed (m/s).
    pub v_cmd_mps: f64,
    /// Time-weighted mean actual forward speed (m/s).
    pub v_act_mps: f64,
    /// Accepted intervals.
    pub n_intervals: usize,
    /// Stamp of the first sample in the cell (ns).
    pub enter_stamp_ns: i64,
    /// Stamp of the last sample in the cell (ns).
    pub exit_stamp_ns: i64,
    /// Accepted time in the cell (ns).
    pub duration_ns: i64,
}

#[derive(Debug, Clone, Copy)]
struct Accum {
    cell: CellIdx,
    enter_ns: i64,
    last_ns: i64,
    cmd_dist: f64,
    act_dist: f64,
    dur_ns: i64,
    n: usize,
}

/// Accumulates slip per traversed cell from synchronised (v_cmd, v_act) samples.
///
/// ```
/// use slipmap_geometry::{grid::CellIdx, slip::{SlipMeter, SlipParams}};
/// let mut m = SlipMeter::new(SlipParams::default()).unwrap();
/// let a = CellIdx::new(0, 0);
/// for k in 0..=10 { assert!(m.push(k * 100_000_000, a, 0.5, 0.4).is_none()); }
/// let s = m.push(1_100_000_000, CellIdx::new(1, 0), 0.5, 0.4).unwrap();
/// assert!((s.slip_pct - 20.0).abs() < 1e-9);
/// ```
#[derive(Debug, Clone)]
pub struct SlipMeter {
    params: SlipParams,
    last_ns: Option<i64>,
    acc: Option<Accum>,
    drops: DropCounts,
}

impl SlipMeter {
    /// A meter with checked parameters.
    pub fn new(params: SlipParams) -> Result<Self> {
        params.check()?;
        Ok(Self {
            params,
            last_ns: None,
            acc: None,
            drops: DropCounts::default(),
        })
    }

    /// Rejection counters so far.
    pub fn drops(&self) -> DropCounts {
        self.drops
    }

    /// Feeds one sample: stamp (ns), the cell base_link is in, commanded and actual forward speed
    /// (m/s). Returns the finished sample of the previous cell when the robot has left it.
    pub fn push(
        &mut self,
        stamp_ns: i64,
        cell: CellIdx,
        v_cmd_mps: f64,
        v_act_mps: f64,
    ) -> Option<CellSlip> {
        if !(v_cmd_mps.is_finite() && v_act_mps.is_finite()) {
            self.drops.bump(DropReason::NonFinite);
            tracing::debug!(stamp_ns, "slip: non-finite speed dropped");
            return None;
        }
        if let Some(last) = self.last_ns {
            if stamp_ns == last {
                self.drops.bump(DropReason::Duplicate);
                tracing::debug!(stamp_ns, "slip: duplicate stamp dropped");
                return None;
            }
            if stamp_ns < last {
                self.drops.bump(DropReason::OutOfOrder);
                tracing::debug!(stamp_ns, last, "slip: out-of-order stamp dropped");
                return None;
            }
        }
        let mut finished = None;
        if self.acc.map(|a| a.cell) != Some(cell) {
            finished = self.finish();
            self.acc = Some(Accum {
                cell,
                enter_ns: stamp_ns,
                last_ns: stamp_ns,
                cmd_dist: 0.0,
                act_dist: 0.0,
                dur_ns: 0,
                n: 0,
            });
        }
        if let (Some(last), Some(acc)) = (self.last_ns, self.acc.as_mut()) {
            let dt_ns = stamp_ns.saturating_sub(last);
            if acc.enter_ns == stamp_ns {
                // Interval straddling a cell boundary: belongs to neither cell.
            } else if dt_ns > self.params.max_gap_ns {
                self.drops.bump(DropReason::Stale);
                tracing::debug!(stamp_ns, dt_ns, "slip: stale interval dropped");
            } else if v_cmd_mps.abs() < self.params.min_speed_mps {
                self.drops.bump(DropReason::LowSpeed);
            } else {
                let dt = dt_ns as f64 * 1e-9;
                acc.cmd_dist += v_cmd_mps * dt;
                acc.act_dist += v_act_mps * dt;
                acc.dur_ns += dt_ns;
                acc.n += 1;
            }
            acc.last_ns = stamp_ns;
        }
        self.last_ns = Some(stamp_ns);
        finished
    }

    /// Closes the current cell (e.g. at end of data) and returns its sample, if it has enough data.
    pub fn finish(&mut self) -> Option<CellSlip> {
        let a = self.acc.take()?;
        if a.n == 0 || a.dur_ns < self.params.min_duration_ns || a.cmd_dist == 0.0 {
            self.drops.short_cells += 1;
            return None;
        }
        let raw = 100.0 * (a.cmd_dist - a.act_dist) / a.cmd_dist;
        let clamped_val = raw.clamp(self.params.min_slip_pct, self.params.max_slip_pct);
        let clamped = clamped_val != raw;
        if clamped {
            self.drops.clamped += 1;
            tracing::warn!(cell = ?a.cell, raw_slip_pct = raw, "slip: implausible value clamped");
        }
        let dur_s = a.dur_ns as f64 * 1e-9;
        Some(CellSlip {
            cell: a.cell,
            slip_pct: clamped_val,
            raw_slip_pct: raw,
            clamped,
            v_cmd_mps: a.cmd_dist / dur_s,
            v_act_mps: a.act_dist / dur_s,
            n_intervals: a.n,
            enter_stamp_ns: a.enter_ns,
            exit_stamp_ns: a.last_ns,
            duration_ns: a.dur_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn meter() -> SlipMeter {
        SlipMeter::new(SlipParams::default()).unwrap()
    }

    #[test]
    fn instantaneous_slip() {
        assert!((slip_pct(0.5, 0.4).unwrap() - 20.0).abs() < 1e-12);
        assert!((slip_pct(-0.5, -0.25).unwrap() - 50.0).abs() < 1e-12);
        assert_eq!(slip_pct(0.0, 0.1), None);
        assert_eq!(slip_pct(f64::NAN, 0.1), None);
    }

    #[test]
    fn exact_distance_weighted_slip_over_cells() {
        let mut m = meter();
        let a = CellIdx::new(0, 0);
        let b = CellIdx::new(1, 0);
        // Cell a: 0..1 s at 100 ms, v_cmd 0.4, v_act 0.3 for the first half and 0.2 for the second.
        for k in 0..=10i64 {
            let v_act = if k <= 5 { 0.3 } else { 0.2 };
            assert!(m.push(k * 100 * MS, a, 0.4, v_act).is_none());
        }
        // Cell b: v_cmd 0.5, v_act 0.45 with a 200 ms interval in the middle.
        let s_a = m.push(1100 * MS, b, 0.5, 0.45).unwrap();
        // Distances: cmd = 0.4 * 1.0 = 0.4, act = 0.3 * 0.5 + 0.2 * 0.5 = 0.25.
        assert_eq!(s_a.cell, a);
        assert_eq!(s_a.n_intervals, 10);
        assert!((s_a.slip_pct - 37.5).abs() < 1e-9, "{}", s_a.slip_pct);
        assert!((s_a.v_act_mps - 0.25).abs() < 1e-9);
        assert_eq!(s_a.duration_ns, 1000 * MS);
        assert!(!s_a.clamped);
        for t in [1200, 1400, 1500, 1600] {
            assert!(m.push(t * MS, b, 0.5, 0.45).is_none());
        }
        let s_b = m.finish().unwrap();
        assert!((s_b.slip_pct - 10.0).abs() < 1e-9);
        assert_eq!(s_b.n_intervals, 4);
        assert_eq!(
            (s_b.enter_stamp_ns, s_b.exit_stamp_ns),
            (1100 * MS, 1600 * MS)
        );
        assert_eq!(m.drops(), DropCounts::default());
    }

    #[test]
    fn bad_samples_rejected_and_counted() {
        let mut m = meter();
        let a = CellIdx::new(0, 0);
        m.push(0, a, 0.4, 0.4);
        m.push(100 * MS, a, 0.4, 0.2);
        m.push(100 * MS, a, 0.4, 0.0); // duplicate
        m.push(50 * MS, a, 0.4, 0.0); // out of order
        m.push(150 * MS, a, f64::NAN, 0.0); // NaN
        m.push(160 * MS, a, 0.4, f64::INFINITY); // inf
        m.push(200 * MS, a, 0.0, 0.0); // zero commanded speed
        m.push(300 * MS, a, 0.01, 0.0); // low speed
        m.push(1300 * MS, a, 0.4, 0.0); // stale gap (1 s)
        m.push(1400 * MS, a, 0.4, 0.2);
        m.push(1500 * MS, a, 0.4, 0.2);
        let d = m.drops();
        assert_eq!(
            (
                d.duplicate,
                d.out_of_order,
                d.non_finite,
                d.low_speed,
                d.stale
            ),
            (1, 1, 2, 2, 1)
        );
        let s = m.finish().unwrap();
        // Accepted intervals: 0-100 (act 0.2), 1300-1400 (0.2), 1400-1500 (0.2): slip 50 %.
        assert_eq!(s.n_intervals, 3);
        assert!((s.slip_pct - 50.0).abs() < 1e-9);
    }

    #[test]
    fn implausible_slip_is_clamped_and_flagged() {
        let mut m = meter();
        let a = CellIdx::new(2, 2);
        for k in 0..=5 {
            m.push(k * 100 * MS, a, 0.2, -0.4); // moving backwards: raw slip 300 %
        }
        let s = m.finish().unwrap();
        assert!(s.clamped);
        assert_eq!(s.slip_pct, 150.0);
        assert!((s.raw_slip_pct - 300.0).abs() < 1e-9);
        assert_eq!(m.drops().clamped, 1);
    }

    #[test]
    fn short_cells_give_no_sample_and_params_checked() {
        let mut m = meter();
        m.push(0, CellIdx::new(0, 0), 0.4, 0.4);
        m.push(100 * MS, CellIdx::new(0, 0), 0.4, 0.4);
        assert!(m.push(200 * MS, CellIdx::new(0, 1), 0.4, 0.4).is_none());
        assert_eq!(m.drops().short_cells, 1);
        let p = SlipParams::default();
        assert!(SlipMeter::new(SlipParams {
            min_speed_mps: 0.0,
            ..p
        })
        .is_err());
        assert!(SlipMeter::new(SlipParams { max_gap_ns: 0, ..p }).is_err());
        assert!(SlipMeter::new(SlipParams {
            min_duration_ns: -1,
            ..p
        })
        .is_err());
        assert!(SlipMeter::new(SlipParams {
            max_slip_pct: -200.0,
            ..p
        })
        .is_err());
        assert!(SlipMeter::new(SlipParams {
            min_slip_pct: f64::NAN,
            ..p
        })
        .is_err());
    }
}
