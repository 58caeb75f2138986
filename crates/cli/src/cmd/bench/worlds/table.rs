//! The rows, summary and printed table of `slipmap bench worlds`: one row per world from its
//! report.json, means and spreads over worlds, and the targets they meet.

use serde::Serialize;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::PathBuf;

use slipmap_sim::config::CameraConfig;

/// Per-world target: MAE ahead / terrain-blind MAE ahead at most this.
pub const TARGET_RATIO_PER_WORLD: f64 = 0.6;
/// Target on the mean over worlds of that ratio.
pub const TARGET_MEAN_RATIO: f64 = 0.5;
/// Per-world target: coverage ahead (%) at least this.
pub const TARGET_COVERAGE_PCT: f64 = 60.0;
/// Per-world target: slope RMS (deg) at most this.
pub const TARGET_SLOPE_RMS_DEG: f64 = 1.0;

/// The drawn camera of a world (after the --width/--height overrides).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CameraRow {
    /// Image encoding (mono8, rgb8, bgr8).
    pub encoding: String,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length (px).
    pub fx_px: f64,
    /// Stereo baseline (m).
    pub baseline_m: f64,
    /// Camera height above the ground plane of base_link (m).
    pub height_m: f64,
    /// Camera pitch down (deg).
    pub pitch_down_deg: f64,
}

impl CameraRow {
    pub(super) fn of(c: &CameraConfig) -> Self {
        Self {
            encoding: c.encoding.ros_name().to_string(),
            width: c.width,
            height: c.height,
            fx_px: round(c.fx_px(), 1),
            baseline_m: c.baseline_m,
            height_m: c.mount_xyz_m[2],
            pitch_down_deg: c.pitch_down_deg,
        }
    }
}

/// One world of the bench.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct WorldRow {
    /// World seed.
    pub seed: u64,
    /// The error (stage: message) when the world failed, else null.
    pub error: Option<String>,
    /// Drawn camera (null if the world could not be drawn).
    pub camera: Option<CameraRow>,
    /// Number of terrains drawn.
    pub terrains: Option<usize>,
    /// Appearance features the pipeline chose (report.json `features`).
    pub features: Option<String>,
    /// Samples created.
    pub samples: Option<u64>,
    /// Models published.
    pub models: Option<u64>,
    /// Slope RMS against the truth (deg).
    pub slope_rms_deg: Option<f64>,
    /// Slope bias (deg).
    pub slope_bias_deg: Option<f64>,
    /// Costmap MAE on the cells ahead (%).
    pub mae_ahead_pct: Option<f64>,
    /// Terrain-blind baseline MAE ahead (%).
    pub terrain_blind_ahead_pct: Option<f64>,
    /// Constant-0 baseline MAE ahead (%).
    pub constant_0_ahead_pct: Option<f64>,
    /// Human-supervised baseline MAE ahead (%): a curve per true terrain fit on the run's
    /// samples, read at slipmap's slope (the cells ahead whose terrain has such a curve).
    pub supervised_ahead_pct: Option<f64>,
    /// The same baseline online (curves from the samples before each costmap) (%).
    pub supervised_online_ahead_pct: Option<f64>,
    /// MAE ahead / terrain-blind MAE ahead.
    pub ratio_to_terrain_blind: Option<f64>,
    /// Coverage ahead (%).
    pub coverage_ahead_pct: Option<f64>,
    /// Probability (%) that the slip the rover would measure falls in the published interval,
    /// mean over the known cells ahead (`costmap.interval.coverage_pct`).
    pub interval_coverage_ahead_pct: Option<f64>,
    /// Mean width (points) of the interval on the cells ahead.
    pub interval_width_ahead_pct: Option<f64>,
    /// Share (%) of the rover's traversals whose slip the interval in use held (prequential).
    pub interval_traversal_coverage_pct: Option<f64>,
    /// Coverage (%) ahead of a constant-width band of the same mean width around the mean.
    pub interval_constant_band_coverage_pct: Option<f64>,
    /// Width (points) a constant band around the mean needs for 90 % ahead (chosen with the truth).
    pub interval_constant_band_width_pct: Option<f64>,
    /// Replay speed (multiple of real time).
    pub realtime_factor: Option<f64>,
    /// Median frame cost (ms).
    pub frame_ms_median: Option<f64>,
    /// The bag was reused from an earlier run (no simulation).
    pub bag_reused: bool,
    /// Wall time of the simulation (s; 0 when reused).
    pub sim_s: Option<f64>,
    /// Wall time of the replay and scoring (s).
    pub replay_s: Option<f64>,
    /// The bag folder.
    pub bag: Option<PathBuf>,
    /// The replay folder (report.json).
    pub out: Option<PathBuf>,
}

