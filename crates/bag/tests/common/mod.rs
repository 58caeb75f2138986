//! Shared test data: a populated message of every generated type.

#![allow(dead_code)]

use slipmap_bag::{BagWriter, QosProfile, WriterOptions};
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::std_msgs::Header;
use slipmap_msgs::RosMessage;

/// Topic name used for a type in the all-types bag: `/all/<pkg>/<Type>`.
pub fn topic_for(type_name: &str) -> String {
    format!(
        "/all/{}",
        type_name.replace("/msg/", "/").replace("/srv/", "/")
    )
}

/// A header with a stamp derived from `i`.
pub fn header(i: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_nanos(1_700_000_000_000_000_000 + i as i64 * 1_000_000),
        frame_id: frame.into(),
    }
}

/// Non-default content for several types (others use Default).
pub fn sample<T: RosMessage>(i: u64) -> T {
    use ::slipmap_msgs::slipmap_msgs as slip;
    use ::slipmap_msgs::{
        diagnostic_msgs, geometry_msgs, grid_map_msgs, nav_msgs, rosgraph_msgs, sensor_msgs,
        std_msgs, tf2_msgs,
    };
    let any: Box<dyn std::any::Any> = match T::TYPE_NAME {
        "sensor_msgs/msg/Image" => Box::new(sensor_msgs::Image {
            header: header(i, "left_optical_frame"),
            height: 4,
            width: 5,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 15,
            data: (0..60).map(|k| (k as u64 * 7 + i) as u8).collect(),
        }),
        "sensor_msgs/msg/CameraInfo" => Box::new(sensor_msgs::CameraInfo {
            header: header(i, "right_optical_frame"),
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [400.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                400.0, 0.0, 320.0, -120.0, 0.0, 400.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            ..Default::default()
        }),
        "sensor_msgs/msg/Imu" => Box::new(sensor_msgs::Imu {
            header: header(i, "imu_link"),
            linear_acceleration: geometry_msgs::Vector3 {
                x: 0.1,
                y: -0.2,
                z: 9.81,
            },
            angular_velocity: geometry_msgs::Vector3 {
                x: 0.0,
                y: 0.0,
                z: i as f64 * 0.01,
            },
            ..Default::default()
        }),
        "nav_msgs/msg/Odometry" => {
            let mut o = nav_msgs::Odometry {
                header: header(i, "odom"),
                child_frame_id: "base_link".into(),
                ..Default::default()
            };
            o.pose.pose.position.x = i as f64 * 0.1;
            o.pose.covariance[35] = 0.5;
            o.twist.twist.linear.x = 0.5;
            Box::new(o)
        }
        "nav_msgs/msg/OccupancyGrid" => Box::new(nav_msgs::OccupancyGrid {
            header: header(i, "odom"),
            info: nav_msgs::MapMetaData {
                resolution: 0.4,
                width: 3,
                height: 2,
                ..Default::default()
            },
            data: vec![-1, 0, 10, 50, 100, -1],
        }),
        "tf2_msgs/msg/TFMessage" => Box::new(tf2_msgs::TFMessage {
            transforms: vec![geometry_msgs::TransformStamped {
                header: header(i, "base_link"),
                child_frame_id: "left_optical_frame".into(),
                transform: geometry_msgs::Transform {
                    translation: geometry_msgs::Vector3 {
                        x: 0.3,
                        y: 0.06,
                        z: 1.2,
                    },
                    rotation: geometry_msgs::Quaternion {
                        x: -0.5,
                        y: 0.5,
                        z: -0.5,
                        w: 0.5,
                    },
                },
            }],
        }),
        "diagnostic_msgs/msg/DiagnosticArray" => Box::new(diagnostic_msgs::DiagnosticArray {
            header: header(i, ""),
            status: vec![diagnostic_msgs::DiagnosticStatus {
                level: diagnostic_msgs::DiagnosticStatus::WARN,
                name: "slipmap".into(),
                message: "ok".into(),
                hardware_id: String::new(),
                values: vec![diagnostic_msgs::KeyValue {
                    key: "samples".into(),
                    value: i.to_string(),
                }],
            }],
        }),
        "grid_map_msgs/msg/GridMap" => Box::new(grid_map_msgs::GridMap {
            header: header(i, "odom"),
            layers: vec!["slip_mean_pct".into()],
            data: vec![std_msgs::Float32MultiArray {
                data: vec![1.0, 2.5, -3.25],
                ..Default::default()
            }],
            ..Default::default()
        }),
        "slipmap_msgs/msg/SlipSample" => Box::new(slip::SlipSample {
            header: header(i, "odom"),
            sample_id: i,
            cell_ix: -2,
            cell_iy: 7,
            features: vec![0.3, 0.4],
            feature_kind: "rg".into(),
            slope_deg: 10.5,
            slip_pct: 20.0,
            ..Default::default()
        }),
        "std_msgs/msg/String" => Box::new(std_msgs::String {
            data: format!("hello {i}"),
        }),
        "rosgraph_msgs/msg/Clock" => Box::new(rosgraph_msgs::Clock {
            clock: header(i, "").stamp,
        }),
        _ => Box::new(T::default()),
    };
    match any.downcast::<T>() {
        Ok(b) => *b,
        Err(_) => T::default(),
    }
}

/// Writes a bag with `per_type` messages of every generated type, interleaved in time order.
/// Returns the number of messages written.
pub fn write_all_types(path: &std::path::Path, options: WriterOptions, per_type: u64) -> u64 {
    let mut w = BagWriter::create(path, options).unwrap();
    let mut n = 0;
    for i in 0..per_type {
        macro_rules! put {
            ($t:ty) => {{
                let topic = topic_for(<$t as RosMessage>::TYPE_NAME);
                if i == 0 {
                    w.add_topic::<$t>(&topic, QosProfile::default()).unwrap();
                }
                w.write(&topic, 1_000_000_000 + n * 1_000_000, &sample::<$t>(i))
                    .unwrap();
                n += 1;
            }};
        }
        slipmap_msgs::for_each_message_type!(put);
    }
    w.finish().unwrap();
    n
}

/// Path to the shared data folder (`/work/shared` next to the workspace).
pub fn shared_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}
