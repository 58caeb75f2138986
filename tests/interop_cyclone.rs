//! Interoperability with a real third-party DDS implementation: Eclipse CycloneDDS (Python
//! `cyclonedds==11.0.1`, tests/python/cyclone_peer.py) talks to `slipmap node` over loopback
//! (ROS domain 72). The peer receives the latched model and a costmap, and its odometry on
//! /vo/odom is counted by the node (read back from /diagnostics).

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use common::Proc;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use slipmap_msgs::diagnostic_msgs::DiagnosticArray;
use slipmap_node::dds::qos_reliable;

const DOMAIN: u16 = 72;

fn slipmap(args: &[&str]) -> Proc {
    common::spawn_slipmap(DOMAIN, "warn,rustdds=off,ros2_client=off", args)
}

/// A data directory holding a trained model: a short tiny-world bag replayed with `--data-dir`.
fn data_dir_with_model(tmp: &Path) -> PathBuf {
    let bag = tmp.join("tiny");
    common::simulate("config/worlds/tiny.yaml", "40", &[], &bag);
    let data = tmp.join("data");
    common::output_ok(
        Command::new(common::slipmap_bin())
            .current_dir(common::workspace_root())
            .arg("replay")
            .arg(&bag)
            .args(["--params", "config/slipmap.yaml", "--quiet", "--no-timing"])
            .arg("--out")
            .arg(tmp.join("replay"))
            .arg("--data-dir")
            .arg(&data),
        "replay",
    );
    data
}

const CYCLONE_XML: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"#;

#[test]
fn cyclonedds_peer_receives_model_and_costmap_and_sends_odometry() {
    let python = match common::interop_python() {
        Ok(Some(p)) => p,
        Ok(None) => {
            eprintln!("skipping: SLIPMAP_PYTHON not set (the venv with cyclonedds)");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    if common::shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let t_prep = Instant::now();
    let data = data_dir_with_model(tmp.path());
    eprintln!("prepared a data dir with a model in {:?}", t_prep.elapsed());
    let xml = tmp.path().join("cyclone.xml");
    std::fs::write(&xml, CYCLONE_XML).unwrap();

    let data_dir = format!("data_dir:={}", data.display());
    let _node = slipmap(&[
        "node",
        "--ros-args",
        "-p",
        &data_dir,
        "-p",
        "diagnostics_period_s:=0.5",
    ]);

    // Our own ros2-client participant reads the node's /diagnostics.
    let mut me = common::test_node(DOMAIN, "interop_cyclone_test");
    let diags = me.subscribe::<DiagnosticArray>("/diagnostics", qos_reliable(10));
    let read_counts = |vo: &mut u64, decode_errors: &mut u64| {
        while let Ok(Some((d, _))) = diags.take() {
            for kv in d.status.iter().flat_map(|s| s.values.iter()) {
                match kv.key.as_str() {
                    "received /vo/odom" => *vo = kv.value.parse().unwrap_or(0),
                    "decode_errors" => *decode_errors = kv.value.parse().unwrap_or(0),
                    _ => {}
                }
            }
        }
    };

    let t0 = Instant::now();
    let peer = Command::new(&python)
        .arg(common::workspace_root().join("tests/python/cyclone_peer.py"))
        .args([&DOMAIN.to_string(), "45"])
        .env("CYCLONEDDS_URI", format!("file://{}", xml.display()))
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut peer = Proc(peer);

    // Only the Cyclone peer publishes /vo/odom until the simulator starts.
    let (mut vo, mut decode_errors) = (0u64, 0u64);
    while t0.elapsed() < Duration::from_secs(20) && vo < 5 {
        if let Some(st) = peer.0.try_wait().unwrap() {
            panic!("cyclone_peer.py exited early: {st}");
        }
        read_counts(&mut vo, &mut decode_errors);
        std::thread::sleep(Duration::from_millis(20));
    }
    eprintln!(
        "node counted {vo} /vo/odom from CycloneDDS after {:?} (decode errors {decode_errors})",
        t0.elapsed()
    );
    assert!(
        vo >= 5,
        "the node counted {vo} odometry messages from Cyclone"
    );
    assert_eq!(
        decode_errors, 0,
        "the node could not decode Cyclone's odometry"
    );

    // Input for the costmap (the sim also publishes /vo/odom from now on).
    let _sim = slipmap(&common::tiny_sim_publish_args("12"));
    let deadline = Instant::now() + Duration::from_secs(45);
    let status = loop {
        if let Some(st) = peer.0.try_wait().unwrap() {
            break st;
        }
        assert!(Instant::now() < deadline, "the Cyclone peer did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut out = String::new();
    std::io::Read::read_to_string(peer.0.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert!(status.success(), "cyclone_peer.py failed: {out}");
    eprintln!("Cyclone peer: {out}");
    let r: serde_json::Value = serde_json::from_str(out.trim()).unwrap();

    // The model, latched: what the replay trained.
    assert!(
        r["models"].as_u64().unwrap() >= 1,
        "no model reached Cyclone: {r}"
    );
    let m = &r["model"];
    let k = m["n_classes"].as_u64().unwrap();
    assert!(m["model_version"].as_u64().unwrap() >= 1, "{m}");
    assert!(k >= 1 && m["n_samples"].as_u64().unwrap() >= 20, "{m}");
    assert_eq!(m["class_names"].as_array().unwrap().len() as u64, k);
    assert_eq!(m["n_curves"].as_u64().unwrap(), k);
    let prior: f64 = m["class_prior"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_f64().unwrap())
        .sum();
    assert!((prior - 1.0).abs() < 1e-6, "class priors sum to {prior}");
    assert!(m["model_json_ok"].as_bool().unwrap(), "model_json parses");
    assert!(m["log_likelihood"].as_f64().unwrap().is_finite());

    // The costmap.
    assert!(
        r["costmaps"].as_u64().unwrap() >= 1,
        "no costmap reached Cyclone: {r}"
    );
    let g = &r["costmap"];
    let (w, h) = (g["width"].as_u64().unwrap(), g["height"].as_u64().unwrap());
    assert!(w > 0 && h > 0);
    assert_eq!(g["data_len"].as_u64().unwrap(), w * h);
    assert!(
        (g["resolution"].as_f64().unwrap() - 0.4).abs() < 1e-6,
        "{g}"
    );
    assert_eq!(g["frame_id"], "odom");
    assert!(
        g["min"].as_i64().unwrap() >= -1 && g["max"].as_i64().unwrap() <= 100,
        "{g}"
    );
    // With a model, some cells carry a prediction.
    assert!(
        g["n_unknown"].as_u64().unwrap() < w * h,
        "every cell unknown: {g}"
    );
}
