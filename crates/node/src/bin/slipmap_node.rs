//! `slipmap_node`: the slipmap ROS 2 node as its own executable (as `ros2 run` would start it):
//! `slipmap_node --ros-args --params-file config/slipmap.yaml -p name:=value -r from:=to`.

fn main() -> std::process::ExitCode {
    slipmap_node::logging::init("info");
    match slipmap_node::run_from_args(std::env::args().skip(1)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // the whole chain of causes, `outer: inner: ...`
            eprintln!("error: {:#}", anyhow::Error::from(e));
            std::process::ExitCode::from(1)
        }
    }
}
