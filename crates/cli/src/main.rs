//! `slipmap`: the command line of the slip-learning costmap (simulate, replay, evaluate, train,
//! predict, inspect bags, benchmark, run the ROS 2 node).

mod cmd;
mod featurize;
mod plots;
mod score;

use slipmap::table;

use clap::{Parser, Subcommand};

/// slipmap: learn terrain slip from automatic mechanical supervision and publish it as a costmap.
#[derive(Debug, Parser)]
#[command(name = "slipmap", version, about, long_about = None)]
struct Cli {
    /// Log filter (tracing `EnvFilter` syntax; rustdds is kept to errors unless named);
    /// `RUST_LOG` wins when set.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Score unsupervised / automatic / supervised training on a sample table (paper Tables I/II).
    Eval(cmd::eval::Args),
    /// Train a terrain slip model on a sample table and write it as JSON.
    Train(cmd::train::Args),
    /// Predict terrain class and slip for every row of a sample table with a saved model.
    Predict(cmd::predict::Args),
    /// The node's learning on a sample table in stamp order: train on the first n rows, predict the next.
    Prequential(cmd::prequential::Args),
    /// Compute appearance features (rg or texton) for a patch table and write them as f0.. columns.
    Features(cmd::features::Args),
    /// Run the stereo matcher on a rectified pair, with Middlebury metrics when ground truth is given.
    Stereo(cmd::stereo::Args),
    /// Inspect rosbag2 MCAP bags.
    Bag(cmd::bag::Args),
    /// Simulate a LAGR-like rover in a world and write a rosbag2 MCAP bag (or publish it live).
    Sim(cmd::sim::Args),
    /// Replay a bag through the pipeline offline: outputs.mcap, report.json and plots.
    Replay(cmd::replay::Args),
    /// Score a replay's predicted-slip costmaps against the simulator's ground truth.
    #[command(long_about = score::DEFINITIONS)]
    Score(cmd::score::Args),
    /// Publish a bag's topics over DDS at real time times a rate factor, with /clock.
    Play(cmd::play::Args),
    /// Run the ROS 2 node (accepts the ROS 2 command line after `--ros-args`).
    Node(cmd::node::Args),
    /// Benchmarks that print speed ratios against their named anchors.
    Bench(cmd::bench::Args),
    /// Closed loop: drive to goals planning with no slip, slipmap's costmap, or the true slip.
    Drive(cmd::drive::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    slipmap_node::logging::init(&cli.log);
    let result = match cli.command {
        Command::Eval(a) => cmd::eval::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Predict(a) => cmd::predict::run(a),
        Command::Prequential(a) => cmd::prequential::run(a),
        Command::Features(a) => cmd::features::run(a),
        Command::Stereo(a) => cmd::stereo::run(a),
        Command::Bag(a) => cmd::bag::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Score(a) => cmd::score::run(a),
        Command::Play(a) => cmd::play::run(a),
        Command::Node(a) => cmd::node::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Drive(a) => cmd::drive::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(1)
        }
    }
}
