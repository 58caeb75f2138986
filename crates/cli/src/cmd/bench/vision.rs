//! `slipmap bench vision`: texton descriptor of a 120x80 patch, Isomap fit on 2000 x 90-D
//! Swiss-roll points and out-of-sample embedding of 500 points, timed against
//! scikit-learn's `Isomap(n_neighbors=10, n_components=2)` fit / transform run in the same
//! command on the same data (the law of shared/ref/bench_ref.py; python writes the points to
//! CSV and both sides read them). Prints the ratios; never pass/fail.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use slipmap_vision::{IsomapParams, Landmarks, PatchRef, TextonDictionary, TextonParams};

/// Command-line arguments of `slipmap bench vision`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Python interpreter with numpy and scikit-learn (the anchor); skipped if it fails.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Training points for the Isomap fit.
    #[arg(long, default_value_t = 2000)]
    pub n: usize,
    /// Repeats per timing (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
}

const PY: &str = r#"
import sys, time, json, warnings
import numpy as np
from sklearn.manifold import Isomap
warnings.filterwarnings("ignore")
n, out, reps = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
def swiss_roll_90d(rng, n, Q):
    t = 1.5 * np.pi * (1.0 + 2.0 * rng.random(n))
    h = 21.0 * rng.random(n)
    P = np.column_stack([t * np.cos(t), h, t * np.sin(t)])
    return P @ Q.T + 0.01 * rng.standard_normal((n, Q.shape[0]))
rng = np.random.default_rng(11)
Q, _ = np.linalg.qr(rng.standard_normal((90, 3)))
Xnew = swiss_roll_90d(rng, 500, Q)
Xtr = swiss_roll_90d(np.random.default_rng([13, n]), n, Q)
np.savetxt(out + "/train.csv", Xtr, delimiter=",", fmt="%.17g")
np.savetxt(out + "/new.csv", Xnew, delimiter=",", fmt="%.17g")
fit, tr = [], []
for _ in range(reps):
    iso = Isomap(n_neighbors=10, n_components=2)
    t = time.perf_counter(); iso.fit(Xtr); fit.append(time.perf_counter() - t)
    t = time.perf_counter(); iso.transform(Xnew); tr.append(time.perf_counter() - t)
print(json.dumps({"fit_s": float(np.median(fit)), "transform_s": float(np.median(tr))}))
"#;

fn read_points(path: &Path) -> Result<Vec<Vec<f64>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            l.split(',')
                .map(|v| {
                    v.trim()
                        .parse::<f64>()
                        .with_context(|| format!("{}: line {}", path.display(), i + 1))
                })
                .collect()
        })
        .collect()
}

/// SplitMix64: a small seeded generator for bench data (uniform in [0, 1)).
struct SplitMix(u64);
impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Swiss roll in 90-D from Rust (same law as bench_ref.py, different random numbers).
fn swiss_roll_90d(n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut q = SplitMix(11);
    let mut cols: Vec<Vec<f64>> = (0..3)
        .map(|_| (0..90).map(|_| 2.0 * q.next_f64() - 1.0).collect())
        .collect();
    for i in 0..3 {
        for j in 0..i {
            let d: f64 = cols[i].iter().zip(&cols[j]).map(|(a, b)| a * b).sum();
            let cj = cols[j].clone();
            cols[i].iter_mut().zip(&cj).for_each(|(a, b)| *a -= d * b);
        }
        let nrm = cols[i].iter().map(|a| a * a).sum::<f64>().sqrt();
        cols[i].iter_mut().for_each(|a| *a /= nrm);
    }
    let mut rng = SplitMix(seed);
    (0..n)
        .map(|_| {
            let t = 1.5 * std::f64::consts::PI * (1.0 + 2.0 * rng.next_f64());
            let h = 21.0 * rng.next_f64();
            let p = [t * t.cos(), h, t * t.sin()];
            (0..90)
                .map(|r| {
                    (0..3).map(|c| cols[c][r] * p[c]).sum::<f64>()
                        + 0.01 * (rng.next_f64() - 0.5) * 3.46
                })
                .collect()
        })
        .collect()
}

