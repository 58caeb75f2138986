//! `slipmap play BAG`: publishes a bag's sensor, odometry and transform topics over DDS at real
//! time times `--rate`, with /clock (ROS_DOMAIN_ID and ROS_LOCALHOST_ONLY honoured). Also the
//! live mock publisher behind `slipmap sim --publish`.

use std::path::PathBuf;

use anyhow::Context;
use slipmap_node::anymsg::AnyMsg;
use slipmap_node::dds::DdsConfig;
use slipmap_node::play::{publish_stream, PlayOptions, PlayReport};
use slipmap_sim::{Payload, Simulator};

/// Command-line arguments of `slipmap play`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Bag folder (rosbag2 layout) or .mcap file.
    pub bag: PathBuf,
    /// Playback speed as a multiple of real time.
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Wait up to this long (s) for subscribers on the first topics before starting.
    #[arg(long, default_value_t = 0.0)]
    pub wait_s: f64,
    /// Do not publish /clock.
    #[arg(long)]
    pub no_clock: bool,
}

/// Converts a simulator message into a publishable input message (`None` for ground truth).
pub fn payload_to_any(p: Payload) -> Option<AnyMsg> {
    Some(match p {
        Payload::Clock(m) => AnyMsg::Clock(m),
        Payload::Tf(m) => AnyMsg::Tf(m),
        Payload::Imu(m) => AnyMsg::Imu(m),
        Payload::Odometry(m) => AnyMsg::Odometry(m),
        Payload::CameraInfo(m) => AnyMsg::CameraInfo(m),
        Payload::Image(m) => AnyMsg::Image(m),
        Payload::TerrainCurves(_)
        | Payload::GridMap(_)
        | Payload::SlipSample(_)
        | Payload::Float32MultiArray(_) => return None,
    })
}

fn print_report(what: &str, r: &PlayReport) {
    eprintln!(
        "{what}: {} messages over {:.1} s of stream time in {:.1} s ({} sent, {} without \
         subscriber, {} errors, {} out of order, max lateness {:.1} ms)",
        r.messages,
        r.stream_s,
        r.wall_s,
        r.counts.sent,
        r.counts.held_no_subscriber,
        r.counts.errors,
        r.out_of_order,
        r.max_late_ms
    );
}

/// Publishes a simulation live (`slipmap sim --publish`); ground-truth topics stay local.
pub fn publish_sim(sim: Simulator, rate: f64, wait_s: f64) -> anyhow::Result<()> {
    let dds = DdsConfig::from_env()?;
    let opts = PlayOptions {
        rate,
        wait_for_subscribers_s: wait_s,
        node_name: "slipmap_sim".into(),
        ..PlayOptions::default()
    };
    let stream = sim.filter_map(|m| {
        let stamp_ns = i64::try_from(m.stamp_ns).ok()?;
        payload_to_any(m.payload).map(|a| (m.topic.to_string(), stamp_ns, a))
    });
    let report = publish_stream(stream, &dds, &opts)?;
    print_report("sim --publish", &report);
    Ok(())
}

/// Runs `slipmap play`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let dds = DdsConfig::from_env()?;
    let reader = slipmap_bag::BagReader::open(&args.bag)
        .with_context(|| format!("opening bag {}", args.bag.display()))?;
    let messages = reader
        .messages(None)
        .with_context(|| format!("reading bag {}", args.bag.display()))?;
    let mut skipped: std::collections::BTreeMap<String, u64> = Default::default();
    let mut read_error: Option<String> = None;
    let stream = messages.map_while(|r| match r {
        Ok(m) => Some(Some(m)),
        Err(e) => {
            read_error = Some(e.to_string());
            None
        }
    });
    let stream = stream.flatten().filter_map(|m| {
        if !AnyMsg::supports(&m.type_name) {
            *skipped
                .entry(format!("{} ({})", m.topic, m.type_name))
                .or_insert(0) += 1;
            return None;
        }
        match AnyMsg::from_cdr(&m.type_name, &m.data) {
            Ok(a) => Some((m.topic.to_string(), i64::try_from(m.log_time_ns).ok()?, a)),
            Err(e) => {
                tracing::warn!(topic = %m.topic, "undecodable message skipped: {e}");
                *skipped
                    .entry(format!("{} (undecodable)", m.topic))
                    .or_insert(0) += 1;
                None
            }
        }
    });
    let opts = PlayOptions {
        rate: args.rate,
        publish_clock: !args.no_clock,
        wait_for_subscribers_s: args.wait_s,
        ..PlayOptions::default()
    };
    let report = publish_stream(stream, &dds, &opts)?;
    print_report("play", &report);
    for (topic, n) in &skipped {
        eprintln!("not published: {topic}: {n} messages");
    }
    if let Some(e) = read_error {
        anyhow::bail!("bag read stopped early: {e}");
    }
    Ok(())
}
