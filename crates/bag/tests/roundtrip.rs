//! Round trips, determinism, layout, truncation and corruption of bags written by slipmap-bag.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::{sample, topic_for, write_all_types};
use slipmap_bag::{
    BagError, BagReader, BagWriter, Compression, QosProfile, RawMessage, WriterOptions,
};
use slipmap_msgs::sensor_msgs::Imu;
use slipmap_msgs::RosMessage;

fn read_all(path: &std::path::Path) -> Vec<RawMessage> {
    BagReader::open(path)
        .unwrap()
        .messages(None)
        .unwrap()
        .map(|m| m.unwrap())
        .collect()
}

#[test]
fn every_type_round_trips_with_each_compression() {
    for compression in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let dir = tempfile::tempdir().unwrap();
        let bag = dir.path().join("bag");
        // Small chunks: many chunks per file.
        let n = write_all_types(
            &bag,
            WriterOptions::default()
                .compression(compression)
                .chunk_size_bytes(2048),
            3,
        );
        let reader = BagReader::open(&bag).unwrap();
        let msgs: Vec<RawMessage> = reader.messages(None).unwrap().map(|m| m.unwrap()).collect();
        assert_eq!(msgs.len() as u64, n);
        assert!(msgs
            .windows(2)
            .all(|w| w[0].log_time_ns <= w[1].log_time_ns));
        let mut decoded = 0;
        for m in &msgs {
            let i =
                (m.log_time_ns - 1_000_000_000) / 1_000_000 / slipmap_msgs::ALL_TYPES.len() as u64;
            macro_rules! check {
                ($t:ty) => {
                    if &*m.type_name == <$t as RosMessage>::TYPE_NAME {
                        assert_eq!(&*m.topic, topic_for(<$t as RosMessage>::TYPE_NAME));
                        assert_eq!(
                            m.decode::<$t>().unwrap(),
                            sample::<$t>(i),
                            "{}",
                            m.type_name
                        );
                        decoded += 1;
                    }
                };
            }
            slipmap_msgs::for_each_message_type!(check);
        }
        assert_eq!(decoded, msgs.len());
        let info = reader.info().unwrap();
        assert_eq!(info.message_count, n);
        assert_eq!(info.topics.len(), slipmap_msgs::ALL_TYPES.len());
        assert!(info.error.is_none());
        let expected = match compression {
            Compression::None => "none",
            Compression::Lz4 => "lz4",
            Compression::Zstd => "zstd",
        };
        assert_eq!(info.compression, vec![expected.to_string()]);
    }
}

