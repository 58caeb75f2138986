//! The predictive slip interval (issue 15): on a table drawn from a known two-terrain model the
//! nominal 90 % interval of `SlipModel::predict` covers about 90 % of fresh draws at the
//! driven slopes, widens beyond them and for a terrain driven on few slopes, and an appearance
//! unlike every class gets the spread of both terrains.
#![allow(clippy::unwrap_used)]

mod common;

use common::{truth_pct, two_terrains};
use slipmap_learn::*;

fn fit(ds: &SlipDataset, scenario: Scenario) -> SlipModel {
    SlipEm::params(2)
        .scenario(scenario)
        .seed(5)
        .fit(ds)
        .unwrap()
}

/// Coverage (%) of the 90 % interval and its mean width (points) on fresh draws of the data
/// set's own law (seed `seed`).
fn coverage(m: &SlipModel, seed: u64) -> (f64, f64) {
    let fresh = two_terrains(seed, [(4000, -5.0, 15.0), (4000, -5.0, 15.0)], 3.0);
    let (mut hit, mut width) = (0usize, 0.0);
    for i in 0..fresh.len() {
        let p = m
            .predict(fresh.features_of(i), fresh.slope_deg()[i])
            .unwrap();
        let [lo, hi] = p.distribution.interval_pct(0.9);
        let z = fresh.slip_pct()[i];
        hit += usize::from(lo <= z && z <= hi);
        width += hi - lo;
    }
    let n = fresh.len() as f64;
    (100.0 * hit as f64 / n, width / n)
}

#[test]
fn the_90_pct_interval_covers_90_pct_of_fresh_draws() {
    for scenario in [Scenario::Supervised, Scenario::Automatic] {
        let mut covs = vec![];
        for seed in 0..4u64 {
            let ds = two_terrains(seed, [(400, -5.0, 15.0), (400, -5.0, 15.0)], 3.0);
            let m = fit(&ds, scenario);
            let (cov, width) = coverage(&m, 100 + seed);
            // Noise 3 %: a perfect interval is 2 * 1.645 * 3 = 9.9 points wide.
            assert!(
                width > 9.0 && width < 12.5,
                "{scenario:?} seed {seed}: width {width:.2}"
            );
            covs.push(cov);
        }
        let mean = covs.iter().sum::<f64>() / covs.len() as f64;
        eprintln!("{scenario:?}: 90 % interval coverage {covs:.1?}, mean {mean:.2} %");
        assert!(
            (88.0..=92.0).contains(&mean),
            "{scenario:?}: coverage {covs:?}"
        );
    }
}

#[test]
fn the_interval_widens_beyond_the_driven_slopes_and_for_unfamiliar_looks() {
    // Terrain 1 driven on -2..6 deg only.
    let ds = two_terrains(7, [(300, -5.0, 15.0), (300, -2.0, 6.0)], 3.0);
    let m = fit(&ds, Scenario::Supervised);
    let width = |f: [f64; 2], s: f64| {
        let [lo, hi] = m.predict(&f, s).unwrap().distribution.interval_pct(0.9);
        hi - lo
    };
    let t1 = [5.0, 0.0];
    let (inside, beyond) = (width(t1, 2.0), width(t1, 14.0));
    eprintln!("terrain 1 widths: 2 deg {inside:.2}, 14 deg {beyond:.2}");
    assert!(
        beyond > inside + 4.0,
        "inside {inside:.2}, at 14 deg {beyond:.2}"
    );
    // Terrain 0, driven up to 15 deg, stays narrow at 14 deg.
    let t0 = [0.0, 0.0];
    assert!(
        width(t0, 14.0) < inside + 1.5,
        "{} vs {inside}",
        width(t0, 14.0)
    );
    // Features 40 sd from both terrains: both curves are possible (they differ by 6 points).
    let far = width([2.5, 12.0], 2.0);
    assert!(far > inside + 4.0, "unfamiliar {far:.2} vs {inside:.2}");
    // Inside the range the interval holds the truth of the terrain that looks like it.
    let [lo, hi] = m.predict(&t1, 2.0).unwrap().distribution.interval_pct(0.9);
    assert!(lo < truth_pct(1, 2.0) && truth_pct(1, 2.0) < hi);
}

#[test]
fn the_curve_covariance_survives_json() {
    let m = fit(
        &two_terrains(3, [(200, -5.0, 15.0), (200, -5.0, 15.0)], 3.0),
        Scenario::Automatic,
    );
    assert!(m.classes().iter().all(|c| c.curve_cov_pct2.is_some()));
    let back = SlipModel::from_json(&m.to_json().unwrap()).unwrap();
    let (a, b) = (
        m.predict(&[0.0, 0.0], 3.0).unwrap(),
        back.predict(&[0.0, 0.0], 3.0).unwrap(),
    );
    assert_eq!(a.distribution, b.distribution);
}
