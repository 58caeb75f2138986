//! Sample-table CSV reader (format: docs/DATASETS.md) for `slipmap eval`, `train` and
//! `predict`. Every malformed cell is an error naming the file, the line and the column.
//!
//! # How image featurization plugs in (`--features rg|texton`)
//! Rows keep the optional `patch` (path relative to [`SampleTable::folder`]) and the crop
//! `patch_x/y/w/h` in pixels. The vision side provides, in `crate::cmd::features`,
//! ```text
//! pub fn featurize_runs(kind: &str, table: &SampleTable, train: &[&SampleRow], test: &[&SampleRow])
//!     -> anyhow::Result<(Vec<Vec<f64>>, Vec<Vec<f64>>, slipmap_learn::FeatureSpec)>
//! ```
//! which learns whatever it needs (texton dictionary, Isomap) from the `train` rows of ONE run
//! only, and returns one feature vector per train row and per test row (same order) plus the
//! spec to store in the model. The binary's `featurize` module is the single call site: it
//! returns the `f0..` columns for `given` and calls `featurize_runs` for `rg`/`texton`; for
//! prediction with a saved model it restores the fitted `slipmap_vision::Featurizer` from the
//! model's `FeatureSpec::state` and embeds the rows out of sample.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use slipmap_learn::SlipDataset;

/// Which split a row belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Split {
    /// Training row.
    Train,
    /// Test row.
    Test,
}

/// One parsed row of a sample table.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleRow {
    /// 1-based line number in the file (header is line 1).
    pub line: u64,
    /// Repetition id (`run`, default 0).
    pub run: i64,
    /// `split` (train/test), if the column exists.
    pub split: Option<Split>,
    /// Longitudinal slope (degrees, uphill positive).
    pub slope_deg: f64,
    /// Measured slip (%).
    pub slip_pct: f64,
    /// Given features `f0, f1, ...` (empty when the table has none).
    pub features: Vec<f64>,
    /// Patch image path relative to the table's folder.
    pub patch: Option<String>,
    /// Crop of the patch `[x, y, w, h]` in pixels (None: whole image).
    pub patch_crop_px: Option<[u32; 4]>,
    /// True terrain name.
    pub label: Option<String>,
    /// Noise-free slip for scoring (%).
    pub slip_true_pct: Option<f64>,
}

impl SampleRow {
    /// Slip to score predictions against (%): `slip_true_pct` or else `slip_pct`.
    pub fn score_slip_pct(&self) -> f64 {
        self.slip_true_pct.unwrap_or(self.slip_pct)
    }
}

/// A parsed sample table.
#[derive(Clone, Debug)]
pub struct SampleTable {
    /// Path of the CSV file.
    pub path: PathBuf,
    /// Folder of the CSV file (patch paths are relative to it).
    pub folder: PathBuf,
    /// Number of given features (`f0..`), 0 if none.
    pub n_features: usize,
    /// Whether the table has a `patch` column.
    pub has_patch: bool,
    /// Whether the table has a `split` column.
    pub has_split: bool,
    /// Whether the table has a `label` column.
    pub has_label: bool,
    /// Rows in file order.
    pub rows: Vec<SampleRow>,
    /// Sorted distinct label names (class index = position).
    pub label_names: Vec<String>,
}

/// The error for a bad cell: file, 1-based line and column name, then the message.
pub fn cell_err(path: &Path, line: u64, col: &str, msg: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("{}: line {line}, column `{col}`: {msg}", path.display())
}

