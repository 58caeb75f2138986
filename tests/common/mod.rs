//! Helpers shared by the workspace end-to-end tests in this folder (compiled into each test).
#![allow(dead_code)]

use std::path::PathBuf;

/// The workspace root (the folder holding the top-level Cargo.toml).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The `slipmap` binary cargo built for this test run.
pub fn slipmap_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_slipmap"))
}

/// The shared data folder beside the checkout (`../shared/data`), if present; under `CI=true` a
/// missing folder panics (CI must not skip).
pub fn shared_data() -> Option<PathBuf> {
    let p = workspace_root().join("../shared/data");
    if !p.is_dir() && std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("../shared/data not found under CI: the data folder must sit beside the checkout");
    }
    p.is_dir().then_some(p)
}

/// True when a test may skip for want of `../shared/data` (`what` says what it needs from
/// it), with a message; under `CI=true` a missing folder panics instead.
pub fn skip_without_shared(what: &str) -> bool {
    if shared_data().is_some() {
        return false;
    }
    let ci = std::env::var("CI").map(|v| v == "true").unwrap_or(false);
    assert!(!ci, "../shared/data not found under CI=true ({what})");
    eprintln!("skipping: ../shared/data not found ({what})");
    true
}

/// The Python interpreter with the interop packages (`SLIPMAP_PYTHON`, set by tests/run.sh).
/// Under CI (`CI=true`) a missing interpreter is an error; elsewhere `Ok(None)` and the caller skips.
pub fn interop_python() -> Result<Option<PathBuf>, String> {
    match std::env::var_os("SLIPMAP_PYTHON") {
        Some(p) if PathBuf::from(&p).exists() => Ok(Some(PathBuf::from(p))),
        _ if std::env::var("CI").map(|v| v == "true").unwrap_or(false) => {
            Err("SLIPMAP_PYTHON is not set under CI: run the suite with tests/run.sh".into())
        }
        _ => Ok(None),
    }
}

