//! Behaviour of the EM (paper Fig. 4) on data from known models, determinism, bad input, and
//! the Table I scenarios on the shared dev table against the Python reference (shared/ref).
#![allow(clippy::unwrap_used, clippy::type_complexity)]

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use slipmap_learn::em::{simulate_table1, simulated_slip_pct};
use slipmap_learn::*;

/// Three well-separated classes with known parameters; slip curves linear in slope.
/// Returns the data set and the true (mean, slope coefficient %/deg, intercept %, sigma %, prior).
fn known_model(n: usize, seed: u64) -> (SlipDataset, Vec<([f64; 2], f64, f64, f64, f64)>) {
    let truth = vec![
        ([0.0, 0.0], 0.5, 2.0, 1.0, 0.5),
        ([3.0, 0.5], 2.0, 5.0, 2.0, 0.3),
        ([0.5, 3.0], 1.0, 20.0, 1.5, 0.2),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nn = Normal::new(0.0, 1.0).unwrap();
    let (mut f, mut y, mut z, mut l) = (vec![], vec![], vec![], vec![]);
    for _ in 0..n {
        let u: f64 = rng.gen();
        let j = if u < 0.5 {
            0
        } else if u < 0.8 {
            1
        } else {
            2
        };
        let (m, a, b, s, _) = truth[j];
        f.push(m[0] + 0.4 * nn.sample(&mut rng));
        f.push(m[1] + 0.3 * nn.sample(&mut rng));
        let slope: f64 = rng.gen_range(-5.0..25.0);
        y.push(slope);
        z.push(a * slope + b + s * nn.sample(&mut rng));
        l.push(j);
    }
    (
        SlipDataset::new(2, f, y, z)
            .unwrap()
            .with_labels(l)
            .unwrap(),
        truth,
    )
}

#[test]
fn em_recovers_known_parameters() {
    let (ds, truth) = known_model(3000, 1);
    let model = SlipEm::params(3).seed(3).outlier(false).fit(&ds).unwrap();
    for (m, a, b, s, prior) in truth {
        // the learnt class nearest to this true mean
        let c = model
            .classes()
            .iter()
            .enumerate()
            .min_by(|x, y| {
                let dx = (x.1.mean[0] - m[0]).powi(2) + (x.1.mean[1] - m[1]).powi(2);
                let dy = (y.1.mean[0] - m[0]).powi(2) + (y.1.mean[1] - m[1]).powi(2);
                dx.total_cmp(&dy)
            })
            .unwrap();
        let (j, c) = c;
        assert!(
            (c.mean[0] - m[0]).abs() < 0.05 && (c.mean[1] - m[1]).abs() < 0.05,
            "mean {:?} vs {m:?}",
            c.mean
        );
        assert!(
            (c.cov[0] - 0.16).abs() < 0.03 && (c.cov[3] - 0.09).abs() < 0.02,
            "cov {:?}",
            c.cov
        );
        assert!(
            (c.prior - prior).abs() < 0.03,
            "prior {} vs {prior}",
            c.prior
        );
        assert!(
            (c.slip_var_pct2.sqrt() - s).abs() < 0.15 * s,
            "sigma {} vs {s}",
            c.slip_var_pct2.sqrt()
        );
        // compare curves, not coefficients (the basis is nearly collinear)
        for slope in [-4.0, 0.0, 10.0, 20.0, 24.0] {
            let got = model.slip_curve_pct(j, slope);
            assert!(
                (got - (a * slope + b)).abs() < 0.6,
                "class {j} at {slope} deg: {got} vs {}",
                a * slope + b
            );
        }
    }
    assert!(model.summary().converged);
}

/// EM's monotonicity holds for the exact M-step, so the ridge is off and the covariance
/// regulariser negligible here (with them the M-step maximises a slightly penalised objective).
#[test]
fn log_likelihood_never_decreases() {
    let mut checked = 0;
    for seed in 0..6u64 {
        let ds = simulate_table1(600, seed);
        for (scenario, outlier) in [
            (Scenario::Automatic, false),
            (Scenario::Automatic, true),
            (Scenario::Unsupervised, false),
        ] {
            let m = SlipEm::params(3)
                .scenario(scenario)
                .outlier(outlier)
                .seed(seed)
                .n_restarts(2)
                .sub_components(1) // the paper's EM (the sub-mixture search has its own tests)
                .tol(0.0)
                .max_iters(60)
                .ridge(0.0)
                .cov_reg(1e-12)
                .fit(&ds)
                .unwrap();
            let t = &m.summary().log_likelihood_trace;
            assert!(t.len() >= 5, "too short a trace: {}", t.len());
            for w in t.windows(2) {
                assert!(
                    w[1] >= w[0] - 1e-9 * w[0].abs().max(1.0),
                    "{scenario} outlier={outlier} seed {seed}: {} -> {}",
                    w[0],
                    w[1]
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 300);
}

#[test]
fn same_seed_same_model_with_one_and_two_threads() {
    let ds = simulate_table1(5000, 4);
    let fit = || {
        SlipEm::params(3)
            .seed(9)
            .n_restarts(4)
            .fit(&ds)
            .unwrap()
            .to_json()
            .unwrap()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(fit);
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(fit);
    assert_eq!(one, two);
    let other = SlipEm::params(3)
        .seed(10)
        .n_restarts(4)
        .fit(&ds)
        .unwrap()
        .to_json()
        .unwrap();
    assert_ne!(one, other, "the seed must matter");
}

#[test]
fn trained_model_round_trips_through_json() {
    let ds = simulate_table1(500, 2);
    let m = SlipEm::params(3).seed(1).fit(&ds).unwrap();
    let back = SlipModel::from_json(&m.to_json().unwrap()).unwrap();
    assert_eq!(m, back);
    let (p, q) = (
        m.predict(&[0.37, 0.33], 12.0).unwrap(),
        back.predict(&[0.37, 0.33], 12.0).unwrap(),
    );
    assert_eq!(p, q);
}

#[test]
fn warm_start_continues_from_a_model() {
    let ds = simulate_table1(2000, 5);
    let cold = SlipEm::params(3).seed(2).fit(&ds).unwrap();
    let warm = SlipEm::params(3)
        .warm_start(Some(cold.clone()))
        .fit(&ds)
        .unwrap();
    assert!(
        warm.summary().n_iters <= 3,
        "warm start from a converged model took {} iterations",
        warm.summary().n_iters
    );
    assert!(
        (warm.summary().log_likelihood - cold.summary().log_likelihood).abs()
            < 1e-3 * cold.summary().log_likelihood.abs()
    );
    let e = SlipEm::params(2)
        .warm_start(Some(cold))
        .fit(&ds)
        .unwrap_err();
    assert!(matches!(e, LearnError::WarmStartMismatch { .. }), "{e}");
}

#[test]
fn bic_chooses_three_classes_on_three_class_data() {
    let (ds, _) = known_model(1500, 8);
    let m = SlipEm::params(3)
        .classes(ClassCount::Auto { min: 1, max: 5 })
        .n_restarts(4)
        .fit(&ds)
        .unwrap();
    assert_eq!(m.n_classes(), 3, "{:?}", m.summary().bic_by_classes);
    assert_eq!(m.summary().bic_by_classes.len(), 5);
}

#[test]
fn outlier_component_finds_injected_outliers() {
    let (ds, _) = known_model(2000, 3);
    let mut slip = ds.slip_pct().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for v in slip.iter_mut().step_by(20) {
        *v = rng.gen_range(0.0..100.0);
    }
    let ds2 = SlipDataset::new(2, ds.features().to_vec(), ds.slope_deg().to_vec(), slip).unwrap();
    let m = SlipEm::params(3).outlier(true).seed(1).fit(&ds2).unwrap();
    let frac = m.outlier().unwrap().weight;
    assert!(
        (0.03..0.07).contains(&frac),
        "outlier fraction {frac} (injected 5 %)"
    );
}

#[test]
fn nonneg_curves_have_nonnegative_coefficients() {
    let ds = simulate_table1(800, 1);
    let m = SlipEm::params(3).nonneg(true).seed(1).fit(&ds).unwrap();
    assert!(m
        .classes()
        .iter()
        .all(|c| c.theta.iter().all(|t| *t >= 0.0)));
}

#[test]
fn bad_inputs_return_errors() {
    assert!(matches!(
        SlipDataset::new(2, vec![0.0; 3], vec![1.0, 2.0], vec![1.0, 2.0]),
        Err(LearnError::Shape { .. })
    ));
    assert!(matches!(
        SlipDataset::new(1, vec![0.0, f64::NAN], vec![1.0, 2.0], vec![1.0, 2.0]),
        Err(LearnError::NonFinite {
            what: "features",
            index: 1
        })
    ));
    assert!(matches!(
        SlipDataset::new(1, vec![0.0, 1.0], vec![1.0, f64::INFINITY], vec![1.0, 2.0]),
        Err(LearnError::NonFinite {
            what: "slope_deg",
            index: 1
        })
    ));
    assert!(matches!(
        SlipDataset::new(1, vec![0.0, 1.0], vec![1.0, 2.0], vec![f64::NAN, 2.0]),
        Err(LearnError::NonFinite {
            what: "slip_pct",
            index: 0
        })
    ));
    let empty = SlipDataset::empty(2);
    assert!(matches!(
        SlipEm::params(3).fit(&empty),
        Err(LearnError::EmptyDataset)
    ));
    let two = SlipDataset::new(1, vec![0.0, 1.0], vec![1.0, 2.0], vec![1.0, 2.0]).unwrap();
    assert!(matches!(
        SlipEm::params(3).fit(&two),
        Err(LearnError::TooFewSamples {
            n_samples: 2,
            n_classes: 3
        })
    ));
    assert!(matches!(
        SlipEm::params(2).scenario(Scenario::Supervised).fit(&two),
        Err(LearnError::MissingLabels)
    ));
    let labelled = two.clone().with_labels(vec![0, 5]).unwrap();
    assert!(matches!(
        SlipEm::params(2)
            .scenario(Scenario::Supervised)
            .fit(&labelled),
        Err(LearnError::LabelOutOfRange {
            label: 5,
            index: 1,
            ..
        })
    ));
    assert!(matches!(
        two.clone().with_labels(vec![0]),
        Err(LearnError::Shape { .. })
    ));
    assert!(matches!(
        SlipEm::params(0).fit(&two),
        Err(LearnError::Param(_))
    ));
    let mut ds = SlipDataset::empty(2);
    assert!(matches!(
        ds.push(&SlipSample {
            features: vec![1.0],
            slope_deg: 0.0,
            slip_pct: 0.0,
            label: None
        }),
        Err(LearnError::FeatureDim {
            expected: 2,
            got: 1
        })
    ));
    let m = SlipEm::params(2)
        .fit(
            &SlipDataset::new(
                1,
                vec![0.0, 0.1, 1.0, 1.1],
                vec![0.0, 5.0, 0.0, 5.0],
                vec![0.0, 1.0, 5.0, 6.0],
            )
            .unwrap(),
        )
        .unwrap();
    assert!(matches!(
        m.predict(&[0.0, 1.0], 1.0),
        Err(LearnError::FeatureDim {
            expected: 1,
            got: 2
        })
    ));
    assert!(matches!(
        m.predict(&[f64::NAN], 1.0),
        Err(LearnError::NonFinite { .. })
    ));
    assert!(matches!(
        m.predict(&[0.0], f64::NAN),
        Err(LearnError::NonFinite { .. })
    ));
    let wide = SlipDataset::new(7, vec![0.0; 14], vec![0.0; 2], vec![0.0; 2]).unwrap();
    assert!(matches!(
        SlipEm::params(1).fit(&wide),
        Err(LearnError::Shape { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
    #[test]
    fn responsibilities_and_class_probs_sum_to_one(x0 in -1.0f64..2.0, x1 in -1.0f64..2.0, slope in -10.0f64..30.0, slip in -20.0f64..120.0) {
        let ds = simulate_table1(300, 1);
        let m = SlipEm::params(3).n_restarts(1).sub_components(1).seed(0).fit(&ds).unwrap();
        let mut r = [0.0; 3];
        m.responsibilities(&[x0, x1], slope, slip, &mut r).unwrap();
        prop_assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        prop_assert!(r.iter().all(|v| (0.0..=1.0).contains(v)));
        m.class_probs(&[x0, x1], &mut r).unwrap();
        prop_assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let p = m.predict(&[x0, x1], slope).unwrap();
        prop_assert!(p.slip_std_pct >= 0.0 && p.class_prob >= 1.0 / 3.0 - 1e-12);
    }
}

/// Rows of the shared dev table: (run, train?, features, slope, slip, label, slip_true).
type Row = (i64, bool, [f64; 2], f64, f64, usize, f64);

fn dev_table() -> Option<Vec<Row>> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/slip_datasets/sim_table1_dev.csv");
    let text = std::fs::read_to_string(&path).ok()?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next()?.split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (cr, cs, c0, c1, cy, cz, cl, ct) = (
        col("run"),
        col("split"),
        col("f0"),
        col("f1"),
        col("slope_deg"),
        col("slip_pct"),
        col("label"),
        col("slip_true_pct"),
    );
    let names = ["gravel", "sand", "soil"];
    Some(
        lines
            .map(|l| {
                let v: Vec<&str> = l.split(',').collect();
                let f = |c: usize| v[c].parse::<f64>().unwrap();
                (
                    v[cr].parse().unwrap(),
                    v[cs] == "train",
                    [f(c0), f(c1)],
                    f(cy),
                    f(cz),
                    names.iter().position(|n| *n == v[cl]).unwrap(),
                    f(ct),
                )
            })
            .collect(),
    )
}

/// Mean (class error %, slip MAE %) over runs for each scenario.
fn table1(rows: &[Row], outlier: bool) -> Vec<(f64, f64)> {
    let mut runs: Vec<i64> = rows.iter().map(|r| r.0).collect();
    runs.dedup();
    let mut sums = vec![(0.0, 0.0); 3];
    for &run in &runs {
        let pick = |train: bool| -> Vec<&Row> {
            rows.iter().filter(|r| r.0 == run && r.1 == train).collect()
        };
        let (tr, te) = (pick(true), pick(false));
        let ds = SlipDataset::new(
            2,
            tr.iter().flat_map(|r| r.2).collect(),
            tr.iter().map(|r| r.3).collect(),
            tr.iter().map(|r| r.4).collect(),
        )
        .unwrap()
        .with_labels(tr.iter().map(|r| r.5).collect())
        .unwrap();
        for (s, sc) in Scenario::ALL.iter().enumerate() {
            let m = SlipEm::params(3)
                .scenario(*sc)
                .seed(run as u64)
                .outlier(outlier)
                .sub_components(1) // the reference runs the paper's EM
                .fit(&ds)
                .unwrap();
            let preds: Vec<SlipPrediction> =
                te.iter().map(|r| m.predict(&r.2, r.3).unwrap()).collect();
            let truth: Vec<usize> = te.iter().map(|r| r.5).collect();
            let pc: Vec<usize> = preds.iter().map(|p| p.class).collect();
            let ce = if *sc == Scenario::Supervised {
                class_error_pct(&truth, &pc)
            } else {
                matched_class_error_pct(&truth, &pc, 3)
            };
            let mae = slip_mae_pct(
                &te.iter().map(|r| r.6).collect::<Vec<_>>(),
                &preds.iter().map(|p| p.slip_pct).collect::<Vec<_>>(),
            );
            sums[s].0 += ce / runs.len() as f64;
            sums[s].1 += mae / runs.len() as f64;
        }
    }
    sums
}

/// Python reference on sim_table1_dev.csv (docs/DATASETS.md, shared/ref/README.md:
/// `sim_table1.py --from-csv`, 20 runs): (class error %, slip MAE %) for unsupervised,
/// automatic, supervised.
const REFERENCE: [(f64, f64); 3] = [(36.0, 8.40), (20.38, 4.81), (15.46, 3.98)];

#[test]
fn dev_table_matches_or_beats_the_python_reference() {
    let Some(rows) = dev_table() else {
        eprintln!("skipping: ../shared/data/slip_datasets/sim_table1_dev.csv not found");
        return;
    };
    // Reference-exact configuration (no outlier component).
    let plain = table1(&rows, false);
    for (s, ((ce, mae), (rce, rmae))) in plain.iter().zip(REFERENCE).enumerate() {
        assert!(
            *ce <= rce * 1.10 && *mae <= rmae * 1.10,
            "scenario {s}: {ce:.2} / {mae:.2} vs reference {rce} / {rmae}"
        );
    }
    // Supervised is deterministic: it must match the reference (given to 2 decimals).
    assert!(
        (plain[2].0 - 15.46).abs() < 0.006 && (plain[2].1 - 3.98).abs() < 0.006,
        "supervised {:?}",
        plain[2]
    );
    // Default configuration (outlier component): the targets of the issue.
    let robust = table1(&rows, true);
    let gap = |i: usize, t: &[(f64, f64)]| {
        let g = |f: fn(&(f64, f64)) -> f64| 100.0 * (f(&t[0]) - f(&t[1])) / (f(&t[0]) - f(&t[2]));
        if i == 0 {
            g(|x| x.1)
        } else {
            g(|x| x.0)
        }
    };
    eprintln!(
        "plain {plain:?}\nrobust {robust:?}\ngap slip {:.1} class {:.1}",
        gap(0, &robust),
        gap(1, &robust)
    );
    assert!(
        gap(0, &robust) >= 85.0 && gap(1, &robust) >= 80.0,
        "gap closed {:.1} / {:.1}",
        gap(0, &robust),
        gap(1, &robust)
    );
    assert!(robust[1].1 - robust[2].1 <= 1.0);
    for (s, ((ce, mae), (rce, rmae))) in robust.iter().zip(REFERENCE).enumerate() {
        assert!(
            *ce <= rce * 1.10 && *mae <= rmae * 1.10,
            "robust scenario {s}: {ce:.2} / {mae:.2}"
        );
    }
}

#[test]
fn simulated_curves_match_the_reference_figures() {
    // shared/ref/README.md: ~34/10/6 % at 10 deg, 94/40/20 % at 20 deg.
    assert!((simulated_slip_pct(0, 10.0) - 33.9).abs() < 0.5);
    assert!((simulated_slip_pct(1, 20.0) - 39.8).abs() < 0.5);
    assert!((simulated_slip_pct(2, 20.0) - 20.0).abs() < 1e-9);
}
