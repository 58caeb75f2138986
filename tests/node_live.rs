//! Mock publisher (`slipmap play BAG --loops 2` of a simulated tiny-world bag) -> `slipmap node`
//! -> subscribers and service clients in this test, over real DDS on loopback (ROS domain 71,
//! ROS_LOCALHOST_ONLY=1). The node learns during the first pass; on the second pass the
//! predicted slip of its costmap on each cell, taken before the rover enters the cell, is
//! compared with the simulator's truth for that cell (/sim/truth/samples of the bag).
// Test support code may unwrap: a failure is the test's failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::Proc;

use std::time::{Duration, Instant};

use slipmap_msgs::diagnostic_msgs::DiagnosticArray;
use slipmap_msgs::nav_msgs::OccupancyGrid;
use slipmap_msgs::slipmap_msgs::SlipSample;
use slipmap_msgs::std_srvs::{
    SetBool_Request, SetBool_Response, Trigger_Request, Trigger_Response,
};
use slipmap_node::anymsg::AnyMsg;
use slipmap_node::dds::{qos_latched, qos_reliable};
use slipmap_node::play::loop_shift_ns;
use slipmap_node::ros2_client::{self, Name, ServiceMapping, ServiceTypeName};

const DOMAIN: u16 = 71;

fn slipmap(args: &[&str]) -> Proc {
    common::spawn_slipmap(DOMAIN, "warn,rustdds=off,ros2_client=off", args)
}

