//! `slipmap node` killed with SIGKILL mid-run and restarted on the same data directory (ROS domain
//! 73): every sample logged before the kill is reloaded, and the trained model comes back
//! (latched on /slipmap/model, version and sample count on /slipmap/status). And a SIGTERM
//! mid-run (ROS domain 74): the node exits with status 0 after saving the model and closing
//! the sample log, which then reads back complete.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use common::Proc;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use std::time::{Duration, Instant};

use slipmap_msgs::diagnostic_msgs::DiagnosticArray;
use slipmap_msgs::slipmap_msgs::TerrainModel;
use slipmap_node::dds::{qos_latched, qos_reliable};

const DOMAIN: u16 = 73;
/// Domain of the SIGTERM test (runs in parallel with the SIGKILL test).
const DOMAIN_TERM: u16 = 74;

fn slipmap(args: &[&str]) -> Proc {
    common::spawn_slipmap(DOMAIN, "error,rustdds=off,ros2_client=off", args)
}

/// `slipmap node` on the data directory argument `data_dir` (`data_dir:=...`), training early
/// (a model after 6 samples, retrained every 5).
fn training_node_args(data_dir: &str) -> [&str; 8] {
    [
        "node",
        "--ros-args",
        "-p",
        data_dir,
        "-p",
        "min_train_samples:=6",
        "-p",
        "retrain_every_samples:=5",
    ]
}

/// Per sample-log segment: (samples, complete), oldest first.
fn segments(data_dir: &Path) -> Vec<(PathBuf, usize, bool)> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(data_dir.join("samples"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let (samples, complete) = slipmap_pipeline::persist::read_sample_file(&f).unwrap();
            (f, samples.len(), complete)
        })
        .collect()
}

/// Waits (up to 35 s) until at least 6 samples are logged and a model snapshot exists; returns
/// the logged sample ids.
fn wait_for_samples_and_model(data: &Path) -> Vec<u64> {
    let t0 = Instant::now();
    let mut ids = Vec::new();
    while t0.elapsed() < Duration::from_secs(35) {
        std::thread::sleep(Duration::from_millis(100));
        ids = common::logged_ids(data);
        if ids.len() >= 6 && common::latest_model_version(data).is_some() {
            break;
        }
    }
    ids
}

#[test]
fn sigkilled_node_restarts_with_every_sample_and_the_model() {
    if common::shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let data_dir = format!("data_dir:={}", data.display());
    let mut node_args = training_node_args(&data_dir).to_vec();
    node_args.extend(["-p", "diagnostics_period_s:=0.5"]);
    let mut node = slipmap(&node_args);
    let _sim = slipmap(&common::tiny_sim_publish_args("40"));
    // Run until samples are logged and a model snapshot is written.
    let t0 = Instant::now();
    let before = wait_for_samples_and_model(&data);
    let model_before = common::latest_model_version(&data);
    eprintln!(
        "{} samples logged, model {model_before:?} after {:?}",
        before.len(),
        t0.elapsed()
    );
    node.0.kill().unwrap(); // SIGKILL
    let _ = node.0.wait();
    drop(_sim);
    assert!(
        before.len() >= 6,
        "samples logged before the kill: {}",
        before.len()
    );
    let model_before = model_before.expect("a model was trained before the kill");

    let after = common::logged_ids(&data);
    let after_set: BTreeSet<u64> = after.iter().copied().collect();
    assert_eq!(
        after_set.len(),
        after.len(),
        "duplicate sample ids: {after:?}"
    );
    for id in &before {
        assert!(after_set.contains(id), "sample {id} lost by the kill");
    }

    // Restart on the same data directory; listen to its status and latched model.
    let mut me = common::test_node(DOMAIN, "node_restart_test");
    let models = me.subscribe::<TerrainModel>("/slipmap/model", qos_latched());
    let diags = me.subscribe::<DiagnosticArray>("/diagnostics", qos_reliable(10));
    let t1 = Instant::now();
    let _node2 = slipmap(&node_args);
    let (mut model, mut status) = (None, None);
    while t1.elapsed() < Duration::from_secs(15) && (model.is_none() || status.is_none()) {
        if let Ok(Some((m, _))) = models.take() {
            model = Some(m);
        }
        while let Ok(Some((d, _))) = diags.take() {
            let get = |key: &str| {
                d.status
                    .iter()
                    .flat_map(|s| s.values.iter())
                    .find(|kv| kv.key == key)
                    .and_then(|kv| kv.value.parse::<u64>().ok())
            };
            if let (Some(n), Some(v)) = (get("samples"), get("model_version")) {
                status = Some((n, v));
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    eprintln!("restart: model and status after {:?}", t1.elapsed());
    let model: TerrainModel = model.expect("the model came back on /slipmap/model");
    let (n_samples, version) = status.expect("/diagnostics arrived after the restart");
    eprintln!(
        "reloaded {n_samples} samples (logged {}), model v{version}",
        after.len()
    );
    assert_eq!(model.model_version, model_before, "reloaded model version");
    assert!(model.n_classes >= 1 && !model.model_json.is_empty());
    assert_eq!(version, u64::from(model_before));
    assert_eq!(
        n_samples as usize,
        after.len(),
        "every logged sample reloaded"
    );
}

#[test]
fn sigterm_saves_the_model_closes_the_log_and_exits_0() {
    if common::shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let data_dir = format!("data_dir:={}", data.display());
    let log = tmp.path().join("node.log");
    let mut node = common::spawn_slipmap_logged(
        DOMAIN_TERM,
        "info,rustdds=off,ros2_client=off",
        &training_node_args(&data_dir),
        &log,
    );
    let _sim = common::spawn_slipmap(
        DOMAIN_TERM,
        "error,rustdds=off,ros2_client=off",
        &common::tiny_sim_publish_args("40"),
    );
    let before = wait_for_samples_and_model(&data);
    assert!(before.len() >= 6, "samples logged: {}", before.len());
    assert!(
        common::latest_model_version(&data).is_some(),
        "no model trained"
    );
    // While running, the open segment has no MCAP summary yet: it reads as cut.
    let open = segments(&data);
    assert!(
        !open.last().unwrap().2,
        "the open segment should not read complete before the shutdown: {open:?}"
    );

    common::sigterm(&node);
    let status = common::wait_timeout(&mut node, Duration::from_secs(15));
    let text = std::fs::read_to_string(&log).unwrap();
    let status = status.unwrap_or_else(|| panic!("node still running 15 s after SIGTERM:\n{text}"));
    assert!(
        status.success(),
        "exit status {status:?} after SIGTERM:\n{text}"
    );

    let segs = segments(&data);
    for (f, _, complete) in &segs {
        assert!(complete, "{} not closed cleanly:\n{text}", f.display());
    }
    let after = common::logged_ids(&data);
    for id in &before {
        assert!(after.contains(id), "sample {id} lost by the shutdown");
    }
    let line = text
        .lines()
        .find(|l| l.contains("shutdown:"))
        .unwrap_or_else(|| panic!("no shutdown line in the node log:\n{text}"));
    eprintln!("{line}");
    let version = common::latest_model_version(&data).unwrap();
    assert!(
        line.contains(&format!("model v{version} saved to")),
        "newest snapshot v{version}, log: {line}"
    );
    assert!(
        line.contains(&format!("({} samples)", after.len())),
        "{} samples in the log, log line: {line}",
        after.len()
    );
}
