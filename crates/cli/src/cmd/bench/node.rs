//! `slipmap bench node`: resident memory over time while the node's costmap writer publishes at
//! rate with no subscriber, against the named anchor, a plain ros2-client transient-local writer
//! (RustDDS keeps every sample of such a writer while no reader is matched). With `--live BAG`:
//! a soak of `slipmap play BAG --loop` -> `slipmap node` (child processes) -> a subscriber here,
//! measuring discovery, dropped costmaps, end-to-end latency, node RSS and CPU per frame
//! against the targets of issue 7.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use slipmap_bag::BagReader;
use slipmap_msgs::diagnostic_msgs::DiagnosticArray;
use slipmap_msgs::nav_msgs::OccupancyGrid;
use slipmap_msgs::sensor_msgs::Image;
use slipmap_msgs::RosMessage;
use slipmap_node::anymsg::AnyMsg;
use slipmap_node::bench::{
    costmap_memory_run, count_costmaps, rss_slope_kb_per_s, BenchWriter, RssSample,
};
use slipmap_node::dds::{
    message_type_name, qos_latched, qos_reliable, ros_name, start_node, DdsConfig,
};
use slipmap_node::play::loop_shift_ns;
use slipmap_node::ros2_client::qos::History;
use slipmap_node::ros2_client::NodeOptions;
use slipmap_node::rss::{clock_ticks_per_s, process_cpu_ticks, process_rss_kb};

use crate::cmd::play::TRUTH_PREFIX;

/// Left image topic of the bags `slipmap sim` writes (one costmap is expected per frame).
const LEFT_IMAGE_TOPIC: &str = "/stereo/left/image_rect";

/// Command-line arguments of `slipmap bench node`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Duration of the bounded-writer run (s).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Duration of the anchor run (s; 0 skips it).
    #[arg(long, default_value_t = 10.0)]
    anchor_seconds: f64,
    /// Costmap publish rate (Hz, default 10); with --live: playback speed (x real time, default 1).
    #[arg(long)]
    rate: Option<f64>,
    /// Costmap side (cells); 50 = the default 20 m window at 0.4 m.
    #[arg(long, default_value_t = 200)]
    side: u32,
    /// RSS sampling period (s); with --live: period of the printed rows.
    #[arg(long, default_value_t = 1.0)]
    every: f64,
    /// Live soak over DDS: play this bag in a loop into a `slipmap node` for --seconds.
    #[arg(long, value_name = "BAG")]
    live: Option<PathBuf>,
    /// With --live: ROS domain id of the run (default ROS_DOMAIN_ID, else 77).
    #[arg(long)]
    domain: Option<u16>,
    /// With --live: extra node parameter `name:=value` (repeatable).
    #[arg(short = 'p', long = "param", value_name = "NAME:=VALUE")]
    params: Vec<String>,
    /// Also run the resource-limited writer without the subscriber gate.
    #[arg(long)]
    limits_only: bool,
    /// With --live: busy threads (CPU hogs) run by the bench during the middle third of the run,
    /// to measure the node under load (0: none).
    #[arg(long, default_value_t = 0)]
    hog: usize,
}

