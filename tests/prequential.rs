//! `slipmap prequential` end to end on a synthetic drive: the node's training on the first n
//! samples predicts the next ones better than one curve for every terrain, about as well as the
//! same training with the true labels.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::fmt::Write as _;
use std::process::Command;

use common::{output_ok, slipmap_bin};

/// Deterministic standard normal draws (splitmix64 + Box-Muller).
struct Normal(u64);

impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn draw(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-12), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// 160 samples in blocks of 10 alternating between firm ground (slip 0.5 s + 2) and sand
/// (2 s + 20), slopes -10..15 deg, 2 % slip noise; the features tell them apart.
fn table() -> String {
    let mut rng = Normal(7);
    let mut t = String::from("run,slope_deg,slip_pct,label,slip_true_pct,f0,f1\n");
    for i in 0..160 {
        let sand = (i / 10) % 2 == 1;
        let s = -10.0 + 25.0 * rng.uniform();
        let truth = if sand { 2.0 * s + 20.0 } else { 0.5 * s + 2.0 };
        let f0 = if sand { 3.0 } else { 0.0 } + 0.2 * rng.draw();
        let f1 = 0.2 * rng.draw();
        let label = if sand { "sand" } else { "ground" };
        let slip = truth + 2.0 * rng.draw();
        writeln!(t, "0,{s},{slip},{label},{truth},{f0},{f1}").unwrap();
    }
    t
}

#[test]
fn the_nodes_training_predicts_the_next_samples_better_than_one_curve() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("drive.csv");
    std::fs::write(&csv, table()).unwrap();
    let json = tmp.path().join("p.json");
    let out = output_ok(
        Command::new(slipmap_bin())
            .arg("prequential")
            .arg(&csv)
            .args(["-p", "em_restarts:=2", "--json"])
            .arg(&json),
        "prequential",
    );
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}");
    assert!(
        text.contains("one-curve") && text.contains("supervised"),
        "{text}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let get = |k: &str| j[k].as_f64().unwrap();
    // First model at 20 samples (min_train_samples), then every 20: 140 predictions in 7 steps.
    assert_eq!(j["predictions"], 140);
    assert_eq!(j["steps"].as_array().unwrap().len(), 7);
    let (slipmap, one, mean, sup) = (
        get("slipmap_mae_pct"),
        get("one_curve_mae_pct"),
        get("mean_mae_pct"),
        get("supervised_mae_pct"),
    );
    // The two terrains are 20-40 points apart uphill: one curve splits the difference.
    assert!(
        slipmap < 0.5 * one,
        "slipmap {slipmap:.2} vs one curve {one:.2}"
    );
    assert!(one < mean, "one curve {one:.2} vs mean {mean:.2}");
    // Mechanical supervision finds the two terrains the labels name.
    assert!(
        slipmap < sup + 1.0,
        "slipmap {slipmap:.2} vs supervised {sup:.2}"
    );
    assert!(slipmap < 3.0, "slipmap {slipmap:.2}");
}

#[test]
fn a_table_without_features_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("bare.csv");
    std::fs::write(&csv, "run,slope_deg,slip_pct\n0,1.0,2.0\n0,2.0,3.0\n").unwrap();
    let out = Command::new(slipmap_bin())
        .arg("prequential")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("f0"), "{err}");
}
