//! Criterion bench of the semi-global matcher on synthetic textured pairs (320x240, 640x480,
//! 64 disparities), with a textbook scalar 9x9 SAD block matcher as the named anchor in the
//! same run. The OpenCV comparison lives in `slipmap bench stereo`.
#![allow(missing_docs)] // criterion's macros generate undocumented items

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use image::{GrayImage, Luma};
use slipmap_geometry::{SgmMatcher, SgmParams};

fn pair(w: u32, h: u32, shift: u32) -> (GrayImage, GrayImage) {
    let mut s = 0x1234_5678u32;
    let tw = w + 2 * shift + 8;
    let tex: Vec<u8> = (0..tw * h)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 24) as u8
        })
        .collect();
    let left = GrayImage::from_fn(w, h, |x, y| Luma([tex[(y * tw + x + shift) as usize]]));
    let right = GrayImage::from_fn(w, h, |x, y| Luma([tex[(y * tw + x + 2 * shift) as usize]]));
    (left, right)
}

/// Anchor: textbook SAD block matching (9x9 window, winner takes all), scalar.
fn sad_block_matcher(left: &GrayImage, right: &GrayImage, nd: usize) -> Vec<u8> {
    let (w, h) = (left.width() as usize, left.height() as usize);
    let (l, r) = (left.as_raw(), right.as_raw());
    let mut out = vec![0u8; w * h];
    let rad = 4;
    for y in rad..h - rad {
        for x in nd + rad..w - rad {
            let mut best = (u32::MAX, 0usize);
            for d in 0..nd {
                let mut sad = 0u32;
                for dy in 0..=2 * rad {
                    let row = (y + dy - rad) * w;
                    for dx in 0..=2 * rad {
                        let xl = x + dx - rad;
                        sad += u32::from(l[row + xl].abs_diff(r[row + xl - d]));
                    }
                }
                if sad < best.0 {
                    best = (sad, d);
                }
            }
            out[y * w + x] = best.1 as u8;
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("stereo_64disp");
    g.sample_size(10);
    for (w, h) in [(320u32, 240u32), (640, 480)] {
        let (l, r) = pair(w, h, 20);
        let id = format!("{w}x{h}");
        for paths in [8, 4] {
            let mut m = SgmMatcher::new(SgmParams::default().paths(paths)).expect("params");
            g.bench_with_input(
                BenchmarkId::new(format!("slipmap_sgm{paths}"), &id),
                &(),
                |b, _| b.iter(|| m.compute(&l, &r).expect("match")),
            );
        }
        g.bench_with_input(
            BenchmarkId::new("anchor_textbook_sad9x9", &id),
            &(),
            |b, _| b.iter(|| sad_block_matcher(&l, &r, 64)),
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default();
    targets = bench
}
criterion_main!(benches);
