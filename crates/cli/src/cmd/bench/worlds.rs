//! `slipmap bench worlds`: the accuracy of the shipped pipeline over randomized simulated worlds
//! (`slipmap sim --randomize N`; seeds 0-999 draw the tuning photos, 1000 and above the held-out
//! photos that judge the defaults).
//!
//! For each seed, in this process (no subprocess): draw the world with
//! [`slipmap_sim::randomize::randomize_world`], simulate it into `BAGS/rand_N_T_WxH/` (a complete
//! bag already there, drawn from the same world yaml, is reused), replay it as `slipmap replay`
//! does into `OUT/rand_N/` (outputs.mcap, report.json, plots; the pipeline's data directory
//! `OUT/rand_N/data` is cleared first so every world starts cold), then delete the bag unless
//! `--keep-bags`. One table row per world goes to stdout as it finishes, then a summary (mean and
//! standard deviation over worlds, and how many worlds meet the targets); progress goes to
//! stderr. Everything is written to `--json` (default `OUT/worlds.json`) after every world.
//!
//! A world whose drawing, simulation or replay fails (an error or a panic) is a row with the
//! error; the bench goes on and counts it (it meets no target).

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;
use serde_json::{json, Value};
use slipmap_bag::{BagReader, BagWriter, WriterOptions};
use slipmap_pipeline::{Params, Pipeline};
use slipmap_sim::config::{CameraConfig, WorldConfig};
use slipmap_sim::randomize;
use slipmap_sim::{SimParams, Simulator, World};

use crate::cmd::replay::{build_report, load_params, run_bag};

/// Per-world target: MAE ahead / terrain-blind MAE ahead at most this.
pub const TARGET_RATIO_PER_WORLD: f64 = 0.6;
/// Target on the mean over worlds of that ratio.
pub const TARGET_MEAN_RATIO: f64 = 0.5;
/// Per-world target: coverage ahead (%) at least this.
pub const TARGET_COVERAGE_PCT: f64 = 60.0;
/// Per-world target: slope RMS (deg) at most this.
pub const TARGET_SLOPE_RMS_DEG: f64 = 1.0;

/// Command-line arguments of `slipmap bench worlds`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// World seeds: a range `A..B` (B exclusive) or a comma list `A,B,C` (1000 and above are
    /// the held-out worlds).
    #[arg(long, value_parser = parse_seeds)]
    pub seeds: Seeds,
    /// Simulated seconds per world.
    #[arg(long, default_value_t = 240.0)]
    pub seconds: f64,
    /// Image width in pixels (overrides the drawn camera; the field of view is kept).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height in pixels (overrides the drawn camera).
    #[arg(long)]
    pub height: Option<u32>,
    /// ROS 2 params file (default: config/slipmap.yaml, the shipped defaults).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Parameter overrides `name:=value` (as for replay).
    #[arg(short = 'p', long = "param")]
    pub overrides: Vec<String>,
    /// Folder of the simulated bags (BAGS/rand_N_T_WxH/).
    #[arg(long, default_value = "out/worlds/bags")]
    pub bags: PathBuf,
    /// Folder of the replays (OUT/rand_N/: outputs.mcap, report.json, plots).
    #[arg(long, default_value = "out/worlds")]
    pub out: PathBuf,
    /// Keep each bag after its replay (default: deleted; 640x480 240 s bags are several GB).
    #[arg(long)]
    pub keep_bags: bool,
    /// Write the rows and the summary as JSON here (default OUT/worlds.json).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The shared data folder with the photos (default: $SLIPMAP_SHARED_DATA, ../shared/data,
    /// or the one beside the source tree).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

/// The seeds of `--seeds`, in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