impl SampleTable {
    /// Reads and validates a sample table.
    pub fn read(path: &Path) -> Result<Self> {
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_path(path)
            .with_context(|| format!("opening sample table {}", path.display()))?;
        let headers = rdr
            .headers()
            .with_context(|| format!("{}: line 1: reading the header", path.display()))?
            .clone();
        let col = |name: &str| headers.iter().position(|h| h == name);
        let need = |name: &str| {
            col(name).ok_or_else(|| {
                cell_err(path, 1, name, "required column is missing from the header")
            })
        };
        let c_slope = need("slope_deg")?;
        let c_slip = need("slip_pct")?;
        let c_run = col("run");
        let c_split = col("split");
        let c_label = col("label");
        let c_true = col("slip_true_pct");
        let c_patch = col("patch");
        let crop_cols: Vec<Option<usize>> = ["patch_x", "patch_y", "patch_w", "patch_h"]
            .iter()
            .map(|c| col(c))
            .collect();
        let mut f_cols = Vec::new();
        while let Some(c) = col(&format!("f{}", f_cols.len())) {
            f_cols.push(c);
        }
        if f_cols.is_empty() && c_patch.is_none() {
            return Err(cell_err(
                path,
                1,
                "f0",
                "the table needs feature columns f0, f1, ... or a `patch` column",
            ));
        }
        let mut rows = Vec::new();
        for (i, rec) in rdr.records().enumerate() {
            // One line per record (the csv crate's own line count is off by one on CRLF files).
            let line = i as u64 + 2;
            let rec = rec.map_err(|e| anyhow!("{}: line {line}: {e}", path.display()))?;
            let get = |c: usize, name: &str| -> Result<&str> {
                rec.get(c).ok_or_else(|| {
                    cell_err(
                        path,
                        line,
                        name,
                        "missing cell (row is shorter than the header)",
                    )
                })
            };
            let num = |c: usize, name: &str| -> Result<f64> {
                let s = get(c, name)?;
                let v: f64 = s
                    .parse()
                    .map_err(|_| cell_err(path, line, name, format!("`{s}` is not a number")))?;
                if !v.is_finite() {
                    return Err(cell_err(
                        path,
                        line,
                        name,
                        format!("`{s}` is not a finite number"),
                    ));
                }
                Ok(v)
            };
            let run = match c_run {
                Some(c) => {
                    let s = get(c, "run")?;
                    s.parse::<i64>().map_err(|_| {
                        cell_err(path, line, "run", format!("`{s}` is not an integer"))
                    })?
                }
                None => 0,
            };
            let split = match c_split {
                Some(c) => match get(c, "split")? {
                    "train" => Some(Split::Train),
                    "test" => Some(Split::Test),
                    s => {
                        return Err(cell_err(
                            path,
                            line,
                            "split",
                            format!("`{s}` is neither `train` nor `test`"),
                        ))
                    }
                },
                None => None,
            };
            let features = f_cols
                .iter()
                .enumerate()
                .map(|(k, c)| num(*c, &format!("f{k}")))
                .collect::<Result<Vec<_>>>()?;
            let patch = match c_patch {
                Some(c) => {
                    let s = get(c, "patch")?;
                    if s.is_empty() && f_cols.is_empty() {
                        return Err(cell_err(path, line, "patch", "empty patch path"));
                    }
                    (!s.is_empty()).then(|| s.to_string())
                }
                None => None,
            };
            let mut crop = [0u32; 4];
            let mut any_crop = false;
            for (k, (c, name)) in crop_cols
                .iter()
                .zip(["patch_x", "patch_y", "patch_w", "patch_h"])
                .enumerate()
            {
                if let Some(c) = c {
                    let s = get(*c, name)?;
                    if s.is_empty() {
                        continue;
                    }
                    crop[k] = s.parse().map_err(|_| {
                        cell_err(
                            path,
                            line,
                            name,
                            format!("`{s}` is not a non-negative integer"),
                        )
                    })?;
                    any_crop = true;
                }
            }
            let label = match c_label {
                Some(c) => {
                    let s = get(c, "label")?;
                    (!s.is_empty()).then(|| s.to_string())
                }
                None => None,
            };
            let slip_true_pct = match c_true {
                Some(c) if !get(c, "slip_true_pct")?.is_empty() => Some(num(c, "slip_true_pct")?),
                _ => None,
            };
            rows.push(SampleRow {
                line,
                run,
                split,
                slope_deg: num(c_slope, "slope_deg")?,
                slip_pct: num(c_slip, "slip_pct")?,
                features,
                patch,
                patch_crop_px: any_crop.then_some(crop),
                label,
                slip_true_pct,
            });
        }
        if rows.is_empty() {
            bail!("{}: the table has a header but no rows", path.display());
        }
        let label_names: Vec<String> = rows
            .iter()
            .filter_map(|r| r.label.clone())
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        Ok(SampleTable {
            folder: path.parent().map(Path::to_path_buf).unwrap_or_default(),
            path: path.to_path_buf(),
            n_features: f_cols.len(),
            has_patch: c_patch.is_some(),
            has_split: c_split.is_some(),
            has_label: c_label.is_some(),
            rows,
            label_names,
        })
    }

