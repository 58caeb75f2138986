//! Building ROS messages: stamps, headers, poses, odometry, camera info, images.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::geometry_msgs::{
    Point, Pose, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist,
    TwistWithCovariance, Vector3 as RosVector3,
};
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::sensor_msgs::{CameraInfo, Image};
use slipmap_msgs::std_msgs::Header;
use slipmap_msgs::RosMessage;

use super::ChannelInfo;
use crate::config::Encoding;
use crate::render::Intrinsics;
use crate::topics;

pub(super) fn time(stamp_ns: u64) -> Time {
    Time::from_nanos(stamp_ns as i64)
}

pub(super) fn header(stamp_ns: u64, frame: &str) -> Header {
    Header {
        stamp: time(stamp_ns),
        frame_id: frame.to_string(),
    }
}

pub(super) fn ros_quat(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

pub(super) fn ros_vec(v: &Vector3<f64>) -> RosVector3 {
    RosVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub(super) fn ros_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: ros_quat(&iso.rotation),
    }
}

pub(super) fn ros_transform(
    stamp_ns: u64,
    parent: &str,
    child: &str,
    iso: &Isometry3<f64>,
) -> TransformStamped {
    TransformStamped {
        header: header(stamp_ns, parent),
        child_frame_id: child.to_string(),
        transform: Transform {
            translation: ros_vec(&iso.translation.vector),
            rotation: ros_quat(&iso.rotation),
        },
    }
}

pub(super) fn diag6(p: [f64; 6]) -> [f64; 36] {
    let mut c = [0.0; 36];
    for (k, v) in p.iter().enumerate() {
        c[k * 7] = *v;
    }
    c
}

pub(super) fn diag3(p: [f64; 3]) -> [f64; 9] {
    let mut c = [0.0; 9];
    for (k, v) in p.iter().enumerate() {
        c[k * 4] = *v;
    }
    c
}

pub(super) fn odometry(
    stamp_ns: u64,
    pose: &Isometry3<f64>,
    lin: &Vector3<f64>,
    ang: &Vector3<f64>,
    pose_var: [f64; 6],
    twist_var: [f64; 6],
) -> Odometry {
    Odometry {
        header: header(stamp_ns, topics::ODOM_FRAME),
        child_frame_id: topics::BASE_FRAME.to_string(),
        pose: PoseWithCovariance {
            pose: ros_pose(pose),
            covariance: diag6(pose_var),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: ros_vec(lin),
                angular: ros_vec(ang),
            },
            covariance: diag6(twist_var),
        },
    }
}

pub(super) fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

pub(super) fn gauss3(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
    Vector3::new(gauss(rng) * s, gauss(rng) * s, gauss(rng) * s)
}

pub(super) fn chan<T: RosMessage>(topic: &'static str, latched: bool, rate_hz: f64) -> ChannelInfo {
    let sensor_data = topic.starts_with("/stereo/") || topic == topics::IMU;
    ChannelInfo {
        topic,
        type_name: T::TYPE_NAME,
        schema_text: T::SCHEMA_TEXT,
        latched,
        sensor_data,
        rate_hz,
    }
}

/// CameraInfo of a rectified camera; `baseline_m` > 0 for the right camera (`P[3]` = -fx * B).
pub fn camera_info(stamp_ns: u64, frame: &str, intr: &Intrinsics, baseline_m: f64) -> CameraInfo {
    let (fx, fy, cx, cy) = (intr.fx_px, intr.fy_px, intr.cx_px, intr.cy_px);
    CameraInfo {
        header: header(stamp_ns, frame),
        height: intr.height,
        width: intr.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            fx,
            0.0,
            cx,
            -fx * baseline_m,
            0.0,
            fy,
            cy,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: Default::default(),
    }
}

pub(super) fn image_msg(
    stamp_ns: u64,
    frame: &str,
    data: Vec<u8>,
    intr: &Intrinsics,
    enc: Encoding,
) -> Image {
    Image {
        header: header(stamp_ns, frame),
        height: intr.height,
        width: intr.width,
        encoding: enc.ros_name().into(),
        is_bigendian: 0,
        step: intr.width * enc.channels() as u32,
        data,
    }
}