fn f64_at(v: &Value, path: &[&str]) -> Option<f64> {
    path.iter()
        .try_fold(v, |v, k| v.get(k))
        .and_then(Value::as_f64)
        .filter(|x| x.is_finite())
}

impl WorldRow {
    /// Fills the metrics from a replay's report.json.
    pub fn fill_from_report(&mut self, r: &Value) {
        self.features = match r.get("features") {
            Some(Value::String(s)) => Some(s.clone()),
            Some(Value::Null) | None => None,
            Some(v) => Some(v.to_string()),
        };
        self.samples = r.get("samples").and_then(Value::as_u64);
        self.models = r.get("models").and_then(Value::as_u64);
        self.slope_rms_deg = f64_at(r, &["slope_rms_deg"]);
        self.slope_bias_deg = f64_at(r, &["slope_bias_deg"]);
        self.mae_ahead_pct = f64_at(r, &["costmap", "ahead", "mae_pct"]);
        self.terrain_blind_ahead_pct = f64_at(
            r,
            &["costmap", "baselines", "terrain_blind", "ahead", "mae_pct"],
        );
        self.constant_0_ahead_pct = f64_at(
            r,
            &["costmap", "baselines", "constant_0", "ahead", "mae_pct"],
        );
        self.supervised_ahead_pct = f64_at(
            r,
            &[
                "costmap",
                "ahead_breakdown",
                "supervised_at_predicted_slope",
                "mae_pct",
            ],
        );
        self.supervised_online_ahead_pct = f64_at(
            r,
            &[
                "costmap",
                "ahead_breakdown",
                "supervised_online_at_predicted_slope",
                "mae_pct",
            ],
        );
        self.ratio_to_terrain_blind = f64_at(r, &["costmap", "mae_ratio_to_terrain_blind_ahead"])
            .or_else(
                || match (self.mae_ahead_pct, self.terrain_blind_ahead_pct) {
                    (Some(m), Some(b)) if b > 0.0 => Some(m / b),
                    _ => None,
                },
            );
        self.coverage_ahead_pct = f64_at(r, &["costmap", "ahead", "coverage_pct"]);
        self.interval_coverage_ahead_pct = f64_at(r, &["costmap", "interval", "coverage_pct"]);
        self.interval_width_ahead_pct = f64_at(r, &["costmap", "interval", "mean_width_pct"]);
        self.interval_traversal_coverage_pct = f64_at(r, &["interval", "coverage_pct"]);
        let band = ["costmap", "interval", "baseline_constant_width"];
        self.interval_constant_band_coverage_pct = f64_at(
            r,
            &[band[0], band[1], band[2], "coverage_at_same_width_pct"],
        );
        self.interval_constant_band_width_pct =
            f64_at(r, &[band[0], band[1], band[2], "width_for_nominal_pct"]);
        self.realtime_factor = f64_at(r, &["realtime_factor"]);
        self.frame_ms_median = f64_at(r, &["frame_ms_median"]);
    }
}

/// Mean and sample standard deviation of a metric over the worlds that have it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Stat {
    /// Worlds with a finite value.
    pub n: usize,
    /// Mean (null when n = 0).
    pub mean: Option<f64>,
    /// Sample standard deviation, n - 1 in the denominator (null when n < 2).
    pub sd: Option<f64>,
}

impl Stat {
    /// Over the finite values of `v`.
    pub fn of(v: impl IntoIterator<Item = Option<f64>>) -> Self {
        let v: Vec<f64> = v.into_iter().flatten().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self::default();
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = (n >= 2)
            .then(|| (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt());
        Self {
            n,
            mean: Some(mean),
            sd,
        }
    }
}

/// How many worlds meet the targets (a failed world or a missing value meets none).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Targets {
    /// Worlds counted (all, failed included).
    pub worlds: usize,
    /// Worlds with MAE / terrain-blind <= 0.6.
    pub ratio_le_0_6: usize,
    /// The mean ratio over worlds is <= 0.5.
    pub mean_ratio_le_0_5: bool,
    /// Worlds with coverage ahead >= 60 %.
    pub coverage_ge_60_pct: usize,
    /// Worlds with slope RMS <= 1.0 deg.
    pub slope_rms_le_1_deg: usize,
    /// Worlds meeting all three per-world targets.
    pub all_per_world: usize,
}