/// Parses `A..B` (B exclusive, A < B) or a comma list of seeds (a single seed included).
pub fn parse_seeds(s: &str) -> std::result::Result<Seeds, String> {
    let s = s.trim();
    let num = |t: &str| {
        t.trim()
            .parse::<u64>()
            .map_err(|e| format!("seed `{}`: {e}", t.trim()))
    };
    if let Some((a, b)) = s.split_once("..") {
        if b.starts_with('=') {
            return Err(format!(
                "`{s}`: use A..B with B exclusive (A..=B is not accepted)"
            ));
        }
        let (a, b) = (num(a)?, num(b)?);
        if a >= b {
            return Err(format!(
                "`{s}`: empty range (A..B needs A < B; B is exclusive)"
            ));
        }
        if b - a > 100_000 {
            return Err(format!("`{s}`: more than 100000 seeds"));
        }
        return Ok(Seeds((a..b).collect()));
    }
    let v = s
        .split(',')
        .map(num)
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let mut seen = std::collections::BTreeSet::new();
    if let Some(d) = v.iter().find(|x| !seen.insert(**x)) {
        return Err(format!("`{s}`: seed {d} given twice"));
    }
    Ok(Seeds(v))
}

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
    fn of(c: &CameraConfig) -> Self {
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
        let lines: [(&str, &Stat); 8] = [
            ("MAE ahead %", &self.mae_ahead_pct),
            ("terrain-blind %", &self.terrain_blind_ahead_pct),
            ("constant 0 %", &self.constant_0_ahead_pct),
            ("supervised %", &self.supervised_ahead_pct),
            ("superv. online %", &self.supervised_online_ahead_pct),
            ("ratio", &self.ratio_to_terrain_blind),
            ("coverage %", &self.coverage_ahead_pct),
            ("slope RMS deg", &self.slope_rms_deg),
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

fn round(x: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (x * f).round() / f
}

fn fmt(v: Option<f64>, digits: usize) -> String {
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
         {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>6}",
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
        "frame"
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
        " {:<13} {:>5} {:>4} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} {:>5} {:>5} {:>6}",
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
    );
    s
}

/// What every world shares.
struct Ctx {
    params: Params,
    data_dir: PathBuf,
    seconds: f64,
    width: Option<u32>,
    height: Option<u32>,
    bags: PathBuf,
    out: PathBuf,
    keep_bags: bool,
}

/// The shipped params file: config/slipmap.yaml from the working directory, else the one of
/// this source tree.
fn default_params_file() -> Option<PathBuf> {
    [
        PathBuf::from("config/slipmap.yaml"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/slipmap.yaml"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// `BAGS/rand_N_T_WxH` (T the seconds as given, e.g. 240 or 20.5).
fn bag_dir(bags: &Path, seed: u64, seconds: f64, cam: &CameraConfig) -> PathBuf {
    bags.join(format!(
        "rand_{seed}_{seconds}_{}x{}",
        cam.width, cam.height
    ))
}

/// A bag written completely by an earlier run of the same world: metadata.yaml (written last by
/// the bag writer), a readable bag with messages, and world.yaml (written after the bag) equal
/// to the world drawn now.
fn bag_complete(bag: &Path, yaml: &str) -> bool {
    let same_world = std::fs::read_to_string(bag.join("world.yaml")).is_ok_and(|y| y == yaml);
    same_world
        && bag.join("metadata.yaml").is_file()
        && BagReader::open(bag)
            .ok()
            .and_then(|r| r.metadata().map(|m| m.message_count))
            .is_some_and(|n| n > 0)
}

/// Simulates the world into `bag` (as `slipmap sim --randomize N --seed N`), then writes
/// world.yaml beside it; a partial bag is removed on failure.
fn simulate(cfg: WorldConfig, yaml: &str, seed: u64, seconds: f64, bag: &Path) -> Result<()> {
    if bag.exists() {
        std::fs::remove_dir_all(bag)
            .with_context(|| format!("removing incomplete bag {}", bag.display()))?;
    }
    if let Some(parent) = bag.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    let world =
        Arc::new(World::from_config(cfg, Path::new("/")).context("building the randomized world")?);
    let params = SimParams::from_world(&world, seconds);
    let mut sim = Simulator::new(world, params, seed).context("configuring the simulator")?;
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(sim.n_ticks()),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} sim rand_{msg} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(seed.to_string());
    let written = slipmap_sim::bag::write_bag(&mut sim, bag, WriterOptions::default(), |d, _| {
        bar.set_position(d)
    })
    .with_context(|| format!("writing bag {}", bag.display()))
    .and_then(|_| {
        let p = bag.join("world.yaml");
        std::fs::write(&p, yaml).with_context(|| format!("writing {}", p.display()))
    });
    bar.finish_and_clear();
    if written.is_err() {
        let _ = std::fs::remove_dir_all(bag);
    }
    written
}

/// Replays `bag` as `slipmap replay BAG --out OUT` does (deterministic training, outputs.mcap,
/// costmap score, report.json, plots) without printing, on a fresh data directory OUT/data.
/// Returns the report.
fn replay(bag: &Path, out: &Path, params: &Params) -> Result<Value> {
    let mut params = params.clone();
    params.deterministic_training = true;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let data_dir = out.join("data");
    if data_dir.exists() {
        std::fs::remove_dir_all(&data_dir)
            .with_context(|| format!("clearing {}", data_dir.display()))?;
    }
    let mut pipeline = Pipeline::new(params.clone(), &data_dir).context("starting the pipeline")?;
    let out_bag = out.join("outputs.mcap");
    if out_bag.exists() {
        std::fs::remove_file(&out_bag)
            .with_context(|| format!("removing old {}", out_bag.display()))?;
    }
    let mut writer = BagWriter::create(&out_bag, WriterOptions::default())?;
    let run = run_bag(bag, &mut pipeline, Some(&mut writer), 0.0, 0.0, true)?;
    writer.finish()?;
    let costmap = if run.truth_grid.is_some() && run.truth_curves.is_some() && run.n_costmaps > 0 {
        match crate::cmd::score::score_bags(&out_bag, bag, &params, None) {
            Ok(s) => s.to_json(),
            Err(e) => {
                tracing::warn!("costmap score not computed: {e:#}");
                Value::Null
            }
        }
    } else {
        Value::Null
    };
    let mut report = build_report(&params, &pipeline, &run, 0, true);
    if let Some(r) = report.as_object_mut() {
        r.insert("costmap".into(), costmap);
    }
    let text = serde_json::to_string_pretty(&report)? + "\n";
    std::fs::write(out.join("report.json"), &text).context("writing report.json")?;
    if let Err(e) = crate::plots::write_all(out, &pipeline, &run) {
        tracing::warn!("plots not written: {e:#}");
    }
    Ok(report)
}

/// One world: draw, simulate (or reuse), replay, delete the bag; fills `row` as it goes.
fn run_world(ctx: &Ctx, seed: u64, row: &mut WorldRow) -> Result<()> {
    let mut cfg = randomize::randomize_world(seed, &ctx.data_dir).context("drawing the world")?;
    let cam = &mut cfg.sensors.camera;
    if let Some(w) = ctx.width {
        cam.width = w; // the focal length follows the width (the field of view is kept)
    }
    if let Some(h) = ctx.height {
        cam.height = h;
    }
    row.camera = Some(CameraRow::of(&cfg.sensors.camera));
    row.terrains = Some(cfg.terrains.len());
    let yaml = randomize::to_yaml(&cfg, seed).context("drawing the world")?;
    let bag = bag_dir(&ctx.bags, seed, ctx.seconds, &cfg.sensors.camera);
    row.bag = Some(bag.clone());
    eprintln!("world {seed}: {}", randomize::summary(&cfg));
    let t = Instant::now();
    if bag_complete(&bag, &yaml) {
        row.bag_reused = true;
        row.sim_s = Some(0.0);
        eprintln!("world {seed}: reusing {}", bag.display());
    } else {
        simulate(cfg, &yaml, seed, ctx.seconds, &bag).context("sim")?;
        row.sim_s = Some(round(t.elapsed().as_secs_f64(), 1));
        eprintln!(
            "world {seed}: simulated {} s into {} in {:.1} s",
            ctx.seconds,
            bag.display(),
            t.elapsed().as_secs_f64()
        );
    }
    let out = ctx.out.join(format!("rand_{seed}"));
    row.out = Some(out.clone());
    let t = Instant::now();
    let report = replay(&bag, &out, &ctx.params).context("replay");
    row.replay_s = Some(round(t.elapsed().as_secs_f64(), 1));
    if !ctx.keep_bags {
        if let Err(e) = std::fs::remove_dir_all(&bag) {
            tracing::warn!("could not delete {}: {e}", bag.display());
        }
    }
    row.fill_from_report(&report?);
    Ok(())
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}

/// The JSON written to --json.
fn to_json(args: &Args, params_file: Option<&Path>, rows: &[WorldRow]) -> Value {
    json!({
        "bench": "worlds",
        "seeds": args.seeds.0,
        "seconds": args.seconds,
        "width": args.width,
        "height": args.height,
        "params": params_file,
        "overrides": args.overrides,
        "targets": {
            "ratio_per_world_max": TARGET_RATIO_PER_WORLD,
            "mean_ratio_max": TARGET_MEAN_RATIO,
            "coverage_ahead_min_pct": TARGET_COVERAGE_PCT,
            "slope_rms_max_deg": TARGET_SLOPE_RMS_DEG,
        },
        "worlds": rows,
        "summary": Summary::of(rows),
    })
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let text = serde_json::to_string_pretty(v)? + "\n";
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Runs `slipmap bench worlds`.
pub fn run(args: Args) -> Result<()> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be positive");
    }
    let params_file = args.params.clone().or_else(default_params_file);
    if params_file.is_none() {
        tracing::warn!("config/slipmap.yaml not found: using the built-in parameter defaults");
    }
    let params = load_params(params_file.as_deref(), &args.overrides)?;
    let data_dir = match &args.data_dir {
        Some(d) => d.clone(),
        None => randomize::default_data_dir().context(
            "no shared data folder found for the randomized worlds (set --data-dir or \
             SLIPMAP_SHARED_DATA, or put the data in ../shared/data)",
        )?,
    };
    let json_path = args
        .json
        .clone()
        .unwrap_or_else(|| args.out.join("worlds.json"));
    let ctx = Ctx {
        params,
        data_dir,
        seconds: args.seconds,
        width: args.width,
        height: args.height,
        bags: args.bags.clone(),
        out: args.out.clone(),
        keep_bags: args.keep_bags,
    };
    let n = args.seeds.0.len();
    eprintln!(
        "bench worlds: {n} worlds, {} s each, params {}{}",
        args.seconds,
        params_file
            .as_deref()
            .map_or("(built-in defaults)".into(), |p| p.display().to_string()),
        if args.overrides.is_empty() {
            String::new()
        } else {
            format!(" with {}", args.overrides.join(" "))
        }
    );
    let mut stdout = std::io::stdout();
    let _ = writeln!(stdout, "{}", header());
    let _ = stdout.flush();
    let started = Instant::now();
    let mut rows: Vec<WorldRow> = Vec::with_capacity(n);
    for (i, &seed) in args.seeds.0.iter().enumerate() {
        eprintln!("== world {seed} ({}/{n})", i + 1);
        let mut row = WorldRow {
            seed,
            ..WorldRow::default()
        };
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run_world(&ctx, seed, &mut row)
        }));
        let error = match result {
            Ok(Ok(())) => None,
            Ok(Err(e)) => Some(format!("{e:#}")),
            Err(p) => Some(format!("panic: {}", panic_message(p.as_ref()))),
        };
        if let Some(e) = &error {
            eprintln!("world {seed} failed: {e}");
        }
        row.error = error;
        let _ = writeln!(stdout, "{}", row_line(&row));
        let _ = stdout.flush();
        rows.push(row);
        write_json(&json_path, &to_json(&args, params_file.as_deref(), &rows))?;
    }
    let summary = Summary::of(&rows);
    let _ = write!(stdout, "{}", summary.text());
    let _ = stdout.flush();
    eprintln!(
        "wrote {} ({n} worlds in {:.1} s)",
        json_path.display(),
        started.elapsed().as_secs_f64()
    );
    if summary.failed == n {
        bail!("all {n} worlds failed");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_ranges_and_lists() {
        assert_eq!(parse_seeds("1000..1003").unwrap().0, vec![1000, 1001, 1002]);
        assert_eq!(parse_seeds(" 1..2 ").unwrap().0, vec![1]);
        assert_eq!(parse_seeds("5").unwrap().0, vec![5]);
        assert_eq!(parse_seeds("1003, 1000,7").unwrap().0, vec![1003, 1000, 7]);
        for bad in [
            "3..3",
            "4..2",
            "1..=3",
            "a..3",
            "1,,2",
            "",
            "1,2,1",
            "-1..3",
            "0..1000000",
        ] {
            assert!(parse_seeds(bad).is_err(), "{bad:?} accepted");
        }
    }

    fn ok_row(seed: u64, mae: f64, blind: f64, cov: f64, slope: f64) -> WorldRow {
        WorldRow {
            seed,
            mae_ahead_pct: Some(mae),
            terrain_blind_ahead_pct: Some(blind),
            constant_0_ahead_pct: Some(2.0 * blind),
            ratio_to_terrain_blind: Some(mae / blind),
            coverage_ahead_pct: Some(cov),
            slope_rms_deg: Some(slope),
            ..WorldRow::default()
        }
    }

    #[test]
    fn summary_statistics_and_targets() {
        let rows = vec![
            ok_row(1, 4.0, 10.0, 70.0, 0.5), // ratio 0.4: meets all
            ok_row(2, 6.0, 10.0, 50.0, 1.0), // ratio 0.6 (at target), coverage short, slope at 1.0
            ok_row(3, 8.0, 10.0, 60.0, 1.5), // ratio 0.8, coverage at 60, slope over
            WorldRow {
                seed: 4,
                error: Some("replay: boom".into()),
                ..WorldRow::default()
            },
            WorldRow {
                seed: 5, // ran, but no costmap score
                slope_rms_deg: Some(0.9),
                ..WorldRow::default()
            },
        ];
        let s = Summary::of(&rows);
        assert_eq!((s.worlds, s.failed), (5, 1));
        let near = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-12);
        assert_eq!(s.mae_ahead_pct.n, 3);
        assert!(near(s.mae_ahead_pct.mean, 6.0));
        assert!(near(s.mae_ahead_pct.sd, 2.0)); // sample sd of 4, 6, 8
        assert!(near(s.terrain_blind_ahead_pct.mean, 10.0));
        assert!(near(s.terrain_blind_ahead_pct.sd, 0.0));
        assert!(near(s.constant_0_ahead_pct.mean, 20.0));
        assert!(near(s.ratio_to_terrain_blind.mean, 0.6));
        assert!(near(s.ratio_to_terrain_blind.sd, 0.2));
        assert!(near(s.coverage_ahead_pct.mean, 60.0));
        assert!(near(s.coverage_ahead_pct.sd, 10.0));
        assert_eq!(s.slope_rms_deg.n, 4);
        assert!(near(s.slope_rms_deg.mean, (0.5 + 1.0 + 1.5 + 0.9) / 4.0));
        let t = s.targets;
        assert_eq!(t.worlds, 5);
        assert_eq!(t.ratio_le_0_6, 2); // 0.4 and 0.6
        assert!(!t.mean_ratio_le_0_5); // 0.6
        assert_eq!(t.coverage_ge_60_pct, 2); // 70 and 60
        assert_eq!(t.slope_rms_le_1_deg, 3); // 0.5, 1.0, 0.9
        assert_eq!(t.all_per_world, 1);
        let text = s.text();
        assert!(text.contains("2/5 worlds"), "{text}");
        assert!(text.contains("mean ratio <= 0.5: no (0.600)"), "{text}");

        // One world: a mean, no sd; the mean-ratio target met.
        let one = Summary::of(&rows[..1]);
        assert!(near(one.ratio_to_terrain_blind.mean, 0.4));
        assert_eq!(one.ratio_to_terrain_blind.sd, None);
        assert!(one.targets.mean_ratio_le_0_5);
        // No worlds: nothing, and no panic.
        let none = Summary::of(&[]);
        assert_eq!(none.mae_ahead_pct, Stat::default());
        assert!(!none.targets.mean_ratio_le_0_5);
        assert!(Stat::of([Some(f64::NAN), None, Some(2.0)]).mean == Some(2.0));
    }

    #[test]
    fn rows_read_report_json() {
        let report = json!({
            "features": "ground_colour", "samples": 120, "models": 4,
            "slope_rms_deg": 0.8, "slope_bias_deg": -0.1,
            "realtime_factor": 3.5, "frame_ms_median": 40.0,
            "costmap": {
                "ahead": {"mae_pct": 5.0, "coverage_pct": 72.0},
                "baselines": {
                    "terrain_blind": {"ahead": {"mae_pct": 10.0}},
                    "constant_0": {"ahead": {"mae_pct": 20.0}},
                },
                "mae_ratio_to_terrain_blind_ahead": null,
                "ahead_breakdown": {
                    "supervised_at_predicted_slope": {"mae_pct": 3.25},
                    "supervised_online_at_predicted_slope": {"mae_pct": 4.75},
                },
            },
        });
        let mut r = WorldRow::default();
        r.fill_from_report(&report);
        assert_eq!(r.features.as_deref(), Some("ground_colour"));
        assert_eq!((r.samples, r.models), (Some(120), Some(4)));
        assert_eq!(r.mae_ahead_pct, Some(5.0));
        assert_eq!(r.terrain_blind_ahead_pct, Some(10.0));
        assert_eq!(r.constant_0_ahead_pct, Some(20.0));
        assert_eq!(r.supervised_ahead_pct, Some(3.25));
        assert_eq!(r.supervised_online_ahead_pct, Some(4.75));
        assert_eq!(r.ratio_to_terrain_blind, Some(0.5)); // computed when the report has none
        assert_eq!(r.coverage_ahead_pct, Some(72.0));
        assert_eq!(r.slope_bias_deg, Some(-0.1));
        let line = row_line(&r);
        assert!(
            line.contains("ground_colour") && line.contains("0.500") && line.contains("3.25"),
            "{line}"
        );
        let mut empty = WorldRow::default();
        empty.fill_from_report(&json!({"costmap": null}));
        assert_eq!(empty.mae_ahead_pct, None);
        assert!(row_line(&empty).contains("n/a"));
    }
}
