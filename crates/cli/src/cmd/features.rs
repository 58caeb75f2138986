//! `slipmap features TABLE.csv --features rg|texton --out F.csv`: computes appearance features of
//! every patch of a sample table and writes the table back with `f0, f1, ...` columns. Per run,
//! the texton dictionary and Isomap are fitted on the run's `train` rows only (all rows of the
//! run when the table has no `split` column) and the other rows are embedded out of sample.
//!
//! Also home of [`featurize_runs`], the featurization `slipmap eval --features rg|texton` calls
//! for each run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use rayon::prelude::*;
use slipmap_learn::FeatureSpec;
use slipmap_vision::{FeatureKind, Featurizer, FeaturizerParams, Patch, PatchRef};

use crate::table::{SampleRow, SampleTable, Split};

/// Command-line arguments of `slipmap features`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Sample table with a `patch` column (CSV, docs/DATASETS.md).
    pub table: PathBuf,
    /// Feature kind: `rg` (mean normalised colour) or `texton` (texton histogram + Isomap).
    #[arg(long, default_value = "texton", value_parser = ["rg", "texton"])]
    pub features: String,
    /// Output CSV: the input table with its f0.. columns replaced by the computed features.
    #[arg(long)]
    pub out: PathBuf,
}

/// Reads a row's patch image (8-bit RGB, RGBA with alpha dropped, or grey) and crops it; errors
/// name the table row.
pub fn load_patch(table: &SampleTable, row: &SampleRow) -> Result<Patch> {
    let rel = row.patch.as_deref().ok_or_else(|| {
        anyhow!(
            "{}: line {}, column `patch`: no patch path in this row",
            table.path.display(),
            row.line
        )
    })?;
    let img = read_image(&table.folder.join(rel)).with_context(|| {
        format!(
            "{}: line {}, column `patch`",
            table.path.display(),
            row.line
        )
    })?;
    crop_patch(&img, row.patch_crop_px).with_context(|| {
        format!(
            "{}: line {}, columns `patch_x/y/w/h`",
            table.path.display(),
            row.line
        )
    })
}

fn read_image(path: &Path) -> Result<Patch> {
    let img = image::open(path).with_context(|| format!("cannot read image {}", path.display()))?;
    use image::DynamicImage as D;
    Ok(match img {
        D::ImageLuma8(g) => Patch::Gray(g),
        D::ImageLumaA8(_) | D::ImageLuma16(_) | D::ImageLumaA16(_) => Patch::Gray(img.to_luma8()),
        D::ImageRgb8(c) => Patch::Rgb(c),
        other => Patch::Rgb(other.to_rgb8()),
    })
}

fn crop_patch(img: &Patch, crop: Option<[u32; 4]>) -> Result<Patch> {
    let (w, h) = img.view().size_px();
    let [x, y, cw, ch] = crop.unwrap_or([0, 0, w, h]);
    if cw == 0
        || ch == 0
        || u64::from(x) + u64::from(cw) > u64::from(w)
        || u64::from(y) + u64::from(ch) > u64::from(h)
    {
        bail!("crop x={x} y={y} w={cw} h={ch} is not inside the {w}x{h} image");
    }
    if crop.is_none() {
        return Ok(img.clone());
    }
    Ok(match img {
        Patch::Rgb(i) => Patch::Rgb(image::imageops::crop_imm(i, x, y, cw, ch).to_image()),
        Patch::Gray(i) => Patch::Gray(image::imageops::crop_imm(i, x, y, cw, ch).to_image()),
    })
}

/// Loads the patches of `rows`, decoding each distinct image file once.
fn load_patches(table: &SampleTable, rows: &[&SampleRow]) -> Result<Vec<Patch>> {
    let mut files: BTreeMap<&str, ()> = BTreeMap::new();
    for r in rows {
        match r.patch.as_deref() {
            Some(p) => {
                files.insert(p, ());
            }
            None => bail!(
                "{}: line {}, column `patch`: empty patch path",
                table.path.display(),
                r.line
            ),
        }
    }
    let names: Vec<&str> = files.keys().copied().collect();
    let decoded: Vec<Result<Patch>> = names
        .par_iter()
        .map(|n| read_image(&table.folder.join(n)))
        .collect();
    let cache: BTreeMap<&str, Result<Patch>> = names.into_iter().zip(decoded).collect();
    rows.par_iter()
        .map(|r| {
            let name = r.patch.as_deref().unwrap_or_default();
            let ctx = || format!("{}: line {}, column `patch`", table.path.display(), r.line);
            let img = match cache.get(name) {
                Some(Ok(img)) => img,
                Some(Err(e)) => return Err(anyhow!("{e:#}")).with_context(ctx),
                None => bail!("{}: internal: patch {name} not loaded", ctx()),
            };
            crop_patch(img, r.patch_crop_px).with_context(|| {
                format!(
                    "{}: line {}, columns `patch_x/y/w/h`",
                    table.path.display(),
                    r.line
                )
            })
        })
        .collect()
}

