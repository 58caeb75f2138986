//! End to end: `slipmap drive --randomize 4 --goals 1 --seconds 90 --bag` runs the three
//! planners, writes drive.json (every planner's figures, the gap closed) and drive.png, and a
//! bag of the slipmap drive that `slipmap replay` reads and scores like any other.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::process::Command;

use common::{output_ok, shared_data, skip_without_shared, slipmap_bin, workspace_root};

#[test]
fn drive_writes_its_figures_and_a_replayable_bag() {
    if skip_without_shared("the randomized worlds' photos") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("drive");
    let o = output_ok(
        Command::new(slipmap_bin())
            .current_dir(workspace_root())
            .args(["--log", "warn", "drive", "--randomize", "4", "--goals", "1"])
            .args([
                "--seconds",
                "90",
                "--params",
                "config/slipmap.yaml",
                "--bag",
            ])
            .arg("--data-dir")
            .arg(shared_data().unwrap())
            .arg("--out")
            .arg(&out),
        "slipmap drive",
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("gap closed"), "{stdout}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("drive.json")).unwrap()).unwrap();
    let planners = &doc["planners"];
    for name in ["terrain_blind", "slipmap", "oracle"] {
        let p = &planners[name];
        let integral = p["slip_integral_pct_m"].as_f64().unwrap();
        let dist = p["distance_m"].as_f64().unwrap();
        let wheel = p["wheel_distance_m"].as_f64().unwrap();
        assert!(integral > 0.0 && dist > 5.0 && wheel >= dist, "{name}: {p}");
        assert_eq!(p["goals"], 1, "{name}");
        assert!(p["time_s"].as_f64().unwrap() <= 90.0 + 1e-6);
        for k in [
            "stuck_events",
            "cells_over_stop_slip",
            "goals_reached",
            "replans",
        ] {
            assert!(p[k].is_u64(), "{name}.{k}: {p}");
        }
    }
    assert!(planners["slipmap"]["costmaps"].as_u64().unwrap() > 100);
    assert_eq!(planners["oracle"]["costmaps"], 0);
    let (b, s, o_) = (
        planners["terrain_blind"]["slip_integral_pct_m"]
            .as_f64()
            .unwrap(),
        planners["slipmap"]["slip_integral_pct_m"].as_f64().unwrap(),
        planners["oracle"]["slip_integral_pct_m"].as_f64().unwrap(),
    );
    match doc["gap_closed_pct"]["slip_integral"].as_f64() {
        Some(g) => assert!((g - 100.0 * (b - s) / (b - o_)).abs() < 1e-6, "{g}"),
        None => assert!(b - o_ < 0.05 * b, "null gap with blind {b}, oracle {o_}"),
    }
    assert_eq!(doc["goals_m"].as_array().unwrap().len(), 1);
    let png = std::fs::metadata(out.join("drive.png")).unwrap();
    assert!(png.len() > 10_000, "drive.png is {} bytes", png.len());

    // The slipmap drive's bag replays like any other (the sensor topics and the truth).
    let rep = tmp.path().join("replay");
    output_ok(
        Command::new(slipmap_bin())
            .current_dir(workspace_root())
            .args(["--log", "warn", "replay", "--params", "config/slipmap.yaml"])
            .args(["--max-seconds", "40", "--quiet", "--no-timing"])
            .arg(out.join("bag"))
            .arg("--out")
            .arg(&rep),
        "slipmap replay of the drive bag",
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("report.json")).unwrap()).unwrap();
    let n = report["samples"].as_u64().unwrap_or(0);
    assert!(n >= 20, "replayed drive bag made {n} samples: {report}");
}
