//! `slipmap bench train`: the node's default training (K by BIC over 1..`max_classes`, the
//! appearance class search, `em_restarts` restarts, one trainer thread) on Table I-style sample
//! tables of several sizes, on the whole table and as the node's bounded retrain
//! (`max_train_samples`, crates/pipeline/src/training_set.rs), against the Python reference's
//! K sweep (em_ref.fit, automatic supervision, K = 1..`max_classes`, 5 restarts each, BIC;
//! crates/cli/py/ref_sweep.py) on the same table in the same run. CSV reading is timed in
//! every column; the reference runs with one BLAS thread.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result};
use slipmap_learn::em::simulate_table1;
use slipmap_learn::SlipDataset;
use slipmap_pipeline::{train_dataset, Params};

use crate::table::SampleTable;

/// The reference sweep, embedded so the binary runs it from anywhere.
const REF_SWEEP_PY: &str = include_str!("../../../py/ref_sweep.py");

/// Command-line arguments of `slipmap bench train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample counts to time.
    #[arg(long, num_args = 1.., default_values_t = vec![2_000usize, 20_000])]
    pub n: Vec<usize>,
    /// The Python anchor.
    #[command(flatten)]
    pub py: super::PythonArgs,
    /// Also time the default training on the whole table (slow past 1e4 samples).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    pub whole: bool,
}

/// Writes `ds` as a sample table (run, split, f0.., slope_deg, slip_pct, label).
fn write_table(ds: &SlipDataset, path: &Path) -> Result<()> {
    use std::fmt::Write as _;
    let d = ds.n_features();
    let mut text = String::from("run,split,");
    for j in 0..d {
        let _ = write!(text, "f{j},");
    }
    text.push_str("slope_deg,slip_pct,label\n");
    let labels = ds.labels();
    for i in 0..ds.len() {
        text.push_str("0,train,");
        for v in ds.features_of(i) {
            let _ = write!(text, "{v:.17e},");
        }
        let label = labels.map_or(0, |l| l[i]);
        let _ = writeln!(
            text,
            "{:.17e},{:.17e},{label}",
            ds.slope_deg()[i],
            ds.slip_pct()[i]
        );
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Times reading the table and the node's training run on it ([`train_dataset`]), bounded by
/// `max_train_samples` or on the whole table; returns (seconds, samples fit, K).
fn time_rust(params: &Params, csv: &Path, bounded: bool) -> Result<(f64, usize, usize)> {
    let mut params = params.clone();
    if !bounded {
        params.max_train_samples = 0;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(params.trainer_threads.max(1) as usize)
        .build()?;
    pool.install(|| {
        let t = Instant::now();
        let table = SampleTable::read(csv)?;
        let rows: Vec<_> = table.rows.iter().collect();
        let feats: Vec<Vec<f64>> = rows.iter().map(|r| r.features.clone()).collect();
        let model = train_dataset(&params, &table.dataset(&rows, &feats)?, None)?;
        let fit_n = model.summary().n_samples;
        Ok((t.elapsed().as_secs_f64(), fit_n, model.n_classes()))
    })
}

fn time_python(
    python: &str,
    ref_dir: &Path,
    script: &Path,
    csv: &Path,
    kmax: i64,
) -> Result<(f64, u64)> {
    let out = Command::new(python)
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("OMP_NUM_THREADS", "1")
        .arg(script)
        .arg(ref_dir)
        .arg(csv)
        .args(["--kmax", &kmax.to_string()])
        .output()
        .with_context(|| format!("running {python} ref_sweep.py"))?;
    let v = super::script_json(&out, "ref_sweep.py")?;
    let s = v["seconds"]
        .as_f64()
        .context("ref_sweep.py output lacks seconds")?;
    Ok((s, v["k"].as_u64().unwrap_or(0)))
}

/// Runs `slipmap bench train`.
pub fn run(args: Args) -> Result<()> {
    let params = Params::default();
    let ref_dir = super::python_anchor(&args.py, "em_ref.py");
    let tmp = std::env::temp_dir().join(format!("slipmap-bench-train-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let result = sweep(&args, &params, &tmp, ref_dir.as_deref());
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

/// The timed table of `run`, in the temporary folder `tmp`; the Python column when `ref_dir`.
fn sweep(args: &Args, params: &Params, tmp: &Path, ref_dir: Option<&Path>) -> Result<()> {
    let script = tmp.join("ref_sweep.py");
    std::fs::write(&script, REF_SWEEP_PY).context("writing ref_sweep.py")?;
    println!(
        "default training (K by BIC 1..{}, class search with {} sub-components, {} restarts, {} trainer thread) on Table I-style tables (d = 2); python: em_ref.fit K = 1..{}, 5 restarts each, BIC, one BLAS thread; CSV reading timed in each",
        params.max_classes, params.em_sub_components, params.em_restarts, params.trainer_threads, params.max_classes
    );
    println!(
        "{:>8} {:>11} {:>4} {:>13} {:>6} {:>4} {:>11} {:>4} {:>10} {:>12}",
        "N", "whole_s", "K", "bounded_s", "fit_n", "K", "python_s", "K", "py/whole", "py/bounded"
    );
    for &n in &args.n {
        let csv = tmp.join(format!("table_{n}.csv"));
        write_table(&simulate_table1(n, 7), &csv)?;
        let whole = if args.whole {
            Some(time_rust(params, &csv, false)?)
        } else {
            None
        };
        let (bounded_s, fit_n, bounded_k) = time_rust(params, &csv, true)?;
        let py = match ref_dir {
            Some(dir) => Some(time_python(
                &args.py.python,
                dir,
                &script,
                &csv,
                params.max_classes,
            )?),
            None => None,
        };
        let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
        let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.1}x", a / b),
            _ => "-".into(),
        };
        let py_s = py.map(|p| p.0);
        let whole_s = whole.map(|w| w.0);
        println!(
            "{:>8} {:>11} {:>4} {:>13.2} {:>6} {:>4} {:>11} {:>4} {:>10} {:>12}",
            n,
            f(whole_s),
            whole.map_or("-".into(), |w| w.2.to_string()),
            bounded_s,
            fit_n,
            bounded_k,
            f(py_s),
            py.map_or("-".into(), |p| p.1.to_string()),
            ratio(py_s, whole_s),
            ratio(py_s, Some(bounded_s)),
        );
    }
    Ok(())
}
