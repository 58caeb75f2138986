//! CDR round trips of every generated type, schema text layout, and malformed input handling.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use slipmap_msgs::geometry_msgs::{Quaternion, TransformStamped};
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::sensor_msgs::{CameraInfo, Image};
use slipmap_msgs::{decode_cdr, encode_cdr, MsgError, RosMessage};

#[test]
fn every_type_round_trips_its_default_and_has_a_schema() {
    let mut n = 0;
    macro_rules! rt {
        ($t:ty) => {{
            let v = <$t>::default();
            let bytes = encode_cdr(&v).unwrap();
            assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
            assert!(
                bytes.len() > 4,
                "{} encodes to no payload",
                <$t as RosMessage>::TYPE_NAME
            );
            assert_eq!(decode_cdr::<$t>(&bytes).unwrap(), v);
            let name = <$t as RosMessage>::TYPE_NAME;
            assert_eq!(name.split('/').count(), 3, "{name}");
            assert_eq!(
                slipmap_msgs::schema_text_for(name),
                Some(<$t>::schema_text())
            );
            n += 1;
        }};
    }
    slipmap_msgs::for_each_message_type!(rt);
    assert_eq!(n, slipmap_msgs::ALL_TYPES.len());
    assert!(n >= 40);
}

#[test]
fn quaternion_default_is_identity_as_in_the_msg() {
    assert_eq!(
        Quaternion::default(),
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0
        }
    );
    assert_eq!(Odometry::default().pose.pose.orientation.w, 1.0);
}

#[test]
fn schema_text_lists_each_dependency_once_depth_first() {
    let s = Odometry::schema_text();
    let sep = format!("{}\n", "=".repeat(80));
    let names: Vec<&str> = s
        .split(&sep)
        .skip(1)
        .map(|sec| sec.lines().next().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "MSG: std_msgs/Header",
            "MSG: builtin_interfaces/Time",
            "MSG: geometry_msgs/PoseWithCovariance",
            "MSG: geometry_msgs/Pose",
            "MSG: geometry_msgs/Point",
            "MSG: geometry_msgs/Quaternion",
            "MSG: geometry_msgs/TwistWithCovariance",
            "MSG: geometry_msgs/Twist",
            "MSG: geometry_msgs/Vector3",
        ]
    );
    assert!(s.starts_with("# This represents an estimate of a position and velocity"));
    assert_eq!(Image::TYPE_NAME, "sensor_msgs/msg/Image");
    assert!(!slipmap_msgs::std_msgs::String::schema_text().contains("MSG:"));
}

fn sample_camera_info() -> CameraInfo {
    CameraInfo {
        header: slipmap_msgs::std_msgs::Header {
            stamp: slipmap_msgs::builtin_interfaces::Time { sec: 3, nanosec: 7 },
            frame_id: "left_optical_frame".into(),
        },
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, 0.2, 0.0, 0.0, 0.3],
        k: [1.0; 9],
        ..Default::default()
    }
}

#[test]
fn every_truncation_is_an_error_not_a_panic() {
    let bytes = encode_cdr(&sample_camera_info()).unwrap();
    for len in 0..bytes.len() {
        let r = decode_cdr::<CameraInfo>(&bytes[..len]);
        assert!(r.is_err(), "prefix of {len}/{} bytes decoded", bytes.len());
        if len < 4 {
            assert!(matches!(r, Err(MsgError::TooShort { .. })));
        }
    }
    assert_eq!(
        decode_cdr::<CameraInfo>(&bytes).unwrap(),
        sample_camera_info()
    );
}

#[test]
fn bad_header_and_garbage_are_errors() {
    let mut bytes = encode_cdr(&Image::default()).unwrap();
    bytes[1] = 0x07;
    assert!(matches!(
        decode_cdr::<Image>(&bytes),
        Err(MsgError::BadEncapsulation { .. })
    ));
    // A huge sequence length with no data behind it must fail cleanly (no giant allocation).
    let mut evil = vec![0, 1, 0, 0];
    evil.extend_from_slice(&[0xff; 64]);
    assert!(decode_cdr::<Image>(&evil).is_err());
    assert!(decode_cdr::<slipmap_msgs::tf2_msgs::TFMessage>(&evil).is_err());
    // Pseudo-random garbage of many lengths never panics.
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    for len in 0..300 {
        let mut g = vec![0, 1, 0, 0];
        for _ in 0..len {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            g.push((x >> 24) as u8);
        }
        let _ = decode_cdr::<Odometry>(&g);
        let _ = decode_cdr::<TransformStamped>(&g);
        let _ = decode_cdr::<slipmap_msgs::slipmap_msgs::TerrainModel>(&g);
        let _ = decode_cdr::<slipmap_msgs::diagnostic_msgs::DiagnosticArray>(&g);
    }
}

#[test]
fn big_endian_cdr_decodes() {
    // builtin_interfaces/Time {sec: 1, nanosec: 2} in big-endian CDR.
    let be = [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 2];
    let t: slipmap_msgs::builtin_interfaces::Time = decode_cdr(&be).unwrap();
    assert_eq!(
        t,
        slipmap_msgs::builtin_interfaces::Time { sec: 1, nanosec: 2 }
    );
}

#[test]
fn image_bytes_are_copied_raw_after_length() {
    let img = Image {
        height: 1,
        width: 3,
        encoding: "mono8".into(),
        step: 3,
        data: vec![7, 8, 9],
        ..Default::default()
    };
    let b = encode_cdr(&img).unwrap();
    // ... u32 step, u32 len = 3, then the 3 data bytes at the end.
    assert_eq!(&b[b.len() - 7..], &[3, 0, 0, 0, 7, 8, 9]);
}
