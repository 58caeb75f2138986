//! `slipmap replay --table FILE`: the replay's samples as a sample table (docs/DATASETS.md
//! columns), so `slipmap eval` and `slipmap train` can study what the robot learnt from.
//!
//! Rows are in stamp order; `split` is `train` for the first half and `test` for the rest (the
//! split replay's own scenario scores use). With the simulator's truth in the bag, `label` is the
//! true terrain and `slip_true_pct` the noise-free curve slip at the traversal's true slope.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};

use super::replay::{truth_of, ReplayRun};

/// Writes `run`'s samples to `path` as a sample table; returns the number of rows.
pub fn write_table(path: &Path, run: &ReplayRun) -> Result<usize> {
    let d = run.samples.first().map_or(0, |s| s.features.len());
    let names = |class: usize| -> String {
        run.truth_curves
            .as_ref()
            .and_then(|c| c.curves.iter().find(|t| usize::from(t.class_id) == class))
            .map(|t| t.terrain.replace([',', '"', '\n'], "_"))
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| format!("class_{class}"))
    };
    let truth: Vec<_> = run.samples.iter().map(|s| truth_of(s, run)).collect();
    let has_truth = truth.iter().any(Option::is_some);
    let mut out = String::from("run,split,slope_deg,slip_pct");
    if has_truth {
        out.push_str(",label,slip_true_pct");
    }
    for a in 0..d {
        out.push_str(&format!(",f{a}"));
    }
    out.push('\n');
    let split = run.samples.len() / 2;
    let mut n = 0;
    for (i, (s, t)) in run.samples.iter().zip(&truth).enumerate() {
        // A row the reader would refuse (a missing truth, another feature count, a non-finite
        // value) is left out rather than written.
        if s.features.len() != d || !(s.slope_deg.is_finite() && s.slip_pct.is_finite()) {
            continue;
        }
        if s.features.iter().any(|v| !v.is_finite()) || (has_truth && t.is_none()) {
            continue;
        }
        let tag = if i < split { "train" } else { "test" };
        out.push_str(&format!("0,{tag},{},{}", s.slope_deg, s.slip_pct));
        if let Some(t) = t {
            out.push_str(&format!(",{},{}", names(t.class), t.curve_pct));
        }
        for v in &s.features {
            out.push_str(&format!(",{v}"));
        }
        out.push('\n');
        n += 1;
    }
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(out.as_bytes()))
        .with_context(|| format!("writing the sample table {}", path.display()))?;
    Ok(n)
}
