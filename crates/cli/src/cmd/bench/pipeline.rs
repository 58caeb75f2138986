//! `slipmap bench pipeline`: the per-frame cost of the full pipeline (stereo + cells + features +
//! prediction + costmap) on one core, the replay speed against real time on all cores, and the
//! frame latency while the trainer runs, against the same replay with training paused (anchor).
//!
//! Prints ratios against the targets of DESIGN.md section 7; never pass/fail.

use std::path::PathBuf;

use anyhow::Context;
use slipmap_pipeline::Pipeline;

use crate::cmd::replay::{load_params, run_bag, ReplayRun};

/// Command-line arguments of `slipmap bench pipeline`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bag to replay (rosbag2 folder or .mcap); default: simulate `--world` for `--seconds`.
    #[arg(long)]
    pub bag: Option<PathBuf>,
    /// World simulated when no bag is given (640x480 stereo at 10 Hz).
    #[arg(long, default_value = "config/worlds/park.yaml")]
    pub world: PathBuf,
    /// Simulated seconds when no bag is given.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// ROS 2 params file.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Image encoding of the simulated bag (rgb8 gives rg features).
    #[arg(long, default_value = "rgb8")]
    pub encoding: String,
}

fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s[(((s.len() - 1) as f64) * q).round() as usize]
}

fn replay_once(
    bag: &std::path::Path,
    params: &slipmap_pipeline::Params,
) -> anyhow::Result<ReplayRun> {
    let dir = tempfile_dir()?;
    let mut p = Pipeline::new(params.clone(), &dir)?;
    let run = run_bag(bag, &mut p, None, 0.0, 0.0, false)?;
    drop(p);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(run)
}

fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let d = std::env::temp_dir().join(format!(
        "slipmap-bench-{}-{}",
        std::process::id(),
        rand_suffix()
    ));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

fn rand_suffix() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

/// Runs `slipmap bench pipeline`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let params = load_params(args.params.as_deref(), &[])?;
    let (bag, _tmp) = match &args.bag {
        Some(b) => (b.clone(), None),
        None => {
            let dir = tempfile_dir()?;
            let bag = dir.join("bench");
            eprintln!(
                "simulating {} for {} s ...",
                args.world.display(),
                args.seconds
            );
            let exe = std::env::current_exe().context("locating the slipmap binary")?;
            let st = std::process::Command::new(exe)
                .args([
                    "sim",
                    "--compression",
                    "none",
                    "--width",
                    "640",
                    "--height",
                    "480",
                    "--seed",
                    "1",
                ])
                .arg("--world")
                .arg(&args.world)
                .arg("--seconds")
                .arg(args.seconds.to_string())
                .arg("--encoding")
                .arg(&args.encoding)
                .arg("--out")
                .arg(&bag)
                .status()
                .context("running slipmap sim")?;
            anyhow::ensure!(st.success(), "slipmap sim failed");
            (bag, Some(dir))
        }
    };
    // 1. One core: everything (stereo included) on a 1-thread rayon pool, deterministic training.
    let mut det = params.clone();
    det.deterministic_training = true;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let one = pool.install(|| replay_once(&bag, &det))?;
    let med1 = percentile(&one.frame_ms, 0.5);
    // 2. Replay speed, all cores.
    let all = replay_once(&bag, &det)?;
    let rt = all.bag_s / all.wall_s.max(1e-9);
    // 3. Frame latency with training running continuously (live mode, re-fit after every sample)
    //    against the anchor: the same replay with training paused.
    let mut live = params.clone();
    live.deterministic_training = false;
    live.retrain_every_samples = 1;
    live.min_train_samples = 10;
    let busy = replay_once(&bag, &live)?;
    let mut paused = live.clone();
    paused.min_train_samples = 1_000_000_000;
    let quiet = replay_once(&bag, &paused)?;
    let (p99_busy, p99_quiet) = (
        percentile(&busy.frame_ms, 0.99),
        percentile(&quiet.frame_ms, 0.99),
    );
    let (med_busy, med_quiet) = (
        percentile(&busy.frame_ms, 0.5),
        percentile(&quiet.frame_ms, 0.5),
    );
    println!(
        "bag: {} ({:.1} s, {} frames)",
        bag.display(),
        all.bag_s,
        all.frame_ms.len()
    );
    println!(
        "per-frame pipeline, one core: median {med1:.1} ms, p99 {:.1} ms  (target <= 50 ms: {:.2}x of budget)",
        percentile(&one.frame_ms, 0.99),
        med1 / 50.0
    );
    println!(
        "replay speed: {rt:.2}x real time  (target >= 5x: {:.2} of target)",
        rt / 5.0
    );
    println!(
        "frame latency with training running: median {med_busy:.1} ms, p99 {p99_busy:.1} ms; anchor (training paused): median {med_quiet:.1} ms, p99 {p99_quiet:.1} ms; delay p99 {:+.1} ms (target <= 10 ms), {} models trained",
        p99_busy - p99_quiet,
        busy.n_models
    );
    if let Some(d) = _tmp {
        let _ = std::fs::remove_dir_all(d);
    }
    Ok(())
}
