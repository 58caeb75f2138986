//! Texton featurizer refit (crates/pipeline/src/refit.rs): the refit comes at the documented
//! rule (2x the stored patches of the previous fit) and not before, re-embeds every stored
//! sample with the new featurizer, a restart reproduces the samples' features and the
//! featurizer bit for bit, a damaged or missing patch file is counted and skipped, and the fixed
//! feature kinds store nothing.
//!
//! Samples are recorded with `Pipeline::record_external_sample` (the message path's
//! `record_sample` with a given patch) on synthetic patches of three textures; the first
//! featurizer (version 1) is fit on one texture only and saved to `data_dir` as a previous run
//! would, so the refit has something to fix.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use std::path::Path;

use image::{Rgb, RgbImage};
use nalgebra::Point2;
use slipmap_geometry::grid::CellIdx;
use slipmap_pipeline::input::Picture;
use slipmap_pipeline::refit::{self, FeaturizerEntry};
use slipmap_pipeline::{persist, Params, Pipeline, Sample};
use slipmap_vision::{Featurizer, PatchRef};

/// Samples per texture kind cycle: sample `i` shows texture `i % 3`.
const KINDS: u64 = 3;
/// Patches of the first fit (`featurizer_fit_patches`, its smallest allowed value).
const FIRST_FIT: usize = 20;

/// A 32 x 32 patch of texture `kind` (0 fine checks, 1 wide stripes, 2 diagonal blobs) with a
/// per-patch phase and tint jitter from `k`.
fn texture(kind: u64, k: u64) -> RgbImage {
    let j = (k % 5) as u8;
    RgbImage::from_fn(32, 32, |x, y| {
        let (x, y) = (x + k as u32 % 7, y + (k as u32 / 7) % 5);
        match kind {
            0 => {
                let on = (x / 2 + y / 2) % 2 == 0;
                let s = if on { 60 } else { 0 };
                Rgb([130 + s + j, 110 + s, 80 + s])
            }
            1 => {
                let on = (x / 6) % 2 == 0;
                let s = if on { 50 } else { 0 };
                Rgb([80 + s, 95 + s + j, 125 + s])
            }
            _ => {
                let on = ((x + 2 * y) / 5) % 3 == 0;
                let s = if on { 90 } else { 10 };
                Rgb([70 + s, 120 + s / 2, 60 + j])
            }
        }
    })
}

fn patch(i: u64) -> Picture {
    Picture::Rgb(texture(i % KINDS, i))
}

/// Sample `i` (the pipeline sets its id, kind and features): slope and slip by texture.
fn sample(i: u64) -> Sample {
    let kind = i % KINDS;
    let slope = (i % 11) as f64 * 1.5 - 3.0;
    let slip = [5.0, 20.0, 40.0][kind as usize] + slope * [0.5, 1.5, 3.0][kind as usize];
    Sample {
        id: 0,
        stamp_ns: (i as i64 + 1) * 1_000_000_000,
        cell: CellIdx::new(i as i32, 0),
        cell_centre_m: Point2::new(i as f64 * 0.4 + 0.2, 0.2),
        cell_m: 0.4,
        feature_kind: String::new(),
        features: Vec::new(),
        slope_deg: slope,
        lateral_slope_deg: 0.0,
        slip_pct: slip,
        slip_std_pct: 1.0,
        n_slip_measurements: 5,
        observed_stamp_ns: i as i64 * 1_000_000_000,
        patch_range_m: 1.5,
        traverse_start_ns: i as i64 * 1_000_000_000 + 500_000_000,
        traverse_end_ns: (i as i64 + 1) * 1_000_000_000,
    }
}

fn params(features: &str) -> Params {
    Params {
        features: features.into(),
        featurizer_fit_patches: FIRST_FIT as i64,
        deterministic_training: true,
        min_train_samples: 20,
        retrain_every_samples: 20,
        n_classes: 3,
        em_restarts: 2,
        em_sub_components: 1,
        em_max_iters: 60,
        ..Params::default()
    }
}