#[test]
fn layout_follows_rosbag2() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("run1");
    let mut w = BagWriter::create(&bag, WriterOptions::default()).unwrap();
    w.add_topic::<Imu>("/imu/data", QosProfile::sensor_data())
        .unwrap();
    for k in 0..10_u64 {
        w.write(
            "/imu/data",
            5_000_000_000 + k * 10_000_000,
            &sample::<Imu>(k),
        )
        .unwrap();
    }
    let meta = w.finish().unwrap();
    assert_eq!(meta.message_count, 10);
    assert_eq!(meta.duration.nanoseconds, 90_000_000);
    assert_eq!(meta.starting_time.nanoseconds_since_epoch, 5_000_000_000);

    let bytes = std::fs::read(bag.join("run1_0.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let ch = summary.channels.values().next().unwrap();
    assert_eq!(ch.topic, "/imu/data");
    assert_eq!(ch.message_encoding, "cdr");
    assert!(ch.metadata["offered_qos_profiles"].contains("reliability: 2"));
    assert_eq!(ch.metadata["topic_type_hash"], Imu::TYPE_HASH);
    assert!(Imu::TYPE_HASH.starts_with("RIHS01_"));
    let schema = ch.schema.as_ref().unwrap();
    assert_eq!(schema.name, "sensor_msgs/msg/Imu");
    assert_eq!(schema.encoding, "ros2msg");
    assert_eq!(&*schema.data, Imu::SCHEMA_TEXT.as_bytes());
    assert!(Imu::SCHEMA_TEXT.contains(&format!(
        "{}\nMSG: geometry_msgs/Quaternion\n",
        "=".repeat(80)
    )));
    // Header profile ros2 (record after the 8-byte magic: opcode 1, u64 length, string profile).
    assert_eq!(bytes[8], 0x01);
    assert_eq!(&bytes[17..21], &4u32.to_le_bytes());
    assert_eq!(&bytes[21..25], b"ros2");
    // The rosbag2 Metadata record.
    let rec = mcap::read::LinearReader::new(&bytes)
        .unwrap()
        .filter_map(|r| match r.unwrap() {
            mcap::records::Record::Metadata(m) => Some(m),
            _ => None,
        })
        .next()
        .unwrap();
    assert_eq!(rec.name, "rosbag2");
    assert!(rec.metadata["serialized_metadata"].contains("storage_identifier: mcap"));
    // metadata.yaml
    let yaml: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(bag.join("metadata.yaml")).unwrap()).unwrap();
    let info = &yaml["rosbag2_bagfile_information"];
    assert!(info["version"].as_u64().unwrap() <= 9);
    assert_eq!(info["storage_identifier"].as_str(), Some("mcap"));
    assert_eq!(info["relative_file_paths"][0].as_str(), Some("run1_0.mcap"));
    assert_eq!(info["message_count"].as_u64(), Some(10));
    let t = &info["topics_with_message_count"][0];
    assert_eq!(t["message_count"].as_u64(), Some(10));
    assert_eq!(
        t["topic_metadata"]["type"].as_str(),
        Some("sensor_msgs/msg/Imu")
    );
    assert_eq!(
        t["topic_metadata"]["serialization_format"].as_str(),
        Some("cdr")
    );
    assert!(t["topic_metadata"]["offered_qos_profiles"]
        .as_str()
        .unwrap()
        .contains("depth: 5"));
    // Typed helper and rates.
    let r = BagReader::open(&bag).unwrap();
    let imu = r.read_topic::<Imu>("/imu/data").unwrap();
    assert_eq!(imu.len(), 10);
    assert_eq!(imu[3].1, sample::<Imu>(3));
    let info = r.info().unwrap();
    assert!((info.topics[0].rate_hz() - 100.0).abs() < 1e-9);
    assert!((info.duration_s() - 0.09).abs() < 1e-12);
}

#[test]
fn output_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
        // Same bag name in two places: the name is part of the content (file name, metadata).
        let a = dir.path().join(format!("a{c:?}")).join("bag");
        let b = dir.path().join(format!("b{c:?}")).join("bag");
        write_all_types(&a, WriterOptions::default().compression(c), 4);
        write_all_types(&b, WriterOptions::default().compression(c), 4);
        for f in ["bag_0.mcap", "metadata.yaml"] {
            let fa = std::fs::read(a.join(f)).unwrap();
            let fb = std::fs::read(b.join(f)).unwrap();
            assert!(fa.len() > 100);
            assert!(fa == fb, "{c:?}: {f} differs between two identical runs");
        }
    }
}

#[test]
fn single_file_and_topic_selection() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("x.mcap");
    let n = write_all_types(&file, WriterOptions::default(), 2);
    assert!(!dir.path().join("metadata.yaml").exists());
    let r = BagReader::open(&file).unwrap();
    assert_eq!(r.messages(None).unwrap().count() as u64, n);
    let imu_topic = topic_for(Imu::TYPE_NAME);
    let sel: Vec<_> = r
        .messages(Some(&[imu_topic.as_str(), "/not/there"]))
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(sel.len(), 2);
    assert!(sel.iter().all(|m| *m.topic == *imu_topic));
    // Wrong type requested: a typed error, not garbage.
    assert!(matches!(
        sel[0].decode::<slipmap_msgs::nav_msgs::Odometry>(),
        Err(BagError::TypeMismatch { .. })
    ));
}

