//! The data directory on a full or a read-only filesystem (issue: reliability). A tmpfs of a few
//! KiB is mounted for the test (needs root or CAP_SYS_ADMIN; without it the test says so and
//! skips). Full: `slipmap replay` goes on and publishes every costmap, the log names the path
//! and "No space left on device", and what the full disk kept reads back as complete samples,
//! each byte for byte one the run published (no partial sample is read back). Read-only: the
//! replay fails at start with an error naming the data directory.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{shared_data, simulate, slipmap_bin, workspace_root};
use slipmap_bag::BagReader;

/// A tmpfs mounted at a fresh folder (the folder's temporary parent kept with it), unmounted
/// when dropped.
struct Tmpfs {
    at: PathBuf,
    _parent: tempfile::TempDir,
}

impl Tmpfs {
    /// Mounts a tmpfs with `options` (`size=8k`, `ro`, ...), or says why it cannot.
    fn mount(options: &str) -> Result<Tmpfs, String> {
        let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
        let at = dir.path().join("mnt");
        std::fs::create_dir(&at).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(&at)
            .output()
            .map_err(|e| format!("running mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(Tmpfs { at, _parent: dir })
    }

    fn remount(&self, options: &str) {
        let st = Command::new("mount")
            .args(["-o", &format!("remount,{options}")])
            .arg(&self.at)
            .status()
            .expect("mount");
        assert!(st.success(), "remount {options}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.at).status();
    }
}

/// The tiny world's 20 s bag (rgb8): 19 samples, one model.
fn tiny_bag(dir: &Path) -> Option<PathBuf> {
    shared_data()?;
    let bag = dir.join("tiny.mcap");
    simulate("config/worlds/tiny.yaml", "20", &[], &bag);
    Some(bag)
}

fn replay(bag: &Path, out: &Path, data_dir: &Path, extra: &[&str]) -> (bool, String) {
    let o = Command::new(slipmap_bin())
        .current_dir(workspace_root())
        .env("NO_COLOR", "1")
        .arg("replay")
        .arg(bag)
        .arg("--out")
        .arg(out)
        .arg("--data-dir")
        .arg(data_dir)
        .args(extra)
        .output()
        .expect("starting slipmap replay");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The CDR payloads of the `/slipmap/samples` messages of `path` that read back.
fn sample_payloads(path: &Path) -> Vec<Vec<u8>> {
    let Ok(reader) = BagReader::open(path) else {
        return Vec::new();
    };
    let Ok(messages) = reader.messages(Some(&["/slipmap/samples"])) else {
        return Vec::new();
    };
    messages.map_while(Result::ok).map(|m| m.data).collect()
}

#[test]
fn a_full_data_disk_loses_no_costmap_and_reads_back_only_whole_samples() {
    let mnt = match Tmpfs::mount("size=8k") {
        Ok(m) => m,
        Err(e) => {
            eprintln!("skipped: cannot mount a tmpfs ({e})");
            return;
        }
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let Some(bag) = tiny_bag(dir.path()) else {
        eprintln!("skipped: ../shared/data not found (the tiny world's textures)");
        return;
    };
    let data = mnt.at.join("data");
    let out = dir.path().join("out");
    let (ok, log) = replay(&bag, &out, &data, &[]);
    assert!(ok, "the replay must go on when the data disk fills: {log}");
    assert!(log.contains("No space left on device"), "{log}");
    assert!(log.contains(&data.display().to_string()), "{log}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report"))
            .expect("report json");
    assert_eq!(report["frames"], 200, "{report}");
    assert_eq!(report["costmaps"], 200, "every costmap published: {report}");
    // the tiny world gives 19 samples (20 before the lattice boxes grew by the pixel blur, 7fd4deb)
    let samples = report["samples"].as_u64().expect("samples") as usize;
    assert!(samples >= 15, "{report}");
    // what the full disk kept: complete samples only, each one the run published
    let published = sample_payloads(&out.join("outputs.mcap"));
    assert_eq!(published.len(), samples, "every sample published");
    let mut kept = Vec::new();
    for e in std::fs::read_dir(data.join("samples")).expect("samples folder") {
        kept.extend(sample_payloads(&e.expect("entry").path()));
    }
    assert!(kept.len() <= samples);
    for k in &kept {
        assert!(
            published.contains(k),
            "a sample read back that the run never made"
        );
    }
    // a restart on that data (copied to a disk with room) reloads them and runs
    let copy = dir.path().join("copy");
    let st = Command::new("cp").arg("-r").arg(&data).arg(&copy).status();
    assert!(st.is_ok_and(|s| s.success()));
    let out2 = dir.path().join("out2");
    let (ok, log) = replay(&bag, &out2, &copy, &["--max-seconds", "0.5"]);
    assert!(ok, "{log}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.join("report.json")).expect("report"))
            .expect("report json");
    assert_eq!(report["samples_reloaded"], kept.len(), "{report}");
    eprintln!(
        "full disk: 200/200 costmaps, {} of {samples} samples kept whole and reloaded",
        kept.len()
    );
}

#[test]
fn a_read_only_data_dir_fails_at_start_naming_the_path() {
    let mnt = match Tmpfs::mount("size=64k") {
        Ok(m) => m,
        Err(e) => {
            eprintln!("skipped: cannot mount a tmpfs ({e})");
            return;
        }
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let Some(bag) = tiny_bag(dir.path()) else {
        eprintln!("skipped: ../shared/data not found (the tiny world's textures)");
        return;
    };
    let existing = mnt.at.join("existing");
    std::fs::create_dir_all(existing.join("samples")).expect("mkdir");
    mnt.remount("ro");
    for data in [mnt.at.join("missing"), existing] {
        let out = dir.path().join("out");
        let _ = std::fs::remove_dir_all(&out);
        let (ok, log) = replay(&bag, &out, &data, &[]);
        assert!(
            !ok,
            "{}: a read-only data dir must fail at start",
            data.display()
        );
        let line = log
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or_default();
        assert!(line.contains(&data.display().to_string()), "{log}");
        assert!(line.contains("Read-only file system"), "{log}");
    }
}

#[test]
fn the_sample_log_resumes_when_space_returns_and_loses_nothing() {
    use slipmap_msgs::slipmap_msgs::SlipSample;
    use slipmap_pipeline::persist::SampleLog;
    let mnt = match Tmpfs::mount("size=8k") {
        Ok(m) => m,
        Err(e) => {
            eprintln!("skipped: cannot mount a tmpfs ({e})");
            return;
        }
    };
    let sample = |i: u64| {
        let mut s = SlipSample {
            sample_id: i,
            slip_pct: i as f64,
            features: vec![0.25; 6],
            feature_kind: "ground_colour".into(),
            ..Default::default()
        };
        s.header.stamp =
            slipmap_msgs::builtin_interfaces::Time::from_nanos(i as i64 * 1_000_000_000);
        s
    };
    let (mut log, old) = SampleLog::open(&mnt.at).expect("open on the empty tmpfs");
    assert!(old.is_empty());
    let mut failed = 0;
    for i in 0..200 {
        if log.append(&sample(i)).is_err() {
            failed += 1;
        }
    }
    assert!(
        failed > 100,
        "8 KiB cannot hold 200 samples: {failed} appends failed"
    );
    assert_eq!(log.pending(), failed, "every refused sample is kept");
    mnt.remount("size=4m");
    for i in 200..210 {
        log.append(&sample(i)).expect("space is back");
    }
    assert_eq!(log.pending(), 0);
    drop(log);
    let (_log, back) = SampleLog::open(&mnt.at).expect("reopen");
    let ids: Vec<u64> = back.iter().map(|s| s.id).collect();
    assert_eq!(
        ids,
        (0..210).collect::<Vec<_>>(),
        "every sample, in order, once"
    );
}
