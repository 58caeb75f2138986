//! End to end: `slipmap sim` writes a short tiny-world bag, `slipmap replay` runs it and scores
//! its costmaps against the truth (report.json `costmap`), and `slipmap score` on the replay's
//! outputs gives the same numbers. A bag without truth is refused with the missing topic named.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::path::Path;
use std::process::Command;

use common::{output_ok, simulate, skip_without_shared, slipmap_bin};

/// Simulated seconds: the tiny world's 11 m drive takes about 18 s, then the rover stands.
const SIM_SECONDS: &str = "30";

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn finite(v: &serde_json::Value, key: &str) -> f64 {
    let mut x = v;
    for k in key.split('.') {
        x = &x[k];
    }
    let f = x
        .as_f64()
        .unwrap_or_else(|| panic!("costmap.{key} is not a number: {x}"));
    assert!(f.is_finite(), "costmap.{key} = {f}");
    f
}

#[test]
fn replay_scores_its_costmaps_and_score_agrees() {
    if skip_without_shared("the tiny world's textures") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("tiny");
    simulate("config/worlds/tiny.yaml", SIM_SECONDS, &[], &bag);
    let out = tmp.path().join("out");
    let o = output_ok(
        Command::new(slipmap_bin())
            .arg("replay")
            .arg(&bag)
            .arg("--out")
            .arg(&out)
            .args(["--quiet", "--no-timing"]),
        "replay",
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("costmap vs truth") && stdout.contains("terrain-blind"),
        "costmap summary printed: {stdout}"
    );
    let report = json(&out.join("report.json"));
    let c = &report["costmap"];
    eprintln!("{}", serde_json::to_string_pretty(c).unwrap());
    for k in [
        "mae_pct",
        "bias_pct",
        "rmse_pct",
        "ahead.mae_pct",
        "ahead.bias_pct",
        "ahead.rmse_pct",
        "ahead.coverage_pct",
        "baselines.terrain_blind.mae_pct",
        "baselines.terrain_blind.ahead.mae_pct",
        "baselines.constant_0.mae_pct",
        "baselines.constant_0.ahead.mae_pct",
    ] {
        finite(c, k);
    }
    let cells = c["cells"].as_u64().unwrap();
    let ahead = c["ahead"]["cells"].as_u64().unwrap();
    assert!(ahead > 0 && cells > ahead, "cells {cells}, ahead {ahead}");
    let coverage = finite(c, "ahead.coverage_pct");
    assert!(coverage > 0.0 && coverage <= 100.0, "coverage {coverage} %");
    assert_eq!(
        c["costmaps"]["scored"], report["costmaps"],
        "every costmap scored"
    );
    for name in ["gravel", "sand"] {
        assert!(c["per_class"][name].is_object(), "per_class.{name}");
        // The grid map's terrain_class layer is read: every known cell ahead has its class.
        let by = c["per_class"][name]["ahead"]["by_learnt_class"]
            .as_object()
            .unwrap();
        let n: u64 = by.values().map(|v| v["cells"].as_u64().unwrap()).sum();
        assert_eq!(n, c["per_class"][name]["ahead"]["cells"].as_u64().unwrap());
    }
    // The prediction is registered with the truth: over all known cells it beats always-0 by a
    // wide margin (measured 2.2 vs 11.6 % on this bag).
    let (mae, zero) = (
        finite(c, "mae_pct"),
        finite(c, "baselines.constant_0.mae_pct"),
    );
    assert!(mae < 0.5 * zero, "MAE {mae} % vs constant 0 {zero} %");

    // `slipmap score` on the outputs: the same numbers.
    let score_json = tmp.path().join("score.json");
    let o = output_ok(
        Command::new(slipmap_bin())
            .arg("score")
            .arg(out.join("outputs.mcap"))
            .arg("--truth")
            .arg(&bag)
            .arg("--json")
            .arg(&score_json),
        "score",
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("terrain-blind"));
    assert_eq!(
        json(&score_json),
        *c,
        "slipmap score differs from the replay's report"
    );
    // The replay folder is accepted as OUTPUTS too.
    output_ok(
        Command::new(slipmap_bin())
            .arg("score")
            .arg(&out)
            .arg("--truth")
            .arg(&bag),
        "score DIR",
    );

    // A bag without truth (the outputs themselves): a clear error naming the missing topic.
    let o = Command::new(slipmap_bin())
        .arg("score")
        .arg(&out)
        .arg("--truth")
        .arg(out.join("outputs.mcap"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "scoring against a bag without truth must fail"
    );
    assert!(
        stderr.contains("/sim/truth/pose"),
        "error names the topic: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