    /// Row indices grouped by run (sorted by run id).
    pub fn runs(&self) -> BTreeMap<i64, Vec<usize>> {
        let mut m: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
        for (i, r) in self.rows.iter().enumerate() {
            m.entry(r.run).or_default().push(i);
        }
        m
    }

    /// Class index of a row's label (position in [`SampleTable::label_names`]).
    pub fn label_index(&self, row: &SampleRow) -> Option<usize> {
        row.label
            .as_ref()
            .and_then(|l| self.label_names.binary_search(l).ok())
    }

    /// Builds a learner data set from rows and their feature vectors (labels attached when
    /// every row has one).
    pub fn dataset(&self, rows: &[&SampleRow], features: &[Vec<f64>]) -> Result<SlipDataset> {
        let d = features.first().map_or(0, Vec::len);
        let mut flat = Vec::with_capacity(rows.len() * d);
        for (r, f) in rows.iter().zip(features) {
            if f.len() != d {
                return Err(cell_err(
                    &self.path,
                    r.line,
                    "features",
                    format!("{} features, expected {d}", f.len()),
                ));
            }
            flat.extend_from_slice(f);
        }
        let ds = SlipDataset::new(
            d,
            flat,
            rows.iter().map(|r| r.slope_deg).collect(),
            rows.iter().map(|r| r.slip_pct).collect(),
        )
        .with_context(|| format!("{}: building the data set", self.path.display()))?;
        let labels: Option<Vec<usize>> = rows.iter().map(|r| self.label_index(r)).collect();
        Ok(match labels {
            Some(l) => ds.with_labels(l)?,
            None => ds,
        })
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
    fn crlf_line_numbers() {
        let t = table("run,split,f0,slope_deg,slip_pct\r\n0,train,1,2,3\r\n0,test,1,x,3\r\n")
            .unwrap_err()
            .to_string();
        assert!(t.contains("line 3"), "{t}");
    }

    #[test]
    fn reads_a_good_table() {
        let t = table(&format!(
            "{HEAD}0,train,0.1,0.2,3,4,sand\n1,test,0.3,0.4,5,6,soil\n"
        ))
        .unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.n_features, 2);
        assert_eq!(t.rows[1].line, 3);
        assert_eq!(t.label_names, vec!["sand", "soil"]);
        assert_eq!(t.runs().len(), 2);
    }

    #[test]
    fn missing_column_names_header() {
        let e = table("run,split,f0,slip_pct\n0,train,1,2\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1") && e.contains("slope_deg"), "{e}");
        let e = table("slope_deg,slip_pct\n1,2\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("f0"), "{e}");
    }

    #[test]
    fn non_numeric_and_nan_cells_name_line_and_column() {
        let e = table(&format!(
            "{HEAD}0,train,0.1,0.2,3,4,sand\n0,train,0.1,abc,3,4,sand\n"
        ))
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("line 3") && e.contains("`f1`") && e.contains("abc"),
            "{e}"
        );
        let e = table(&format!("{HEAD}0,train,0.1,0.2,NaN,4,sand\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("`slope_deg`"), "{e}");
        let e = table(&format!("{HEAD}0,valid,0.1,0.2,1,4,sand\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("`split`"), "{e}");
        let e = table(&format!("{HEAD}0,train,0.1,0.2\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2"), "{e}");
        assert!(table(HEAD).is_err());
    }
}
