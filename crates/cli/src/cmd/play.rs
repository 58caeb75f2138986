//! `slipmap play BAG`: publishes a bag's sensor, odometry and transform topics over DDS at real
//! time times `--rate`, with /clock (ROS_DOMAIN_ID and ROS_LOCALHOST_ONLY honoured), once or
//! looped (`--loop`, `--loops N`) with stamps shifted so that time keeps increasing; the
//! simulator's `/sim/truth/*` topics are not published. Also the live mock publisher behind
//! `slipmap sim --publish`.

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;

use anyhow::Context;
use slipmap_node::anymsg::AnyMsg;
use slipmap_node::dds::DdsConfig;
use slipmap_node::play::{publish_stream, Looped, PlayOptions, PlayReport};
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
    /// Play the bag again and again (until stopped), each pass with its stamps (headers,
    /// transforms, /clock) shifted by the bag's span plus 0.1 s so that time keeps increasing.
    #[arg(long = "loop")]
    pub looped: bool,
    /// Play the bag this many times in a row (stamps shifted as with --loop); 0 = forever.
    #[arg(long, value_name = "N")]
    pub loops: Option<u64>,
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

/// Topics of the simulator's ground truth: they stay in the bag (as with `sim --publish`).
pub const TRUTH_PREFIX: &str = "/sim/truth/";

/// What the bag passes skipped, shared by every pass of a looped playback.
#[derive(Default)]
struct Skipped {
    per_topic: std::collections::BTreeMap<String, u64>,
    read_error: Option<String>,
}

/// One pass over the bag: its publishable messages as `(topic, log time, message)`; ground
/// truth, messages of other types and undecodable ones are counted in `skipped`, a read error
/// ends the pass.
fn bag_pass(
    reader: &slipmap_bag::BagReader,
    skipped: Rc<RefCell<Skipped>>,
) -> anyhow::Result<impl Iterator<Item = (String, i64, AnyMsg)>> {
    let messages = reader
        .messages(None)
        .with_context(|| format!("reading bag {}", reader.path().display()))?;
    let on_error = skipped.clone();
    let stream = messages.map_while(move |r| match r {
        Ok(m) => Some(m),
        Err(e) => {
            on_error.borrow_mut().read_error = Some(e.to_string());
            None
        }
    });
    Ok(stream.filter_map(move |m| {
        if m.topic.starts_with(TRUTH_PREFIX) {
            *skipped
                .borrow_mut()
                .per_topic
                .entry(format!("{} (ground truth)", m.topic))
                .or_insert(0) += 1;
            return None;
        }
        if !AnyMsg::supports(&m.type_name) {
            *skipped
                .borrow_mut()
                .per_topic
                .entry(format!("{} ({})", m.topic, m.type_name))
                .or_insert(0) += 1;
            return None;
        }
        match AnyMsg::from_cdr(&m.type_name, &m.data) {
            Ok(a) => Some((m.topic.to_string(), i64::try_from(m.log_time_ns).ok()?, a)),
            Err(e) => {
                tracing::warn!(topic = %m.topic, "undecodable message skipped: {e}");
                *skipped
                    .borrow_mut()
                    .per_topic
                    .entry(format!("{} (undecodable)", m.topic))
                    .or_insert(0) += 1;
                None
            }
        }
    }))
}

/// Runs `slipmap play`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let dds = DdsConfig::from_env()?;
    let reader = slipmap_bag::BagReader::open(&args.bag)
        .with_context(|| format!("opening bag {}", args.bag.display()))?;
    let passes = match (args.loops, args.looped) {
        (Some(0), _) | (None, true) => None,
        (Some(n), _) => Some(n),
        (None, false) => Some(1),
    };
    let skipped = Rc::new(RefCell::new(Skipped::default()));
    // The first pass is opened here so that a bag that cannot be read fails at once.
    let mut first = Some(bag_pass(&reader, skipped.clone())?);
    let open_skipped = skipped.clone();
    let mut stream = Looped::new(
        move |pass: u64| {
            if pass == 0 {
                return first
                    .take()
                    .map(|s| Box::new(s) as Box<dyn Iterator<Item = _>>);
            }
            if open_skipped.borrow().read_error.is_some() {
                return None; // do not loop over a bag that ends in a read error
            }
            eprintln!("play: pass {}", pass + 1);
            match bag_pass(&reader, open_skipped.clone()) {
                Ok(s) => Some(Box::new(s) as Box<dyn Iterator<Item = _>>),
                Err(e) => {
                    open_skipped.borrow_mut().read_error = Some(format!("{e:#}"));
                    None
                }
            }
        },
        passes,
    );
    let opts = PlayOptions {
        rate: args.rate,
        publish_clock: !args.no_clock,
        wait_for_subscribers_s: args.wait_s,
        ..PlayOptions::default()
    };
    let report = publish_stream(&mut stream, &dds, &opts)?;
    print_report("play", &report);
    let skipped = skipped.borrow();
    for (topic, n) in &skipped.per_topic {
        eprintln!("not published: {topic}: {n} messages");
    }
    if let Some(e) = &skipped.read_error {
        anyhow::bail!("bag read stopped early: {e}");
    }
    Ok(())
}
