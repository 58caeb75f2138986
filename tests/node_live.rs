//! Mock publisher (`slipmap sim --publish`) -> `slipmap node` -> subscribers and service clients
//! in this test, over real DDS on loopback (ROS domain 71, ROS_LOCALHOST_ONLY=1).
// Test support code may unwrap: a failure is the test's failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::Proc;

use std::time::{Duration, Instant};

use slipmap_msgs::diagnostic_msgs::DiagnosticArray;
use slipmap_msgs::nav_msgs::OccupancyGrid;
use slipmap_msgs::std_srvs::{
    SetBool_Request, SetBool_Response, Trigger_Request, Trigger_Response,
};
use slipmap_node::dds::{qos_latched, qos_reliable, start_node, DdsConfig};
use slipmap_node::ros2_client::{
    self, MessageTypeName, Name, NodeOptions, ServiceMapping, ServiceTypeName,
};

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

#[test]
fn mock_publisher_node_costmap_and_services() {
    let world = common::workspace_root().join("config/worlds/tiny.yaml");
    if !world.exists() || common::shared_data().is_none() {
        eprintln!("skipping: config/worlds/tiny.yaml or ../shared/data not found");
        return;
    }
    let data = tempfile::tempdir().unwrap();
    let data_dir = format!("data_dir:={}", data.path().display());
    let _node = slipmap(&[
        "node",
        "--ros-args",
        "-p",
        &data_dir,
        "-p",
        "diagnostics_period_s:=0.5",
    ]);

    let dds = DdsConfig {
        domain_id: DOMAIN,
        localhost_only: true,
    };
    let ctx = dds.context().unwrap();
    let mut me = start_node(
        &ctx,
        "/",
        "node_live_test",
        NodeOptions::new().enable_rosout(false),
    )
    .unwrap();
    let topic = |n: &str, t: &str, qos: &ros2_client::QosProfile| {
        let (pkg, ty) = t.split_once('/').unwrap();
        me.create_topic(&Name::parse(n).unwrap(), MessageTypeName::new(pkg, ty), qos)
            .unwrap()
    };
    let cm_t = topic("/slipmap/costmap", "nav_msgs/OccupancyGrid", &qos_latched());
    let diag_t = topic(
        "/diagnostics",
        "diagnostic_msgs/DiagnosticArray",
        &qos_reliable(10),
    );
    let costmaps = me
        .create_subscription::<OccupancyGrid>(&cm_t, Some(qos_latched()))
        .unwrap();
    let diags = me
        .create_subscription::<DiagnosticArray>(&diag_t, Some(qos_reliable(10)))
        .unwrap();
    let q = qos_reliable(10);
    let trigger = ServiceTypeName::new("std_srvs", "Trigger");
    let save = me
        .create_client::<Trigger_Request, Trigger_Response>(
            ServiceMapping::Enhanced,
            &Name::parse("/slipmap/save_model").unwrap(),
            &trigger,
            q.clone(),
            q.clone(),
        )
        .unwrap();
    let pause = me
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

    let _sim = slipmap(&[
        "sim",
        "--world",
        "config/worlds/tiny.yaml",
        "--seconds",
        "12",
        "--seed",
        "1",
        "--publish",
        "--wait-s",
        "10",
    ]);
    let start = Instant::now();
    let mut grid: Option<OccupancyGrid> = None;
    let mut vo_received = 0u64;
    while start.elapsed() < Duration::from_secs(45) && (grid.is_none() || vo_received <= 10) {
        if let Ok(Some((g, _))) = costmaps.take() {
            grid = Some(g);
        }
        while let Ok(Some((d, _))) = diags.take() {
            for kv in d.status.iter().flat_map(|s| s.values.iter()) {
                if kv.key == "received /vo/odom" {
                    vo_received = kv.value.parse().unwrap_or(0);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let g = grid.expect("a costmap arrived within 45 s");
    assert!(g.info.width > 0 && g.info.height > 0);
    assert_eq!(g.data.len(), (g.info.width * g.info.height) as usize);
    assert!(
        (g.info.resolution - 0.4).abs() < 1e-6,
        "cell 0.4 m, got {}",
        g.info.resolution
    );
    assert_eq!(g.header.frame_id, "odom");
    assert!(g.data.iter().all(|v| *v == -1 || (0..=100).contains(v)));
    assert!(
        vo_received > 10,
        "the node counted {vo_received} /vo/odom messages"
    );
}
