//! The closed loop on randomized worlds (tuning photos): the plumbing (a planner fed the true
//! costmap through the costmap path drives exactly as the oracle, one fed zeros exactly as the
//! terrain-blind one), the speed limit, and the live slipmap pipeline accumulating less slip than
//! the terrain-blind planner.
//!
//! Needs `../shared/data` (the photos): skips with a message when it is absent, fails under
//! CI=true.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use slipmap_drive::costs::{costmap_of, true_slip_pct};
use slipmap_drive::{
    draw_goals, drive, gap_closed_pct, DriveParams, DriveRun, PlanGrid, SlipSource,
};
use slipmap_pipeline::{Params, Pipeline};
use slipmap_sim::randomize::randomize_world;
use slipmap_sim::{SimParams, World};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The shared data folder, or None (with a message) when it is absent; panics under CI=true.
fn data_dir() -> Option<PathBuf> {
    let p = workspace().join("../shared/data");
    if p.join("textures/deep_pavements").is_dir() && p.join("mars").is_dir() {
        return Some(p);
    }
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    assert!(
        !ci,
        "CI=true but the shared data {} is missing: the closed-loop tests cannot run",
        p.display()
    );
    eprintln!("skipping: shared data {} not found", p.display());
    None
}

struct Setup {
    world: Arc<World>,
    grid: PlanGrid,
    goals: Vec<[f64; 2]>,
    sim: SimParams,
    seed: u64,
}

fn setup(seed: u64, goals: usize, seconds: f64) -> Option<Setup> {
    let data = data_dir()?;
    let cfg = randomize_world(seed, &data).unwrap();
    let world = Arc::new(World::from_config(cfg, Path::new("/")).unwrap());
    let grid = PlanGrid::of_world(&world);
    let start = world.config.rover.waypoints_m[0];
    let goals = draw_goals(
        &grid,
        &DriveParams::default().planner,
        start,
        goals,
        17.6,
        seed,
    )
    .unwrap();
    let sim = SimParams::from_world(&world, seconds);
    Some(Setup {
        world,
        grid,
        goals,
        sim,
        seed,
    })
}

fn run(s: &Setup, source: SlipSource, params: &DriveParams) -> DriveRun {
    drive(
        s.world.clone(),
        s.sim.clone(),
        s.seed,
        &s.goals,
        source,
        params,
        None,
    )
    .unwrap()
}

#[test]
fn fed_truth_drives_as_the_oracle_and_fed_zeros_as_terrain_blind() {
    let Some(s) = setup(4, 3, 400.0) else {
        return;
    };
    let params = DriveParams::default();
    let blind = run(&s, SlipSource::None, &params);
    let oracle = run(&s, SlipSource::Truth, &params);
    let (world, grid) = (s.world.clone(), s.grid.clone());
    let fed_truth = run(
        &s,
        SlipSource::Fed(Box::new(move |t, heading| {
            costmap_of(&grid, t, |k| Some(true_slip_pct(&world, &grid, k, heading)))
        })),
        &params,
    );
    let grid = s.grid.clone();
    let fed_zero = run(
        &s,
        SlipSource::Fed(Box::new(move |t, _| costmap_of(&grid, t, |_| Some(0.0)))),
        &params,
    );
    let (b, o) = (&blind.metrics, &oracle.metrics);
    eprintln!("blind {b:?}\noracle {o:?}");
    // Every planner reaches every goal on this world; terrain choice matters here.
    assert_eq!((b.goals_reached, o.goals_reached), (3, 3));
    assert!(
        o.slip_integral_pct_m < 0.7 * b.slip_integral_pct_m,
        "oracle {} vs blind {}",
        o.slip_integral_pct_m,
        b.slip_integral_pct_m
    );
    assert!(b.replans as f64 >= b.time_s - 1.0, "replans at >= 1 Hz");
    // The true costmap through the costmap path: exactly the oracle's drive.
    assert_eq!(fed_truth.metrics.slip_integral_pct_m, o.slip_integral_pct_m);
    assert_eq!(fed_truth.path_m, oracle.path_m);
    let gap = gap_closed_pct(
        b.slip_integral_pct_m,
        fed_truth.metrics.slip_integral_pct_m,
        o.slip_integral_pct_m,
    );
    assert!(gap.is_some_and(|g| (g - 100.0).abs() < 1e-9), "{gap:?}");
    assert_eq!(fed_truth.costmaps_skipped, 0);
    assert_eq!(fed_truth.known_cells, s.grid.len());
    // A costmap of zeros: exactly the terrain-blind drive.
    assert_eq!(fed_zero.metrics.slip_integral_pct_m, b.slip_integral_pct_m);
    assert_eq!(fed_zero.metrics.time_s, b.time_s);
    assert_eq!(fed_zero.path_m, blind.path_m);
}

#[test]
fn the_speed_limit_slows_the_rover_where_the_layer_slips() {
    let Some(s) = setup(4, 2, 300.0) else {
        return;
    };
    let grid = s.grid.clone();
    // Everything at 60 % slip: the limit is min_speed_pct (50 % here) everywhere, the path as
    // on uniform ground (the same cost factor everywhere).
    let params = DriveParams {
        min_speed_pct: 50.0,
        ..DriveParams::default()
    };
    let slow = run(
        &s,
        SlipSource::Fed(Box::new(move |t, _| costmap_of(&grid, t, |_| Some(60.0)))),
        &params,
    );
    let fast = run(&s, SlipSource::None, &params);
    let (f, w) = (&fast.metrics, &slow.metrics);
    eprintln!("fast {f:?}\nslow {w:?}");
    assert_eq!((f.goals_reached, w.goals_reached), (2, 2));
    let ratio = w.time_s / f.time_s;
    // Half the speed: twice the time on the straights, a little more where pure pursuit
    // steers more slowly.
    assert!((1.8..2.6).contains(&ratio), "time ratio {ratio}");
    assert!((w.distance_m / f.distance_m - 1.0).abs() < 0.1);
}

#[test]
fn slipmap_learning_on_the_drive_slips_less_than_terrain_blind() {
    let Some(s) = setup(4, 3, 400.0) else {
        return;
    };
    let params = DriveParams::default();
    let blind = run(&s, SlipSource::None, &params);
    let dir = tempfile::tempdir().unwrap();
    let mut p = Params::from_ros_yaml_file(&workspace().join("config/slipmap.yaml")).unwrap();
    p.deterministic_training = true;
    let pipeline = Pipeline::new(p, dir.path()).unwrap();
    let slipmap = run(&s, SlipSource::Pipeline(Box::new(pipeline)), &params);
    let (b, m) = (&blind.metrics, &slipmap.metrics);
    eprintln!(
        "blind {b:?}\nslipmap {m:?}, {} costmaps ({} skipped), {} samples, {} models",
        slipmap.costmaps, slipmap.costmaps_skipped, slipmap.samples, slipmap.models
    );
    assert_eq!(m.goals_reached, b.goals_reached);
    assert!(slipmap.samples >= 100 && slipmap.models >= 3);
    assert!(slipmap.costmaps_skipped * 100 <= slipmap.costmaps);
    assert!(
        m.slip_integral_pct_m < 0.95 * b.slip_integral_pct_m,
        "slipmap {} vs blind {}",
        m.slip_integral_pct_m,
        b.slip_integral_pct_m
    );
    assert!(m.time_s <= 1.3 * b.time_s);
}