fn call<Req, Resp>(
    client: &ros2_client::Client<Req, Resp>,
    req: Req,
    timeout: Duration,
) -> Option<Resp>
where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
{
    let deadline = Instant::now() + timeout;
    // Retry sends until the server is discovered and answers (wait_for_service can hang).
    while Instant::now() < deadline {
        let Ok(id) = client.send_request(req.clone()) else {
            std::thread::sleep(Duration::from_millis(50));
            continue;
        };
        let resend = Instant::now() + Duration::from_millis(700);
        while Instant::now() < resend {
            if let Ok(Some((rid, resp))) = client.receive_response() {
                if rid == id {
                    return Some(resp);
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    None
}

/// Largest mean absolute error (slip points) allowed between the costmap's predicted slip on a
/// cell (before the rover enters it, second pass) and the simulator's true slip on that cell.
/// Measured 1.91-2.43 over 11 runs (load average 6-10.5 on 2 cores); predicting 0 everywhere
/// scores 16.8 on the same cells, predicting the truth's mean 19.9.
const MAX_SLIP_MAE_PCT: f64 = 5.0;
/// Least cells with both a prediction before traversal and a truth sample (measured 21 of 23 in
/// 11 of 12 runs; the other lost its map to a false clock-jump reset under load 10.6, which the
/// node's input clock now prevents).
const MIN_MATCHED_CELLS: usize = 15;

/// The truth and playback facts the comparison needs, from the bag.
struct BagTruth {
    /// True per-cell traversal summaries (`/sim/truth/samples`, first pass stamps).
    cells: Vec<SlipSample>,
    /// Stamp shift of the second pass (ns), as `slipmap play --loops` applies it.
    pass2_shift_ns: i64,
    /// First stamp of the second pass (ns).
    pass2_start_ns: i64,
}

fn bag_truth(bag: &std::path::Path) -> BagTruth {
    let reader = slipmap_bag::BagReader::open(bag).unwrap();
    let cells: Vec<SlipSample> = reader
        .read_topic::<SlipSample>("/sim/truth/samples")
        .unwrap()
        .into_iter()
        .map(|(_, s)| s)
        .collect();
    let (mut first, mut last) = (i64::MAX, i64::MIN);
    for m in reader.messages(None).unwrap() {
        let m = m.unwrap();
        if AnyMsg::supports(&m.type_name) && !m.topic.starts_with("/sim/truth/") {
            let t = m.log_time_ns as i64;
            first = first.min(t);
            last = last.max(t);
        }
    }
    BagTruth {
        cells,
        pass2_shift_ns: loop_shift_ns(first, last, 1),
        pass2_start_ns: first + loop_shift_ns(first, last, 1),
    }
}

/// Costmap value (predicted slip %, -1 unknown) of cell (ix, iy), if inside the grid.
fn cell_value(g: &OccupancyGrid, ix: i32, iy: i32) -> Option<i8> {
    let res = f64::from(g.info.resolution);
    let ox = (g.info.origin.position.x / res).round() as i64;
    let oy = (g.info.origin.position.y / res).round() as i64;
    let (dx, dy) = (i64::from(ix) - ox, i64::from(iy) - oy);
    let (w, h) = (i64::from(g.info.width), i64::from(g.info.height));
    if !(0..w).contains(&dx) || !(0..h).contains(&dy) {
        return None;
    }
    g.data.get((dy * w + dx) as usize).copied()
}

/// Predicted-vs-true slip on the cells of the second pass: (matched cells, MAE of the
/// prediction, MAE of predicting 0, MAE of predicting the truth's mean), slip points.
fn compare(costmaps: &[OccupancyGrid], truth: &BagTruth) -> (usize, f64, f64, f64) {
    let shift = truth.pass2_shift_ns;
    let pass2: Vec<&OccupancyGrid> = costmaps
        .iter()
        .filter(|g| g.header.stamp.to_nanos() >= truth.pass2_start_ns)
        .collect();
    let mut pairs: Vec<(f64, f64)> = Vec::new();
    for cell in &truth.cells {
        let enter_ns = cell.traverse_start_stamp.to_nanos() + shift;
        // The newest costmap published before the rover entered the cell that knows it.
        let pred = pass2
            .iter()
            .rev()
            .filter(|g| g.header.stamp.to_nanos() < enter_ns)
            .find_map(|g| cell_value(g, cell.cell_ix, cell.cell_iy).filter(|v| *v >= 0));
        if let Some(p) = pred {
            pairs.push((f64::from(p), cell.slip_pct.clamp(0.0, 100.0)));
        }
    }
    let n = pairs.len().max(1) as f64;
    let mae = pairs.iter().map(|(p, t)| (p - t).abs()).sum::<f64>() / n;
    let mae_zero = pairs.iter().map(|(_, t)| t.abs()).sum::<f64>() / n;
    let mean = pairs.iter().map(|(_, t)| t).sum::<f64>() / n;
    let mae_mean = pairs.iter().map(|(_, t)| (t - mean).abs()).sum::<f64>() / n;
    for (p, t) in &pairs {
        eprintln!("  predicted {p:5.1} %  true {t:5.1} %");
    }
    (pairs.len(), mae, mae_zero, mae_mean)
}

#[test]
fn mock_publisher_node_costmap_and_services() {
    let world = common::workspace_root().join("config/worlds/tiny.yaml");
    if !world.exists() || common::shared_data().is_none() {
        eprintln!("skipping: config/worlds/tiny.yaml or ../shared/data not found");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("tiny_bag");
    let bag_arg = bag.display().to_string();
    // rgb8: the default `rg` features need colour.
    common::simulate(
        "config/worlds/tiny.yaml",
        "20",
        &["--compression", "none"],
        &bag,
    );
    let truth = bag_truth(&bag);
    assert!(truth.cells.len() >= 15, "{} truth cells", truth.cells.len());
    let data_dir = format!("data_dir:={}", tmp.path().join("data").display());
    let _node = slipmap(&[
        "node",
        "--ros-args",
        "-p",
        &data_dir,
        "-p",
        "diagnostics_period_s:=0.5",
        "-p",
        "min_train_samples:=8",
        "-p",
        "retrain_every_samples:=4",
    ]);

    let mut me = common::test_node(DOMAIN, "node_live_test");
    // A deeper reader history than the writer's depth 1, so no costmap is overwritten unread.
    let costmaps = me.subscribe::<OccupancyGrid>(
        "/slipmap/costmap",
        qos_latched().history(ros2_client::qos::History::KeepLast { depth: 200 }),
    );
    let diags = me.subscribe::<DiagnosticArray>("/diagnostics", qos_reliable(10));
    let q = qos_reliable(10);
    let trigger = ServiceTypeName::new("std_srvs", "Trigger");
    let save = me
        .node
        .create_client::<Trigger_Request, Trigger_Response>(
            ServiceMapping::Enhanced,
            &Name::parse("/slipmap/save_model").unwrap(),
            &trigger,
            q.clone(),
            q.clone(),
        )
        .unwrap();
    let pause = me
        .node
        .create_client::<SetBool_Request, SetBool_Response>(
            ServiceMapping::Enhanced,
            &Name::parse("/slipmap/pause_training").unwrap(),
            &ServiceTypeName::new("std_srvs", "SetBool"),
            q.clone(),
            q,
        )
        .unwrap();

    // Services answer before any data: no model yet, so save_model fails with a reason.
    let r = call(&save, Trigger_Request::default(), Duration::from_secs(15))
        .expect("save_model answered");
    assert!(!r.success, "save_model without a model must fail: {r:?}");
    assert!(r.message.contains("no model"), "{r:?}");
    let r = call(
        &pause,
        SetBool_Request { data: true },
        Duration::from_secs(5),
    )
    .expect("pause answered");
    assert!(r.success && r.message == "training paused", "{r:?}");
    let r = call(
        &pause,
        SetBool_Request { data: false },
        Duration::from_secs(5),
    )
    .expect("resume answered");
    assert!(r.success && r.message == "training resumed", "{r:?}");

    let mut play = slipmap(&[
        "play",
        bag_arg.as_str(),
        "--loops",
        "2",
        "--rate",
        "2",
        "--wait-s",
        "10",
    ]);
    let start = Instant::now();
    let mut grids: Vec<OccupancyGrid> = Vec::new();
    let mut vo_received = 0u64;
    let mut model_version = 0u64;
    let mut play_done: Option<Instant> = None;
    while start.elapsed() < Duration::from_secs(60)
        && play_done.is_none_or(|t| t.elapsed() < Duration::from_millis(1500))
    {
        while let Ok(Some((g, _))) = costmaps.take() {
            grids.push(g);
        }
        while let Ok(Some((d, _))) = diags.take() {
            for kv in d.status.iter().flat_map(|s| s.values.iter()) {
                match kv.key.as_str() {
                    "received /vo/odom" => vo_received = kv.value.parse().unwrap_or(0),
                    "model_version" => model_version = kv.value.parse().unwrap_or(0),
                    _ => {}
                }
            }
        }
        if play_done.is_none() && play.0.try_wait().unwrap().is_some() {
            play_done = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let status = play.0.try_wait().unwrap();
    assert!(
        status.is_some_and(|s| s.success()),
        "slipmap play finished within 60 s: {status:?}"
    );
    eprintln!(
        "{} costmaps in {:?}, model v{model_version}",
        grids.len(),
        start.elapsed()
    );
    let g = grids.last().expect("costmaps arrived");
    assert!(g.info.width > 0 && g.info.height > 0);
    assert_eq!(g.data.len(), (g.info.width * g.info.height) as usize);
    assert!(
        (g.info.resolution - 0.4).abs() < 1e-6,
        "cell 0.4 m, got {}",
        g.info.resolution
    );
    assert_eq!(g.header.frame_id, "odom");
    assert!(grids
        .iter()
        .all(|g| g.data.iter().all(|v| *v == -1 || (0..=100).contains(v))));
    assert!(
        vo_received > 10,
        "the node counted {vo_received} /vo/odom messages"
    );
    assert!(
        model_version >= 1,
        "a model was trained during the first pass"
    );

    let (n, mae, mae_zero, mae_mean) = compare(&grids, &truth);
    eprintln!(
        "predicted vs true slip on {n} of {} cells: MAE {mae:.2} (predicting 0: {mae_zero:.2}, \
         predicting the mean: {mae_mean:.2}) slip points",
        truth.cells.len()
    );
    assert!(
        n >= MIN_MATCHED_CELLS,
        "only {n} traversed cells had a prediction before the rover entered them"
    );
    assert!(
        mae <= MAX_SLIP_MAE_PCT,
        "predicted slip MAE {mae:.2} > {MAX_SLIP_MAE_PCT} slip points"
    );
    assert!(
        mae < 0.5 * mae_mean.min(mae_zero),
        "the model is no better than a constant: MAE {mae:.2} vs {mae_zero:.2} (0) and {mae_mean:.2} (mean)"
    );
}
