//! `slipmap_node`: the slipmap ROS 2 node as its own executable (as `ros2 run` would start it):
//! `slipmap_node --ros-args --params-file config/slipmap.yaml -p name:=value -r from:=to`.

fn main() -> std::process::ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("info,rustdds=error,ros2_client=warn")
    });
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match slipmap_node::run_from_args(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(1)
        }
    }
}
