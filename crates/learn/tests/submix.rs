//! The automatic scenario's appearance sub-mixture search (`sub_components`, em/submix.rs):
//! terrain whose appearance is several clumps per class is grouped by its slip, and Gaussian
//! terrain keeps the paper's single-Gaussian EM (chosen by BIC).
#![allow(clippy::unwrap_used, clippy::type_complexity)] // test helpers

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use slipmap_learn::em::simulate_table1;
use slipmap_learn::*;

/// Appearance clumps (centre x, centre y, terrain): crops of one photo or one patch of ground
/// look alike, so each terrain is a few tight clumps. The terrains lie along a bent line, one
/// after the other, with clumps spread unevenly: one Gaussian per terrain classifies them well
/// (as the supervised scenario shows) but a 3-Gaussian fit of the appearance splits them where
/// the clumps are far apart, not where the terrain changes.
const CLUMPS: [(f64, f64, usize); 11] = [
    (0.0, 0.0, 0),
    (0.3, 0.05, 0),
    (0.6, 0.1, 0),
    (0.9, 0.2, 0),
    (1.2, 0.35, 1),
    (1.5, 0.5, 1),
    (1.8, 0.7, 1),
    (4.0, 1.5, 2),
    (6.5, 2.0, 2),
    (9.0, 1.8, 2),
    (11.5, 1.2, 2),
];

/// Slip (%) of terrain `class` at `slope_deg`: 0.3, 0.6 and 0.9 % per degree uphill.
fn slip_curve_pct(class: usize, slope_deg: f64) -> f64 {
    0.3 * (class + 1) as f64 * slope_deg.max(0.0)
}

