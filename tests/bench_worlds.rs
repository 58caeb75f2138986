//! End to end: `slipmap bench worlds` on one short randomized world (seed 1, 20 s, 320x240)
//! simulates it, replays it with the shipped params and writes worlds.json with one world whose
//! costmap MAE ahead is finite. A second run reuses the kept bag (no simulation) and deletes it.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::path::Path;
use std::process::Command;

use common::{output_ok, shared_data, skip_without_shared, slipmap_bin, workspace_root};

fn bench(tmp: &Path, extra: &[&str]) -> (serde_json::Value, String) {
    let json_path = tmp.join("worlds.json");
    let o = output_ok(
        Command::new(slipmap_bin())
            .current_dir(workspace_root())
            .args(["bench", "worlds", "--seeds", "1..2", "--seconds", "20"])
            .args(["--width", "320", "--height", "240"])
            // 20 s of driving gives fewer samples than the shipped first-training threshold
            // (20): train earlier so the costmap has predictions to score.
            .args(["-p", "min_train_samples:=5"])
            .arg("--data-dir")
            .arg(shared_data().unwrap())
            .arg("--bags")
            .arg(tmp.join("bags"))
            .arg("--out")
            .arg(tmp.join("out"))
            .arg("--json")
            .arg(&json_path)
            .args(extra),
        "slipmap bench worlds",
    );
    let j = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    (j, String::from_utf8_lossy(&o.stdout).into_owned())
}

#[test]
fn bench_worlds_one_short_world() {
    if skip_without_shared("the randomized worlds' photos") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("bags/rand_1_20_320x240");

    let (j, stdout) = bench(tmp.path(), &["--keep-bags"]);
    let worlds = j["worlds"].as_array().unwrap();
    assert_eq!(worlds.len(), 1, "{j}");
    let w = &worlds[0];
    assert!(w["error"].is_null(), "world failed: {w}");
    assert_eq!(w["seed"], 1);
    assert_eq!(w["camera"]["width"], 320);
    assert_eq!(w["camera"]["height"], 240);
    assert_eq!(w["bag_reused"], false);
    let mae = w["mae_ahead_pct"]
        .as_f64()
        .unwrap_or_else(|| panic!("no MAE ahead: {w}"));
    assert!(mae.is_finite() && mae >= 0.0, "MAE ahead {mae}");
    assert!(w["terrain_blind_ahead_pct"].as_f64().is_some(), "{w}");
    assert!(w["samples"].as_u64().unwrap() > 0, "{w}");
    assert_eq!(j["summary"]["worlds"], 1);
    assert_eq!(j["summary"]["failed"], 0);
    assert_eq!(j["summary"]["mae_ahead_pct"]["n"], 1);
    assert!(tmp.path().join("out/rand_1/report.json").is_file());
    assert!(
        bag.join("metadata.yaml").is_file(),
        "--keep-bags kept the bag"
    );
    assert!(stdout.contains("summary over 1 worlds"), "{stdout}");
    assert!(stdout.contains("targets:"), "{stdout}");

    // Again: the complete bag is reused, the result is the same (deterministic replay), and
    // without --keep-bags the bag is deleted afterwards.
    let (j2, _) = bench(tmp.path(), &[]);
    let w2 = &j2["worlds"][0];
    assert_eq!(w2["bag_reused"], true, "{w2}");
    assert_eq!(w2["mae_ahead_pct"], w["mae_ahead_pct"]);
    assert_eq!(w2["samples"], w["samples"]);
    assert!(!bag.exists(), "the bag is deleted after its replay");
}

/// `slipmap bench train` (Rust only): a table past `max_train_samples` (2000) is fit on the
/// bounded subset, a smaller one whole, and each row names the K chosen.
#[test]
fn bench_train_fits_the_bounded_retrain() {
    let o = output_ok(
        Command::new(slipmap_bin())
            .current_dir(workspace_root())
            .args(["bench", "train", "--n", "300", "2500", "--no-python"])
            .args(["--whole", "false"]),
        "bench train",
    );
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|w| w.first().is_some_and(|c| c.parse::<usize>().is_ok()))
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    // columns: N whole_s K bounded_s fit_n K python_s K ...
    assert_eq!((rows[0][0], rows[0][4]), ("300", "300"), "{text}");
    assert_eq!((rows[1][0], rows[1][4]), ("2500", "2000"), "{text}");
    for r in &rows {
        let secs: f64 = r[3].parse().unwrap();
        let k: usize = r[5].parse().unwrap();
        assert!(secs > 0.0 && (1..=6).contains(&k), "{r:?}");
        assert_eq!(r[6], "-", "no python column with --no-python: {r:?}");
    }
}
