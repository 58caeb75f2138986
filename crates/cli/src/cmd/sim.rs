//! `slipmap sim`: simulate a LAGR-like rover in a world and write a rosbag2 MCAP bag.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use slipmap_bag::{Compression, WriterOptions};
use slipmap_sim::{Encoding, SimParams, Simulator, World};

/// Command-line arguments of `slipmap sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// World yaml (e.g. config/worlds/park.yaml); texture and DEM paths are relative to it.
    #[arg(long)]
    pub world: PathBuf,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Seed of every random process (same seed, same bytes).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output bag folder (rosbag2 layout), or a single file ending in .mcap.
    #[arg(long, required_unless_present = "publish")]
    pub out: Option<PathBuf>,
    /// Chunk compression: none, lz4 or zstd.
    #[arg(long, default_value = "zstd")]
    pub compression: Compression,
    /// Image encoding (overrides the world): mono8 or rgb8.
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

/// Runs `slipmap sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let world = World::load(&args.world)
        .with_context(|| format!("loading world {}", args.world.display()))?;
    let world = Arc::new(world);
    let mut params = SimParams::from_world(&world, args.seconds);
    let cam = &mut params.sensors.camera;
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
    let mut sim =
        Simulator::new(world.clone(), params, args.seed).context("configuring the simulator")?;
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