/// Saves featurizer version 1, fit on `FIRST_FIT` patches of texture 0 only, as a previous run
/// would (the pipeline's own first fit needs camera frames).
fn seed_first_featurizer(dir: &Path, seed: u64) -> Featurizer {
    let imgs: Vec<RgbImage> = (0..FIRST_FIT as u64).map(|k| texture(0, 100 + k)).collect();
    let refs: Vec<PatchRef> = imgs.iter().map(Into::into).collect();
    let f = refit::texton_params(seed).fit(&refs).unwrap();
    let entry = FeaturizerEntry {
        version: 1,
        fit_size: FIRST_FIT,
        base_n: FIRST_FIT,
        first_model_version: 0,
    };
    let f = refit::save_featurizer(dir, &entry, &f).unwrap();
    refit::commit_entry(dir, entry).unwrap();
    f
}

fn versions(dir: &Path) -> Vec<u32> {
    refit::read_manifest(dir)
        .unwrap()
        .map(|m| m.entries.iter().map(|e| e.version).collect())
        .unwrap_or_default()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn stored_features(dir: &Path, f: &Featurizer, s: &Sample) -> Vec<f64> {
    let p = persist::read_patch(dir, s.id, s.stamp_ns).unwrap();
    let r = match &p {
        Picture::Rgb(i) => PatchRef::Rgb(i),
        Picture::Gray(i) => PatchRef::Gray(i),
    };
    f.transform(r).unwrap()
}

fn json(f: &Featurizer) -> String {
    serde_json::to_string(f).unwrap()
}

/// Records samples `from..to`, finishing each training (deterministic swap) before the next.
fn record(p: &mut Pipeline, from: u64, to: u64) {
    for i in from..to {
        p.record_external_sample(sample(i), patch(i));
        p.flush_training();
    }
}

/// (a) + (c): no refit before 2 x 20 stored patches, a refit at 40 that re-embeds every stored
/// sample, the next not before 2 x 40 = 80, then one at 80.
#[test]
fn refit_comes_at_twice_the_patches_and_re_embeds_every_sample() {
    let dir = tempfile::tempdir().unwrap();
    let prm = params("texton");
    let v1 = seed_first_featurizer(dir.path(), prm.seed as u64);
    let mut p = Pipeline::new(prm, dir.path()).unwrap();
    assert_eq!(
        json(&p.featurizer().unwrap()),
        json(&v1),
        "version 1 reloaded"
    );

    record(&mut p, 0, 39);
    assert_eq!(
        versions(dir.path()),
        vec![1],
        "no refit with 39 < 2 x 20 patches"
    );
    assert!(
        p.status().model_version >= 1,
        "trained on version 1 meanwhile"
    );
    assert_eq!(json(&p.featurizer().unwrap()), json(&v1));

    // the 40th sample triggers the refit; its job has not been taken yet
    p.record_external_sample(sample(39), patch(39));
    let before: Vec<Vec<f64>> = p.samples().iter().map(|s| s.features.clone()).collect();
    for s in p.samples() {
        assert_eq!(
            bits(&s.features),
            bits(&stored_features(dir.path(), &v1, s))
        );
    }
    let model_before = p.status().model_version;
    p.flush_training();
    assert_eq!(
        versions(dir.path()),
        vec![1, 2],
        "refit at 40 = 2 x 20 patches"
    );
    let v2 = p.featurizer().unwrap();
    assert_ne!(json(&v2), json(&v1));
    assert_eq!(
        p.status().model_version,
        model_before + 1,
        "model swapped with it"
    );
    assert_eq!(p.model().unwrap().n_features(), v2.dim());
    assert_eq!(p.samples().len(), 40);
    for (s, old) in p.samples().iter().zip(&before) {
        let want = stored_features(dir.path(), &v2, s);
        assert_eq!(
            bits(&s.features),
            bits(&want),
            "sample {} re-embedded",
            s.id
        );
        assert_ne!(bits(&s.features), bits(old), "sample {} changed", s.id);
    }
    let manifest = refit::read_manifest(dir.path()).unwrap().unwrap();
    let e2 = manifest.entries[1];
    assert_eq!((e2.fit_size, e2.base_n), (40, 40));
    assert_eq!(e2.first_model_version, model_before + 1);

    record(&mut p, 40, 79);
    assert_eq!(
        versions(dir.path()),
        vec![1, 2],
        "no refit with 79 < 2 x 40 patches"
    );
    record(&mut p, 79, 80);
    assert_eq!(
        versions(dir.path()),
        vec![1, 2, 3],
        "refit at 80 = 2 x 40 patches"
    );
    let v3 = p.featurizer().unwrap();
    for s in p.samples() {
        assert_eq!(
            bits(&s.features),
            bits(&stored_features(dir.path(), &v3, s))
        );
    }
}

/// (b) + (d): a restart reproduces every sample's features and the featurizer bit for bit; a
/// corrupt and a missing patch file are counted and skipped (their samples kept).
#[test]
fn restart_reproduces_features_bit_for_bit_and_skips_bad_patches() {
    let dir = tempfile::tempdir().unwrap();
    let prm = params("texton");
    seed_first_featurizer(dir.path(), prm.seed as u64);
    let (feats, f_json) = {
        let mut p = Pipeline::new(prm.clone(), dir.path()).unwrap();
        record(&mut p, 0, 45);
        assert_eq!(versions(dir.path()), vec![1, 2]);
        let feats: Vec<Vec<u64>> = p.samples().iter().map(|s| bits(&s.features)).collect();
        (feats, json(&p.featurizer().unwrap()))
    };
    let q = Pipeline::new(prm.clone(), dir.path()).unwrap();
    assert_eq!(
        json(&q.featurizer().unwrap()),
        f_json,
        "featurizer bit for bit"
    );
    let again: Vec<Vec<u64>> = q.samples().iter().map(|s| bits(&s.features)).collect();
    assert_eq!(again, feats, "samples' features bit for bit");
    assert_eq!(q.status().drops.get("patch_corrupt"), None);
    drop(q);

    // damage sample 3's patch, delete sample 7's
    let p3 = persist::patch_path(dir.path(), 3);
    let mut b = std::fs::read(&p3).unwrap();
    let mid = b.len() / 2;
    b[mid] ^= 0x40;
    std::fs::write(&p3, &b).unwrap();
    std::fs::remove_file(persist::patch_path(dir.path(), 7)).unwrap();
    let r = Pipeline::new(prm, dir.path()).unwrap();
    let st = r.status();
    assert_eq!(st.drops.get("patch_corrupt"), Some(&1), "{:?}", st.drops);
    assert_eq!(st.drops.get("patch_missing"), Some(&1), "{:?}", st.drops);
    assert_eq!(r.samples().len(), 45, "no sample lost");
    for (i, s) in r.samples().iter().enumerate() {
        if i != 3 && i != 7 {
            assert_eq!(bits(&s.features), feats[i], "sample {i}");
        }
    }
    assert_eq!(json(&r.featurizer().unwrap()), f_json);
}

/// A crash after the refit's manifest commit but before its model snapshot: the restart pairs the
/// newest model with the featurizer it was trained on.
#[test]
fn restart_without_the_refit_model_takes_the_older_featurizer() {
    let dir = tempfile::tempdir().unwrap();
    let prm = params("texton");
    let v1 = seed_first_featurizer(dir.path(), prm.seed as u64);
    {
        let mut p = Pipeline::new(prm.clone(), dir.path()).unwrap();
        record(&mut p, 0, 40);
    }
    let m = refit::read_manifest(dir.path()).unwrap().unwrap();
    let first = m.entries[1].first_model_version;
    for v in first..first + 10 {
        let _ = std::fs::remove_file(dir.path().join(format!("models/model-{v:06}.json")));
    }
    let q = Pipeline::new(prm, dir.path()).unwrap();
    assert_eq!(json(&q.featurizer().unwrap()), json(&v1));
    assert_eq!(q.status().model_version, first - 1);
    for s in q.samples() {
        assert_eq!(
            bits(&s.features),
            bits(&stored_features(dir.path(), &v1, s))
        );
    }
}

/// The fixed kinds store no patch and no featurizer file.
#[test]
fn fixed_kinds_store_nothing_extra() {
    for kind in ["rg", "ground_colour"] {
        let dir = tempfile::tempdir().unwrap();
        let mut p = Pipeline::new(params(kind), dir.path()).unwrap();
        record(&mut p, 0, 45);
        assert_eq!(p.samples().len(), 45);
        assert!(!dir.path().join(persist::PATCH_DIR).exists(), "{kind}");
        assert!(!dir.path().join(refit::FEATURIZER_DIR).exists(), "{kind}");
    }
}

/// Samples made while the refit job runs (features of the old version) are re-embedded with the
/// new version right after the swap, before any training uses them.
#[test]
fn samples_made_during_the_refit_job_catch_up() {
    let dir = tempfile::tempdir().unwrap();
    let prm = params("texton");
    let v1 = seed_first_featurizer(dir.path(), prm.seed as u64);
    let mut p = Pipeline::new(prm, dir.path()).unwrap();
    record(&mut p, 0, 39);
    // the 40th sample submits the refit; two more arrive before its swap
    for i in 39..42 {
        p.record_external_sample(sample(i), patch(i));
    }
    for s in &p.samples()[40..] {
        assert_eq!(
            bits(&s.features),
            bits(&stored_features(dir.path(), &v1, s))
        );
    }
    p.flush_training();
    assert_eq!(versions(dir.path()), vec![1, 2]);
    record(&mut p, 42, 43);
    let v2 = p.featurizer().unwrap();
    for s in p.samples() {
        let want = stored_features(dir.path(), &v2, s);
        assert_eq!(bits(&s.features), bits(&want), "sample {}", s.id);
    }
}

/// Cuts a file to half its length, as a failing disk or a copy cut short would leave it.
fn cut_in_half(path: &Path) {
    let b = std::fs::read(path).unwrap();
    std::fs::write(path, &b[..b.len() / 2]).unwrap();
}

/// A damaged newest model snapshot is skipped: the restart takes the snapshot before it (with
/// the featurizer that one was trained on), and a damaged refit featurizer file makes the restart
/// take the older featurizer and the newest model trained on it.
#[test]
fn restart_skips_a_damaged_snapshot_or_featurizer_file() {
    let dir = tempfile::tempdir().unwrap();
    let prm = params("texton");
    let v1 = seed_first_featurizer(dir.path(), prm.seed as u64);
    let (newest, v2) = {
        let mut p = Pipeline::new(prm.clone(), dir.path()).unwrap();
        record(&mut p, 0, 65);
        (p.status().model_version, json(&p.featurizer().unwrap()))
    };
    let first = refit::read_manifest(dir.path()).unwrap().unwrap().entries[1].first_model_version;
    let snapshots: Vec<u32> = persist::model_snapshots(dir.path())
        .unwrap()
        .iter()
        .map(|x| x.0)
        .collect();
    assert!(
        newest > first && first > 1,
        "{newest} {first} {snapshots:?}"
    );
    let before = *snapshots.iter().filter(|&&v| v < newest).max().unwrap();
    assert!(before >= first, "{before} {first}");

    cut_in_half(&dir.path().join(format!("models/model-{newest:06}.json")));
    let q = Pipeline::new(prm.clone(), dir.path()).unwrap();
    assert_eq!(q.status().model_version, before, "the snapshot before");
    assert_eq!(json(&q.featurizer().unwrap()), v2);
    assert_eq!(q.samples().len(), 65, "no sample lost");
    drop(q);

    cut_in_half(&refit::featurizer_path(dir.path(), 2));
    let r = Pipeline::new(prm, dir.path()).unwrap();
    assert_eq!(
        json(&r.featurizer().unwrap()),
        json(&v1),
        "the older featurizer"
    );
    assert_eq!(r.status().model_version, first - 1, "its newest model");
    assert_eq!(r.samples().len(), 65, "no sample lost");
    for s in r.samples() {
        assert_eq!(
            bits(&s.features),
            bits(&stored_features(dir.path(), &v1, s))
        );
    }
}
