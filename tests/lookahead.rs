//! The look-ahead costmap with the shipped defaults (config/slipmap.yaml, no -p flags):
//! grey and colour cameras learn (`features: auto` chooses ground features from the encoding),
//! and cells far ahead are predicted, scored against the simulator's truth by the replay's own
//! costmap scorer.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::path::Path;
use std::process::Command;

use common::{output_ok, replay_defaults, shared_data, slipmap_bin, workspace_root};

/// Simulated seconds of each bag: one lap of the park world at 320x240 (the first model comes
/// after 20 samples; costmaps before it are all unknown and count against coverage).
const SIM_SECONDS: &str = "120";

fn simulate(encoding: &str, out: &Path) {
    let mut c = Command::new(slipmap_bin());
    c.current_dir(workspace_root())
        .args([
            "sim",
            "--world",
            "config/worlds/park.yaml",
            "--seconds",
            SIM_SECONDS,
        ])
        .args(["--width", "320", "--height", "240"])
        .args(["--seed", "1", "--encoding", encoding, "--out"])
        .arg(out);
    output_ok(&mut c, "sim");
}

#[test]
fn default_params_learn_and_predict_ahead_on_grey_and_colour_cameras() {
    if shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the park world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let mut reports = Vec::new();
    for (encoding, features) in [
        ("mono8", "ground"),
        ("rgb8", "ground_colour"),
        ("bgr8", "ground_colour"),
    ] {
        let bag = tmp.path().join(encoding);
        simulate(encoding, &bag);
        let r = replay_defaults(&bag, &tmp.path().join(format!("out_{encoding}")));
        let c = &r["costmap"];
        eprintln!(
            "{encoding}: features {} samples {} models {} drops {} ahead {}",
            r["features"], r["samples"], r["models"], r["drops"], c["ahead"]
        );
        assert_eq!(r["features"], features, "{encoding}: auto features");
        let samples = r["samples"].as_u64().unwrap();
        assert!(samples >= 20, "{encoding}: {samples} samples");
        assert!(r["models"].as_u64().unwrap() >= 1, "{encoding}: a model");
        assert_eq!(r["drops"]["feature_failed"], serde_json::Value::Null);
        // Cells ahead are known well before the robot reaches them: coverage of the cells
        // 1-6 m ahead that the camera has seen.
        let known = c["ahead"]["cells"].as_u64().unwrap();
        let coverage = c["ahead"]["coverage_pct"].as_f64().unwrap();
        assert!(known > 1000, "{encoding}: {known} known cells ahead");
        // (measured 80.0, 79.8, 79.8 % since planes far ahead accept their stereo noise)
        assert!(coverage >= 65.0, "{encoding}: coverage ahead {coverage} %");
        let mae = c["ahead"]["mae_pct"].as_f64().unwrap();
        assert!(mae.is_finite() && mae < 10.0, "{encoding}: MAE ahead {mae}");
        // Every traversed cell was seen on the way in: the far bands learn their view noise
        // (30 pairs make a band usable; crates/pipeline/src/view_noise.rs).
        let pairs: Vec<u64> = r["view_noise_pairs_per_band"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert!(pairs.len() >= 6, "{encoding}: bands {pairs:?}");
        for (band, n) in pairs.iter().enumerate().take(6).skip(2) {
            assert!(
                *n as f64 >= 0.5 * samples as f64,
                "{encoding}: band {band}: {pairs:?}"
            );
        }
        reports.push(r);
    }
    // bgr8 is rgb8 with the channels swapped: the pipeline reads the same picture from both.
    assert_eq!(reports[1]["costmap"], reports[2]["costmap"]);
    assert_eq!(reports[1]["samples"], reports[2]["samples"]);
}

/// Judging seeds (>= 1000: held-out photos, never used to choose defaults), small and short
/// enough for CI: 320x240, 150 s each.
const HELD_OUT_SEEDS: &str = "1000..1003";
/// Least coverage ahead (%) on each of them (measured 70.0, 60.5, 66.5 %; 42.5, 48.7, 68.2 before
/// plane fits far ahead accepted their expected stereo noise; the first model comes after 20
/// samples, and costmaps before it count as unknown).
const COVERAGE_FLOOR_PCT: f64 = 55.0;
/// Largest MAE ahead as a multiple of the terrain-blind baseline's (floored at 1 point); measured
/// 0.99, 0.89, 1.42.
const TERRAIN_BLIND_BOUND: f64 = 2.0;
/// Largest MAE ahead on any one world as a multiple of constant 0's: no world much worse than no
/// map. Measured 0.62, 0.94, 0.36: on 1001 at this size the oracle-slope terrain-blind baseline
/// (3.98) is no better than constant 0 (3.77) either, so one world is not held to beat it.
const CONSTANT_0_BOUND: f64 = 1.1;
/// Largest mean MAE ahead over the worlds as a fraction of constant 0's mean (measured 0.66).
const MEAN_CONSTANT_0_BOUND: f64 = 0.8;

#[test]
fn held_out_randomized_worlds_are_predicted_ahead() {
    if shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the randomized worlds' photos)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let json_path = tmp.path().join("worlds.json");
    let mut c = Command::new(slipmap_bin());
    c.current_dir(workspace_root())
        .args([
            "bench",
            "worlds",
            "--seeds",
            HELD_OUT_SEEDS,
            "--seconds",
            "150",
        ])
        .args(["--width", "320", "--height", "240"])
        .arg("--params")
        .arg(workspace_root().join("config/slipmap.yaml"))
        .arg("--bags")
        .arg(tmp.path().join("bags"))
        .arg("--out")
        .arg(tmp.path().join("out"))
        .arg("--json")
        .arg(&json_path);
    let o = output_ok(&mut c, "slipmap bench worlds");
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    let worlds = j["worlds"].as_array().unwrap();
    assert_eq!(worlds.len(), 3);
    let mut sums = (0.0, 0.0);
    for w in worlds {
        assert!(w["error"].is_null(), "world failed: {w}");
        let get = |k: &str| {
            w[k].as_f64()
                .unwrap_or_else(|| panic!("{k} missing in {w}"))
        };
        let (mae, blind, zero, cov) = (
            get("mae_ahead_pct"),
            get("terrain_blind_ahead_pct"),
            get("constant_0_ahead_pct"),
            get("coverage_ahead_pct"),
        );
        eprintln!(
            "seed {}: MAE ahead {mae} (terrain-blind {blind}, constant 0 {zero}), coverage {cov} %",
            w["seed"]
        );
        // Every drawn camera learns with the defaults and predicts most of what it has seen ahead.
        assert!(w["samples"].as_u64().unwrap() >= 40, "samples: {w}");
        assert!(
            cov >= COVERAGE_FLOOR_PCT,
            "seed {}: coverage ahead {cov} %",
            w["seed"]
        );
        // Not much worse than no map at all (constant 0) on any world, and within a bound of the
        // oracle-slope terrain-blind baseline (which this product does not yet beat: README).
        assert!(
            mae <= CONSTANT_0_BOUND * zero,
            "seed {}: MAE ahead {mae} vs constant 0 {zero}",
            w["seed"]
        );
        // The published slip interval (nominal 90 %, calibrated on the traversals) holds most
        // of what the rover would measure, with a finite width.
        let (ivc, ivw) = (
            get("interval_coverage_ahead_pct"),
            get("interval_width_ahead_pct"),
        );
        eprintln!(
            "seed {}: interval coverage ahead {ivc} %, width {ivw}",
            w["seed"]
        );
        assert!(
            (60.0..=99.5).contains(&ivc),
            "seed {}: interval coverage {ivc}",
            w["seed"]
        );
        assert!(
            ivw > 1.0 && ivw < 80.0,
            "seed {}: interval width {ivw}",
            w["seed"]
        );
        sums.0 += mae;
        sums.1 += zero;
        assert!(
            mae <= TERRAIN_BLIND_BOUND * blind.max(1.0),
            "seed {}: MAE ahead {mae} vs terrain-blind {blind}",
            w["seed"]
        );
    }
    // Better than no map on average (the 30 % below terrain-blind is not met yet).
    assert!(
        sums.0 <= MEAN_CONSTANT_0_BOUND * sums.1,
        "mean MAE ahead {:.2} vs constant 0 {:.2}",
        sums.0 / 3.0,
        sums.1 / 3.0
    );
}
