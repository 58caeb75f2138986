//! `slipmap bench`: speed benchmarks that time slipmap against a named anchor in the same run
//! and print the ratio (never pass/fail timings).

pub mod em;
pub mod node;
pub mod pipeline;
pub mod stereo;
pub mod vision;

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
}

/// Runs the selected benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.which {
        Which::Em(a) => em::run(a),
        Which::Vision(a) => vision::run(a),
        Which::Stereo(a) => stereo::run(a),
        Which::Pipeline(a) => pipeline::run(a),
        Which::Node(a) => node::run(a),
    }
}