/// Featurizer parameters used by `eval` and `features` for a kind (`rg` or `texton`).
pub fn featurizer_params(kind: &str) -> Result<FeaturizerParams> {
    let kind: FeatureKind = kind.parse().map_err(|e| anyhow!("--features: {e}"))?;
    Ok(FeaturizerParams::new(kind))
}

/// Features of one run's train rows, its test rows, and the spec to store in the model.
pub type RunFeatures = (Vec<Vec<f64>>, Vec<Vec<f64>>, FeatureSpec);

/// Features of one run: fits the featurizer (texton dictionary and Isomap) on the `train` rows
/// only, returns their fitted features, embeds the `test` rows out of sample, and returns the
/// spec (with the serialised featurizer) to store in the model.
pub fn featurize_runs(
    kind: &str,
    table: &SampleTable,
    train: &[&SampleRow],
    test: &[&SampleRow],
) -> Result<RunFeatures> {
    let params = featurizer_params(kind)?;
    if !table.has_patch {
        bail!(
            "{}: line 1, column `patch`: `--features {kind}` needs a patch column",
            table.path.display()
        );
    }
    if train.is_empty() {
        bail!(
            "{}: no train rows to fit `{kind}` features on",
            table.path.display()
        );
    }
    let train_p = load_patches(table, train)?;
    let test_p = load_patches(table, test)?;
    let train_v: Vec<PatchRef> = train_p.iter().map(Patch::view).collect();
    let test_v: Vec<PatchRef> = test_p.iter().map(Patch::view).collect();
    let fz = params
        .fit(&train_v)
        .map_err(|e| row_error(table, train, &train_v, e))?;
    let ftrain = match fz.params.kind {
        FeatureKind::Texton => fz.train_features(),
        _ => fz
            .transform_batch(&train_v)
            .map_err(|e| row_error(table, train, &train_v, e))?,
    };
    let ftest = transform_rows(&fz, table, test, &test_v)?;
    let spec = FeatureSpec {
        kind: kind.to_string(),
        dim: fz.dim(),
        state: serde_json::to_value(&fz).context("serialising the featurizer")?,
    };
    Ok((ftrain, ftest, spec))
}

fn transform_rows(
    fz: &Featurizer,
    table: &SampleTable,
    rows: &[&SampleRow],
    patches: &[PatchRef],
) -> Result<Vec<Vec<f64>>> {
    rows.par_iter()
        .zip(patches.par_iter())
        .map(|(r, p)| {
            fz.transform(*p).map_err(|e| {
                anyhow!(
                    "{}: line {}, column `patch`: {e}",
                    table.path.display(),
                    r.line
                )
            })
        })
        .collect()
}

/// Names the first row whose patch fails on its own; otherwise passes the error on.
fn row_error(
    table: &SampleTable,
    rows: &[&SampleRow],
    patches: &[PatchRef],
    e: slipmap_vision::VisionError,
) -> anyhow::Error {
    if matches!(
        e,
        slipmap_vision::VisionError::NeedsColour
            | slipmap_vision::VisionError::AllBlack { .. }
            | slipmap_vision::VisionError::EmptyPatch { .. }
    ) {
        for (r, p) in rows.iter().zip(patches) {
            if let Err(e2) = slipmap_vision::mean_rg(*p) {
                return anyhow!(
                    "{}: line {}, column `patch`: {e2}",
                    table.path.display(),
                    r.line
                );
            }
        }
    }
    anyhow!("{}: fitting features: {e}", table.path.display())
}

/// Runs `slipmap features`.
pub fn run(args: Args) -> Result<()> {
    let table = SampleTable::read(&args.table)?;
    if !table.has_patch {
        bail!(
            "{}: line 1, column `patch`: the table has no patch column",
            table.path.display()
        );
    }
    let mut features: Vec<Option<Vec<f64>>> = vec![None; table.rows.len()];
    let index: BTreeMap<u64, usize> = table
        .rows
        .iter()
        .enumerate()
        .map(|(i, r)| (r.line, i))
        .collect();
    for (run, idx) in table.runs() {
        let rows: Vec<&SampleRow> = idx.iter().map(|i| &table.rows[*i]).collect();
        let train: Vec<&SampleRow> = if table.has_split {
            rows.iter()
                .copied()
                .filter(|r| r.split == Some(Split::Train))
                .collect()
        } else {
            rows.clone()
        };
        let other: Vec<&SampleRow> = rows
            .iter()
            .copied()
            .filter(|r| table.has_split && r.split != Some(Split::Train))
            .collect();
        if train.is_empty() {
            bail!(
                "{}: run {run} has no train rows to fit features on",
                table.path.display()
            );
        }
        let (ftr, fte, _) = featurize_runs(&args.features, &table, &train, &other)?;
        for (r, f) in train.iter().zip(ftr).chain(other.iter().zip(fte)) {
            features[index[&r.line]] = Some(f);
        }
        tracing::info!(
            run,
            train = train.len(),
            other = other.len(),
            "features computed"
        );
    }
    write_table(&table, &features, &args.out)
}

