//! `slipmap bench`: speed benchmarks that time slipmap against a named anchor in the same run
//! and print the ratio (never pass/fail timings), and `bench worlds`, the accuracy of the shipped
//! defaults over randomized simulated worlds against the terrain-blind baseline.

pub mod em;
pub mod node;
pub mod pipeline;
pub mod stereo;
pub mod train;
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
    /// The node's default training, whole and bounded, against the Python reference's K sweep.
    Train(train::Args),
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

/// The Python reference folder: `explicit`, else the first `../shared/ref` or `shared/ref`
/// holding `marker` found from the current directory upwards.
fn find_ref_dir(explicit: Option<&std::path::Path>, marker: &str) -> Option<std::path::PathBuf> {
    if let Some(p) = explicit {
        return Some(p.to_path_buf());
    }
    let mut dir = std::env::current_dir().ok()?;
    loop {
        for cand in [dir.join("../shared/ref"), dir.join("shared/ref")] {
            if cand.join(marker).is_file() {
                return Some(cand);
            }
        }
        if !dir.pop() {
            return None;
        }
    }
}

/// Where the Python reference anchor of `bench em` / `bench train` runs.
#[derive(Debug, clap::Args)]
pub struct PythonArgs {
    /// Python interpreter with numpy and scipy (the anchor).
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Folder of the Python reference (default: ../shared/ref or shared/ref found from the
    /// current dir upwards).
    #[arg(long)]
    pub ref_dir: Option<std::path::PathBuf>,
    /// Skip the Python anchor.
    #[arg(long)]
    pub no_python: bool,
}

/// The Python anchor's reference folder (found as [`find_ref_dir`] does, holding `marker`) when
/// the interpreter imports numpy and scipy; `None` (said on stdout unless skipped) otherwise.
fn python_anchor(py: &PythonArgs, marker: &str) -> Option<std::path::PathBuf> {
    if py.no_python {
        return None;
    }
    let python = &py.python;
    let ref_dir = find_ref_dir(py.ref_dir.as_deref(), marker);
    let ok = ref_dir.is_some()
        && std::process::Command::new(python)
            .args(["-c", "import numpy, scipy"])
            .output()
            .is_ok_and(|o| o.status.success());
    if !ok {
        println!(
            "python anchor unavailable ({python} with numpy/scipy, ref dir {ref_dir:?}): timing Rust only"
        );
        return None;
    }
    ref_dir
}

/// The last JSON line a reference script printed, after checking that it succeeded.
fn script_json(out: &std::process::Output, what: &str) -> anyhow::Result<serde_json::Value> {
    use anyhow::Context as _;
    if !out.status.success() {
        anyhow::bail!("{what} failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .unwrap_or("");
    serde_json::from_str(line).with_context(|| format!("parsing {what} output `{line}`"))
}

/// Runs the selected benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.which {
        Which::Em(a) => em::run(a),
        Which::Train(a) => train::run(a),
        Which::Vision(a) => vision::run(a),
        Which::Stereo(a) => stereo::run(a),
        Which::Pipeline(a) => pipeline::run(a),
        Which::Node(a) => node::run(a),
        Which::Worlds(a) => worlds::run(a),
    }
}
