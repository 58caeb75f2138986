//! Faults injected into a live stream (ROS domain 76). A simulated drive on the tiny world (there
//! and back, so cells are crossed again after the faults) is published to `slipmap node` over
//! loopback DDS by two successive `slipmap play` processes (a publisher restart). In an 8 s window
//! the stream carries malformed images (step too short, data cut in half, zero width, a
//! 1,000,000 x 1,000,000 claim, an unknown encoding), camera infos with fx = 0 or NaN, IMU
//! readings with NaN or zero quaternions, odometry with NaN poses and twists, a lone IMU message
//! stamped 1 h ahead, a lone VO message stamped 20 s back, and a 10x burst of every message; later
//! the right camera is silent for 5 s. The node must stay up, publish costmaps through and after
//! the faults, count each fault under its reason on /diagnostics, never take a lone stamp for a
//! clock jump (no map reset), keep training, and know cells after the window. The same faulty bag
//! replayed offline counts the same faults in report.json.
// Test support code may unwrap: a failure is the test's failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use slipmap_bag::{BagReader, BagWriter, RawMessage};
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::diagnostic_msgs::DiagnosticArray;
use slipmap_msgs::nav_msgs::{OccupancyGrid, Odometry};
use slipmap_msgs::sensor_msgs::{CameraInfo, Image, Imu};
use slipmap_node::dds::{qos_latched, qos_reliable};
use slipmap_node::ros2_client;

const DOMAIN: u16 = 76;
const S: u64 = 1_000_000_000;
/// The fault window, seconds after the first message.
const WINDOW_S: (u64, u64) = (24, 32);
/// The right camera is silent from..to, seconds after the first message.
const SILENT_S: (u64, u64) = (36, 41);
/// The first publisher stops (and a new one starts) here, seconds after the first message.
const RESTART_S: u64 = 44;

