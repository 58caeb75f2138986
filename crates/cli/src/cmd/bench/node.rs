//! `slipmap bench node`: resident memory over time while the node's costmap writer publishes at
//! rate with no subscriber, against the named anchor, a plain ros2-client transient-local writer
//! (RustDDS keeps every sample of such a writer while no reader is matched).

use slipmap_node::bench::{costmap_memory_run, rss_slope_kb_per_s, BenchWriter};
use slipmap_node::dds::DdsConfig;

/// Command-line arguments of `slipmap bench node`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Duration of the bounded-writer run (s).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Duration of the anchor run (s; 0 skips it).
    #[arg(long, default_value_t = 10.0)]
    anchor_seconds: f64,
    /// Costmap publish rate (Hz).
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// Costmap side (cells); 50 = the default 20 m window at 0.4 m.
    #[arg(long, default_value_t = 200)]
    side: u32,
    /// RSS sampling period (s).
    #[arg(long, default_value_t = 1.0)]
    every: f64,
    /// Also run the resource-limited writer without the subscriber gate.
    #[arg(long)]
    limits_only: bool,
}

fn run_one(dds: &DdsConfig, a: &Args, which: BenchWriter, seconds: f64) -> anyhow::Result<f64> {
    println!(
        "# {which:?}: {}x{} costmap at {} Hz for {seconds} s, no subscriber",
        a.side, a.side, a.rate
    );
    println!("t_s\trss_mb\tpublished");
    let samples = costmap_memory_run(dds, which, seconds, a.rate, a.side, a.every, |s| {
        println!(
            "{:.1}\t{:.1}\t{}",
            s.t_s,
            s.rss_kb as f64 / 1024.0,
            s.published
        );
    })?;
    let skip = (seconds * 0.2).min(5.0);
    let slope = rss_slope_kb_per_s(&samples, skip);
    let first = samples
        .iter()
        .find(|s| s.t_s >= skip)
        .map_or(0, |s| s.rss_kb);
    let last = samples.last().map_or(0, |s| s.rss_kb);
    println!(
        "# {which:?}: RSS {:.1} -> {:.1} MB after {skip:.0} s warm-up, slope {:.1} kB/s ({:.1} MB/h)",
        first as f64 / 1024.0,
        last as f64 / 1024.0,
        slope,
        slope * 3600.0 / 1024.0
    );
    Ok(slope)
}

/// Runs `slipmap bench node`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut dds = DdsConfig::from_env()?;
    dds.localhost_only = true;
    let bounded = run_one(&dds, &args, BenchWriter::Bounded, args.seconds)?;
    if args.limits_only {
        run_one(&dds, &args, BenchWriter::LimitsOnly, args.seconds)?;
    }
    if args.anchor_seconds > 0.0 {
        let anchor = run_one(
            &dds,
            &args,
            BenchWriter::PlainTransientLocal,
            args.anchor_seconds,
        )?;
        println!(
            "# growth: bounded {bounded:.1} kB/s vs anchor (plain transient-local) {anchor:.1} kB/s"
        );
    }
    Ok(())
}
