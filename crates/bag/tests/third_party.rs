//! Third-party readers accept our bags: Python `mcap` + `mcap-ros2-support` decode every message
//! to the values written, `rosbags` reads the folder, `pymcap-cli doctor` reports no errors or
//! warnings (tests/py/check_bag.py). The interpreter comes from SLIPMAP_PYTHON (a venv with
//! tests/requirements.txt); without it the test skips, except under CI=true where it fails.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::{sample, topic_for};
use slipmap_bag::{BagReader, BagWriter, Compression, QosProfile, WriterOptions};
use slipmap_msgs::RosMessage;

fn python() -> Option<String> {
    match std::env::var("SLIPMAP_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            if std::env::var("CI").is_ok_and(|v| v == "true") {
                panic!("SLIPMAP_PYTHON is not set under CI=true: run tests/run.sh");
            }
            eprintln!("skipping: SLIPMAP_PYTHON not set (a venv with tests/requirements.txt)");
            None
        }
    }
}

#[test]
fn python_readers_accept_every_type() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut args = Vec::new();
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let bag = dir.path().join(format!("all_types_{compression:?}"));
        let mut w = BagWriter::create(
            &bag,
            WriterOptions::default()
                .compression(compression)
                .chunk_size_bytes(4096),
        )
        .unwrap();
        let mut expected = Vec::new();
        let mut t = 1_000_000_000_u64;
        for i in 0..2_u64 {
            macro_rules! put {
                ($ty:ty) => {{
                    let topic = topic_for(<$ty as RosMessage>::TYPE_NAME);
                    if i == 0 {
                        w.add_topic::<$ty>(&topic, QosProfile::sensor_data()).unwrap();
                    }
                    let msg = sample::<$ty>(i);
                    w.write(&topic, t, &msg).unwrap();
                    expected.push(serde_json::json!({
                        "topic": topic,
                        "type": <$ty as RosMessage>::TYPE_NAME,
                        "log_time_ns": t,
                        "value": serde_json::to_value(&msg).unwrap(),
                    }));
                    t += 1_000;
                }};
            }
            slipmap_msgs::for_each_message_type!(put);
        }
        w.finish().unwrap();
        assert_eq!(
            BagReader::open(&bag)
                .unwrap()
                .messages(None)
                .unwrap()
                .count(),
            expected.len()
        );
        let exp_path = dir.path().join(format!("expected_{compression:?}.json"));
        std::fs::write(&exp_path, serde_json::to_string(&expected).unwrap()).unwrap();
        args.push(bag);
        args.push(exp_path);
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/py/check_bag.py");
    let out = std::process::Command::new(&py)
        .arg(script)
        .args(&args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stdout}");
    assert!(
        out.status.success(),
        "third-party check failed:\n{stdout}\n{stderr}"
    );
    assert_eq!(
        stdout.matches("0 errors, 0 warnings").count(),
        3,
        "{stdout}"
    );
}