/// Runs `c` to completion and returns its output; panics with its stderr unless it succeeded.
pub fn output_ok(c: &mut std::process::Command, what: &str) -> std::process::Output {
    let o = c
        .output()
        .unwrap_or_else(|e| panic!("starting {what}: {e}"));
    assert!(
        o.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// Writes a bag with `slipmap sim --world WORLD --seconds S --seed 1 --encoding rgb8 EXTRA
/// --out OUT` (from the workspace root; `world` relative to it) and asserts it succeeded.
pub fn simulate(world: &str, seconds: &str, extra: &[&str], out: &std::path::Path) {
    let st = std::process::Command::new(slipmap_bin())
        .current_dir(workspace_root())
        .args(["sim", "--world", world, "--seconds", seconds])
        .args(["--seed", "1", "--encoding", "rgb8"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("starting slipmap sim: {e}"));
    assert!(st.success(), "slipmap sim --world {world} failed: {st:?}");
}

/// A child process killed (SIGKILL) and reaped when dropped, so a failing test leaves no node
/// or publisher behind on its ROS domain.
pub struct Proc(pub std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The command `slipmap ARGS` from the workspace root on ROS domain `domain`, loopback only,
/// with the log filter `rust_log` and stdout discarded.
fn slipmap_command(domain: u16, rust_log: &str, args: &[&str]) -> std::process::Command {
    let mut c = std::process::Command::new(slipmap_bin());
    c.args(args)
        .current_dir(workspace_root())
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_LOCALHOST_ONLY", "1")
        .env("RUST_LOG", rust_log)
        .stdout(std::process::Stdio::null());
    c
}

fn spawn(mut c: std::process::Command) -> Proc {
    let child = c
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", slipmap_bin().display()));
    Proc(child)
}

/// Starts `slipmap ARGS` from the workspace root on ROS domain `domain`, loopback only, with the
/// log filter `rust_log`; stdout discarded, stderr inherited.
pub fn spawn_slipmap(domain: u16, rust_log: &str, args: &[&str]) -> Proc {
    let mut c = slipmap_command(domain, rust_log, args);
    c.stderr(std::process::Stdio::inherit());
    spawn(c)
}

/// As [`spawn_slipmap`], with stderr written to the file `log` (read it after the process ends).
pub fn spawn_slipmap_logged(
    domain: u16,
    rust_log: &str,
    args: &[&str],
    log: &std::path::Path,
) -> Proc {
    let file = std::fs::File::create(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let mut c = slipmap_command(domain, rust_log, args);
    c.env("NO_COLOR", "1")
        .stderr(std::process::Stdio::from(file));
    spawn(c)
}

/// Arguments of `slipmap sim` publishing the tiny world live (rgb8, seed 1) for `seconds`.
pub fn tiny_sim_publish_args(seconds: &'static str) -> [&'static str; 12] {
    [
        "sim",
        "--world",
        "config/worlds/tiny.yaml",
        "--seconds",
        seconds,
        "--seed",
        "1",
        "--encoding",
        "rgb8",
        "--publish",
        "--wait-s",
        "4",
    ]
}

/// Sends SIGTERM to a child (with the `kill` command; the tests use no libc).
pub fn sigterm(p: &Proc) {
    let st = std::process::Command::new("kill")
        .args(["-TERM", &p.0.id().to_string()])
        .status()
        .unwrap_or_else(|e| panic!("running kill: {e}"));
    assert!(st.success(), "kill -TERM {}: {st:?}", p.0.id());
}

/// Waits up to `timeout` for a child to exit; its status, or `None` if it is still running.
pub fn wait_timeout(
    p: &mut Proc,
    timeout: std::time::Duration,
) -> Option<std::process::ExitStatus> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        if let Ok(Some(st)) = p.0.try_wait() {
            return Some(st);
        }
        if std::time::Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// `slipmap replay BAG --params config/slipmap.yaml --out OUT` (the shipped defaults, quiet, no
/// timing) and its report.json.
pub fn replay_defaults(bag: &std::path::Path, out: &std::path::Path) -> serde_json::Value {
    let mut c = std::process::Command::new(slipmap_bin());
    c.arg("replay")
        .arg(bag)
        .arg("--params")
        .arg(workspace_root().join("config/slipmap.yaml"))
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--no-timing"]);
    output_ok(&mut c, "replay");
    let report = std::fs::read_to_string(out.join("report.json")).expect("report.json");
    serde_json::from_str(&report).expect("report.json is JSON")
}

/// The test's own ros2-client participant and node on ROS domain `domain`, loopback only.
pub struct TestNode {
    /// The node (create subscriptions and service clients on it).
    pub node: slipmap_node::ros2_client::Node,
    _context: slipmap_node::ros2_client::Context,
}

/// Starts node `name` (no rosout) on ROS domain `domain`, loopback only.
pub fn test_node(domain: u16, name: &str) -> TestNode {
    let context = slipmap_node::dds::DdsConfig {
        domain_id: domain,
        localhost_only: true,
    }
    .context()
    .unwrap_or_else(|e| panic!("DDS context on domain {domain}: {e}"));
    let node = slipmap_node::dds::start_node(
        &context,
        "/",
        name,
        slipmap_node::ros2_client::NodeOptions::new().enable_rosout(false),
    )
    .unwrap_or_else(|e| panic!("test node {name}: {e}"));
    TestNode {
        node,
        _context: context,
    }
}

impl TestNode {
    /// A subscription to `topic` of message type `T` with `qos` (also the topic's QoS).
    pub fn subscribe<T>(
        &mut self,
        topic: &str,
        qos: slipmap_node::ros2_client::QosProfile,
    ) -> slipmap_node::ros2_client::Subscription<T>
    where
        T: slipmap_msgs::RosMessage + serde::de::DeserializeOwned + 'static,
    {
        let t = self
            .node
            .create_topic(
                &slipmap_node::dds::ros_name(topic)
                    .unwrap_or_else(|e| panic!("topic name {topic}: {e}")),
                slipmap_node::dds::message_type_name(T::TYPE_NAME)
                    .unwrap_or_else(|e| panic!("type name {}: {e}", T::TYPE_NAME)),
                &qos,
            )
            .unwrap_or_else(|e| panic!("topic {topic}: {e:?}"));
        self.node
            .create_subscription::<T>(&t, Some(qos))
            .unwrap_or_else(|e| panic!("subscription to {topic}: {e:?}"))
    }
}

/// Sample ids in a data directory's sample log, read the way the pipeline reloads it (complete
/// records only; a truncated tail is ignored); empty when there is no log.
pub fn logged_ids(data_dir: &std::path::Path) -> Vec<u64> {
    let Ok(rd) = std::fs::read_dir(data_dir.join("samples")) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    files
        .iter()
        .filter_map(|f| slipmap_pipeline::persist::read_sample_file(f).ok())
        .flat_map(|(s, _)| s.into_iter().map(|s| s.sample_id))
        .collect()
}

/// Version of the newest model snapshot in a data directory, if any.
pub fn latest_model_version(data_dir: &std::path::Path) -> Option<u32> {
    slipmap_pipeline::persist::latest_model_version(data_dir)
        .ok()
        .flatten()
}

/// A bag writer at `path` (default options) with every topic of `messages` registered under its
/// type and schema, ready for `write_raw` of (possibly altered) copies of them.
pub fn bag_writer_for(
    path: &std::path::Path,
    messages: &[slipmap_bag::RawMessage],
) -> slipmap_bag::BagWriter {
    let mut w = slipmap_bag::BagWriter::create(path, slipmap_bag::WriterOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    for m in messages {
        // add_topic_raw accepts a topic already added with the same type
        let schema = slipmap_msgs::schema_text_for(&m.type_name).unwrap_or_default();
        w.add_topic_raw(
            &m.topic,
            &m.type_name,
            schema,
            slipmap_bag::QosProfile::default(),
        )
        .unwrap_or_else(|e| panic!("topic {}: {e}", m.topic));
    }
    w
}
