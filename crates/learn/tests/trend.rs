//! The shared slip trend (`curve_trend`): a terrain driven only on gentle slopes is predicted on
//! steeper ones from its own level plus the rise that all terrains show there, instead of its
//! curve held flat; inside its driven slopes nothing changes.
#![allow(clippy::unwrap_used)]

mod common;

use common::{curve_error, two_terrains};
use slipmap_learn::*;

/// Terrain 0: 300 samples over -5..15 deg; terrain 1: 60 samples over -2..6 deg only; slip
/// noise 3 %.
fn data(seed: u64) -> SlipDataset {
    two_terrains(seed, [(300, -5.0, 15.0), (60, -2.0, 6.0)], 3.0)
}

fn fit(ds: &SlipDataset, trend: bool) -> SlipModel {
    SlipEm::params(2)
        .scenario(Scenario::Supervised)
        .curve_trend(trend)
        .seed(3)
        .fit(ds)
        .unwrap()
}

#[test]
fn the_trend_carries_a_gently_driven_terrain_up_steeper_slopes() {
    let (mut held, mut trended) = (0.0, 0.0);
    let seeds = 0..10u64;
    for seed in seeds.clone() {
        let ds = data(seed);
        let hold = fit(&ds, false);
        let trend = fit(&ds, true);
        assert!(hold.trend().is_none());
        assert!(trend.trend().is_some());
        // Inside terrain 1's driven slopes the curves are the same, bit for bit.
        for s in [-1.5, 0.0, 3.0, 5.0] {
            assert_eq!(hold.slip_curve_pct(1, s), trend.slip_curve_pct(1, s));
            assert_eq!(hold.slip_curve_pct(0, s), trend.slip_curve_pct(0, s));
        }
        held += curve_error(&hold, 1, 9.0, 15.0);
        trended += curve_error(&trend, 1, 9.0, 15.0);
    }
    let n = seeds.count() as f64;
    let (held, trended) = (held / n, trended / n);
    // Held flat at ~6 deg, terrain 1 is 5-9 points low at 9-15 deg; the trend recovers the rise.
    assert!(held > 4.0, "held curve error {held:.2}");
    assert!(
        trended < 0.4 * held && trended < 2.5,
        "trend {trended:.2} vs held {held:.2}"
    );
}

#[test]
fn the_trend_survives_json_and_a_corrupt_one_is_refused() {
    let m = fit(&data(1), true);
    let text = m.to_json().unwrap();
    let back = SlipModel::from_json(&text).unwrap();
    assert_eq!(back.trend(), m.trend());
    assert_eq!(back.slip_curve_pct(1, 12.0), m.slip_curve_pct(1, 12.0));
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["trend"]["theta"] = serde_json::json!([1.0, 2.0]);
    let err = SlipModel::from_json(&v.to_string()).unwrap_err();
    assert!(err.to_string().contains("trend"), "{err}");
    v["trend"]["theta"] = serde_json::json!([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    v["trend"]["slope_range_deg"] = serde_json::json!([5.0, -5.0]);
    assert!(SlipModel::from_json(&v.to_string()).is_err());
    // A model saved without a trend still loads and holds its curves flat.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v.as_object_mut().unwrap().remove("trend");
    let old = SlipModel::from_json(&v.to_string()).unwrap();
    assert!(old.trend().is_none());
    assert_eq!(old.slip_curve_pct(1, 12.0), old.slip_curve_pct(1, 30.0));
}

#[test]
fn beyond_every_driven_slope_the_trend_goes_on_at_the_samples_mean_rate() {
    // Both terrains driven only on -2..6 deg: the truth's mean gradient there is
    // 0.2 + 0.08 * 2 = 0.36 % per deg; at 9-15 deg terrain 0 is 5.0-12.0 % (held: 2.6 %; at
    // the mean rate 3.7-5.8 %, a line under the convex truth: two thirds of the error).
    let (mut flat, mut rated, mut rate) = (0.0, 0.0, 0.0);
    let seeds = 0..10u64;
    for seed in seeds.clone() {
        let ds = two_terrains(seed, [(200, -2.0, 6.0), (60, -2.0, 6.0)], 3.0);
        let m = fit(&ds, true);
        let t = m.trend().unwrap().clone();
        rate += t.rate_pct_per_deg;
        let mut held = m.clone();
        held.set_trend(Some(SlipTrend {
            rate_pct_per_deg: 0.0,
            ..t
        }))
        .unwrap();
        // inside the driven slopes the rate changes nothing
        assert_eq!(m.slip_curve_pct(0, 3.0), held.slip_curve_pct(0, 3.0));
        flat += curve_error(&held, 0, 9.0, 15.0);
        rated += curve_error(&m, 0, 9.0, 15.0);
    }
    let n = seeds.count() as f64;
    let (flat, rated, rate) = (flat / n, rated / n, rate / n);
    assert!(
        (0.26..0.46).contains(&rate),
        "mean rate {rate:.3} % per deg"
    );
    assert!(flat > 4.0, "held flat: {flat:.2}");
    assert!(
        rated < 0.75 * flat,
        "at the mean rate {rated:.2} vs held {flat:.2}"
    );
}

#[test]
fn slip_that_falls_on_steeper_climbs_gives_no_rate() {
    // Samples whose slip falls as the slope rises (a VO artefact, not ground): the rate is
    // floored at 0 and the curves are held flat beyond the driven slopes, as before.
    let n = 80;
    let slope: Vec<f64> = (0..n)
        .map(|i| -2.0 + 8.0 * f64::from(i) / f64::from(n))
        .collect();
    let slip: Vec<f64> = slope.iter().map(|s| 20.0 - 1.5 * s).collect();
    let features: Vec<f64> = (0..n).map(|i| f64::from(i % 2)).collect();
    let ds = SlipDataset::new(1, features, slope, slip).unwrap();
    let m = SlipEm::params(1)
        .curve_trend(true)
        .seed(3)
        .fit(&ds)
        .unwrap();
    assert_eq!(m.trend().unwrap().rate_pct_per_deg, 0.0);
    assert_eq!(m.slip_curve_pct(0, 12.0), m.slip_curve_pct(0, 25.0));
}
