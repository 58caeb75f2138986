//! `slipmap bench em`: times the automatic-supervision EM (K = 3, d = 2, 100 iterations,
//! init = terciles of f0) against the Python reference shared/ref/time_em.py on the SAME
//! samples (the reference writes them with `--csv`), run with one BLAS thread
//! (OPENBLAS_NUM_THREADS=1), and prints the speed ratio. Without python3 + numpy/scipy it
//! times the Rust EM alone on the Rust simulation.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use slipmap_learn::em::{bench_em_fixed_iters, simulate_table1, tercile_labels};
use slipmap_learn::SlipDataset;

use crate::table::{SampleRow, SampleTable};

/// Command-line arguments of `slipmap bench em`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample counts to time.
    #[arg(long, num_args = 1.., default_values_t = vec![1_000usize, 10_000, 100_000])]
    pub n: Vec<usize>,
    /// Timed repeats per size (median reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// The Python anchor.
    #[command(flatten)]
    pub py: super::PythonArgs,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_rust(ds: &SlipDataset, init: &[usize], repeats: usize) -> Result<f64> {
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t = Instant::now();
        let ll = bench_em_fixed_iters(ds, init, 3, 100)?;
        times.push(t.elapsed().as_secs_f64());
        if !ll.is_finite() {
            bail!("EM diverged (log-likelihood {ll})");
        }
    }
    Ok(median(times))
}

/// Runs `slipmap bench em`.
pub fn run(args: Args) -> Result<()> {
    if args.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    let ref_dir = super::python_anchor(&args.py, "time_em.py");
    let tmp = tempfile_dir()?;
    println!(
        "automatic EM, K=3, d=2, 100 iterations, init = terciles of f0; rayon threads: {}",
        rayon::current_num_threads()
    );
    println!(
        "{:>9} {:>12} {:>14} {:>12} {:>10} {:>12}",
        "N", "rust_s", "rust_1thr_s", "python_s", "ratio", "ratio_1thr"
    );
    for &n in &args.n {
        let (ds, py) = if let Some(dir) = ref_dir.as_deref() {
            let csv = tmp.join(format!("em_{n}.csv"));
            // the script runs in the reference folder: a relative interpreter path must not
            // be read from there
            let given = PathBuf::from(&args.py.python);
            let python = if args.py.python.contains('/') {
                std::path::absolute(&given).unwrap_or(given)
            } else {
                given
            };
            let out = Command::new(&python)
                .current_dir(dir)
                .env("OPENBLAS_NUM_THREADS", "1")
                .env("OMP_NUM_THREADS", "1")
                .arg("time_em.py")
                .arg(n.to_string())
                .arg("--repeats")
                .arg(args.repeats.to_string())
                .arg("--csv")
                .arg(&csv)
                .output()
                .with_context(|| format!("running {} time_em.py", args.py.python))?;
            let v = super::script_json(&out, &format!("time_em.py {n}"))?;
            let py = v["median_s"]
                .as_f64()
                .context("time_em.py output lacks median_s")?;
            let table = SampleTable::read(&csv)?;
            let rows: Vec<&SampleRow> = table.rows.iter().collect();
            let feats: Vec<Vec<f64>> = rows.iter().map(|r| r.features.clone()).collect();
            let ds = table.dataset(&rows, &feats)?;
            let _ = std::fs::remove_file(&csv);
            (ds, Some(py))
        } else {
            (simulate_table1(n, 7), None)
        };
        let init = tercile_labels(&ds);
        let rust = time_rust(&ds, &init, args.repeats)?;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
        let rust1 = pool.install(|| time_rust(&ds, &init, args.repeats))?;
        let fmt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
        let ratio = py.map(|p| p / rust);
        let ratio1 = py.map(|p| p / rust1);
        println!(
            "{:>9} {:>12.4} {:>14.4} {:>12} {:>10} {:>12}",
            n,
            rust,
            rust1,
            fmt(py),
            ratio.map_or("-".into(), |r| format!("{r:.1}x")),
            ratio1.map_or("-".into(), |r| format!("{r:.1}x"))
        );
    }
    let _ = std::fs::remove_dir(&tmp);
    Ok(())
}

fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("slipmap-bench-em-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
