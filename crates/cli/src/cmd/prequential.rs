//! `slipmap prequential TABLE.csv [--params FILE] [-p name:=value]`: the node's learning as the
//! robot lives it, on a sample table in stamp order: train with the node's training parameters
//! on the first `n` rows (`min_train_samples`, then every `retrain_every_samples`), predict the
//! next `retrain_every_samples` rows from their appearance and slope (the mixture-of-experts
//! mean the costmap publishes), score them against `slip_true_pct` (else the measured slip).
//! Printed next to it, on the same rows: one slip curve for every terrain (the learned
//! terrain-blind baseline: the same training with one class), the training slip's mean and,
//! when every row has a `label`, the paper's human-supervised baseline (the same training with
//! the true labels, predicting from appearance too).
//!
//! A replay writes such a table with `slipmap replay BAG --table FILE`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use slipmap_learn::{ClassCount, Scenario, SlipDataset, SlipModel};
use slipmap_pipeline::em_params;

use crate::cmd::replay::load_params;
use crate::table::{SampleRow, SampleTable};

/// Command-line arguments of `slipmap prequential`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample table (CSV, docs/DATASETS.md) in stamp order with f0.. feature columns.
    pub table: PathBuf,
    /// ROS 2 params file with the node's training parameters (default: the built-in defaults).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Parameter overrides `name:=value`.
    #[arg(short = 'p', long = "param")]
    pub overrides: Vec<String>,
    /// Write the figures as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Mean absolute error (%) running sums.
#[derive(Debug, Clone, Copy, Default)]
struct Mae {
    sum: f64,
    n: usize,
}

impl Mae {
    fn add(&mut self, predicted: f64, truth: f64) {
        self.sum += (predicted - truth).abs();
        self.n += 1;
    }
    fn get(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

fn fmt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "n/a".into())
}

fn dataset(rows: &[&SampleRow]) -> Result<SlipDataset> {
    let d = rows.first().map_or(0, |r| r.features.len());
    let feats: Vec<f64> = rows.iter().flat_map(|r| r.features.clone()).collect();
    let slope = rows.iter().map(|r| r.slope_deg).collect();
    let slip = rows.iter().map(|r| r.slip_pct).collect();
    Ok(SlipDataset::new(d, feats, slope, slip)?)
}

/// Runs `slipmap prequential`.
pub fn run(args: Args) -> Result<()> {
    let params = load_params(args.params.as_deref(), &args.overrides)?;
    let table = SampleTable::read(&args.table)?;
    if table.n_features == 0 {
        bail!(
            "{}: line 1, column `f0`: prequential needs the f0.. feature columns",
            table.path.display()
        );
    }
    let rows: Vec<&SampleRow> = table.rows.iter().collect();
    let first = (params.min_train_samples.max(1)) as usize;
    let every = (params.retrain_every_samples.max(1)) as usize;
    if rows.len() <= first {
        bail!(
            "{}: {} rows, none left to predict after the first {first} (min_train_samples)",
            table.path.display(),
            rows.len()
        );
    }
    let node = em_params(&params, Scenario::Automatic);
    let mut one = node.clone();
    one.classes = ClassCount::Fixed(1);
    let labels: Option<Vec<usize>> = rows.iter().map(|r| table.label_index(r)).collect();
    let mut sup = em_params(&params, Scenario::Supervised);
    sup.classes = ClassCount::Fixed(table.label_names.len().max(1));
    println!(
        "{}: {} rows; train on the first n (from {first}, every {every}), predict the next {every}; MAE % against {}",
        table.path.display(),
        rows.len(),
        if rows.iter().all(|r| r.slip_true_pct.is_some()) {
            "slip_true_pct"
        } else {
            "the measured slip (no slip_true_pct)"
        }
    );
    println!(
        "{:>6} {:>3} {:>9} {:>9} {:>9} {:>10}",
        "n", "K", "slipmap", "one-curve", "mean", "supervised"
    );
    let (mut all, mut all_one, mut all_mean) = (Mae::default(), Mae::default(), Mae::default());
    let mut all_sup = Mae::default();
    let mut steps = Vec::new();
    let mut n = first;
    while n < rows.len() {
        let train = dataset(&rows[..n])?;
        let model = node
            .fit(&train)
            .with_context(|| format!("training on the first {n} rows"))?;
        let pooled = one
            .fit(&train)
            .with_context(|| format!("training one curve on the first {n} rows"))?;
        // Supervised: every class present in the first n rows (labels re-indexed to 0..k).
        let supervised = match &labels {
            Some(l) => {
                let mut seen: Vec<usize> = l[..n].to_vec();
                seen.sort_unstable();
                seen.dedup();
                let relabel: Vec<usize> = l[..n]
                    .iter()
                    .map(|c| seen.binary_search(c).unwrap_or(0))
                    .collect();
                let mut p = sup.clone();
                p.classes = ClassCount::Fixed(seen.len());
                let ds = train.clone().with_labels(relabel)?;
                Some(p.fit(&ds).with_context(|| {
                    format!("training with the true labels on the first {n} rows")
                })?)
            }
            None => None,
        };
        let mean = rows[..n].iter().map(|r| r.slip_pct).sum::<f64>() / n as f64;
        let (mut m, mut m_one, mut m_mean) = (Mae::default(), Mae::default(), Mae::default());
        let mut m_sup = Mae::default();
        for r in &rows[n..(n + every).min(rows.len())] {
            let t = r.score_slip_pct();
            let p = predict(&model, r)?;
            let q = predict(&pooled, r)?;
            m.add(p, t);
            m_one.add(q, t);
            m_mean.add(mean, t);
            if let Some(s) = &supervised {
                let v = predict(s, r)?;
                m_sup.add(v, t);
                all_sup.add(v, t);
            }
            all.add(p, t);
            all_one.add(q, t);
            all_mean.add(mean, t);
        }
        steps.push(serde_json::json!({
            "n_train": n,
            "classes": model.n_classes(),
            "slipmap_mae_pct": m.get(),
            "one_curve_mae_pct": m_one.get(),
            "mean_mae_pct": m_mean.get(),
            "supervised_mae_pct": m_sup.get(),
        }));
        println!(
            "{n:>6} {:>3} {:>9} {:>9} {:>9} {:>10}",
            model.n_classes(),
            fmt(m.get()),
            fmt(m_one.get()),
            fmt(m_mean.get()),
            fmt(m_sup.get())
        );
        n += every;
    }
    println!(
        "{:>6} {:>3} {:>9} {:>9} {:>9} {:>10}   ({} predictions; ratio to one-curve {})",
        "all",
        "",
        fmt(all.get()),
        fmt(all_one.get()),
        fmt(all_mean.get()),
        fmt(all_sup.get()),
        all.n,
        fmt(all.get().zip(all_one.get()).map(|(a, b)| a / b))
    );
    if let Some(p) = &args.json {
        let j = serde_json::json!({
            "table": table.path.display().to_string(),
            "rows": rows.len(),
            "retrain_every_samples": every,
            "predictions": all.n,
            "slipmap_mae_pct": all.get(),
            "one_curve_mae_pct": all_one.get(),
            "mean_mae_pct": all_mean.get(),
            "supervised_mae_pct": all_sup.get(),
            "steps": steps,
        });
        let text = serde_json::to_string_pretty(&j)? + "\n";
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

fn predict(model: &SlipModel, r: &SampleRow) -> Result<f64> {
    Ok(model
        .predict(&r.features, r.slope_deg)
        .with_context(|| format!("predicting line {}", r.line))?
        .slip_mean_pct)
}
