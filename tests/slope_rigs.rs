//! Slope on randomized rigs with the shipped defaults: `slipmap sim --randomize N` draws a world
//! and robot (tuning seeds), shrunk to 320x240 to keep the test short, and `slipmap replay`
//! with config/slipmap.yaml must measure the driven cells' slopes within the targets
//! (bias <= 0.5 deg, RMS <= 1.0 deg against the simulator's truth over the same traversal).
//!
//! Seed 5: a low (0.62 m), wide-baseline (0.195 m) camera pitched 23 deg, whose nearest ground
//! has a 72 px disparity, past the former fixed 64 px search range (before: 1.74 deg RMS, bias
//! +0.77 deg; now 0.68 / -0.03). Seed 10: a narrow (0.093 m) baseline, whose noisy far views of
//! the cells ahead tilted the driven cells' planes (before: 1.71 deg RMS, bias -1.14 deg; now
//! 0.78 / -0.13). Needs ../shared/data (the photos); skips without it, fails under CI=true.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::path::Path;
use std::process::Command;

use common::{output_ok, shared_data, slipmap_bin, workspace_root};

fn check_seed(seed: u32) {
    if shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the randomized worlds' photos)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("bag");
    let out = tmp.path().join("out");
    let seed_s = seed.to_string();
    output_ok(
        Command::new(slipmap_bin())
            .current_dir(workspace_root())
            .args(["sim", "--randomize", &seed_s, "--seconds", "60"])
            .args(["--width", "320", "--height", "240", "--out"])
            .arg(&bag),
        "slipmap sim --randomize",
    );
    output_ok(
        Command::new(slipmap_bin())
            .arg("replay")
            .arg(&bag)
            .arg("--params")
            .arg(workspace_root().join("config/slipmap.yaml"))
            .arg("--out")
            .arg(&out)
            .args(["--quiet", "--no-timing"]),
        "slipmap replay",
    );
    let r: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&out).join("report.json")).unwrap(),
    )
    .unwrap();
    let n = r["samples_matched_to_truth"].as_u64().unwrap();
    let rms = r["slope_rms_deg"].as_f64().unwrap();
    let bias = r["slope_bias_deg"].as_f64().unwrap();
    eprintln!("seed {seed}: {n} samples, slope RMS {rms} deg, bias {bias} deg");
    assert!(
        n >= 40,
        "seed {seed}: only {n} samples matched to the truth"
    );
    assert!(rms <= 1.0, "seed {seed}: slope RMS {rms} deg");
    assert!(bias.abs() <= 0.5, "seed {seed}: slope bias {bias} deg");
}

#[test]
fn wide_baseline_low_camera_seed_5() {
    check_seed(5);
}

#[test]
fn narrow_baseline_seed_10() {
    check_seed(10);
}