#[test]
fn writer_rejects_misuse() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = BagWriter::create(dir.path().join("b.mcap"), WriterOptions::default()).unwrap();
    w.add_topic::<Imu>("/imu", QosProfile::sensor_data())
        .unwrap();
    assert!(matches!(
        w.add_topic::<slipmap_msgs::nav_msgs::Odometry>("/imu", QosProfile::default()),
        Err(BagError::TypeMismatch { .. })
    ));
    assert!(matches!(
        w.write("/imu", 1, &slipmap_msgs::nav_msgs::Odometry::default()),
        Err(BagError::TypeMismatch { .. })
    ));
    assert!(matches!(
        w.write_raw("/nope", 1, &[0, 1, 0, 0]),
        Err(BagError::UnknownTopic { .. })
    ));
    w.finish().unwrap();
    // Non-empty output folder is refused.
    let full = dir.path().join("full");
    std::fs::create_dir_all(&full).unwrap();
    std::fs::write(full.join("f"), b"x").unwrap();
    assert!(matches!(
        BagWriter::create(&full, WriterOptions::default()),
        Err(BagError::OutputExists { .. })
    ));
    // Not a bag.
    assert!(matches!(
        BagReader::open(dir.path().join("full")),
        Err(BagError::NotABag { .. })
    ));
}

#[test]
fn folder_of_several_files_is_merged_by_time() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("multi");
    std::fs::create_dir_all(&folder).unwrap();
    for (f, offset) in [("a.mcap", 0_u64), ("b.mcap", 5)] {
        let mut w = BagWriter::create(folder.join(f), WriterOptions::default()).unwrap();
        for k in 0..5_u64 {
            w.write(&format!("/{f}"), offset + k * 10, &sample::<Imu>(k))
                .unwrap();
        }
        w.finish().unwrap();
    }
    let msgs = read_all(&folder);
    let times: Vec<u64> = msgs.iter().map(|m| m.log_time_ns).collect();
    assert_eq!(times, vec![0, 5, 10, 15, 20, 25, 30, 35, 40, 45]);
}

