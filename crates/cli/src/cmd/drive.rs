//! `slipmap drive --world W | --randomize N [--seed S] [--goals K] [--seconds T] --out DIR`:
//! the closed-loop experiment (issue 16). The simulated rover drives to the same goals three
//! times, with the same planner and seed, changing only what the planner knows of slip:
//! `terrain_blind` (slope and length), `slipmap` (the live pipeline learning from scratch on
//! this drive, its costmap in the cost and its speed mask as the speed limit) and `oracle`
//! (the true slip of each cell). Writes DIR/drive.json and DIR/drive.png; `--bag` also writes
//! the slipmap drive's sensor bag (DIR/bag) for `slipmap replay`.
//!
//! Files: this one runs the drives and writes drive.json; `drive/plot.rs` draws drive.png.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;
use slipmap_bag::{BagWriter, WriterOptions};
use slipmap_drive::{
    draw_goals, drive, gap_closed_pct, DriveParams, DriveRun, PlanGrid, PlannerParams, SlipSource,
};
use slipmap_pipeline::Pipeline;
use slipmap_sim::randomize;
use slipmap_sim::{SimParams, World};

use crate::cmd::replay::load_params;
use crate::cmd::sim::draw_world;

mod plot;

/// Command-line arguments of `slipmap drive`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// World yaml (e.g. config/worlds/park.yaml).
    #[arg(
        long,
        required_unless_present = "randomize",
        conflicts_with = "randomize"
    )]
    pub world: Option<PathBuf>,
    /// Draw the world from this seed instead (seeds 1000 and above: held-out photos).
    #[arg(long, value_name = "N")]
    pub randomize: Option<u64>,
    /// With --randomize: the shared data folder (default: $SLIPMAP_SHARED_DATA, ../shared/data).
    #[arg(long, requires = "randomize")]
    pub data_dir: Option<PathBuf>,
    /// Seed of the goals and of every random process. Default 1, or N with --randomize.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Goals to drive to, in turn.
    #[arg(long, default_value_t = 4)]
    pub goals: usize,
    /// Time limit (s of sim time) of each drive.
    #[arg(long, default_value_t = 600.0)]
    pub seconds: f64,
    /// Least distance (m) between consecutive goals (default 40 % of the world's shorter side).
    #[arg(long)]
    pub goal_separation_m: Option<f64>,
    /// Weight of slip in the path cost (a cell at 100 % slip costs 1 + this times its length).
    #[arg(long, default_value_t = 2.0)]
    pub slip_weight: f64,
    /// Cells steeper than this (deg) are not driven.
    #[arg(long, default_value_t = 20.0)]
    pub max_slope_deg: f64,
    /// Replans per second of sim time.
    #[arg(long, default_value_t = 1.0)]
    pub replan_hz: f64,
    /// slipmap's ROS 2 params file (the shipped config/slipmap.yaml); defaults when absent.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// slipmap parameter overrides `name:=value`.
    #[arg(short = 'p', long = "param")]
    pub overrides: Vec<String>,
    /// Output folder (drive.json, drive.png, data/, bag/).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the slipmap drive's sensor messages as a bag (OUT/bag) to replay and score.
    #[arg(long)]
    pub bag: bool,
    /// The slipmap planner keeps the slip of cells that left the rolling costmap window
    /// (default: its layer is the latest costmap alone).
    #[arg(long)]
    pub remember_cells: bool,
}

/// The world and the seed.
fn load_world(args: &Args) -> anyhow::Result<(World, u64)> {
    if let Some(n) = args.randomize {
        let cfg = draw_world(n, args.data_dir.as_deref())?;
        println!("{}", randomize::summary(&cfg));
        let world = World::from_config(cfg, Path::new("/"))
            .with_context(|| format!("building randomized world {n}"))?;
        Ok((world, args.seed.unwrap_or(n)))
    } else {
        let path = args
            .world
            .clone()
            .context("--world or --randomize is required")?;
        let world =
            World::load(&path).with_context(|| format!("loading world {}", path.display()))?;
        Ok((world, args.seed.unwrap_or(1)))
    }
}

/// One planner's entry of drive.json.
fn planner_json(run: &DriveRun, wall_s: f64) -> serde_json::Value {
    let mut v = serde_json::to_value(&run.metrics).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("costmaps".into(), json!(run.costmaps));
        o.insert("costmaps_skipped".into(), json!(run.costmaps_skipped));
        o.insert("samples".into(), json!(run.samples));
        o.insert("models".into(), json!(run.models));
        o.insert("plan_failures".into(), json!(run.plan_failures));
        o.insert("known_cells".into(), json!(run.known_cells));
        o.insert("wall_s".into(), json!(wall_s));
    }
    v
}

/// What the three drives share.
struct Setup<'a> {
    world: &'a Arc<World>,
    sim: &'a SimParams,
    seed: u64,
    goals: &'a [[f64; 2]],
    params: &'a DriveParams,
}

impl Setup<'_> {
    /// One drive with `source`, its summary line printed; the run and its wall time (s).
    fn run(
        &self,
        name: &str,
        source: SlipSource,
        bag: Option<&mut BagWriter>,
    ) -> anyhow::Result<(DriveRun, f64)> {
        let t0 = Instant::now();
        let r = drive(
            self.world.clone(),
            self.sim.clone(),
            self.seed,
            self.goals,
            source,
            self.params,
            bag,
        )
        .with_context(|| format!("the {name} drive"))?;
        let wall_s = t0.elapsed().as_secs_f64();
        let m = &r.metrics;
        println!(
            "{name:>13}: slip integral {:8.1} %m, time {:6.1} s, distance {:6.1} m, goals {}/{}, \
             stuck {}, cells over stop slip {}, mean slip {:.1} % ({wall_s:.0} s wall)",
            m.slip_integral_pct_m,
            m.time_s,
            m.distance_m,
            m.goals_reached,
            m.goals,
            m.stuck_events,
            m.cells_over_stop_slip,
            m.mean_slip_pct,
        );
        Ok((r, wall_s))
    }
}

