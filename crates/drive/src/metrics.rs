//! What a drive is judged by, accumulated from the simulator's ground truth (`/sim/truth/slip`
//! at its 20 Hz, and the true pose): slip integrated over the distance the wheels drove, time,
//! distance over ground, goals reached, stuck events and cells driven above the stop slip.

use std::collections::BTreeSet;

use serde::Serialize;

/// Slip (%) at or above which the rover counts as stuck...
pub const STUCK_SLIP_PCT: f64 = 90.0;
/// ...for at least this long (s).
pub const STUCK_MIN_S: f64 = 2.0;

/// The figures of one drive (drive.json, per planner).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DriveMetrics {
    /// Integral of the true slip (%) over the distance the wheels drove (commanded, m).
    pub slip_integral_pct_m: f64,
    /// Time (s) from the start to the last goal reached, or to the time limit.
    pub time_s: f64,
    /// Distance driven over ground (m).
    pub distance_m: f64,
    /// Distance the wheels drove (commanded, m).
    pub wheel_distance_m: f64,
    /// Mean slip (%) over the wheel distance.
    pub mean_slip_pct: f64,
    /// Goals reached, in order.
    pub goals_reached: usize,
    /// Goals set.
    pub goals: usize,
    /// Episodes of slip >= 90 % lasting >= 2 s while driving.
    pub stuck_events: usize,
    /// Distinct 0.4 m cells driven where the terrain's noise-free slip was >= the stop slip.
    pub cells_over_stop_slip: usize,
    /// Replans made.
    pub replans: usize,
}

/// Accumulates [`DriveMetrics`] from truth ticks.
#[derive(Debug, Clone)]
pub struct MetricsTracker {
    metrics: DriveMetrics,
    stop_slip_pct: f64,
    last_stamp_ns: Option<u64>,
    stuck_s: f64,
    stuck_counted: bool,
    cells_over: BTreeSet<usize>,
}

/// One `/sim/truth/slip` tick, the fields the metrics use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthTick {
    /// Stamp (ns).
    pub stamp_ns: u64,
    /// True slip (%), noise and outliers included.
    pub slip_pct: f64,
    /// Noise-free slip (%) of the terrain curve at the current slope.
    pub slip_curve_pct: f64,
    /// Commanded forward speed (m/s).
    pub v_cmd_mps: f64,
    /// Actual forward speed (m/s).
    pub v_act_mps: f64,
}

impl TruthTick {
    /// Reads a `/sim/truth/slip` array (slip, curve, slope, lateral, class, v_cmd, v_act,
    /// outlier); None when it is short or not finite.
    pub fn from_values(stamp_ns: u64, v: &[f32]) -> Option<Self> {
        if v.len() < 7 || v[..7].iter().any(|x| !x.is_finite()) {
            return None;
        }
        Some(Self {
            stamp_ns,
            slip_pct: f64::from(v[0]),
            slip_curve_pct: f64::from(v[1]),
            v_cmd_mps: f64::from(v[5]),
            v_act_mps: f64::from(v[6]),
        })
    }
}

impl MetricsTracker {
    /// A tracker for `goals` goals, counting cells at or above `stop_slip_pct`.
    pub fn new(goals: usize, stop_slip_pct: f64) -> Self {
        Self {
            metrics: DriveMetrics {
                goals,
                ..DriveMetrics::default()
            },
            stop_slip_pct,
            last_stamp_ns: None,
            stuck_s: 0.0,
            stuck_counted: false,
            cells_over: BTreeSet::new(),
        }
    }

    /// Adds a truth tick with the map cell the rover is on (None off the map).
    pub fn on_tick(&mut self, tick: &TruthTick, cell: Option<usize>) {
        let dt = match self.last_stamp_ns {
            Some(t) if tick.stamp_ns > t => (tick.stamp_ns - t) as f64 * 1e-9,
            Some(_) => return,
            None => 0.0,
        };
        self.last_stamp_ns = Some(tick.stamp_ns);
        let m = &mut self.metrics;
        let wheel = tick.v_cmd_mps.abs() * dt;
        m.slip_integral_pct_m += tick.slip_pct * wheel;
        m.wheel_distance_m += wheel;
        m.distance_m += tick.v_act_mps.abs() * dt;
        if tick.slip_pct >= STUCK_SLIP_PCT && tick.v_cmd_mps > 0.01 {
            self.stuck_s += dt;
            if self.stuck_s >= STUCK_MIN_S && !self.stuck_counted {
                m.stuck_events += 1;
                self.stuck_counted = true;
            }
        } else {
            self.stuck_s = 0.0;
            self.stuck_counted = false;
        }
        if tick.v_cmd_mps > 0.01 && tick.slip_curve_pct >= self.stop_slip_pct {
            if let Some(c) = cell {
                self.cells_over.insert(c);
            }
        }
    }

