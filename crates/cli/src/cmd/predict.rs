//! `slipmap predict model.json TABLE.csv [--out CSV]`: terrain class (vision only), its
//! probability, slip from that class's curve (paper rule), and the mixture-of-experts mean and
//! predictive standard deviation, for every row of a sample table.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use slipmap_learn::SlipModel;

use crate::featurize::featurize_with_spec;
use crate::table::{SampleRow, SampleTable};

/// Command-line arguments of `slipmap predict`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model JSON written by `slipmap train`.
    pub model: PathBuf,
    /// Sample table (CSV); `slip_pct` is read but not used.
    pub table: PathBuf,
    /// Output CSV (default: standard output).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `slipmap predict`.
pub fn run(args: Args) -> Result<()> {
    let text = std::fs::read_to_string(&args.model)
        .with_context(|| format!("reading model {}", args.model.display()))?;
    let model = SlipModel::from_json(&text)
        .with_context(|| format!("loading model {}", args.model.display()))?;
    let table = SampleTable::read(&args.table)?;
    let given = matches!(
        model.feature_spec().map(|s| s.kind.as_str()),
        None | Some("given")
    );
    if given && table.n_features != model.n_features() {
        bail!(
            "{}: line 1, column `f{}`: the table has {} features, the model {}",
            table.path.display(),
            table.n_features.min(model.n_features()),
            table.n_features,
            model.n_features()
        );
    }
    let rows: Vec<&SampleRow> = table.rows.iter().collect();
    let feats = featurize_with_spec(model.feature_spec(), &table, &rows)?;
    let names = &model.summary().class_names;
    let mut out: Box<dyn Write> = match &args.out {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    writeln!(
        out,
        "line,run,class,class_name,class_prob,slip_pct,slip_mean_pct,slip_std_pct"
    )?;
    for (r, f) in rows.iter().zip(&feats) {
        let p = model
            .predict(f, r.slope_deg)
            .with_context(|| format!("{}: line {}", table.path.display(), r.line))?;
        let name = names.get(p.class).map_or("", String::as_str);
        writeln!(
            out,
            "{},{},{},{},{:.6},{:.4},{:.4},{:.4}",
            r.line, r.run, p.class, name, p.class_prob, p.slip_pct, p.slip_mean_pct, p.slip_std_pct
        )?;
    }
    out.flush()?;
    Ok(())
}
