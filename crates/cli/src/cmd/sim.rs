//! `slipmap sim`: simulate a LAGR-like rover in a world and write a rosbag2 MCAP bag.
//!
//! The world comes from a yaml (`--world`) or is drawn from a seed (`--randomize N`, see
//! `slipmap_sim::randomize`); the drawn world is written beside the bag as `world.yaml`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use slipmap_bag::{Compression, WriterOptions};
use slipmap_sim::config::CameraConfig;
use slipmap_sim::randomize;
use slipmap_sim::{Encoding, SimParams, Simulator, World};

/// Command-line arguments of `slipmap sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// World yaml (e.g. config/worlds/park.yaml); texture and DEM paths are relative to it.
    #[arg(
        long,
        required_unless_present = "randomize",
        conflicts_with = "randomize"
    )]
    pub world: Option<PathBuf>,
    /// Draw a whole world and robot from this seed instead of --world (seeds 0-999 use the
    /// tuning photos, 1000 and above the held-out photos).
    #[arg(long, value_name = "N")]
    pub randomize: Option<u64>,
    /// With --randomize: print the drawn world yaml and exit without simulating.
    #[arg(long, requires = "randomize")]
    pub print_world: bool,
    /// With --randomize: the shared data folder (default: $SLIPMAP_SHARED_DATA, ../shared/data,
    /// or the one beside the source tree).
    #[arg(long, requires = "randomize")]
    pub data_dir: Option<PathBuf>,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Seed of every random process (same seed, same bytes). Default 1, or N with --randomize.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output bag folder (rosbag2 layout), or a single file ending in .mcap.
    #[arg(long, required_unless_present_any = ["publish", "print_world"])]
    pub out: Option<PathBuf>,
    /// Chunk compression: none, lz4 or zstd.
    #[arg(long, default_value = "zstd")]
    pub compression: Compression,
    /// Image encoding (overrides the world): mono8, rgb8 or bgr8.
    #[arg(long)]
    pub encoding: Option<Encoding>,
    /// Image width in pixels (overrides the world).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height in pixels (overrides the world).
    #[arg(long)]
    pub height: Option<u32>,
    /// Do not render or write stereo images (odometry, IMU and truth only).
    #[arg(long)]
    pub no_images: bool,
    /// Publish the simulation live over DDS (ROS_DOMAIN_ID, ROS_LOCALHOST_ONLY) instead of writing a bag.
    #[arg(long)]
    pub publish: bool,
    /// With --publish: speed as a multiple of real time.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// With --publish: wait up to this long (s) for subscribers before starting.
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
}

/// Applies the camera flags (--encoding, --width, --height, --no-images) to a camera.
fn override_camera(args: &Args, cam: &mut CameraConfig) {
    if let Some(e) = args.encoding {
        cam.encoding = e;
    }
    if let Some(w) = args.width {
        // Keep the field of view: the focal length follows the width.
        cam.width = w;
    }
    if let Some(h) = args.height {
        cam.height = h;
    }
    if args.no_images {
        cam.enabled = false;
    }
}

/// Where the drawn world is written: DIR/world.yaml for a bag folder, NAME.world.yaml beside a
/// single .mcap file.
fn world_yaml_path(out: &Path) -> PathBuf {
    if out.extension().is_some_and(|e| e == "mcap") {
        out.with_extension("world.yaml")
    } else {
        out.join("world.yaml")
    }
}

/// The world of `--randomize N`, with the photos of `data_dir` (default: the shared data
/// folder found by [`randomize::default_data_dir`]).
pub fn draw_world(n: u64, data_dir: Option<&Path>) -> anyhow::Result<slipmap_sim::WorldConfig> {
    let data_dir = match data_dir {
        Some(d) => d.to_path_buf(),
        None => randomize::default_data_dir().context(
            "no shared data folder found for --randomize (set --data-dir or \
             SLIPMAP_SHARED_DATA, or put the data in ../shared/data)",
        )?,
    };
    randomize::randomize_world(n, &data_dir)
        .with_context(|| format!("drawing randomized world {n}"))
}

/// Runs `slipmap sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    if args.randomize.is_none() && (args.print_world || args.data_dir.is_some()) {
        anyhow::bail!("--print-world and --data-dir go with --randomize N");
    }
    let (world, drawn_yaml, seed) = if let Some(n) = args.randomize {
        let mut cfg = draw_world(n, args.data_dir.as_deref())?;
        // The flags override the drawn camera, and the written yaml carries the override, so
        // `--world DIR/world.yaml --seed N` reproduces the bag.
        override_camera(&args, &mut cfg.sensors.camera);
        let yaml = randomize::to_yaml(&cfg, n)?;
        if args.print_world {
            print!("{yaml}");
            return Ok(());
        }
        println!("{}", randomize::summary(&cfg));
        let world = World::from_config(cfg, Path::new("/"))
            .with_context(|| format!("building randomized world {n}"))?;
        (world, Some(yaml), args.seed.unwrap_or(n))
    } else {
        let path = args
            .world
            .clone()
            .context("--world or --randomize is required")?;
        let world =
            World::load(&path).with_context(|| format!("loading world {}", path.display()))?;
        (world, None, args.seed.unwrap_or(1))
    };
    let world = Arc::new(world);
    let mut params = SimParams::from_world(&world, args.seconds);
    if drawn_yaml.is_none() {
        override_camera(&args, &mut params.sensors.camera);
    }
    let mut sim =
        Simulator::new(world.clone(), params, seed).context("configuring the simulator")?;
    if args.publish {
        return crate::cmd::play::publish_sim(sim, args.rate, args.wait_s);
    }
    let out = args
        .out
        .clone()
        .context("--out is required unless --publish")?;
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(sim.n_ticks()),
        indicatif::ProgressDrawTarget::stderr(),
    );
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} sim {msg} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(world.config.name.clone());
    let options = WriterOptions::default().compression(args.compression);
    let summary =
        slipmap_sim::bag::write_bag(&mut sim, &out, options, |done, _| bar.set_position(done))
            .with_context(|| format!("writing bag {}", out.display()))?;
    bar.finish_and_clear();
    if let Some(yaml) = &drawn_yaml {
        // Written after the bag: the bag writer wants an empty (or new) folder.
        let path = world_yaml_path(&out);
        std::fs::write(&path, yaml).with_context(|| format!("writing {}", path.display()))?;
        eprintln!(
            "wrote {} (reproduce: slipmap sim --world {} --seed {seed} --seconds {})",
            path.display(),
            path.display(),
            args.seconds
        );
    }
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "wrote {} ({} messages, {} stereo frames, {:.1} MB) in {:.1} s ({:.1}x real time)",
        summary.mcap_path.display(),
        summary.messages,
        summary.stereo_frames,
        summary.mcap_bytes as f64 / 1e6,
        secs,
        args.seconds / secs.max(1e-9),
    );
    Ok(())
}
