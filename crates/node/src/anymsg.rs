//! One enum over the message types that cross the node's DDS boundary as inputs (sensors,
//! odometry, transforms, clock), so bags and the simulator stream can be published and
//! received generically.

use slipmap_msgs::{
    geometry_msgs::PoseStamped, nav_msgs::Odometry, rosgraph_msgs::Clock, sensor_msgs::CameraInfo,
    sensor_msgs::Image, sensor_msgs::Imu, stereo_msgs::DisparityImage, tf2_msgs::TFMessage,
    RosMessage,
};

use crate::error::{NodeError, Result};

/// A sensor, odometry, transform or clock message of a known ROS 2 type.
// Messages are moved once from the source to the publisher; boxing the large variants would
// add an allocation per message for no gain.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum AnyMsg {
    /// `sensor_msgs/msg/Image` (mono8, rgb8, bgr8).
    Image(Image),
    /// `sensor_msgs/msg/CameraInfo`.
    CameraInfo(CameraInfo),
    /// `sensor_msgs/msg/Imu`.
    Imu(Imu),
    /// `nav_msgs/msg/Odometry` (wheel or visual odometry).
    Odometry(Odometry),
    /// `geometry_msgs/msg/PoseStamped` (fused global pose).
    PoseStamped(PoseStamped),
    /// `tf2_msgs/msg/TFMessage` (/tf and /tf_static).
    Tf(TFMessage),
    /// `stereo_msgs/msg/DisparityImage`.
    Disparity(DisparityImage),
    /// `rosgraph_msgs/msg/Clock`.
    Clock(Clock),
}

fn shift_time(t: &mut slipmap_msgs::builtin_interfaces::Time, shift_ns: i64) {
    *t = slipmap_msgs::builtin_interfaces::Time::from_nanos(t.to_nanos().saturating_add(shift_ns));
}

impl AnyMsg {
    /// Moves every stamp of the message (headers, each transform of a TFMessage, the clock)
    /// by `shift_ns` nanoseconds: a looped playback's later passes keep time increasing.
    pub fn shift_stamps(&mut self, shift_ns: i64) {
        match self {
            AnyMsg::Image(m) => shift_time(&mut m.header.stamp, shift_ns),
            AnyMsg::CameraInfo(m) => shift_time(&mut m.header.stamp, shift_ns),
            AnyMsg::Imu(m) => shift_time(&mut m.header.stamp, shift_ns),
            AnyMsg::Odometry(m) => shift_time(&mut m.header.stamp, shift_ns),
            AnyMsg::PoseStamped(m) => shift_time(&mut m.header.stamp, shift_ns),
            AnyMsg::Tf(m) => {
                for t in &mut m.transforms {
                    shift_time(&mut t.header.stamp, shift_ns);
                }
            }
            AnyMsg::Disparity(m) => {
                shift_time(&mut m.header.stamp, shift_ns);
                shift_time(&mut m.image.header.stamp, shift_ns);
            }
            AnyMsg::Clock(m) => shift_time(&mut m.clock, shift_ns),
        }
    }
}

macro_rules! any_msg_types {
    ($($variant:ident => $ty:ty),* $(,)?) => {
        impl AnyMsg {
            /// The ROS 2 type name (`pkg/msg/Type`).
            pub fn type_name(&self) -> &'static str {
                match self {
                    $(AnyMsg::$variant(_) => <$ty as RosMessage>::TYPE_NAME,)*
                }
            }

            /// Decodes CDR bytes (with their 4-byte encapsulation header) of the ROS 2 type
            /// `type_name`; unknown types and malformed bytes are errors.
            pub fn from_cdr(type_name: &str, bytes: &[u8]) -> Result<AnyMsg> {
                $(
                    if type_name == <$ty as RosMessage>::TYPE_NAME {
                        return slipmap_msgs::decode_cdr::<$ty>(bytes)
                            .map(AnyMsg::$variant)
                            .map_err(|source| NodeError::Decode {
                                type_name: type_name.to_string(),
                                source,
                            });
                    }
                )*
                Err(NodeError::UnsupportedType {
                    type_name: type_name.to_string(),
                })
            }

            /// True when `type_name` is one of the types this enum carries.
            pub fn supports(type_name: &str) -> bool {
                [$(<$ty as RosMessage>::TYPE_NAME),*].contains(&type_name)
            }
        }
    };
}

any_msg_types! {
    Image => Image,
    CameraInfo => CameraInfo,
    Imu => Imu,
    Odometry => Odometry,
    PoseStamped => PoseStamped,
    Tf => TFMessage,
    Disparity => DisparityImage,
    Clock => Clock,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_through_cdr_by_type_name() {
        let mut odom = Odometry::default();
        odom.twist.twist.linear.x = 0.75;
        odom.header.frame_id = "odom".into();
        let bytes = slipmap_msgs::encode_cdr(&odom).unwrap();
        let back = AnyMsg::from_cdr("nav_msgs/msg/Odometry", &bytes).unwrap();
        assert_eq!(back, AnyMsg::Odometry(odom));
        assert_eq!(back.type_name(), "nav_msgs/msg/Odometry");
        assert!(AnyMsg::supports("sensor_msgs/msg/Image"));
        assert!(!AnyMsg::supports("std_msgs/msg/String"));
    }

    #[test]
    fn shifts_every_stamp() {
        use slipmap_msgs::builtin_interfaces::Time;
        let mut tf = TFMessage {
            transforms: vec![Default::default(), Default::default()],
        };
        tf.transforms[1].header.stamp = Time::from_nanos(5);
        let mut m = AnyMsg::Tf(tf);
        m.shift_stamps(1_000_000_007);
        let AnyMsg::Tf(tf) = &m else { unreachable!() };
        assert_eq!(tf.transforms[0].header.stamp.to_nanos(), 1_000_000_007);
        assert_eq!(tf.transforms[1].header.stamp.to_nanos(), 1_000_000_012);
        let mut c = AnyMsg::Clock(Clock {
            clock: Time::from_nanos(2_500_000_000),
        });
        c.shift_stamps(-500_000_000);
        assert_eq!(
            c,
            AnyMsg::Clock(Clock {
                clock: Time::from_nanos(2_000_000_000)
            })
        );
        let mut d = AnyMsg::Disparity(DisparityImage::default());
        d.shift_stamps(3);
        let AnyMsg::Disparity(d) = &d else {
            unreachable!()
        };
        assert_eq!(
            (d.header.stamp.to_nanos(), d.image.header.stamp.to_nanos()),
            (3, 3)
        );
        let mut img = AnyMsg::Image(Image::default());
        img.shift_stamps(9);
        let AnyMsg::Image(i) = &img else {
            unreachable!()
        };
        assert_eq!(i.header.stamp.to_nanos(), 9);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(AnyMsg::from_cdr("std_msgs/msg/String", &[0, 1, 0, 0]).is_err());
        assert!(AnyMsg::from_cdr("nav_msgs/msg/Odometry", &[0, 1, 0, 0, 3]).is_err());
        assert!(AnyMsg::from_cdr("sensor_msgs/msg/Image", &[]).is_err());
    }
}
