//! `slipmap train TABLE.csv --out model.json`: trains a terrain slip model on a sample table
//! (all rows, or one split) and writes it as versioned JSON (write to a temporary file, then rename).

use std::path::PathBuf;

use anyhow::{anyhow, bail, Context, Result};
use slipmap_learn::{ClassCount, ClassSelection, Scenario, SlipEm};

use crate::featurize::{featurize, FeatureKind};
use crate::table::{SampleRow, SampleTable, Split};

/// Command-line arguments of `slipmap train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample table (CSV, docs/DATASETS.md).
    pub table: PathBuf,
    /// Output model JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Train on this split only (`train` or `test`); default: all rows.
    #[arg(long, value_parser = ["train", "test"])]
    pub split: Option<String>,
    /// Appearance features: the table's f0.. columns, or computed from patches.
    #[arg(long, value_enum, default_value = "given")]
    pub features: FeatureKind,
    /// Training scenario (unsupervised, automatic, supervised).
    #[arg(long, default_value = "automatic")]
    pub scenario: String,
    /// EM settings shared with `slipmap eval`.
    #[command(flatten)]
    pub fit: FitArgs,
}

/// Runs `slipmap train`.
pub fn run(args: Args) -> Result<()> {
    let table = SampleTable::read(&args.table)?;
    let scenario: Scenario = args
        .scenario
        .parse()
        .map_err(|e| anyhow!("--scenario: {e}"))?;
    let want = args.split.as_deref().map(|s| {
        if s == "train" {
            Split::Train
        } else {
            Split::Test
        }
    });
    if want.is_some() && !table.has_split {
        bail!(
            "{}: line 1, column `split`: --split needs a split column",
            table.path.display()
        );
    }
    let rows: Vec<&SampleRow> = table
        .rows
        .iter()
        .filter(|r| want.is_none() || r.split == want)
        .collect();
    if rows.is_empty() {
        bail!(
            "{}: line 1, column `split`: no `{}` rows (empty split)",
            table.path.display(),
            args.split.as_deref().unwrap_or("any")
        );
    }
    let n_labels = table.label_names.len();
    let (classes, _) = args.fit.class_count(n_labels)?;
    if let ClassCount::Fixed(k) = classes {
        if rows.len() < k {
            bail!(
                "{}: line {}: {} rows, fewer than {k} classes",
                table.path.display(),
                rows[rows.len() - 1].line,
                rows.len()
            );
        }
    }
    if scenario == Scenario::Supervised {
        if let Some(r) = rows.iter().find(|r| r.label.is_none()) {
            bail!(
                "{}: line {}, column `label`: the supervised scenario needs a label on every row",
                table.path.display(),
                r.line
            );
        }
    }
    let (feats, _, spec) = featurize(args.features, &table, &rows, &[])?;
    let ds = table.dataset(&rows, &feats)?;
    let params = SlipEm::params(3)
        .classes(if scenario == Scenario::Supervised {
            ClassCount::Fixed(n_labels.max(1))
        } else {
            classes
        })
        .scenario(scenario)
        .n_restarts(args.fit.restarts)
        .seed(args.fit.seed)
        .nonneg(args.fit.nonneg)
        .sub_components(args.fit.sub_components)
        .class_selection(args.fit.selection()?)
        .outlier(args.fit.outlier == "on")
        .feature_spec(Some(spec));
    let mut model = params
        .fit(&ds)
        .with_context(|| format!("training on {}", table.path.display()))?;
    if scenario == Scenario::Supervised {
        model.summary_mut().class_names = table.label_names.clone();
    }
    let text = model.to_json()?;
    let tmp = args.out.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &args.out)
        .with_context(|| format!("renaming {} to {}", tmp.display(), args.out.display()))?;
    let s = model.summary();
    println!(
        "trained {} classes ({} scenario) on {} samples: log-likelihood {:.2}, {} iterations (restart {} of {}); wrote {}",
        model.n_classes(),
        scenario,
        s.n_samples,
        s.log_likelihood,
        s.n_iters,
        s.best_restart,
        s.n_restarts,
        args.out.display()
    );
    for (j, c) in model.classes().iter().enumerate() {
        let curve: Vec<String> = [0.0, 10.0, 20.0]
            .iter()
            .map(|y| format!("{:.1}", model.slip_curve_pct(j, *y)))
            .collect();
        println!(
            "  class {j}: prior {:.3}, mean {:?}, slip at 0/10/20 deg = {} %, sigma {:.2} %",
            c.prior,
            c.mean,
            curve.join("/"),
            c.slip_var_pct2.sqrt()
        );
    }
    Ok(())
}

/// EM settings shared by `slipmap train` and `slipmap eval`.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// Number of terrain classes, or `auto` / `auto:MIN-MAX` (chosen by `--class-selection`);
    /// default: the number of distinct labels (else 3).
    #[arg(long)]
    pub classes: Option<String>,
    /// How `--classes auto` chooses K: `bic` or `slip_cv` (time-blocked cross-validated slip
    /// error of the paper's EM).
    #[arg(long, default_value = "bic", value_parser = ["bic", "slip_cv"])]
    pub class_selection: String,
    /// k-means++ restarts per fit.
    #[arg(long, default_value_t = 10)]
    pub restarts: usize,
    /// Seed (in `eval`, run r uses seed + r).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Constrain slip-curve coefficients to be non-negative.
    #[arg(long)]
    pub nonneg: bool,
    /// Uniform outlier component for non-modelled slip events (`on` or `off`).
    #[arg(long, default_value = "on", value_parser = ["on", "off"])]
    pub outlier: String,
    /// Appearance components per class in the automatic scenario's class search (1 = the
    /// paper's joint EM with one Gaussian per class).
    #[arg(long, default_value_t = 8)]
    pub sub_components: usize,
}

impl FitArgs {
    /// The `--class-selection` value.
    pub fn selection(&self) -> Result<ClassSelection> {
        self.class_selection
            .parse()
            .map_err(|e| anyhow!("--class-selection: {e}"))
    }

    /// The class count from `--classes`, else the number of distinct labels (else 3), and where
    /// it came from (`--classes`, the table's labels, `default`).
    pub fn class_count(&self, n_labels: usize) -> Result<(ClassCount, &'static str)> {
        Ok(match &self.classes {
            Some(c) => (
                c.parse().map_err(|e| anyhow!("--classes: {e}"))?,
                "--classes",
            ),
            None if n_labels > 0 => (
                ClassCount::Fixed(n_labels),
                "distinct labels of the table, train and test rows",
            ),
            None => (ClassCount::Fixed(3), "default"),
        })
    }
}