/// Writes the input CSV with its f0.. columns dropped and the computed ones appended.
fn write_table(table: &SampleTable, features: &[Option<Vec<f64>>], out: &Path) -> Result<()> {
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(&table.path)
        .with_context(|| format!("re-reading {}", table.path.display()))?;
    let headers = rdr.headers()?.clone();
    let is_f =
        |h: &str| h.len() > 1 && h.starts_with('f') && h[1..].chars().all(|c| c.is_ascii_digit());
    let keep: Vec<usize> = (0..headers.len()).filter(|&i| !is_f(&headers[i])).collect();
    let dim = features.iter().flatten().map(Vec::len).next().unwrap_or(0);
    let mut w =
        csv::Writer::from_path(out).with_context(|| format!("creating {}", out.display()))?;
    let mut head: Vec<String> = keep.iter().map(|&i| headers[i].to_string()).collect();
    head.extend((0..dim).map(|k| format!("f{k}")));
    w.write_record(&head)?;
    for (rec, f) in rdr.records().zip(features) {
        let rec = rec?;
        let mut cells: Vec<String> = keep
            .iter()
            .map(|&i| rec.get(i).unwrap_or_default().to_string())
            .collect();
        match f {
            Some(f) => cells.extend(f.iter().map(|v| format!("{v:.9}"))),
            None => cells.extend((0..dim).map(|_| String::new())),
        }
        w.write_record(&cells)?;
    }
    w.flush()
        .with_context(|| format!("writing {}", out.display()))?;
    println!(
        "wrote {} ({} rows, {dim} features)",
        out.display(),
        features.len()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write_png(dir: &Path, name: &str, img: &image::RgbImage) {
        img.save(dir.join(name)).unwrap();
    }

    fn table_in(dir: &Path, body: &str) -> SampleTable {
        let p = dir.join("t.csv");
        let mut f = std::fs::File::create(&p).unwrap();
        f.write_all(body.as_bytes()).unwrap();
        SampleTable::read(&p).unwrap()
    }

    #[test]
    fn bad_crop_and_unreadable_file_name_the_row() {
        let dir = tempfile::tempdir().unwrap();
        write_png(
            dir.path(),
            "a.png",
            &image::RgbImage::from_pixel(20, 10, image::Rgb([100, 50, 20])),
        );
        std::fs::write(dir.path().join("bad.png"), b"not a png").unwrap();
        let t = table_in(
            dir.path(),
            "run,split,patch,patch_x,patch_y,patch_w,patch_h,slope_deg,slip_pct\n\
             0,train,a.png,0,0,20,10,1,2\n0,test,a.png,15,0,10,10,1,2\n0,test,bad.png,,,,,1,2\n",
        );
        let rows: Vec<&SampleRow> = t.rows.iter().collect();
        let e = format!(
            "{:#}",
            featurize_runs("rg", &t, &rows[..1], &rows[1..2]).unwrap_err()
        );
        assert!(
            e.contains("line 3") && e.contains("not inside the 20x10 image"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            featurize_runs("rg", &t, &rows[..1], &rows[2..3]).unwrap_err()
        );
        assert!(e.contains("line 4") && e.contains("bad.png"), "{e}");
        let (tr, te, spec) = featurize_runs("rg", &t, &rows[..1], &rows[..1]).unwrap();
        assert_eq!(spec.dim, 2);
        assert!((tr[0][0] - 100.0 / 170.0).abs() < 1e-12 && tr == te);
    }

    #[test]
    fn grey_images_refuse_rg_and_rgba_drops_alpha() {
        let dir = tempfile::tempdir().unwrap();
        image::GrayImage::from_pixel(8, 8, image::Luma([90]))
            .save(dir.path().join("g.png"))
            .unwrap();
        image::RgbaImage::from_pixel(8, 8, image::Rgba([100, 50, 50, 0]))
            .save(dir.path().join("c.png"))
            .unwrap();
        let t = table_in(
            dir.path(),
            "patch,slope_deg,slip_pct\ng.png,1,2\nc.png,1,2\n",
        );
        let rows: Vec<&SampleRow> = t.rows.iter().collect();
        let e = format!(
            "{:#}",
            featurize_runs("rg", &t, &rows[..1], &[]).unwrap_err()
        );
        assert!(e.contains("line 2") && e.contains("rg needs colour"), "{e}");
        let (tr, _, _) = featurize_runs("rg", &t, &rows[1..], &[]).unwrap();
        assert_eq!(tr[0], vec![0.5, 0.25]);
    }
}