/// The summary over worlds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Worlds run.
    pub worlds: usize,
    /// Worlds that failed (sim or replay error).
    pub failed: usize,
    /// MAE ahead (%).
    pub mae_ahead_pct: Stat,
    /// Terrain-blind MAE ahead (%).
    pub terrain_blind_ahead_pct: Stat,
    /// Constant-0 MAE ahead (%).
    pub constant_0_ahead_pct: Stat,
    /// Human-supervised baseline MAE ahead (%).
    pub supervised_ahead_pct: Stat,
    /// Its online version's MAE ahead (%).
    pub supervised_online_ahead_pct: Stat,
    /// MAE / terrain-blind.
    pub ratio_to_terrain_blind: Stat,
    /// Coverage ahead (%).
    pub coverage_ahead_pct: Stat,
    /// Slope RMS (deg).
    pub slope_rms_deg: Stat,
    /// Interval coverage ahead (%).
    pub interval_coverage_ahead_pct: Stat,
    /// Interval width ahead (points).
    pub interval_width_ahead_pct: Stat,
    /// Interval coverage of the traversals (%).
    pub interval_traversal_coverage_pct: Stat,
    /// Constant band of the same width: coverage ahead (%).
    pub interval_constant_band_coverage_pct: Stat,
    /// Constant band: width for 90 % ahead (points).
    pub interval_constant_band_width_pct: Stat,
    /// Target counts.
    pub targets: Targets,
}

impl Summary {
    /// Over the rows (failed rows count in `worlds` and `failed` only).
    pub fn of(rows: &[WorldRow]) -> Self {
        let ok: Vec<&WorldRow> = rows.iter().filter(|r| r.error.is_none()).collect();
        let stat = |f: fn(&WorldRow) -> Option<f64>| Stat::of(ok.iter().map(|r| f(r)));
        let ratio = stat(|r| r.ratio_to_terrain_blind);
        let meets = |r: &WorldRow, f: fn(&WorldRow) -> Option<f64>, ok: fn(f64) -> bool| {
            r.error.is_none() && f(r).is_some_and(|x| x.is_finite() && ok(x))
        };
        let ratio_ok = |r: &WorldRow| {
            meets(
                r,
                |r| r.ratio_to_terrain_blind,
                |x| x <= TARGET_RATIO_PER_WORLD,
            )
        };
        let cov_ok =
            |r: &WorldRow| meets(r, |r| r.coverage_ahead_pct, |x| x >= TARGET_COVERAGE_PCT);
        let slope_ok = |r: &WorldRow| meets(r, |r| r.slope_rms_deg, |x| x <= TARGET_SLOPE_RMS_DEG);
        let count = |f: &dyn Fn(&WorldRow) -> bool| rows.iter().filter(|r| f(r)).count();
        Self {
            worlds: rows.len(),
            failed: rows.len() - ok.len(),
            mae_ahead_pct: stat(|r| r.mae_ahead_pct),
            terrain_blind_ahead_pct: stat(|r| r.terrain_blind_ahead_pct),
            constant_0_ahead_pct: stat(|r| r.constant_0_ahead_pct),
            supervised_ahead_pct: stat(|r| r.supervised_ahead_pct),
            supervised_online_ahead_pct: stat(|r| r.supervised_online_ahead_pct),
            ratio_to_terrain_blind: ratio,
            coverage_ahead_pct: stat(|r| r.coverage_ahead_pct),
            slope_rms_deg: stat(|r| r.slope_rms_deg),
            interval_coverage_ahead_pct: stat(|r| r.interval_coverage_ahead_pct),
            interval_width_ahead_pct: stat(|r| r.interval_width_ahead_pct),
            interval_traversal_coverage_pct: stat(|r| r.interval_traversal_coverage_pct),
            interval_constant_band_coverage_pct: stat(|r| r.interval_constant_band_coverage_pct),
            interval_constant_band_width_pct: stat(|r| r.interval_constant_band_width_pct),
            targets: Targets {
                worlds: rows.len(),
                ratio_le_0_6: count(&ratio_ok),
                mean_ratio_le_0_5: ratio.mean.is_some_and(|m| m <= TARGET_MEAN_RATIO),
                coverage_ge_60_pct: count(&cov_ok),
                slope_rms_le_1_deg: count(&slope_ok),
                all_per_world: count(&|r| ratio_ok(r) && cov_ok(r) && slope_ok(r)),
            },
        }
    }

