//! Criterion benches of slipmap-vision: texton descriptor of a 120x80 patch, Isomap fit on
//! 2000 x 90-D Swiss-roll points (full and landmark) and out-of-sample embedding of 500 points.
//! The anchor comparison against scikit-learn runs in `slipmap bench vision`.

#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slipmap_vision::{IsomapParams, Landmarks, PatchRef, TextonDictionary, TextonParams};

fn patch(seed: u64) -> image::RgbImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    image::RgbImage::from_fn(120, 80, |_, _| {
        let v: u8 = rng.gen_range(40..200);
        image::Rgb([v, v.saturating_sub(20), v / 2])
    })
}

fn swiss_90d(n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut q = ChaCha8Rng::seed_from_u64(11);
    // fixed random 90x3 map (columns orthonormalised)
    let mut cols: Vec<Vec<f64>> = (0..3)
        .map(|_| (0..90).map(|_| q.gen_range(-1.0..1.0)).collect())
        .collect();
    for i in 0..3 {
        for j in 0..i {
            let d: f64 = cols[i].iter().zip(&cols[j]).map(|(a, b)| a * b).sum();
            let cj = cols[j].clone();
            cols[i].iter_mut().zip(&cj).for_each(|(a, b)| *a -= d * b);
        }
        let nrm = cols[i].iter().map(|a| a * a).sum::<f64>().sqrt();
        cols[i].iter_mut().for_each(|a| *a /= nrm);
    }
    (0..n)
        .map(|_| {
            let t = 1.5 * std::f64::consts::PI * (1.0 + 2.0 * rng.gen::<f64>());
            let h = 21.0 * rng.gen::<f64>();
            let p = [t * t.cos(), h, t * t.sin()];
            (0..90)
                .map(|r| {
                    (0..3).map(|c| cols[c][r] * p[c]).sum::<f64>()
                        + 0.01 * (rng.gen::<f64>() - 0.5) * 3.46
                })
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let imgs: Vec<image::RgbImage> = (0..20).map(patch).collect();
    let patches: Vec<PatchRef> = imgs.iter().map(Into::into).collect();
    let dict = TextonDictionary::fit(&TextonParams::default(), &patches).unwrap();
    c.bench_function("texton_descriptor_120x80", |b| {
        b.iter(|| dict.histogram(patches[3]).unwrap())
    });

    let train = swiss_90d(2000, 13);
    let new = swiss_90d(500, 14);
    let mut g = c.benchmark_group("isomap_2000x90");
    g.sample_size(10);
    for (name, lm) in [
        ("full", Landmarks::All),
        ("landmark300", Landmarks::Count(300)),
    ] {
        let p = IsomapParams {
            landmarks: lm,
            ..Default::default()
        };
        g.bench_with_input(BenchmarkId::new("fit", name), &p, |b, p| {
            b.iter(|| p.fit(&train).unwrap())
        });
        let iso = p.fit(&train).unwrap();
        g.bench_with_input(BenchmarkId::new("transform500", name), &iso, |b, iso| {
            b.iter(|| iso.transform_batch(&new).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
