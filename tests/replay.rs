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

use common::{shared_data, slipmap_bin, workspace_root};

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
        let world = workspace_root().join("config/worlds/tiny.yaml");
        let st = Command::new(slipmap_bin())
            .args(["sim", "--world"])
            .arg(&world)
            .args([
                "--seconds",
                SIM_SECONDS,
                "--seed",
                "1",
                "--encoding",
                "rgb8",
                "--out",
            ])
            .arg(&bag)
            .status()
            .unwrap();
        assert!(st.success(), "slipmap sim failed");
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
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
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
    let o = replay(bag, &a, None, &["--no-timing"]);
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
    assert!(slope <= 1.5, "slope RMS {slope} deg");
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
