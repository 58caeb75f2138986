//! Two-terrain data sets shared by the curve tests (pooling, trend): both terrains rise like MER
//! gravel and terrain 1 slips 6 points more; features far apart, so labels are unambiguous.
#![allow(dead_code, clippy::unwrap_used)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use slipmap_learn::{SlipDataset, SlipModel};

/// True slip (%) of terrain `class` at `s` deg: MER gravel, plus 6 points on terrain 1.
pub fn truth_pct(class: usize, s: f64) -> f64 {
    0.04 * s * s + 0.2 * s + if class == 1 { 6.0 } else { 0.0 }
}

/// Labelled samples: for terrain 0 and 1, `(count, lowest slope, highest slope)` (deg, uniform);
/// slip noise `noise_pct` (%); two features, the first 5 apart between terrains.
pub fn two_terrains(seed: u64, spans: [(usize, f64, f64); 2], noise_pct: f64) -> SlipDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nn = Normal::new(0.0, 1.0).unwrap();
    let (mut f, mut y, mut z, mut l) = (vec![], vec![], vec![], vec![]);
    for (class, (n, lo, hi)) in spans.into_iter().enumerate() {
        for _ in 0..n {
            let s: f64 = rng.gen_range(lo..hi);
            f.push(5.0 * class as f64 + 0.3 * nn.sample(&mut rng));
            f.push(0.3 * nn.sample(&mut rng));
            y.push(s);
            z.push(truth_pct(class, s) + noise_pct * nn.sample(&mut rng));
            l.push(class);
        }
    }
    SlipDataset::new(2, f, y, z)
        .unwrap()
        .with_labels(l)
        .unwrap()
}

/// Mean absolute error (%) of class `j`'s curve against its truth at 41 slopes over `lo..=hi`.
pub fn curve_error(m: &SlipModel, j: usize, lo: f64, hi: f64) -> f64 {
    (0..=40)
        .map(|i| {
            let s = lo + (hi - lo) * f64::from(i) / 40.0;
            (m.slip_curve_pct(j, s) - truth_pct(j, s)).abs()
        })
        .sum::<f64>()
        / 41.0
}