/// The tiny world driven there and back (`loop_path`), written next to the test's files with
/// absolute texture paths.
fn looping_world(dir: &Path) -> std::path::PathBuf {
    let root = common::workspace_root();
    let text = std::fs::read_to_string(root.join("config/worlds/tiny.yaml")).unwrap();
    let shared = root.join("../shared").canonicalize().unwrap();
    let text = text
        .replace("../../../shared", &shared.display().to_string())
        .replace("loop_path: false", "loop_path: true");
    assert!(text.contains("loop_path: true"));
    let path = dir.join("tiny_loop.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Faults written into the bag, by the drop reason they must be counted under: all of them, and
/// those outside the 10x burst (which a node falling behind may lose in part, by its QoS depth).
#[derive(Debug, Default)]
struct Injected {
    all: BTreeMap<&'static str, u64>,
    outside_burst: BTreeMap<&'static str, u64>,
}

impl Injected {
    fn add(&mut self, reason: &'static str, in_burst: bool) {
        *self.all.entry(reason).or_default() += 1;
        if !in_burst {
            *self.outside_burst.entry(reason).or_default() += 1;
        }
    }
    fn get(&self, reason: &str) -> u64 {
        self.all.get(reason).copied().unwrap_or(0)
    }
    fn outside_burst(&self, reason: &str) -> u64 {
        self.outside_burst.get(reason).copied().unwrap_or(0)
    }
}

fn stamp_shifted(t: &Time, ds: i64) -> Time {
    Time::from_nanos(t.to_nanos() + ds * S as i64)
}

/// The bag's messages with faults: returns the two publisher runs (before / after
/// `RESTART_S`) as written bags and one bag of everything, and what was injected.
fn write_faulty_bags(
    messages: &[RawMessage],
    dir: &Path,
) -> (
    std::path::PathBuf,
    std::path::PathBuf,
    std::path::PathBuf,
    Injected,
) {
    let t0 = messages.iter().map(|m| m.log_time_ns).min().unwrap();
    let paths = ["run_a.mcap", "run_b.mcap", "all.mcap"].map(|n| dir.join(n));
    let mut writers: Vec<BagWriter> = paths
        .iter()
        .map(|p| common::bag_writer_for(p, messages))
        .collect();
    let mut inj = Injected::default();
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    let (mut lone_future, mut lone_past, mut burst_done) = (false, false, false);
    for m in messages {
        let rel = m.log_time_ns - t0;
        let in_window = (WINDOW_S.0 * S..WINDOW_S.1 * S).contains(&rel);
        let topic: &str = &m.topic;
        if topic == "/stereo/right/image_rect" && (SILENT_S.0 * S..SILENT_S.1 * S).contains(&rel) {
            continue;
        }
        let k = per_topic.entry(topic.to_string()).or_default();
        *k += 1;
        let k = *k;
        let mut data = m.data.clone();
        let mut repeat = 1;
        let mut reason: Option<&'static str> = None;
        if in_window {
            match topic {
                "/stereo/left/image_rect" => {
                    let mut img: Image = m.decode().unwrap();
                    match k % 8 {
                        0 => {
                            img.encoding = "yuv422_nonsense".into();
                            reason = Some("bad_encoding");
                        }
                        1 => {
                            img.step -= 1;
                            reason = Some("bad_image_size");
                        }
                        2 => {
                            img.data.truncate(img.data.len() / 2);
                            reason = Some("bad_image_size");
                        }
                        3 => {
                            img.width = 0;
                            reason = Some("bad_image_size");
                        }
                        4 => {
                            img.width = 1_000_000;
                            img.height = 1_000_000;
                            img.step = 3_000_000;
                            reason = Some("bad_image_size");
                        }
                        _ => {}
                    }
                    data = slipmap_msgs::encode_cdr(&img).unwrap();
                }
                "/stereo/left/camera_info" | "/stereo/right/camera_info" => {
                    let mut ci: CameraInfo = m.decode().unwrap();
                    match k % 4 {
                        0 => {
                            ci.k[0] = 0.0;
                            reason = Some("bad_camera_info");
                        }
                        1 => {
                            ci.k[4] = f64::NAN;
                            reason = Some("non_finite");
                        }
                        _ => {}
                    }
                    data = slipmap_msgs::encode_cdr(&ci).unwrap();
                }
                "/imu/data" => {
                    let mut imu: Imu = m.decode().unwrap();
                    if !lone_future && rel >= (WINDOW_S.0 + 2) * S {
                        lone_future = true;
                        imu.header.stamp = stamp_shifted(&imu.header.stamp, 3600);
                    } else {
                        match k % 10 {
                            0 => {
                                imu.orientation.x = f64::NAN;
                                reason = Some("non_finite");
                            }
                            1 => {
                                imu.orientation.x = 0.0;
                                imu.orientation.y = 0.0;
                                imu.orientation.z = 0.0;
                                imu.orientation.w = 0.0;
                                reason = Some("non_finite");
                            }
                            _ => {}
                        }
                    }
                    data = slipmap_msgs::encode_cdr(&imu).unwrap();
                }
                "/vo/odom" | "/odom/wheel" => {
                    let mut od: Odometry = m.decode().unwrap();
                    if topic == "/vo/odom" && !lone_past && rel >= (WINDOW_S.0 + 4) * S {
                        lone_past = true;
                        od.header.stamp = stamp_shifted(&od.header.stamp, -20);
                    } else if k.is_multiple_of(10) {
                        od.pose.pose.position.y = f64::NAN;
                        reason = Some("non_finite");
                    } else if k % 10 == 5 {
                        od.twist.twist.linear.x = f64::INFINITY;
                        reason = Some("non_finite");
                    }
                    data = slipmap_msgs::encode_cdr(&od).unwrap();
                }
                _ => {}
            }
            // A 10x burst of every message during one second of the window (same stamps).
            if (WINDOW_S.0 + 6) * S <= rel && rel < (WINDOW_S.0 + 7) * S {
                repeat = 10;
                burst_done = true;
            }
        }
        let run = usize::from(rel >= RESTART_S * S);
        for _ in 0..repeat {
            if let Some(r) = reason {
                inj.add(r, repeat > 1);
            }
            writers[run].write_raw(topic, m.log_time_ns, &data).unwrap();
            writers[2].write_raw(topic, m.log_time_ns, &data).unwrap();
        }
    }
    assert!(lone_future && lone_past && burst_done, "all faults placed");
    for w in writers {
        w.finish().unwrap();
    }
    let [a, b, all] = paths;
    (a, b, all, inj)
}

/// Known cells (0..=100) of a costmap.
fn known(g: &OccupancyGrid) -> usize {
    g.data.iter().filter(|v| (0..=100).contains(*v)).count()
}

#[test]
fn a_faulty_live_stream_is_counted_and_survived() {
    if common::shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let world = looping_world(tmp.path());
    let clean = tmp.path().join("clean.mcap");
    common::simulate(
        &world.display().to_string(),
        "56",
        &["--compression", "none"],
        &clean,
    );
    let messages: Vec<RawMessage> = BagReader::open(&clean)
        .and_then(|r| r.messages(None)?.collect())
        .unwrap();
    let t0 = messages.iter().map(|m| m.log_time_ns).min().unwrap();
    let (run_a, run_b, all, inj) = write_faulty_bags(&messages, tmp.path());
    eprintln!("injected: {:?}", inj.all);

    // Offline: the same faults counted by the replay of the whole faulty bag.
    let out = tmp.path().join("replay");
    let mut c = std::process::Command::new(common::slipmap_bin());
    c.arg("replay")
        .arg(&all)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--no-timing"]);
    common::output_ok(&mut c, "replay of the faulty bag");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let replay_drops = &report["drops"];
    eprintln!("replay drops: {replay_drops}");
    let replay_drop = |r: &str| replay_drops[r].as_u64().unwrap_or(0);
    for reason in [
        "bad_encoding",
        "bad_image_size",
        "bad_camera_info",
        "non_finite",
    ] {
        assert_eq!(replay_drop(reason), inj.get(reason), "replay: {reason}");
    }
    assert_eq!(
        replay_drop("clock_jump_backwards"),
        0,
        "replay reset its map"
    );
    // the IMU message an hour ahead: refused successors, then dropped itself
    assert_eq!(replay_drop("stamp_outlier"), 1, "replay: stamp_outlier");

    // Live: node, then two publishers one after the other.
    let data_dir = format!("data_dir:={}", tmp.path().join("data").display());
    let log = tmp.path().join("node.log");
    let mut node = common::spawn_slipmap_logged(
        DOMAIN,
        "warn,rustdds=off,ros2_client=off",
        &[
            "node",
            "--ros-args",
            "-p",
            &data_dir,
            "-p",
            "diagnostics_period_s:=0.5",
            "-p",
            "min_train_samples:=6",
            "-p",
            "retrain_every_samples:=5",
        ],
        &log,
    );
    let mut me = common::test_node(DOMAIN, "live_faults_test");
    let costmaps = me.subscribe::<OccupancyGrid>(
        "/slipmap/costmap",
        qos_latched().history(ros2_client::qos::History::KeepLast { depth: 400 }),
    );
    let diags = me.subscribe::<DiagnosticArray>("/diagnostics", qos_reliable(10));

    let mut grids: Vec<OccupancyGrid> = Vec::new();
    let mut diag: BTreeMap<String, String> = BTreeMap::new();
    let drain = |grids: &mut Vec<OccupancyGrid>, diag: &mut BTreeMap<String, String>| {
        while let Ok(Some((g, _))) = costmaps.take() {
            grids.push(g);
        }
        while let Ok(Some((d, _))) = diags.take() {
            for kv in d.status.iter().flat_map(|s| s.values.iter()) {
                diag.insert(kv.key.clone(), kv.value.clone());
            }
        }
    };
    for (i, bag) in [&run_a, &run_b].into_iter().enumerate() {
        let wait = if i == 0 { "10" } else { "3" };
        let mut play = common::spawn_slipmap(
            DOMAIN,
            "error,rustdds=off,ros2_client=off",
            &["play", &bag.display().to_string(), "--wait-s", wait],
        );
        let start = Instant::now();
        while play.0.try_wait().unwrap().is_none() {
            assert!(start.elapsed() < Duration::from_secs(90), "play {i} hangs");
            assert!(node.0.try_wait().unwrap().is_none(), "the node exited");
            drain(&mut grids, &mut diag);
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(play.0.wait().unwrap().success(), "play {i} failed");
    }
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_millis(2500) {
        drain(&mut grids, &mut diag);
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(node.0.try_wait().unwrap().is_none(), "the node exited");
    common::sigterm(&node);
    let st = common::wait_timeout(&mut node, Duration::from_secs(20));
    let node_log = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        st.is_some_and(|s| s.success()),
        "node exit on SIGTERM: {st:?}\n{node_log}"
    );

    let drop = |r: &str| -> u64 {
        diag.get(&format!("dropped {r}"))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    let rel_s = |g: &OccupancyGrid| (g.header.stamp.to_nanos() - t0 as i64) as f64 / 1e9;
    let during = grids
        .iter()
        .filter(|g| (WINDOW_S.0 as f64..WINDOW_S.1 as f64).contains(&rel_s(g)))
        .count();
    let after: Vec<&OccupancyGrid> = grids
        .iter()
        .filter(|g| rel_s(g) > (SILENT_S.1 + 1) as f64 && rel_s(g) < 3600.0)
        .collect();
    let known_after = after.iter().map(|g| known(g)).max().unwrap_or(0);
    eprintln!(
        "{} costmaps, {during} in the fault window, {} after the silent camera (most known \
         cells {known_after}); diagnostics: {diag:?}",
        grids.len(),
        after.len()
    );
    for reason in [
        "bad_encoding",
        "bad_image_size",
        "bad_camera_info",
        "non_finite",
    ] {
        // exact in the replay above; live, a node behind the stream may lose burst messages
        let (n, want, outside) = (drop(reason), inj.get(reason), inj.outside_burst(reason));
        assert!(
            n >= outside / 2 && n >= 1 && n <= want,
            "node: {n} {reason} drops counted, {want} injected ({outside} outside the burst)"
        );
    }
    assert_eq!(
        drop("clock_jump_backwards"),
        0,
        "a lone stamp reset the map"
    );
    assert_eq!(drop("stamp_outlier"), 1, "the IMU message an hour ahead");
    let lone: u64 = diag
        .get("lone_stamp_jumps")
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert_eq!(
        lone, 2,
        "lone stamps (1 h ahead, 20 s back) the node's clock ignored"
    );
    assert!(during >= 20, "{during} costmaps in the 8 s fault window");
    assert!(
        after.len() >= 20,
        "{} costmaps after the faults",
        after.len()
    );
    assert!(
        known_after >= 20,
        "at most {known_after} known cells after the faults"
    );
    let model: u64 = diag
        .get("model_version")
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert!(model >= 2, "model version {model}: training stopped");
}