fn write_for_cutting(path: &std::path::Path, compression: Compression) -> Vec<RawMessage> {
    let mut w = BagWriter::create(
        path,
        WriterOptions::default()
            .compression(compression)
            .chunk_size_bytes(1024),
    )
    .unwrap();
    w.add_topic::<Imu>("/imu", QosProfile::sensor_data())
        .unwrap();
    w.add_topic::<slipmap_msgs::sensor_msgs::Image>("/img", QosProfile::sensor_data())
        .unwrap();
    for k in 0..200_u64 {
        w.write("/imu", k * 1000, &sample::<Imu>(k)).unwrap();
        if k % 10 == 0 {
            w.write(
                "/img",
                k * 1000 + 1,
                &sample::<slipmap_msgs::sensor_msgs::Image>(k),
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
    read_all(path)
}

#[test]
fn truncated_files_yield_a_prefix_then_an_error() {
    for compression in [Compression::None, Compression::Zstd] {
        let dir = tempfile::tempdir().unwrap();
        let full_path = dir.path().join("full.mcap");
        let all = write_for_cutting(&full_path, compression);
        assert_eq!(all.len(), 220);
        let bytes = std::fs::read(&full_path).unwrap();
        let mut last_count = 0;
        let cut_path = dir.path().join("cut.mcap");
        for frac in [0.0, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99] {
            let cut = ((bytes.len() as f64) * frac) as usize;
            std::fs::write(&cut_path, &bytes[..cut]).unwrap();
            let reader = BagReader::open(&cut_path).unwrap();
            let mut got = Vec::new();
            let mut err = None;
            for m in reader.messages(None).unwrap() {
                match m {
                    Ok(m) => got.push(m),
                    Err(e) => err = Some(e),
                }
            }
            let err = err.unwrap_or_else(|| panic!("cut at {cut} bytes gave no error"));
            assert!(
                matches!(err, BagError::Mcap { .. } | BagError::TooLong { .. }),
                "{err}"
            );
            assert_eq!(&all[..got.len()], &got[..], "cut at {frac}: not a prefix");
            assert!(got.len() >= last_count, "more data gave fewer messages");
            last_count = got.len();
            // info still works and reports the error.
            let info = reader.info().unwrap();
            assert_eq!(info.message_count, got.len() as u64);
            assert!(info.error.is_some());
        }
        // Most messages survive a cut in the summary region (after all chunks).
        assert!(
            last_count >= 200,
            "{compression:?}: only {last_count} of 220 messages survive a 99% cut"
        );
    }
}

#[test]
fn corrupted_bytes_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let full_path = dir.path().join("full.mcap");
    let all = write_for_cutting(&full_path, Compression::None);
    let bytes = std::fs::read(&full_path).unwrap();
    let bad_path = dir.path().join("bad.mcap");
    let mut errors = 0;
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    for trial in 0..60 {
        let mut b = bytes.clone();
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let pos = 8 + (x as usize) % (b.len() - 16);
        b[pos] ^= 1 << (trial % 8);
        std::fs::write(&bad_path, &b).unwrap();
        let reader = BagReader::open(&bad_path).unwrap();
        let mut got = Vec::new();
        let mut failed = false;
        for m in reader.messages(None).unwrap() {
            match m {
                Ok(m) => got.push(m),
                Err(_) => failed = true,
            }
        }
        errors += failed as u32;
        if failed {
            // Everything delivered before the error is intact (chunk CRCs are checked first).
            assert_eq!(&all[..got.len()], &got[..]);
        }
        let _ = reader.info();
    }
    assert!(errors > 30, "only {errors} of 60 corruptions detected");
}

#[test]
fn real_rosbag2_fixtures_read() {
    let dir = common::shared_dir().join("data/mcap_format_fixtures");
    if !dir.is_dir() {
        eprintln!("skipping: {} not found", dir.display());
        return;
    }
    // rosbag2 talker: /topic std_msgs/msg/String "Hello, world! N", /rosout rcl_interfaces/msg/Log.
    let r = BagReader::open(dir.join("rosbag2_talker.mcap")).unwrap();
    let strings = r
        .read_topic::<slipmap_msgs::std_msgs::String>("/topic")
        .unwrap();
    assert_eq!(strings.len(), 10);
    for (k, (_, s)) in strings.iter().enumerate() {
        assert_eq!(s.data, format!("Hello, world! {k}"));
    }
    assert_eq!(strings[0].0, 1_585_866_235_112_609_068);
    let info = r.info().unwrap();
    assert_eq!(info.message_count, 20);
    assert_eq!(info.compression, vec!["zstd".to_string()]);
    let rosout = info.topics.iter().find(|t| t.topic == "/rosout").unwrap();
    assert_eq!(
        (rosout.type_name.as_str(), rosout.count),
        ("rcl_interfaces/msg/Log", 10)
    );

    // rosbag2 cdr test: test_msgs/msg/BasicTypes on /test_topic (int32_value = 123).
    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct BasicTypes {
        bool_value: bool,
        byte_value: u8,
        char_value: u8,
        float32_value: f32,
        float64_value: f64,
        int8_value: i8,
        uint8_value: u8,
        int16_value: i16,
        uint16_value: u16,
        int32_value: i32,
        uint32_value: u32,
        int64_value: i64,
        uint64_value: u64,
    }
    let r = BagReader::open(dir.join("rosbag2_cdr_test_0.mcap")).unwrap();
    let msgs: Vec<RawMessage> = r
        .messages(Some(&["/test_topic"]))
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(msgs.len(), 3);
    for m in &msgs {
        assert_eq!(&*m.type_name, "test_msgs/msg/BasicTypes");
        let b: BasicTypes = slipmap_msgs::decode_cdr(&m.data).unwrap();
        assert_eq!(b.int32_value, 123);
        assert!(!b.bool_value && b.int64_value == 0);
    }
    assert_eq!(r.info().unwrap().compression, vec!["none".to_string()]);
    assert_eq!(r.messages(Some(&["/array_topic"])).unwrap().count(), 4);
}
