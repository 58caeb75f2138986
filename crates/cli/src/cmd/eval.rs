//! `slipmap eval TABLE.csv`: trains each run's `train` split with the scenarios of paper
//! Table I (unsupervised, automatic, supervised), predicts its `test` split and reports the
//! mean class error (learnt classes matched to labels by the Hungarian algorithm for the
//! unsupervised and automatic scenarios), slip MAE and RMSE, and the gap closed by automatic
//! supervision (docs/DATASETS.md), and the coverage and width of the model's 90 % slip
//! interval on the test split (nominal, and calibrated split-conformally on its first half).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;
use slipmap_learn::{
    class_error_pct, matched_class_error_pct, slip_mae_pct, slip_rmse_pct, ClassCount,
    ClassSelection, Scenario, SlipEm,
};

use crate::cmd::train::FitArgs;
use crate::featurize::{featurize, FeatureKind};
use crate::table::{SampleRow, SampleTable, Split};

/// Command-line arguments of `slipmap eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample table (CSV, docs/DATASETS.md).
    pub table: PathBuf,
    /// Appearance features: the table's f0.. columns, or computed from patches.
    #[arg(long, value_enum, default_value = "given")]
    pub features: FeatureKind,
    /// Comma-separated scenarios to run.
    #[arg(
        long,
        default_value = "unsupervised,automatic,supervised",
        value_delimiter = ','
    )]
    pub scenarios: Vec<String>,
    /// EM settings shared with `slipmap train`.
    #[command(flatten)]
    pub fit: FitArgs,
    /// Write the scores as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Scores of one scenario on one run.
#[derive(Clone, Copy, Debug, Default)]
struct Score {
    class_error_pct: f64,
    slip_mae_pct: f64,
    slip_rmse_pct: f64,
    /// Interval coverage (%) and mean width (points): the model's nominal 90 % interval on every
    /// test row, and that interval widened by the split-conformal margin of the first half of
    /// the test rows, on the second half.
    interval: [f64; 4],
}

/// Nominal coverage of the 90 % interval.
const INTERVAL_COVERAGE: f64 = 0.9;

/// `[nominal coverage %, nominal width, calibrated coverage %, calibrated width]` of the
/// intervals `iv` against the measured slips `z` (rows in table order).
fn interval_scores(iv: &[[f64; 2]], z: &[f64]) -> [f64; 4] {
    let n = iv.len().min(z.len());
    if n < 4 {
        return [f64::NAN; 4];
    }
    let cover = |rows: std::ops::Range<usize>, e: f64| {
        let m = rows.len() as f64;
        let (mut hit, mut width) = (0.0, 0.0);
        for i in rows {
            let [lo, hi] = iv[i];
            hit += f64::from(u8::from(lo - e <= z[i] && z[i] <= hi + e));
            width += hi - lo + 2.0 * e;
        }
        (100.0 * hit / m, width / m)
    };
    let (nc, nw) = cover(0..n, 0.0);
    let half = n / 2;
    let mut s: Vec<f64> = (0..half)
        .map(|i| (iv[i][0] - z[i]).max(z[i] - iv[i][1]))
        .collect();
    s.sort_by(f64::total_cmp);
    // split-conformal rank: ceil((n + 1) c)-th smallest score
    let k = ((half as f64 + 1.0) * INTERVAL_COVERAGE).ceil() as usize;
    let e = s[k.clamp(1, half) - 1];
    let (cc, cw) = cover(half..n, e);
    [nc, nw, cc, cw]
}

