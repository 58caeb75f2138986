//! `slipmap node`: the ROS 2 node (the same as the `slipmap_node` executable).

/// Command-line arguments of `slipmap node`: the ROS 2 command line,
/// `--ros-args [--params-file FILE] [-p name:=value] [-r from:=to] [-r __ns:=/ns] [-r __node:=name]`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// ROS 2 arguments, starting with `--ros-args`.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    ros_args: Vec<String>,
}

/// Runs `slipmap node` until the process is stopped.
pub fn run(args: Args) -> anyhow::Result<()> {
    slipmap_node::run_from_args(args.ros_args)?;
    Ok(())
}
