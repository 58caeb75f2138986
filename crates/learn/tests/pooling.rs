//! Partial pooling of the slip curves (`curve_pool_samples`): a class driven a few times borrows
//! the shape of the pooled curve, a well-driven class keeps its own, and the limits are the
//! paper's independent curves (0) and one shared curve (very large).
#![allow(clippy::unwrap_used)]

mod common;

use common::{curve_error, two_terrains};
use slipmap_learn::*;

/// Terrain 0: 300 samples over -5..15 deg; terrain 1: 10 samples over 0..10 deg; slip noise 4 %.
fn data(seed: u64) -> SlipDataset {
    two_terrains(seed, [(300, -5.0, 15.0), (10, 0.0, 10.0)], 4.0)
}

fn fit(ds: &SlipDataset, pool: f64) -> SlipModel {
    SlipEm::params(2)
        .scenario(Scenario::Supervised)
        .curve_pool_samples(pool)
        .seed(3)
        .fit(ds)
        .unwrap()
}

#[test]
fn pooling_helps_the_rarely_driven_class_and_spares_the_well_driven_one() {
    let (mut own, mut pooled) = (0.0, 0.0);
    let (mut big_own, mut big_pooled) = (0.0, 0.0);
    let seeds = 0..20u64;
    for seed in seeds.clone() {
        let ds = data(seed);
        let m0 = fit(&ds, 0.0);
        let m10 = fit(&ds, 10.0);
        own += curve_error(&m0, 1, 0.0, 10.0);
        pooled += curve_error(&m10, 1, 0.0, 10.0);
        big_own += curve_error(&m0, 0, 0.0, 10.0);
        big_pooled += curve_error(&m10, 0, 0.0, 10.0);
    }
    let n = seeds.count() as f64;
    let (own, pooled, big_own, big_pooled) = (own / n, pooled / n, big_own / n, big_pooled / n);
    // 10 noisy samples fit 6 coefficients poorly; the pooled shape (level kept) does better.
    assert!(
        pooled < 0.75 * own,
        "rare class: pooled {pooled:.2} vs own {own:.2}"
    );
    // 300 samples outweigh 10 pseudo-samples: the well-driven class barely moves.
    assert!(
        (big_pooled - big_own).abs() < 0.1,
        "well-driven class: pooled {big_pooled:.2} vs own {big_own:.2}"
    );
}

#[test]
fn pooling_limits() {
    let ds = data(1);
    // 0 is the paper's fit, bit for bit.
    let paper = SlipEm::params(2)
        .scenario(Scenario::Supervised)
        .seed(3)
        .fit(&ds)
        .unwrap();
    assert_eq!(fit(&ds, 0.0).to_json().unwrap(), paper.to_json().unwrap());
    // Very strong pooling: both classes share one shape, each with its own level (terrain 1
    // is 6 points higher).
    let m = fit(&ds, 1e4);
    // (Read inside terrain 1's driven slopes: curves are held flat outside them.)
    let d0 = m.slip_curve_pct(1, 3.0) - m.slip_curve_pct(0, 3.0);
    assert!((d0 - 6.0).abs() < 2.5, "level difference {d0}");
    for i in 3..=7 {
        let s = f64::from(i);
        let d = m.slip_curve_pct(1, s) - m.slip_curve_pct(0, s) - d0;
        assert!(d.abs() < 0.05, "shape differs at {s} deg by {d}");
    }
    // Out of range values are rejected.
    assert!(SlipEm::params(2).curve_pool_samples(-1.0).fit(&ds).is_err());
}

/// The automatic scenario (classes found by the joint EM) with final pooling `pool`.
fn fit_automatic(ds: &SlipDataset, pool: f64) -> SlipModel {
    SlipEm::params(2)
        .scenario(Scenario::Automatic)
        .final_curve_pool_samples(pool)
        .n_restarts(4)
        .seed(3)
        .fit(ds)
        .unwrap()
}

/// The class of `m` whose appearance is terrain `t`'s (feature 0 at 5 t).
fn class_of_terrain(m: &SlipModel, t: usize) -> usize {
    m.predict(&[5.0 * t as f64, 0.0], 0.0).unwrap().class
}