    /// Counts a goal reached.
    pub fn goal_reached(&mut self) {
        self.metrics.goals_reached += 1;
    }

    /// Counts a replan.
    pub fn replanned(&mut self) {
        self.metrics.replans += 1;
    }

    /// The figures, with the drive's time (s).
    pub fn finish(mut self, time_s: f64) -> DriveMetrics {
        let m = &mut self.metrics;
        m.time_s = time_s;
        m.cells_over_stop_slip = self.cells_over.len();
        m.mean_slip_pct = if m.wheel_distance_m > 0.0 {
            m.slip_integral_pct_m / m.wheel_distance_m
        } else {
            0.0
        };
        self.metrics
    }
}

/// Share (%) of the terrain-blind planner's excess slip integral over the oracle's that
/// slipmap removes: 100 (blind - slipmap) / (blind - oracle); None when blind - oracle is
/// under 5 % of blind (terrain choice did not matter on this drive).
pub fn gap_closed_pct(blind: f64, slipmap: f64, oracle: f64) -> Option<f64> {
    let gap = blind - oracle;
    if !(gap.is_finite() && slipmap.is_finite()) || gap < 0.05 * blind.abs() || gap <= 0.0 {
        return None;
    }
    Some(100.0 * (blind - slipmap) / gap)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(t_s: f64, slip: f64, v: f64) -> TruthTick {
        TruthTick {
            stamp_ns: (t_s * 1e9) as u64,
            slip_pct: slip,
            slip_curve_pct: slip,
            v_cmd_mps: v,
            v_act_mps: v * (1.0 - slip / 100.0),
        }
    }

    #[test]
    fn integrates_slip_over_wheel_distance_and_counts_stuck_episodes() {
        let mut m = MetricsTracker::new(2, 60.0);
        // 10 s at 0.5 m/s and 20 % slip, then 3 s at 95 %, 1 s at 10 %, 1.5 s at 95 %.
        let mut t = 0.0;
        let mut add = |m: &mut MetricsTracker, secs: f64, slip: f64, cell: usize| {
            for _ in 0..(secs * 20.0).round() as usize {
                t += 0.05;
                m.on_tick(&tick(t, slip, 0.5), Some(cell));
            }
        };
        m.on_tick(&tick(0.0, 0.0, 0.5), Some(0));
        add(&mut m, 10.0, 20.0, 1);
        add(&mut m, 3.0, 95.0, 2);
        add(&mut m, 1.0, 10.0, 3);
        add(&mut m, 1.5, 95.0, 4);
        m.goal_reached();
        let r = m.finish(15.5);
        let expect = 20.0 * 5.0 + 95.0 * 1.5 + 10.0 * 0.5 + 95.0 * 0.75;
        assert!(
            (r.slip_integral_pct_m - expect).abs() < 1e-6,
            "{}",
            r.slip_integral_pct_m
        );
        assert!((r.wheel_distance_m - 7.75).abs() < 1e-9);
        let ground = 5.0 * 0.8 + 1.5 * 0.05 + 0.5 * 0.9 + 0.75 * 0.05;
        assert!((r.distance_m - ground).abs() < 1e-9, "{}", r.distance_m);
        assert_eq!(r.stuck_events, 1, "the 1.5 s episode is too short");
        assert_eq!(r.cells_over_stop_slip, 2);
        assert_eq!((r.goals_reached, r.goals), (1, 2));
        assert!((r.mean_slip_pct - expect / 7.75).abs() < 1e-9);
    }

    #[test]
    fn out_of_order_and_bad_ticks_are_ignored() {
        let mut m = MetricsTracker::new(1, 60.0);
        m.on_tick(&tick(1.0, 10.0, 1.0), None);
        m.on_tick(&tick(2.0, 10.0, 1.0), None);
        m.on_tick(&tick(1.5, 99.0, 1.0), None);
        let r = m.finish(2.0);
        assert!((r.slip_integral_pct_m - 10.0).abs() < 1e-9);
        assert!(TruthTick::from_values(0, &[1.0; 6]).is_none());
        assert!(
            TruthTick::from_values(0, &[1.0, f32::NAN, 0.0, 0.0, 0.0, 0.5, 0.4, 0.0]).is_none()
        );
    }

    #[test]
    fn gap_closed() {
        assert_eq!(gap_closed_pct(100.0, 40.0, 20.0), Some(75.0));
        assert_eq!(gap_closed_pct(100.0, 20.0, 20.0), Some(100.0));
        assert_eq!(gap_closed_pct(100.0, 120.0, 20.0), Some(-25.0));
        assert_eq!(gap_closed_pct(100.0, 50.0, 96.0), None, "gap under 5 %");
        assert_eq!(gap_closed_pct(100.0, 50.0, 110.0), None);
    }
}