/// Runs `slipmap eval`.
pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let table = SampleTable::read(&args.table)?;
    let scenarios: Vec<Scenario> = args
        .scenarios
        .iter()
        .map(|s| {
            s.parse::<Scenario>()
                .map_err(|e| anyhow!("--scenarios: {e}"))
        })
        .collect::<Result<_>>()?;
    if scenarios.is_empty() {
        bail!("--scenarios: give at least one of unsupervised, automatic, supervised");
    }
    if !table.has_split {
        bail!(
            "{}: line 1, column `split`: `slipmap eval` needs a split column (train/test)",
            table.path.display()
        );
    }
    let n_labels = table.label_names.len();
    // Where K came from is reported: without --classes the unsupervised and automatic
    // scenarios are told the number of terrains, which they could not know on a robot.
    let (classes, classes_from) = args.fit.class_count(n_labels)?;
    let selection = args.fit.selection()?;
    if scenarios.contains(&Scenario::Supervised) && !table.has_label {
        bail!(
            "{}: line 1, column `label`: the supervised scenario needs a label column",
            table.path.display()
        );
    }
    let runs = table.runs();
    let mut jobs = Vec::new();
    for (run, idx) in &runs {
        let train: Vec<&SampleRow> = idx
            .iter()
            .map(|i| &table.rows[*i])
            .filter(|r| r.split == Some(Split::Train))
            .collect();
        let test: Vec<&SampleRow> = idx
            .iter()
            .map(|i| &table.rows[*i])
            .filter(|r| r.split == Some(Split::Test))
            .collect();
        let first_line = table.rows[idx[0]].line;
        for (name, rows) in [("train", &train), ("test", &test)] {
            if rows.is_empty() {
                bail!(
                    "{}: line {first_line}, column `split`: run {run} has no `{name}` rows (empty split)",
                    table.path.display()
                );
            }
        }
        if let ClassCount::Fixed(k) = classes {
            if train.len() < k {
                bail!(
                    "{}: line {}, column `split`: run {run} has {} train rows, fewer than {k} classes",
                    table.path.display(),
                    train[0].line,
                    train.len()
                );
            }
        }
        if scenarios.contains(&Scenario::Supervised) {
            if let Some(r) = train.iter().chain(&test).find(|r| r.label.is_none()) {
                bail!(
                    "{}: line {}, column `label`: empty label (the supervised scenario needs every label)",
                    table.path.display(),
                    r.line
                );
            }
        }
        jobs.push((*run, train, test));
    }
    let outlier = args.fit.outlier == "on";
    let per_run: Vec<Vec<Score>> = jobs
        .par_iter()
        .map(|(run, train, test)| -> Result<Vec<Score>> {
            let (ftrain, ftest, spec) = featurize(args.features, &table, train, test)?;
            let ds = table.dataset(train, &ftrain)?;
            let truth: Vec<usize> = test
                .iter()
                .map(|r| table.label_index(r).unwrap_or(0))
                .collect();
            let slip_truth: Vec<f64> = test.iter().map(|r| r.score_slip_pct()).collect();
            let mut out = Vec::new();
            for sc in &scenarios {
                let k_sup = ClassCount::Fixed(n_labels.max(1));
                let params = SlipEm::params(3)
                    .classes(if *sc == Scenario::Supervised {
                        k_sup
                    } else {
                        classes
                    })
                    .scenario(*sc)
                    .n_restarts(args.fit.restarts)
                    .seed(args.fit.seed.wrapping_add(*run as u64))
                    .nonneg(args.fit.nonneg)
                    .sub_components(args.fit.sub_components)
                    .class_selection(selection)
                    .outlier(outlier)
                    .feature_spec(Some(spec.clone()));
                let model = params
                    .fit(&ds)
                    .with_context(|| format!("run {run}, scenario {sc}"))?;
                let mut pred_class = Vec::with_capacity(test.len());
                let mut pred_slip = Vec::with_capacity(test.len());
                let mut intervals = Vec::with_capacity(test.len());
                for f in &ftest {
                    let i = pred_class.len();
                    let p = model
                        .predict(f, test[i].slope_deg)
                        .with_context(|| format!("run {run}: predicting line {}", test[i].line))?;
                    pred_class.push(p.class);
                    pred_slip.push(p.slip_pct);
                    intervals.push(p.distribution.interval_pct(INTERVAL_COVERAGE));
                }
                let class_error_pct = if !table.has_label {
                    f64::NAN
                } else if *sc == Scenario::Supervised {
                    class_error_pct(&truth, &pred_class)
                } else {
                    matched_class_error_pct(&truth, &pred_class, model.n_classes().max(n_labels))
                };
                out.push(Score {
                    class_error_pct,
                    slip_mae_pct: slip_mae_pct(&slip_truth, &pred_slip),
                    slip_rmse_pct: slip_rmse_pct(&slip_truth, &pred_slip),
                    interval: interval_scores(&intervals, &slip_truth),
                });
            }
            Ok(out)
        })
        .collect::<Result<_>>()?;
    let n_runs = per_run.len() as f64;
    let mean =
        |s: usize, f: fn(&Score) -> f64| per_run.iter().map(|r| f(&r[s])).sum::<f64>() / n_runs;
    let means: Vec<Score> = (0..scenarios.len())
        .map(|s| Score {
            class_error_pct: mean(s, |x| x.class_error_pct),
            slip_mae_pct: mean(s, |x| x.slip_mae_pct),
            slip_rmse_pct: mean(s, |x| x.slip_rmse_pct),
            interval: [0, 1, 2, 3]
                .map(|k| per_run.iter().map(|r| r[s].interval[k]).sum::<f64>() / n_runs),
        })
        .collect();
    let get = |sc: Scenario| scenarios.iter().position(|s| *s == sc).map(|i| means[i]);
    let gap = match (
        get(Scenario::Unsupervised),
        get(Scenario::Automatic),
        get(Scenario::Supervised),
    ) {
        (Some(u), Some(a), Some(s)) => Some((
            100.0 * (u.slip_mae_pct - a.slip_mae_pct) / (u.slip_mae_pct - s.slip_mae_pct),
            100.0 * (u.class_error_pct - a.class_error_pct)
                / (u.class_error_pct - s.class_error_pct),
        )),
        _ => None,
    };
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{} ({} runs, features {}, classes {} from {classes_from})",
        table.path.display(),
        per_run.len(),
        args.features.name(),
        class_text(classes, selection)
    );
    println!(
        "{:<14} {:>15} {:>12} {:>13} {:>22} {:>22}",
        "scenario",
        "class_error_%",
        "slip_mae_%",
        "slip_rmse_%",
        "90% interval cov/width",
        "calibrated cov/width"
    );
    for (sc, m) in scenarios.iter().zip(&means) {
        let iv = m.interval;
        println!(
            "{:<14} {:>15.2} {:>12.2} {:>13.2} {:>13.1} % {:>6.1} {:>13.1} % {:>6.1}",
            sc.name(),
            m.class_error_pct,
            m.slip_mae_pct,
            m.slip_rmse_pct,
            iv[0],
            iv[1],
            iv[2],
            iv[3]
        );
    }
    println!("(calibrated: widened by the split-conformal margin of each run's first half of test rows, scored on the second half)");
    if let Some((g_slip, g_class)) = gap {
        println!("gap closed by automatic supervision: slip MAE {g_slip:.1} %, class error {g_class:.1} %");
    }
    println!("({seconds:.2} s)");
    if let Some(out) = &args.json {
        let num = |v: f64| {
            if v.is_finite() {
                serde_json::json!(v)
            } else {
                serde_json::Value::Null
            }
        };
        let mut sc_json = serde_json::Map::new();
        for (sc, m) in scenarios.iter().zip(&means) {
            sc_json.insert(
                sc.name().into(),
                serde_json::json!({
                    "class_error_pct": num(m.class_error_pct),
                    "slip_mae_pct": num(m.slip_mae_pct),
                    "slip_rmse_pct": num(m.slip_rmse_pct),
                    "interval": {
                        "nominal_pct": 100.0 * INTERVAL_COVERAGE,
                        "coverage_pct": num(m.interval[0]),
                        "mean_width_pct": num(m.interval[1]),
                        "calibrated_coverage_pct": num(m.interval[2]),
                        "calibrated_mean_width_pct": num(m.interval[3]),
                    },
                }),
            );
        }
        let classes_json = match classes {
            ClassCount::Fixed(k) => serde_json::json!(k),
            ClassCount::Auto { .. } => serde_json::json!(class_text(classes, selection)),
        };
        let j = serde_json::json!({
            "dataset": table.path.display().to_string(),
            "features": args.features.name(),
            "classes": classes_json,
            "classes_from": classes_from,
            "runs": per_run.len(),
            "scenarios": sc_json,
            "gap_closed_pct": gap.map_or(serde_json::Value::Null, |(a, b)| serde_json::json!({"slip_mae": num(a), "class_error": num(b)})),
            "seconds": seconds,
        });
        std::fs::write(out, serde_json::to_string_pretty(&j)? + "\n")
            .with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}

fn class_text(c: ClassCount, selection: ClassSelection) -> String {
    match c {
        ClassCount::Fixed(k) => k.to_string(),
        ClassCount::Auto { min, max } => format!("auto:{min}-{max} by {}", selection.name()),
    }
}
