//! On real ground photos (shared/data/textures/deep_pavements: ground, gravel, asphalt),
//! a Gaussian classifier on texton + Isomap features beats the same classifier on rg features
//! for photos held out from training. Skips when the shared data is absent.

#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use slipmap_vision::{FeatureKind, FeaturizerParams, PatchRef};

const CLASSES: [&str; 3] = ["asphalt", "gravel", "ground"];

fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/textures/deep_pavements");
    p.join("index.csv").exists().then_some(p)
}

/// Up to 4 crops of 96x96 px per photo (corners of the photo's central region).
fn crops(img: &image::RgbImage) -> Vec<image::RgbImage> {
    let (w, h) = img.dimensions();
    let mut out = Vec::new();
    for (fx, fy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
        let x = ((w - 96) as f64 * fx) as u32;
        let y = ((h - 96) as f64 * fy) as u32;
        out.push(image::imageops::crop_imm(img, x, y, 96, 96).to_image());
    }
    out
}

/// 2-D Gaussian per class (full covariance + ridge); error rate (%) on the test set.
fn gaussian_error(train: &[(Vec<f64>, usize)], test: &[(Vec<f64>, usize)]) -> f64 {
    let d = train[0].0.len();
    let mut models = Vec::new();
    for c in 0..3 {
        let xs: Vec<&Vec<f64>> = train.iter().filter(|t| t.1 == c).map(|t| &t.0).collect();
        let n = xs.len() as f64;
        let mu: Vec<f64> = (0..d)
            .map(|j| xs.iter().map(|x| x[j]).sum::<f64>() / n)
            .collect();
        let mut cov = nalgebra::DMatrix::<f64>::zeros(d, d);
        for x in &xs {
            for a in 0..d {
                for b in 0..d {
                    cov[(a, b)] += (x[a] - mu[a]) * (x[b] - mu[b]) / n;
                }
            }
        }
        let ridge = 1e-6 * cov.trace().max(1e-12);
        for a in 0..d {
            cov[(a, a)] += ridge;
        }
        let inv = cov.clone().try_inverse().unwrap();
        models.push((mu, inv, cov.determinant().ln()));
    }
    let wrong = test
        .iter()
        .filter(|(x, c)| {
            let score = |m: &(Vec<f64>, nalgebra::DMatrix<f64>, f64)| {
                let v = nalgebra::DVector::from_iterator(d, x.iter().zip(&m.0).map(|(a, b)| a - b));
                -0.5 * (v.transpose() * &m.1 * &v)[(0, 0)] - 0.5 * m.2
            };
            let best = (0..3)
                .max_by(|&a, &b| score(&models[a]).total_cmp(&score(&models[b])))
                .unwrap();
            best != *c
        })
        .count();
    100.0 * wrong as f64 / test.len() as f64
}

#[test]
fn textons_beat_rg_on_held_out_photos() {
    let Some(dir) = shared() else {
        eprintln!("skipping: ../shared/data/textures/deep_pavements not found");
        return;
    };
    let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
    let mut train = Vec::new();
    let mut test = Vec::new();
    for (c, class) in CLASSES.iter().enumerate() {
        let mut files: Vec<&str> = index
            .lines()
            .skip(1)
            .filter_map(|l| l.strip_prefix(&format!("{class},")))
            .filter_map(|l| l.split(',').next())
            .collect();
        files.sort_unstable();
        assert!(files.len() >= 20, "{class}: {} photos", files.len());
        for (i, f) in files.iter().enumerate() {
            let img = image::open(dir.join(class).join(f)).unwrap().to_rgb8();
            // whole photos held out: even photos train, odd photos test
            let dst = if i % 2 == 0 { &mut train } else { &mut test };
            dst.extend(crops(&img).into_iter().map(|p| (p, c)));
        }
    }
    let tp: Vec<PatchRef> = train.iter().map(|t| (&t.0).into()).collect();
    let sp: Vec<PatchRef> = test.iter().map(|t| (&t.0).into()).collect();
    let mut errors = Vec::new();
    for kind in [FeatureKind::Rg, FeatureKind::Texton] {
        let f = FeaturizerParams::new(kind).fit(&tp).unwrap();
        let ftr = f.transform_batch(&tp).unwrap();
        let fte = f.transform_batch(&sp).unwrap();
        let tr: Vec<(Vec<f64>, usize)> = ftr.into_iter().zip(train.iter().map(|t| t.1)).collect();
        let te: Vec<(Vec<f64>, usize)> = fte.into_iter().zip(test.iter().map(|t| t.1)).collect();
        let e = gaussian_error(&tr, &te);
        eprintln!(
            "{kind:?}: held-out photo class error {e:.1} % ({} train / {} test crops)",
            tr.len(),
            te.len()
        );
        errors.push(e);
    }
    assert!(
        errors[1] < errors[0],
        "texton {:.1} % vs rg {:.1} %",
        errors[1],
        errors[0]
    );
    assert!(errors[1] < 25.0, "texton error {:.1} %", errors[1]);
}