/// Samples of [`CLUMPS`]: slip follows the terrain's curve at slopes -5..20 deg with 3 % noise
/// and 3 % outliers. Returns (features, slopes, slips, true slips, labels).
fn clumpy_terrain(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let jitter = Normal::new(0.0, 0.03).unwrap();
    let noise = Normal::new(0.0, 3.0).unwrap();
    let (mut x, mut y, mut z, mut zt, mut l) = (vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..n {
        let (cx, cy, class) = CLUMPS[rng.gen_range(0..CLUMPS.len())];
        x.push(cx + jitter.sample(&mut rng));
        x.push(cy + jitter.sample(&mut rng));
        let slope = rng.gen_range(-5.0..20.0);
        let truth = slip_curve_pct(class, slope);
        let slip = if rng.gen::<f64>() < 0.03 {
            rng.gen_range(-20.0..100.0)
        } else {
            truth + noise.sample(&mut rng)
        };
        y.push(slope);
        z.push(slip);
        zt.push(truth);
        l.push(class);
    }
    (x, y, z, zt, l)
}

/// Held-out (class error after matching %, slip MAE % against the true curves) of a model.
fn score(m: &SlipModel, seed: u64) -> (f64, f64) {
    let (x, y, _, zt, l) = clumpy_terrain(900, seed);
    let preds: Vec<SlipPrediction> = (0..l.len())
        .map(|i| m.predict(&x[2 * i..2 * i + 2], y[i]).unwrap())
        .collect();
    let pc: Vec<usize> = preds.iter().map(|p| p.class).collect();
    let ps: Vec<f64> = preds.iter().map(|p| p.slip_pct).collect();
    (matched_class_error_pct(&l, &pc, 3), slip_mae_pct(&zt, &ps))
}

#[test]
fn sub_mixtures_group_appearance_clumps_by_their_slip() {
    let (x, y, z, _, _) = clumpy_terrain(900, 11);
    let ds = SlipDataset::new(2, x, y, z).unwrap();
    let searched = SlipEm::params(3).seed(5).fit(&ds).unwrap();
    let paper = SlipEm::params(3)
        .seed(5)
        .sub_components(1)
        .fit(&ds)
        .unwrap();
    let (ce_s, mae_s) = score(&searched, 12);
    let (ce_p, mae_p) = score(&paper, 12);
    let labelled = ds.clone().with_labels(clumpy_terrain(900, 11).4).unwrap();
    let sup = SlipEm::params(3)
        .scenario(Scenario::Supervised)
        .fit(&labelled)
        .unwrap();
    let (ce_h, mae_h) = score(&sup, 12);
    eprintln!("supervised: {ce_h:.2} % / {mae_h:.2} %");
    eprintln!(
        "sub-mixture search: {ce_s:.2} % / {mae_s:.2} % ({} components per class); paper EM: {ce_p:.2} % / {mae_p:.2} %",
        searched.summary().appearance_components
    );
    assert!(searched.summary().appearance_components >= 4);
    assert_eq!(paper.summary().appearance_components, 1);
    // measured: search 0.00 % / 0.32 % (as supervised), paper EM 44.67 % / 0.93 %
    assert!(ce_s < 3.0, "class error {ce_s}");
    assert!(
        mae_s < mae_h + 0.1,
        "slip MAE {mae_s} vs supervised {mae_h}"
    );
    assert!(
        ce_p > 20.0,
        "the paper's EM should not separate this terrain ({ce_p})"
    );
    // the saved model is the paper's: one Gaussian and one curve per class
    assert_eq!(searched.n_classes(), 3);
    // deterministic by seed
    let again = SlipEm::params(3).seed(5).fit(&ds).unwrap();
    assert_eq!(searched.to_json().unwrap(), again.to_json().unwrap());
}

#[test]
fn gaussian_terrain_keeps_the_papers_single_gaussian_em() {
    for seed in 0..3u64 {
        let ds = simulate_table1(400, seed);
        let searched = SlipEm::params(3).seed(seed).fit(&ds).unwrap();
        let paper = SlipEm::params(3)
            .seed(seed)
            .sub_components(1)
            .fit(&ds)
            .unwrap();
        assert_eq!(
            searched.summary().appearance_components,
            1,
            "seed {seed}: BIC chose sub-mixtures on Gaussian terrain"
        );
        assert!(searched.summary().fit_bic.is_finite());
        assert_eq!(
            searched.summary().log_likelihood,
            paper.summary().log_likelihood
        );
        for q in [[0.3, 0.35], [0.5, 0.3], [0.4, 0.4]] {
            assert_eq!(
                searched.predict(&q, 10.0).unwrap(),
                paper.predict(&q, 10.0).unwrap()
            );
        }
    }
}

#[test]
fn warm_start_and_bad_component_counts() {
    let (x, y, z, _, _) = clumpy_terrain(600, 21);
    let ds = SlipDataset::new(2, x, y, z).unwrap();
    let cold = SlipEm::params(3).seed(1).fit(&ds).unwrap();
    let warm = SlipEm::params(3)
        .seed(1)
        .warm_start(Some(cold.clone()))
        .fit(&ds)
        .unwrap();
    // the warm model's classes are one more start of the search: never a worse fit
    assert!(warm.summary().fit_bic <= cold.summary().fit_bic + 1e-6);
    let two = SlipEm::params(2).warm_start(Some(cold)).fit(&ds);
    assert!(matches!(two, Err(LearnError::WarmStartMismatch { .. })));
    for bad in [0, 9] {
        let e = SlipEm::params(3).sub_components(bad).fit(&ds).unwrap_err();
        assert!(e.to_string().contains("sub_components"), "{e}");
    }
    // too few samples for sub-components: the paper's EM runs
    let (x, y, z, _, _) = clumpy_terrain(60, 22);
    let small = SlipDataset::new(2, x, y, z).unwrap();
    let m = SlipEm::params(3).seed(1).fit(&small).unwrap();
    assert_eq!(m.summary().appearance_components, 1);
}

/// `simulate_table1` with every feature multiplied by `factor`.
fn table1_in_units(n: usize, seed: u64, factor: f64) -> SlipDataset {
    let ds = simulate_table1(n, seed);
    let x = ds.features().iter().map(|v| v * factor).collect();
    SlipDataset::new(2, x, ds.slope_deg().to_vec(), ds.slip_pct().to_vec()).unwrap()
}

#[test]
fn the_selection_does_not_depend_on_the_units_of_the_features() {
    // Table I's features spread about 0.03: 0.25x gives <= 0.01, 4000x >= 100. The class
    // search scores its fits on unit-RMS features, the paper's EM on the features as given;
    // both must be compared on one scale or the units pick the winner.
    for seed in 0..3u64 {
        let fit = |factor: f64| {
            let ds = table1_in_units(400, seed, factor);
            let m = SlipEm::params(3)
                .classes(ClassCount::Auto { min: 1, max: 4 })
                .cov_reg(1e-12)
                .seed(seed)
                .fit(&ds)
                .unwrap();
            let classes: Vec<usize> = m
                .predict_dataset(&ds)
                .unwrap()
                .iter()
                .map(|p| p.class)
                .collect();
            (m, classes)
        };
        let (small, small_classes) = fit(0.25);
        let (large, large_classes) = fit(4000.0);
        let (ss, ls) = (small.summary(), large.summary());
        assert_eq!(
            (small.n_classes(), ss.appearance_components),
            (large.n_classes(), ls.appearance_components),
            "seed {seed}: (K, components) differ between small and large units"
        );
        assert_eq!(ss.appearance_components, 1, "seed {seed}: Gaussian terrain");
        assert_eq!(small.n_classes(), 3, "seed {seed}: Table I has 3 terrains");
        // The same classes, up to their order.
        let differ = matched_class_error_pct(&small_classes, &large_classes, 3);
        assert!(
            differ <= 2.0,
            "seed {seed}: {differ:.1} % of samples change class"
        );
    }
}

#[test]
fn one_class_is_never_a_sub_mixture() {
    // Clumpy appearance: a 1-class sub-mixture models the clumps far better than one Gaussian,
    // but the saved model has one Gaussian, and one class has nothing to label. Under K by BIC
    // that fit used to win over real terrain classes.
    let (x, y, z, _, _) = clumpy_terrain(600, 3);
    let ds = SlipDataset::new(2, x, y, z).unwrap();
    let one = SlipEm::params(1).seed(2).fit(&ds).unwrap();
    let paper = SlipEm::params(1)
        .seed(2)
        .sub_components(1)
        .fit(&ds)
        .unwrap();
    assert_eq!(one.summary().appearance_components, 1);
    assert_eq!(one.to_json().unwrap(), paper.to_json().unwrap());
    let auto = SlipEm::params(3)
        .classes(ClassCount::Auto { min: 1, max: 4 })
        .seed(2)
        .fit(&ds)
        .unwrap();
    assert!(auto.n_classes() >= 2, "K = {}", auto.n_classes());
}
