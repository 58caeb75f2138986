//! End to end: `slipmap sim` writes a short bag of the tiny world, `slipmap replay` runs it through
//! the pipeline. Checks: samples are created, a model is trained, costmaps are published, the
//! report metrics stay within measured thresholds; two replays are byte-identical; a replay killed
//! with SIGKILL and restarted on the same data directory loses no logged sample and trains again.

#![allow(clippy::unwrap_used)] // test helpers

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::{output_ok, shared_data, simulate, slipmap_bin, workspace_root};

/// Simulated seconds of the test bag (the tiny world's drive takes about 18 s).
const SIM_SECONDS: &str = "40";

fn sim_bag() -> Option<&'static PathBuf> {
    static BAG: OnceLock<Option<PathBuf>> = OnceLock::new();
    BAG.get_or_init(|| {
        shared_data()?; // the world's textures live in shared/data
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("slipmap-replay-test");
        let bag = dir.join("tiny");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        simulate("config/worlds/tiny.yaml", SIM_SECONDS, &[], &bag);
        Some(bag)
    })
    .as_ref()
}

fn replay(bag: &Path, out: &Path, data_dir: Option<&Path>, extra: &[&str]) -> std::process::Output {
    let mut c = Command::new(slipmap_bin());
    c.arg("replay")
        .arg(bag)
        .arg("--params")
        .arg(workspace_root().join("config/slipmap.yaml"));
    c.arg("--out").arg(out).arg("--quiet");
    if let Some(d) = data_dir {
        c.arg("--data-dir").arg(d);
    }
    c.args(extra);
    output_ok(&mut c, "replay")
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

fn count_samples(data_dir: &Path) -> usize {
    // Reading the sample log the way the pipeline does.
    let mut n = 0;
    let Ok(rd) = std::fs::read_dir(data_dir.join("samples")) else {
        return 0;
    };
    let mut files: Vec<PathBuf> = rd.map(|e| e.unwrap().path()).collect();
    files.sort();
    for f in files {
        n += slipmap_pipeline::persist::read_sample_file(&f)
            .unwrap()
            .0
            .len();
    }
    n
}

#[test]
fn replay_end_to_end_and_deterministic() {
    let Some(bag) = sim_bag() else {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let table = tmp.path().join("samples.csv");
    let o = replay(
        bag,
        &a,
        None,
        &["--no-timing", "--table", table.to_str().unwrap()],
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("slope RMS"), "summary printed: {stdout}");
    replay(bag, &b, None, &["--no-timing"]);
    let r = report(&a);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    // Behaviour: samples, a trained model, costmaps.
    let samples = r["samples"].as_u64().unwrap();
    assert!(samples >= 20, "samples created: {samples}");
    assert!(r["models"].as_u64().unwrap() >= 1, "a model was trained");
    assert!(r["costmaps"].as_u64().unwrap() >= 50, "costmaps published");
    assert!(r["samples_matched_to_truth"].as_u64().unwrap() >= samples * 9 / 10);
    // Measurement accuracy against the simulator's truth (thresholds measured on this bag, with margin).
    let slope = r["slope_rms_deg"].as_f64().unwrap();
    let slip = r["slip_measurement_rms_pct"].as_f64().unwrap();
    // 1.00 deg measured with height_from_tilt (1.15 deg with the odometry's drifting z).
    assert!(slope <= 1.25, "slope RMS {slope} deg");
    assert!(slip <= 3.0, "slip measurement RMS {slip} %");
    for f in [
        "outputs.mcap",
        "report.json",
        "slip_curves.png",
        "costmap.png",
        "clusters.png",
    ] {
        assert!(a.join(f).is_file(), "{f} written");
    }
    // The sample table: one row per sample with its truth, readable by `slipmap eval`.
    let text = std::fs::read_to_string(&table).unwrap();
    let header = text.lines().next().unwrap();
    assert!(header.starts_with("run,split,slope_deg,slip_pct,label,slip_true_pct,f0"));
    let rows = text.lines().count() as u64 - 1;
    assert_eq!(rows, r["samples_matched_to_truth"].as_u64().unwrap());
    let mut c = Command::new(slipmap_bin());
    c.args(["eval", "--scenarios", "supervised", "--log", "warn"])
        .arg(&table);
    let o = output_ok(&mut c, "eval of the replay's table");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("supervised"), "{out}");
    // Determinism.
    let ma = std::fs::read(a.join("outputs.mcap")).unwrap();
    let mb = std::fs::read(b.join("outputs.mcap")).unwrap();
    assert!(ma.len() > 10_000);
    assert!(ma == mb, "outputs.mcap differ between two replays");
    let ra = std::fs::read(a.join("report.json")).unwrap();
    let rb = std::fs::read(b.join("report.json")).unwrap();
    assert!(ra == rb, "report.json differ between two replays");
}

#[test]
fn sigkill_mid_run_loses_no_logged_sample() {
    let Some(bag) = sim_bag() else {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    // Real time x4 so the kill lands mid-run.
    let mut child = Command::new(slipmap_bin())
        .arg("replay")
        .arg(bag)
        .arg("--out")
        .arg(tmp.path().join("killed"))
        .arg("--data-dir")
        .arg(&data)
        .args(["--quiet", "--realtime-factor", "4"])
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let mut before = 0;
    while t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(100));
        before = count_samples(&data);
        if before >= 10 {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL on Unix
    let _ = child.wait();
    let after_kill = count_samples(&data);
    assert!(before >= 10, "samples logged before the kill: {before}");
    assert!(
        after_kill >= before,
        "a logged sample was lost by the kill: {before} -> {after_kill}"
    );
    // Restart on the same data dir: everything reloaded, training resumes.
    let out = tmp.path().join("restart");
    replay(bag, &out, Some(&data), &[]);
    let r = report(&out);
    assert_eq!(
        r["samples_reloaded"].as_u64().unwrap() as usize,
        after_kill,
        "every logged sample reloaded"
    );
    assert!(
        r["samples_total"].as_u64().unwrap() as usize > after_kill,
        "new samples appended"
    );
    assert!(
        r["models"].as_u64().unwrap() >= 1,
        "training resumed after the restart"
    );
    assert!(count_samples(&data) >= after_kill + r["samples"].as_u64().unwrap() as usize);
}

/// The paper's claim end to end, through stereo, cells, slip measurement and the background
/// trainer: on the field world (soil and sand look alike in normalised colour but slip very
/// differently uphill) vision alone merges them, and automatic supervision recovers them.
/// Seed 1, two laps at 160x120 (about 35 s here): measured class error 25.27 / 3.23 / 5.91 % and
/// slip MAE 2.81 / 1.66 / 2.02 % (unsupervised / automatic / supervised), gap closed 146 % (slip
/// MAE) and 114 % (class error).
#[test]
fn automatic_supervision_closes_the_gap_on_the_field_world() {
    if shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the field world's textures)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag = tmp.path().join("field");
    let small = ["--width", "160", "--height", "120"];
    simulate("config/worlds/field.yaml", "240", &small, &bag);
    let out = tmp.path().join("out");
    // The field world is built for normalised colour (its soil and sand share a colour), so the
    // paper's `rg` features are pinned here; the default `auto` features are tested on their own.
    replay(&bag, &out, None, &["--no-timing", "-p", "features:=rg"]);
    let r = report(&out);
    let sc = &r["scenarios"];
    let get = |s: &str, k: &str| sc[s][k].as_f64().unwrap();
    let (u, a, s) = (
        get("unsupervised", "class_error_pct"),
        get("automatic", "class_error_pct"),
        get("supervised", "class_error_pct"),
    );
    eprintln!(
        "class error {u} / {a} / {s} %, gap closed {}",
        r["gap_closed_pct"]
    );
    // A real gap: vision alone merges the look-alike pair.
    assert!(u - s >= 10.0, "no vision ambiguity to resolve: {u} vs {s}");
    // Automatic supervision closes at least 80 % of it, on class error and on slip MAE.
    let closed = |k: &str| r["gap_closed_pct"][k].as_f64().unwrap();
    assert!(
        closed("class_error") >= 80.0,
        "class gap closed {}",
        closed("class_error")
    );
    assert!(
        closed("slip_mae") >= 80.0,
        "slip MAE gap closed {}",
        closed("slip_mae")
    );
    assert!(a <= s + 3.0, "automatic {a} % vs supervised {s} %");
    let slope = r["slope_rms_deg"].as_f64().unwrap();
    assert!(slope <= 1.2, "slope RMS {slope} deg (0.86 measured)");
}
