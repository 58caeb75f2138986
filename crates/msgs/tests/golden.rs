//! Golden CDR bytes from third-party encoders (`rosbags` 0.11.9 with the ROS 2 Jazzy definitions,
//! cross-checked byte for byte with `mcap-ros2-support` 0.6.0), made by
//! `tests/golden/make_vectors.py` into `tests/golden/vectors.json`. Each vector is checked both
//! ways: encoding the JSON value gives exactly the bytes, decoding the bytes gives the value.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use slipmap_msgs::{decode_cdr, encode_cdr, RosMessage};

#[derive(serde::Deserialize)]
struct Vector {
    r#type: String,
    value: serde_json::Value,
    cdr_hex: String,
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn check<T: RosMessage>(v: &Vector) {
    let value: T = serde_json::from_value(v.value.clone())
        .unwrap_or_else(|e| panic!("{}: JSON value does not fit the Rust type: {e}", v.r#type));
    let encoded = encode_cdr(&value).unwrap();
    assert_eq!(
        hex(&encoded),
        v.cdr_hex,
        "{}: encoded bytes differ from the third-party encoder",
        v.r#type
    );
    let bytes: Vec<u8> = (0..v.cdr_hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&v.cdr_hex[i..i + 2], 16).unwrap())
        .collect();
    let decoded: T = decode_cdr(&bytes).unwrap();
    assert_eq!(decoded, value, "{}: decoded value differs", v.r#type);
}

#[test]
fn golden_vectors_match_both_ways() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/golden/vectors.json"
    ))
    .unwrap();
    let vectors: Vec<Vector> = serde_json::from_str(&text).unwrap();
    let mut checked = std::collections::BTreeSet::new();
    for v in &vectors {
        macro_rules! try_type {
            ($t:ty) => {
                if v.r#type == <$t as RosMessage>::TYPE_NAME {
                    check::<$t>(v);
                    checked.insert(v.r#type.clone());
                }
            };
        }
        slipmap_msgs::for_each_message_type!(try_type);
    }
    assert_eq!(
        checked.len(),
        vectors.len(),
        "some vector types are not generated types"
    );
    for needed in [
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CameraInfo",
        "sensor_msgs/msg/Imu",
        "nav_msgs/msg/Odometry",
        "nav_msgs/msg/OccupancyGrid",
        "tf2_msgs/msg/TFMessage",
        "grid_map_msgs/msg/GridMap",
        "slipmap_msgs/msg/SlipSample",
        "std_srvs/srv/Trigger_Request",
    ] {
        assert!(checked.contains(needed), "no golden vector for {needed}");
    }
}

/// RIHS01 hashes computed by `rosbags` 0.11.9 (`Typestore.hash_rihs01`, ROS 2 Jazzy definitions)
/// into tests/golden/type_hashes.json by make_vectors.py; `std_msgs/msg/String` is also checked
/// against the value ROS 2 Jazzy itself reports.
#[test]
fn type_hashes_match_rosbags() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/golden/type_hashes.json"
    ))
    .unwrap();
    let hashes: std::collections::BTreeMap<String, String> = serde_json::from_str(&text).unwrap();
    let mut n = 0;
    macro_rules! check {
        ($t:ty) => {{
            let name = <$t as RosMessage>::TYPE_NAME;
            assert_eq!(
                Some(<$t as RosMessage>::TYPE_HASH),
                hashes.get(name).map(|s| s.as_str()),
                "{name}"
            );
            n += 1;
        }};
    }
    slipmap_msgs::for_each_message_type!(check);
    assert_eq!(n, hashes.len());
    assert_eq!(
        <slipmap_msgs::std_msgs::String as RosMessage>::TYPE_HASH,
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
}
