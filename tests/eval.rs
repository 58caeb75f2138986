//! `slipmap eval` end to end on the shared dev tables (../shared/data/slip_datasets): the paper's
//! three training scenarios, with thresholds measured on these tables (so a regression fails).

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::process::Command;

use common::{output_ok, shared_data, slipmap_bin};

fn eval(table: &str, features: &str) -> Option<serde_json::Value> {
    let data = shared_data()?;
    let tmp = tempfile::tempdir().unwrap();
    let json = tmp.path().join("eval.json");
    output_ok(
        Command::new(slipmap_bin())
            .arg("eval")
            .arg(data.join("slip_datasets").join(table))
            .args(["--features", features, "--json"])
            .arg(&json),
        "eval",
    );
    Some(serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap())
}

fn get(r: &serde_json::Value, scenario: &str, key: &str) -> f64 {
    r["scenarios"][scenario][key].as_f64().unwrap()
}

/// Real photos, texton + Isomap features fitted on each run's train photos, test photos embedded
/// out of sample. Measured (10 runs): class error 25.98 / 7.71 / 8.11 %, slip MAE 2.44 / 1.13 /
/// 1.10 % (unsupervised / automatic / supervised), gap closed 97.9 % (slip) and 102.2 % (class).
/// With `--sub-components 1` (the paper's EM with one Gaussian per class, slip-aware starts)
/// automatic was 17.89 / 1.69 (56.5 % and 45.3 %).
#[test]
fn texton_features_on_real_photos_let_slip_supervise_the_clustering() {
    let Some(r) = eval("patches_dev.csv", "texton") else {
        eprintln!("skipping: ../shared/data not found (patches_dev.csv)");
        return;
    };
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    // Without --classes, K is the table's number of labels, and the report says so.
    assert_eq!(r["classes"], 3);
    assert_eq!(
        r["classes_from"],
        "distinct labels of the table, train and test rows"
    );
    assert!(get(&r, "supervised", "class_error_pct") <= 10.0);
    assert!(get(&r, "automatic", "class_error_pct") <= 10.0);
    assert!(get(&r, "automatic", "slip_mae_pct") <= 1.30);
    // the target: automatic supervision closes >= 80 % of the gap on both
    assert!(r["gap_closed_pct"]["slip_mae"].as_f64().unwrap() >= 80.0);
    assert!(r["gap_closed_pct"]["class_error"].as_f64().unwrap() >= 80.0);
}
