//! slipmap-node: the ROS 2 node on ros2-client (no ROS install needed): the ROS 2 command line,
//! parameters, topics with REP-2003 QoS, services, diagnostics and rosout, driving the same
//! `slipmap_pipeline::Pipeline` as `slipmap replay`; plus the live mock publisher used by
//! `slipmap sim --publish` and `slipmap play`.

pub mod anymsg;
pub mod bench;
pub mod config;
pub mod dds;
pub mod error;
mod input_clock;
pub mod logging;
pub mod params_file;
pub mod play;
pub mod ros_args;
pub mod rss;
pub mod runtime;

pub use error::{NodeError, Result};

/// Runs the node from a full command line (program arguments without the program name, e.g.
/// `--ros-args --params-file config/slipmap.yaml -p seed:=3`), with `ROS_DOMAIN_ID` and
/// `ROS_LOCALHOST_ONLY` from the environment, until SIGINT or SIGTERM (then a clean shutdown,
/// see [`runtime::run`]).
pub fn run_from_args<I, S>(args: I) -> Result<()>
where
    I: IntoIterator<Item = S>,
    S: Into<String>,
{
    let ros_args = ros_args::RosArgs::parse(args)?;
    if let Some(extra) = ros_args.unparsed.first() {
        return Err(NodeError::RosArgs(format!(
            "unexpected argument `{extra}` before `--ros-args` (the node takes only ROS arguments)"
        )));
    }
    let cfg = config::NodeConfig::from_ros_args(&ros_args, dds::DdsConfig::from_env()?)?;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    stop_on_signals(stop.clone())?;
    runtime::run(cfg, stop)
}

/// Sets `stop` on SIGINT, SIGTERM or SIGHUP, so the node shuts down cleanly (model saved,
/// sample log closed, exit status 0); a second signal during the shutdown exits at once with
/// status 130. Can be installed once per process.
pub fn stop_on_signals(stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<()> {
    ctrlc::set_handler(move || {
        if stop.swap(true, std::sync::atomic::Ordering::SeqCst) {
            eprintln!("second stop signal: exiting without a clean shutdown");
            std::process::exit(130);
        }
    })
    .map_err(NodeError::Signal)
}
pub use ros2_client;