/// `path` with whatever an earlier run left there removed.
fn clear(path: PathBuf) -> anyhow::Result<PathBuf> {
    if path.exists() {
        std::fs::remove_dir_all(&path).with_context(|| format!("clearing {}", path.display()))?;
    }
    Ok(path)
}

/// Runs `slipmap drive`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (world, seed) = load_world(&args)?;
    let world = Arc::new(world);
    let mut slipmap_params = load_params(args.params.as_deref(), &args.overrides)?;
    // As in replay: model swaps at points fixed by stamps, so the drive is deterministic.
    slipmap_params.deterministic_training = true;
    let params = DriveParams {
        planner: PlannerParams {
            slip_weight: args.slip_weight,
            max_slope_deg: args.max_slope_deg,
            ..PlannerParams::default()
        },
        replan_hz: args.replan_hz,
        stop_slip_pct: slipmap_params.stop_slip_pct,
        min_speed_pct: slipmap_params.min_speed_pct,
        remember_cells: args.remember_cells,
        ..DriveParams::default()
    };
    params.check().context("drive settings")?;
    anyhow::ensure!(args.goals >= 1, "--goals must be at least 1");
    let grid = PlanGrid::of_world(&world);
    let start = world.config.rover.waypoints_m[0];
    let size = world.config.size_m;
    let separation = args.goal_separation_m.unwrap_or(0.4 * size[0].min(size[1]));
    let goals = draw_goals(&grid, &params.planner, start, args.goals, separation, seed)
        .context("drawing the goals")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let sim_params = SimParams::from_world(&world, args.seconds);
    sim_params.check().context("--seconds")?;

    let setup = Setup {
        world: &world,
        sim: &sim_params,
        seed,
        goals: &goals,
        params: &params,
    };
    let blind = setup.run("terrain_blind", SlipSource::None, None)?;
    let oracle = setup.run("oracle", SlipSource::Truth, None)?;
    // A fresh data folder: slipmap learns from scratch on this drive.
    let data = clear(args.out.join("data"))?;
    let mut bag = if args.bag {
        let path = clear(args.out.join("bag"))?;
        Some(
            BagWriter::create(&path, WriterOptions::default())
                .with_context(|| format!("creating the bag {}", path.display()))?,
        )
    } else {
        None
    };
    let pipeline = Pipeline::new(slipmap_params, &data).context("starting the slipmap pipeline")?;
    let slip = setup.run(
        "slipmap",
        SlipSource::Pipeline(Box::new(pipeline)),
        bag.as_mut(),
    )?;
    if let Some(b) = bag {
        b.finish().context("closing the drive bag")?;
    }
    let runs = [
        ("terrain_blind", &blind),
        ("oracle", &oracle),
        ("slipmap", &slip),
    ];
    let (blind, slip, oracle) = (&blind.0, &slip.0, &oracle.0);
    let gap = gap_closed_pct(
        blind.metrics.slip_integral_pct_m,
        slip.metrics.slip_integral_pct_m,
        oracle.metrics.slip_integral_pct_m,
    );
    let time_ratio = slip.metrics.time_s / blind.metrics.time_s.max(1e-9);
    match gap {
        Some(g) => println!("gap closed on slip integral: {g:.1} %; time slipmap / blind {time_ratio:.2}"),
        None => println!(
            "gap closed: null (terrain_blind - oracle under 5 % of terrain_blind); time slipmap / blind {time_ratio:.2}"
        ),
    }
    let mut planners = serde_json::Map::new();
    for (name, (r, wall_s)) in runs {
        planners.insert(name.to_string(), planner_json(r, *wall_s));
    }
    let doc = json!({
        "world": world.config.name,
        "seed": seed,
        "goals_m": goals,
        "start_m": start,
        "seconds_limit": args.seconds,
        "settings": {
            "slip_weight": params.planner.slip_weight,
            "max_slope_deg": params.planner.max_slope_deg,
            "replan_hz": params.replan_hz,
            "goal_tolerance_m": params.goal_tolerance_m,
            "goal_separation_m": separation,
            "stop_slip_pct": params.stop_slip_pct,
            "min_speed_pct": params.min_speed_pct,
            "remember_cells": params.remember_cells,
        },
        "planners": planners,
        "gap_closed_pct": { "slip_integral": gap },
        "time_ratio_slipmap_vs_terrain_blind": time_ratio,
        "goals_reached_slipmap_minus_terrain_blind":
            slip.metrics.goals_reached as i64 - blind.metrics.goals_reached as i64,
        "plot": plot::LEGEND,
    });
    let path = args.out.join("drive.json");
    std::fs::write(&path, serde_json::to_string_pretty(&doc)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let png = args.out.join("drive.png");
    plot::draw(
        &png,
        &world,
        &grid,
        &goals,
        start,
        [&blind.path_m, &slip.path_m, &oracle.path_m],
    )
    .context("drive.png")?;
    println!("wrote {} and {}", path.display(), png.display());
    Ok(())
}