fn median_s(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut ts = Vec::new();
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        f()?;
        ts.push(t.elapsed().as_secs_f64());
    }
    ts.sort_by(f64::total_cmp);
    Ok(ts[ts.len() / 2])
}

/// Runs `slipmap bench vision`.
pub fn run(args: Args) -> Result<()> {
    if args.n < 20 {
        bail!("--n must be at least 20");
    }
    // texton descriptor of a 120x80 patch (one thread)
    let mut rng = SplitMix(5);
    let imgs: Vec<image::RgbImage> = (0..20)
        .map(|_| {
            image::RgbImage::from_fn(120, 80, |_, _| {
                let v = (40.0 + 160.0 * rng.next_f64()) as u8;
                image::Rgb([v, v.saturating_sub(20), v / 2])
            })
        })
        .collect();
    let patches: Vec<PatchRef> = imgs.iter().map(Into::into).collect();
    let dict = TextonDictionary::fit(&TextonParams::default(), &patches)?;
    let reps = 200;
    let t = Instant::now();
    for i in 0..reps {
        std::hint::black_box(dict.histogram(patches[i % patches.len()])?);
    }
    let tex_ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
    println!("texton descriptor 120x80 (90 textons, 1 thread): {tex_ms:.3} ms per patch (target <= 2 ms: ratio {:.2})", tex_ms / 2.0);

    // data: from python when available, else generated here
    let dir: PathBuf =
        std::env::temp_dir().join(format!("slipmap-bench-vision-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let py = Command::new(&args.python)
        .arg("-c")
        .arg(PY)
        .arg(args.n.to_string())
        .arg(&dir)
        .arg(args.repeats.to_string())
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("OMP_NUM_THREADS", "1")
        .output();
    let anchor: Option<(f64, f64)> = match py {
        Ok(o) if o.status.success() => {
            let v: serde_json::Value =
                serde_json::from_slice(&o.stdout).context("parsing the python anchor's output")?;
            Some((
                v["fit_s"].as_f64().unwrap_or(f64::NAN),
                v["transform_s"].as_f64().unwrap_or(f64::NAN),
            ))
        }
        Ok(o) => {
            println!(
                "anchor skipped: {} failed: {}",
                args.python,
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
            None
        }
        Err(e) => {
            println!("anchor skipped: cannot run {}: {e}", args.python);
            None
        }
    };
    let (train, new) = if anchor.is_some() {
        (
            read_points(&dir.join("train.csv"))?,
            read_points(&dir.join("new.csv"))?,
        )
    } else {
        (swiss_roll_90d(args.n, 13), swiss_roll_90d(500, 14))
    };
    let _ = std::fs::remove_dir_all(&dir);
    println!(
        "Isomap 90-D Swiss roll, N = {}, k = 10, 2 components; median of {} (scikit-learn with 1 BLAS/OpenMP thread; slipmap uses {} rayon threads)",
        train.len(),
        args.repeats,
        rayon::current_num_threads()
    );
    for (name, lm) in [
        ("full", Landmarks::All),
        ("landmark 300", Landmarks::Count(300)),
    ] {
        let params = IsomapParams {
            landmarks: lm,
            ..IsomapParams::default()
        };
        let mut model = None;
        let fit_s = median_s(args.repeats, || {
            model = Some(params.fit(&train)?);
            Ok(())
        })?;
        let Some(iso) = model else { bail!("no fit") };
        let tr_s = median_s(args.repeats, || {
            iso.transform_batch(&new).map(|_| ()).map_err(Into::into)
        })?;
        match anchor {
            Some((sf, st)) => println!(
                "  {name:<13} fit {fit_s:.4} s (sklearn {sf:.4} s, {:.1}x faster)   transform 500: {tr_s:.4} s (sklearn {st:.4} s, {:.1}x faster)",
                sf / fit_s,
                st / tr_s
            ),
            None => println!("  {name:<13} fit {fit_s:.4} s   transform 500: {tr_s:.4} s"),
        }
    }
    Ok(())
}
