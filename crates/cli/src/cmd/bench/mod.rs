//! `slipmap bench`: speed benchmarks that time slipmap against a named anchor in the same run
//! and print the ratio (never pass/fail timings), and `bench worlds`, the accuracy of the shipped
//! defaults over randomized simulated worlds against the terrain-blind baseline.

pub mod em;
pub mod node;
pub mod pipeline;
pub mod stereo;
pub mod vision;
pub mod worlds;

/// Command-line arguments of `slipmap bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    which: Which,
}

#[derive(Debug, clap::Subcommand)]
enum Which {
    /// EM fit (K=3, d=2, 100 iterations) against the Python reference EM.
    Em(em::Args),
    /// Texton descriptor and Isomap against scikit-learn.
    Vision(vision::Args),
    /// Stereo matching against OpenCV StereoBM / StereoSGBM.
    Stereo(stereo::Args),
    /// Per-frame pipeline cost, replay speed and frame latency while training runs.
    Pipeline(pipeline::Args),
    /// Node memory (RSS) over time with no subscriber.
    Node(node::Args),
    /// Accuracy over randomized worlds (`sim --randomize N`): simulate, replay with the shipped
    /// defaults, score the costmaps against the terrain-blind baseline.
    Worlds(worlds::Args),
}

/// Runs the selected benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.which {
        Which::Em(a) => em::run(a),
        Which::Vision(a) => vision::run(a),
        Which::Stereo(a) => stereo::run(a),
        Which::Pipeline(a) => pipeline::run(a),
        Which::Node(a) => node::run(a),
        Which::Worlds(a) => worlds::run(a),
    }
}