#[test]
fn final_pooling_refits_the_curves_and_leaves_the_classes_found() {
    let (mut own, mut pooled) = (0.0, 0.0);
    let (mut big_own, mut big_pooled) = (0.0, 0.0);
    let seeds = 0..20u64;
    for seed in seeds.clone() {
        let ds = data(seed);
        let m0 = fit_automatic(&ds, 0.0);
        let m10 = fit_automatic(&ds, 10.0);
        // The classes are the EM's, untouched: appearance identical, only the curves differ.
        for (a, b) in m0.classes().iter().zip(m10.classes()) {
            assert_eq!((&a.mean, &a.cov, a.prior), (&b.mean, &b.cov, b.prior));
            assert_eq!(a.slope_range_deg, b.slope_range_deg);
        }
        let (rare, big) = (class_of_terrain(&m0, 1), class_of_terrain(&m0, 0));
        assert_ne!(rare, big, "seed {seed}: the EM merged the terrains");
        let err = |m: &SlipModel, j: usize, t: usize| {
            (0..=40)
                .map(|i| {
                    let s = 10.0 * f64::from(i) / 40.0;
                    (m.slip_curve_pct(j, s) - common::truth_pct(t, s)).abs()
                })
                .sum::<f64>()
                / 41.0
        };
        own += err(&m0, rare, 1);
        pooled += err(&m10, rare, 1);
        big_own += err(&m0, big, 0);
        big_pooled += err(&m10, big, 0);
    }
    let n = seeds.count() as f64;
    let (own, pooled, big_own, big_pooled) = (own / n, pooled / n, big_own / n, big_pooled / n);
    assert!(
        pooled < 0.75 * own,
        "rare class: pooled {pooled:.2} vs own {own:.2}"
    );
    assert!(
        (big_pooled - big_own).abs() < 0.1,
        "well-driven class: pooled {big_pooled:.2} vs own {big_own:.2}"
    );
}

#[test]
fn no_final_pooling_is_the_papers_fit() {
    let ds = data(2);
    let paper = SlipEm::params(2)
        .scenario(Scenario::Automatic)
        .n_restarts(4)
        .seed(3)
        .fit(&ds)
        .unwrap();
    assert_eq!(
        fit_automatic(&ds, 0.0).to_json().unwrap(),
        paper.to_json().unwrap()
    );
    assert!(SlipEm::params(2)
        .final_curve_pool_samples(f64::NAN)
        .fit(&ds)
        .is_err());
}

#[test]
fn final_pooling_of_the_supervised_scenario_keeps_its_labels() {
    // One constant feature: appearance says nothing, so only the labels know the classes;
    // terrains 6 points apart under 6 % slip noise (re-labelled by slip, they would split).
    let ds0 = two_terrains(4, [(150, -5.0, 15.0), (150, -5.0, 15.0)], 6.0);
    let n = ds0.len();
    let ds = SlipDataset::new(
        1,
        vec![0.0; n],
        ds0.slope_deg().to_vec(),
        ds0.slip_pct().to_vec(),
    )
    .unwrap()
    .with_labels(ds0.labels().unwrap().to_vec())
    .unwrap();
    let fit = |pool: f64| {
        SlipEm::params(2)
            .scenario(Scenario::Supervised)
            .final_curve_pool_samples(pool)
            .seed(3)
            .fit(&ds)
            .unwrap()
    };
    let (m0, m10) = (fit(0.0), fit(10.0));
    for j in 0..2 {
        let (a, b) = (
            curve_error(&m0, j, 0.0, 10.0),
            curve_error(&m10, j, 0.0, 10.0),
        );
        assert!(b < a + 0.3, "class {j}: pooled {b:.2} vs own {a:.2}");
    }
    // Terrain 1 keeps its 6-point higher level.
    let d = m10.slip_curve_pct(1, 5.0) - m10.slip_curve_pct(0, 5.0);
    assert!((d - 6.0).abs() < 1.5, "level difference {d}");
}
