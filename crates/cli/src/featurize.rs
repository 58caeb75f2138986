//! Appearance features of sample-table rows for `slipmap eval`, `train` and `predict`: the
//! table's own `f0..` columns, or a featurizer (rg, texton, ground) fitted on one run's training
//! patches (see the plug-in contract in the `table` module of the library).

use anyhow::{bail, Context, Result};
use slipmap::table::{cell_err, SampleRow, SampleTable};
use slipmap_learn::FeatureSpec;

/// Feature source of `--features`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FeatureKind {
    /// The table's `f0, f1, ...` columns.
    Given,
    /// Mean normalised (r, g) of each patch.
    Rg,
    /// Texton histogram reduced by Isomap.
    Texton,
    /// Ground-patch statistics (brightness, contrast, blotchiness) of the crop, grey.
    Ground,
    /// Ground-patch statistics plus normalised chromaticity of the mean colour (spelled as the
    /// `features` parameter; `ground-colour` is accepted too).
    #[value(name = "ground_colour", alias = "ground-colour")]
    GroundColour,
}

impl FeatureKind {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            FeatureKind::Given => "given",
            FeatureKind::Rg => "rg",
            FeatureKind::Texton => "texton",
            FeatureKind::Ground => "ground",
            FeatureKind::GroundColour => "ground_colour",
        }
    }
}

/// Features of one run's train and test rows plus the spec to save in the model (see the
/// module docs for the plug-in contract).
pub fn featurize(
    kind: FeatureKind,
    table: &SampleTable,
    train: &[&SampleRow],
    test: &[&SampleRow],
) -> Result<crate::cmd::features::RunFeatures> {
    match kind {
        FeatureKind::Given => {
            if table.n_features == 0 {
                return Err(cell_err(
                    &table.path,
                    1,
                    "f0",
                    "`--features given` needs columns f0, f1, ...",
                ));
            }
            let f =
                |rows: &[&SampleRow]| rows.iter().map(|r| r.features.clone()).collect::<Vec<_>>();
            Ok((
                f(train),
                f(test),
                FeatureSpec {
                    kind: "given".into(),
                    dim: table.n_features,
                    state: serde_json::Value::Null,
                },
            ))
        }
        FeatureKind::Rg | FeatureKind::Texton | FeatureKind::Ground | FeatureKind::GroundColour => {
            crate::cmd::features::featurize_runs(kind.name(), table, train, test)
        }
    }
}

/// Features of `rows` for a saved model: the table's `f0..` for `given`, or the model's
/// fitted featurizer (texton dictionary, Isomap) applied out of sample for `rg`/`texton`.
pub fn featurize_with_spec(
    spec: Option<&FeatureSpec>,
    table: &SampleTable,
    rows: &[&SampleRow],
) -> Result<Vec<Vec<f64>>> {
    match spec.map(|s| s.kind.as_str()) {
        None | Some("given") => Ok(featurize(FeatureKind::Given, table, &[], rows)?.1),
        Some("rg") | Some("texton") | Some("ground") | Some("ground_colour") => {
            let state = spec.map(|s| s.state.clone()).unwrap_or_default();
            let fz: slipmap_vision::Featurizer = serde_json::from_value(state)
                .context("the model's feature spec does not hold a valid featurizer")?;
            rows.iter()
                .map(|r| {
                    let patch = crate::cmd::features::load_patch(table, r)?;
                    fz.transform(patch.view())
                        .map_err(|e| cell_err(&table.path, r.line, "patch", e))
                })
                .collect()
        }
        Some(other) => bail!("unknown feature kind `{other}` in the model"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn table(text: &str) -> Result<SampleTable> {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        SampleTable::read(f.path())
    }

    const HEAD: &str = "run,split,f0,f1,slope_deg,slip_pct,label\n";

    #[test]
    fn rg_needs_a_patch_column() {
        let t = table(&format!("{HEAD}0,train,0.1,0.2,3,4,sand\n")).unwrap();
        let rows: Vec<&SampleRow> = t.rows.iter().collect();
        let e = featurize(FeatureKind::Rg, &t, &rows, &rows)
            .unwrap_err()
            .to_string();
        assert!(e.contains("patch"), "{e}");
        assert_eq!(
            featurize(FeatureKind::Given, &t, &rows, &rows).unwrap().0[0],
            vec![0.1, 0.2]
        );
    }

    #[test]
    fn feature_kinds_parse_as_the_parameter_spells_them() {
        use clap::ValueEnum;
        for (text, kind) in [
            ("ground_colour", FeatureKind::GroundColour),
            ("ground-colour", FeatureKind::GroundColour),
            ("ground", FeatureKind::Ground),
            ("texton", FeatureKind::Texton),
        ] {
            assert_eq!(FeatureKind::from_str(text, false), Ok(kind), "{text}");
            assert_eq!(
                FeatureKind::from_str(kind.name(), false),
                Ok(kind),
                "{}",
                kind.name()
            );
        }
        assert!(FeatureKind::from_str("groundcolour", false).is_err());
    }
}