fn run_one(dds: &DdsConfig, a: &Args, which: BenchWriter, seconds: f64) -> anyhow::Result<f64> {
    println!(
        "# {which:?}: {}x{} costmap at {} Hz for {seconds} s, no subscriber",
        a.side,
        a.side,
        a.rate.unwrap_or(10.0)
    );
    println!("t_s\trss_mb\tpublished");
    let samples = costmap_memory_run(
        dds,
        which,
        seconds,
        a.rate.unwrap_or(10.0),
        a.side,
        a.every,
        |s| {
            println!(
                "{:.1}\t{:.1}\t{}",
                s.t_s,
                s.rss_kb as f64 / 1024.0,
                s.published
            );
        },
    )?;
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
    if let Some(bag) = &args.live {
        return run_live(bag, &args);
    }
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

/// Live mode: `slipmap play BAG --loop` and `slipmap node` as child processes on one ROS domain
/// (loopback only), a subscriber here; prints RSS, CPU per frame and latency over time, then
/// discovery, costmaps received vs expected and the targets.
fn run_live(bag: &Path, a: &Args) -> anyhow::Result<()> {
    let seconds = a.seconds;
    let rate = a.rate.unwrap_or(1.0);
    anyhow::ensure!(
        seconds > 0.0 && rate > 0.0 && a.every > 0.0,
        "--seconds, --rate and --every must be > 0"
    );
    let domain = match a.domain {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v.trim().parse().context("ROS_DOMAIN_ID")?,
            _ => 77,
        },
    };
    // The bag's frames (left image stamps) and the loop period, as `slipmap play` computes it.
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let (mut first, mut last) = (i64::MAX, i64::MIN);
    let mut frames: Vec<i64> = Vec::new();
    let mut image = (0u32, 0u32, String::new());
    for m in reader.messages(None)? {
        let m = m?;
        if m.topic.starts_with(TRUTH_PREFIX) || !AnyMsg::supports(&m.type_name) {
            continue;
        }
        let t = i64::try_from(m.log_time_ns)?;
        first = first.min(t);
        last = last.max(t);
        if &*m.topic == LEFT_IMAGE_TOPIC {
            let img: Image = m.decode()?;
            frames.push(img.header.stamp.to_nanos());
            image = (img.width, img.height, img.encoding.clone());
        }
    }
    anyhow::ensure!(
        !frames.is_empty(),
        "{} has no {LEFT_IMAGE_TOPIC}",
        bag.display()
    );
    frames.sort_unstable();
    let period_ns = loop_shift_ns(first, last, 1);
    let load_start = load_average();
    println!(
        "# live: {} ({} frames of {}x{} {} per pass, pass {:.1} s) looped at {rate}x real time for \
         {seconds} s, ROS domain {domain}, loopback; load average {load_start}",
        bag.display(),
        frames.len(),
        image.0,
        image.1,
        image.2,
        period_ns as f64 * 1e-9
    );

    let work = std::env::temp_dir().join(format!("slipmap-bench-node-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    let exe = std::env::current_exe()?;
    let spawn = |args: &[String], log: &str| -> anyhow::Result<Child> {
        let file = std::fs::File::create(work.join(log))?;
        Ok(Command::new(&exe)
            .args(args)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_LOCALHOST_ONLY", "1")
            .env("NO_COLOR", "1")
            .env(
                "RUST_LOG",
                "warn,slipmap_node=info,rustdds=error,ros2_client=error",
            )
            .stdout(Stdio::null())
            .stderr(Stdio::from(file))
            .spawn()?)
    };
    let mut node_args: Vec<String> = ["node", "--ros-args", "-p"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    node_args.push(format!("data_dir:={}", work.join("data").display()));
    node_args.extend(["-p".to_string(), "diagnostics_period_s:=1.0".to_string()]);
    for p in &a.params {
        node_args.extend(["-p".to_string(), p.clone()]);
    }
    let mut node = Reaped(spawn(&node_args, "node.log")?);
    let node_pid = node.0.id();

    let dds = DdsConfig {
        domain_id: domain,
        localhost_only: true,
    };
    let ctx = dds.context()?;
    let mut me = start_node(
        &ctx,
        "/",
        "slipmap_bench_live",
        NodeOptions::new().enable_rosout(false),
    )?;
    let cm_t = me
        .create_topic(
            &ros_name("/slipmap/costmap")?,
            message_type_name(OccupancyGrid::TYPE_NAME)?,
            &qos_latched(),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let diag_t = me
        .create_topic(
            &ros_name("/diagnostics")?,
            message_type_name(DiagnosticArray::TYPE_NAME)?,
            &qos_reliable(10),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let costmaps = me
        .create_subscription::<OccupancyGrid>(
            &cm_t,
            Some(qos_latched().history(History::KeepLast { depth: 500 })),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let diags = me
        .create_subscription::<DiagnosticArray>(&diag_t, Some(qos_reliable(10)))
        .map_err(|e| anyhow::anyhow!("{e}"))?;

    let play_args: Vec<String> = vec![
        "play".into(),
        bag.display().to_string(),
        "--loop".into(),
        "--rate".into(),
        rate.to_string(),
        "--wait-s".into(),
        "20".into(),
    ];
    let play = Reaped(spawn(&play_args, "play.log")?);
    let t0 = Instant::now();
    let ticks_per_s = clock_ticks_per_s() as f64;
    println!("t_s\tnode_rss_mb\tcostmaps_rx\tnode_frames\tcpu_ms_per_frame\tlat_median_ms\tlat_p99_ms\tlat_max_ms");
    let mut stamps: Vec<i64> = Vec::new();
    let mut first_costmap_s: Option<f64> = None;
    let mut diag: BTreeMap<String, String> = BTreeMap::new();
    let mut rss: Vec<RssSample> = Vec::new();
    let mut p99_worst = 0.0f64;
    let mut medians: Vec<f64> = Vec::new();
    let mut next_row = 0.0f64;
    let mut prev_cpu: Option<(u64, u64)> = None; // (ticks, frames)
                                                 // --hog: busy threads from a third to two thirds of the run; the node's latency figures (over
                                                 // its last 500 costmaps) as they stand at the end of each phase: before, under load, after
    let hog_window_s = (seconds / 3.0, 2.0 * seconds / 3.0);
    let mut hog: Option<Hog> = None;
    let mut phase_latency: [Option<(f64, f64)>; 3] = [None; 3]; // (median, p99) ms
    let mut warm_cpu: Option<(u64, u64)> = None;
    let get = |d: &BTreeMap<String, String>, k: &str| d.get(k).and_then(|v| v.parse::<f64>().ok());
    loop {
        let t_s = t0.elapsed().as_secs_f64();
        while let Ok(Some((g, _))) = costmaps.take() {
            stamps.push(g.header.stamp.to_nanos());
            first_costmap_s.get_or_insert(t0.elapsed().as_secs_f64());
        }
        while let Ok(Some((d, _))) = diags.take() {
            for kv in d.status.iter().flat_map(|s| s.values.iter()) {
                diag.insert(kv.key.clone(), kv.value.clone());
            }
            if let Some(p) = get(&diag, "costmap_latency_p99_ms") {
                p99_worst = p99_worst.max(p);
            }
            if let Some(m) = get(&diag, "costmap_latency_median_ms").filter(|m| *m > 0.0) {
                medians.push(m);
            }
        }
        if a.hog > 0 {
            let phase = usize::from(t_s >= hog_window_s.0) + usize::from(t_s >= hog_window_s.1);
            if phase == 1 && hog.is_none() {
                println!("# {t_s:.1} s: {} busy threads start", a.hog);
                hog = Some(Hog::start(a.hog));
            }
            if phase == 2 {
                if let Some(h) = hog.take() {
                    h.stop();
                    println!("# {t_s:.1} s: busy threads stop");
                }
            }
            if let (Some(m), Some(p)) = (
                get(&diag, "costmap_latency_median_ms"),
                get(&diag, "costmap_latency_p99_ms"),
            ) {
                phase_latency[phase] = Some((m, p));
            }
        }
        if t_s >= next_row || t_s >= seconds {
            next_row += a.every;
            let rss_kb = process_rss_kb(node_pid).unwrap_or(0);
            let ticks = process_cpu_ticks(node_pid).unwrap_or(0);
            let frames_done = get(&diag, "frames").unwrap_or(0.0) as u64;
            let cpu = match prev_cpu {
                Some((t, f)) if frames_done > f => {
                    format!(
                        "{:.1}",
                        (ticks - t) as f64 * 1e3 / ticks_per_s / (frames_done - f) as f64
                    )
                }
                _ => "-".into(),
            };
            if frames_done > 0 {
                prev_cpu = Some((ticks, frames_done));
                warm_cpu.get_or_insert((ticks, frames_done));
            }
            println!(
                "{t_s:.1}\t{:.1}\t{}\t{frames_done}\t{cpu}\t{}\t{}\t{}",
                rss_kb as f64 / 1024.0,
                stamps.len(),
                diag.get("costmap_latency_median_ms")
                    .map_or("-", String::as_str),
                diag.get("costmap_latency_p99_ms")
                    .map_or("-", String::as_str),
                diag.get("costmap_latency_max_ms")
                    .map_or("-", String::as_str),
            );
            rss.push(RssSample {
                t_s,
                rss_kb,
                published: stamps.len() as u64,
            });
        }
        if t_s >= seconds {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let end_ticks = process_cpu_ticks(node_pid).unwrap_or(0);
    let end_frames = get(&diag, "frames").unwrap_or(0.0) as u64;
    drop(play); // SIGKILL the player first: the node's shutdown is measured on its own.
    let t_stop = Instant::now();
    let term = Command::new("kill")
        .args(["-TERM", &node_pid.to_string()])
        .status();
    let mut exit = None;
    while t_stop.elapsed() < Duration::from_secs(20) {
        if let Ok(Some(st)) = node.0.try_wait() {
            exit = Some(st);
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let stop_s = t_stop.elapsed().as_secs_f64();

    let count = count_costmaps(&frames, period_ns, &stamps);
    let node_costmaps = get(&diag, "costmaps").unwrap_or(0.0) as u64;
    let skip = (seconds * 0.2).min(30.0);
    let slope = rss_slope_kb_per_s(&rss, skip);
    let after_warmup = rss.iter().find(|s| s.t_s >= skip).map_or(0, |s| s.rss_kb);
    let rss_last = rss.last().map_or(0, |s| s.rss_kb);
    let rss_max = rss.iter().map(|s| s.rss_kb).max().unwrap_or(0);
    let cpu_per_frame_ms = match warm_cpu {
        Some((t, f)) if end_frames > f => {
            (end_ticks - t) as f64 * 1e3 / ticks_per_s / (end_frames - f) as f64
        }
        _ => f64::NAN,
    };
    let lat_median = get(&diag, "costmap_latency_median_ms").unwrap_or(f64::NAN);
    let first_node_s = get(&diag, "first_costmap_after_first_image_s");
    medians.sort_by(f64::total_cmp);
    println!(
        "# load average at start {load_start}, at end {}",
        load_average()
    );
    println!(
        "# discovery: first costmap {:.3} s after the first image (node), {} s after the player started (here, incl. discovery and its wait for subscribers); target <= 2 s: {}",
        first_node_s.unwrap_or(f64::NAN),
        first_costmap_s.map_or("-".to_string(), |s| format!("{s:.3}")),
        verdict(first_node_s.is_some_and(|s| s <= 2.0))
    );
    println!(
        "# costmaps: {} received, {} expected (every frame between the first and last received), {} missing; node published {node_costmaps}; no dropped costmap: {}",
        count.received,
        count.expected,
        count.missing,
        verdict(count.missing == 0 && count.received > 0)
    );
    println!(
        "# latency (stereo pair arrival -> costmap publish, node, last 500 costmaps): median {lat_median:.2} ms, p99 {:.2} ms, max {:.2} ms; worst p99 over the run {p99_worst:.2} ms; median of the per-second medians {:.2} ms; target median <= 100 ms: {} ({:.2}x of the target)",
        get(&diag, "costmap_latency_p99_ms").unwrap_or(f64::NAN),
        get(&diag, "costmap_latency_max_ms").unwrap_or(f64::NAN),
        medians.get(medians.len() / 2).copied().unwrap_or(f64::NAN),
        verdict(lat_median <= 100.0),
        lat_median / 100.0
    );
    if a.hog > 0 {
        let f = |p: Option<(f64, f64)>| {
            p.map_or("-".to_string(), |(m, q)| {
                format!("median {m:.2} ms, p99 {q:.2} ms")
            })
        };
        println!(
            "# under load: {} busy threads from {:.0} to {:.0} s; node latency over its last 500 costmaps at the end of each phase: before {}; under load {}; after {}",
            a.hog,
            hog_window_s.0,
            hog_window_s.1,
            f(phase_latency[0]),
            f(phase_latency[1]),
            f(phase_latency[2])
        );
    }
    println!(
        "# node RSS: {:.1} MB after {skip:.0} s warm-up, {:.1} MB at the end, max {:.1} MB, slope {slope:.2} kB/s ({:.1} MB/h)",
        after_warmup as f64 / 1024.0,
        rss_last as f64 / 1024.0,
        rss_max as f64 / 1024.0,
        slope * 3600.0 / 1024.0
    );
    println!(
        "# node CPU: {cpu_per_frame_ms:.1} ms per frame over {} frames ({:.0}% of one core)",
        end_frames.saturating_sub(warm_cpu.map_or(0, |w| w.1)),
        (end_ticks as f64 / ticks_per_s) / t0.elapsed().as_secs_f64() * 100.0
    );
    println!(
        "# node shutdown on SIGTERM ({}): {} after {stop_s:.2} s; logs in {}",
        term.map_or_else(|e| e.to_string(), |s| s.to_string()),
        exit.map_or("still running".to_string(), |s| s.to_string()),
        work.display()
    );
    Ok(())
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "yes"
    } else {
        "NO"
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// CPU hogs: threads that spin until stopped.
struct Hog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hog {
    /// Starts `n` spinning threads.
    fn start(n: usize) -> Self {
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let threads = (0..n)
            .map(|i| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = i as u64 + 1;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(
                                x.wrapping_mul(6364136223846793005).wrapping_add(1),
                            );
                        }
                    }
                })
            })
            .collect();
        Hog { stop, threads }
    }

    /// Stops the threads and waits for them.
    fn stop(self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

/// A child process killed (SIGKILL) and reaped when dropped.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