    /// The printed summary.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "summary over {} worlds ({} ok, {} failed): mean, sd (n)",
            self.worlds,
            self.worlds - self.failed,
            self.failed
        );
        let lines: [(&str, &Stat); 13] = [
            ("MAE ahead %", &self.mae_ahead_pct),
            ("terrain-blind %", &self.terrain_blind_ahead_pct),
            ("constant 0 %", &self.constant_0_ahead_pct),
            ("supervised %", &self.supervised_ahead_pct),
            ("superv. online %", &self.supervised_online_ahead_pct),
            ("ratio", &self.ratio_to_terrain_blind),
            ("coverage %", &self.coverage_ahead_pct),
            ("slope RMS deg", &self.slope_rms_deg),
            ("interval cov. %", &self.interval_coverage_ahead_pct),
            ("interval width", &self.interval_width_ahead_pct),
            ("interval trav. %", &self.interval_traversal_coverage_pct),
            (
                "const. band cov %",
                &self.interval_constant_band_coverage_pct,
            ),
            ("const. band w 90", &self.interval_constant_band_width_pct),
        ];
        for (name, st) in lines {
            let _ = writeln!(
                s,
                "  {name:<16} {:>8} {:>8}  ({})",
                fmt(st.mean, 3),
                fmt(st.sd, 3),
                st.n
            );
        }
        let t = &self.targets;
        let _ = writeln!(
            s,
            "targets: ratio <= {TARGET_RATIO_PER_WORLD}: {}/{} worlds; mean ratio <= \
             {TARGET_MEAN_RATIO}: {} ({}); coverage >= {TARGET_COVERAGE_PCT} %: {}/{}; slope RMS \
             <= {TARGET_SLOPE_RMS_DEG} deg: {}/{}; all three: {}/{}",
            t.ratio_le_0_6,
            t.worlds,
            if t.mean_ratio_le_0_5 { "yes" } else { "no" },
            fmt(self.ratio_to_terrain_blind.mean, 3),
            t.coverage_ge_60_pct,
            t.worlds,
            t.slope_rms_le_1_deg,
            t.worlds,
            t.all_per_world,
            t.worlds,
        );
        s
    }
}

pub(super) fn round(x: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (x * f).round() / f
}

pub(super) fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "n/a".into())
}

fn fmt_u(v: Option<u64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_else(|| "n/a".into())
}

/// The table header (matches [`row_line`]).
pub fn header() -> String {
    format!(
        "{:>5} {:<5} {:>9} {:>6} {:>5} {:>5} {:>5} {:<13} {:>5} {:>4} {:>6} {:>6} {:>6} {:>6} \
         {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>6} {:>5} {:>5}",
        "seed",
        "enc",
        "WxH",
        "fx",
        "base",
        "h",
        "pitch",
        "features",
        "smp",
        "mdl",
        "slope",
        "bias",
        "MAE",
        "blind",
        "const0",
        "superv",
        "sup_on",
        "ratio",
        "cov%",
        "rt",
        "frame",
        "ivc%",
        "ivw"
    )
}

/// One table row.
pub fn row_line(r: &WorldRow) -> String {
    let cam = r.camera.as_ref();
    let mut s = format!(
        "{:>5} {:<5} {:>9} {:>6} {:>5} {:>5} {:>5}",
        r.seed,
        cam.map_or("-".into(), |c| c.encoding.clone()),
        cam.map_or("-".into(), |c| format!("{}x{}", c.width, c.height)),
        cam.map_or("-".into(), |c| format!("{:.1}", c.fx_px)),
        cam.map_or("-".into(), |c| format!("{:.3}", c.baseline_m)),
        cam.map_or("-".into(), |c| format!("{:.2}", c.height_m)),
        cam.map_or("-".into(), |c| format!("{:.1}", c.pitch_down_deg)),
    );
    if let Some(e) = &r.error {
        let _ = write!(s, " ERROR {e}");
        return s;
    }
    let _ = write!(
        s,
        " {:<13} {:>5} {:>4} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>6} {:>5} {:>5}",
        r.features.as_deref().unwrap_or("n/a"),
        fmt_u(r.samples),
        fmt_u(r.models),
        fmt(r.slope_rms_deg, 2),
        fmt(r.slope_bias_deg, 2),
        fmt(r.mae_ahead_pct, 2),
        fmt(r.terrain_blind_ahead_pct, 2),
        fmt(r.constant_0_ahead_pct, 2),
        fmt(r.supervised_ahead_pct, 2),
        fmt(r.supervised_online_ahead_pct, 2),
        fmt(r.ratio_to_terrain_blind, 3),
        fmt(r.coverage_ahead_pct, 1),
        fmt(r.realtime_factor, 1),
        fmt(r.frame_ms_median, 1),
        fmt(r.interval_coverage_ahead_pct, 1),
        fmt(r.interval_width_ahead_pct, 1),
    );
    s
}
