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

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use slipmap_bag::{BagReader, BagWriter, WriterOptions};
use slipmap_pipeline::{Params, Pipeline};
use slipmap_sim::config::{CameraConfig, WorldConfig};
use slipmap_sim::randomize;
use slipmap_sim::{SimParams, Simulator, World};

use crate::cmd::replay::{build_report, load_params, run_bag};

mod table;

use table::{
    header, round, row_line, CameraRow, Summary, WorldRow, TARGET_COVERAGE_PCT, TARGET_MEAN_RATIO,
    TARGET_RATIO_PER_WORLD, TARGET_SLOPE_RMS_DEG,
};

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
    use super::table::Stat;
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
