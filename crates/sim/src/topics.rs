//! Topic and frame names written by the simulator (DESIGN.md section 3, REP-103/105).

/// Rectified left image (sensor_msgs/Image).
pub const LEFT_IMAGE: &str = "/stereo/left/image_rect";
/// Rectified right image (sensor_msgs/Image).
pub const RIGHT_IMAGE: &str = "/stereo/right/image_rect";
/// Left camera info (sensor_msgs/CameraInfo).
pub const LEFT_INFO: &str = "/stereo/left/camera_info";
/// Right camera info (sensor_msgs/CameraInfo, `P[3]` = -fx * baseline).
pub const RIGHT_INFO: &str = "/stereo/right/camera_info";
/// IMU (sensor_msgs/Imu).
pub const IMU: &str = "/imu/data";
/// Wheel odometry, kinematic velocity (nav_msgs/Odometry).
pub const WHEEL_ODOM: &str = "/odom/wheel";
/// Visual odometry, the actual motion with noise and drift (nav_msgs/Odometry).
pub const VO_ODOM: &str = "/vo/odom";
/// Dynamic transforms: odom -> base_link from VO (tf2_msgs/TFMessage).
pub const TF: &str = "/tf";
/// Static transforms: base_link -> camera optical frames (tf2_msgs/TFMessage).
pub const TF_STATIC: &str = "/tf_static";
/// Simulated time (rosgraph_msgs/Clock).
pub const CLOCK: &str = "/clock";
/// True pose and body velocity of base_link (nav_msgs/Odometry).
pub const TRUTH_POSE: &str = "/sim/truth/pose";
/// True instantaneous slip at the rover (std_msgs/Float32MultiArray, see README).
pub const TRUTH_SLIP: &str = "/sim/truth/slip";
/// True per-cell traversal summary, one per cell left (slipmap_msgs/SlipSample).
pub const TRUTH_SAMPLES: &str = "/sim/truth/samples";
/// Noise-free slip curve per terrain (slipmap_msgs/TerrainCurves), once.
pub const TRUTH_CURVES: &str = "/sim/truth/curves";
/// Truth layers per 0.4 m cell (grid_map_msgs/GridMap), once.
pub const TRUTH_GRID: &str = "/sim/truth/grid";

/// The fixed odometry frame.
pub const ODOM_FRAME: &str = "odom";
/// The rover body frame (on the ground, x forward, y left, z up).
pub const BASE_FRAME: &str = "base_link";
/// Left camera optical frame (x right, y down, z forward).
pub const LEFT_OPTICAL_FRAME: &str = "stereo_left_optical_frame";
/// Right camera optical frame.
pub const RIGHT_OPTICAL_FRAME: &str = "stereo_right_optical_frame";

/// Labels of the values in each /sim/truth/slip message, in order.
pub const TRUTH_SLIP_LABELS: [&str; 8] = [
    "slip_pct",
    "slip_curve_pct",
    "slope_deg",
    "lateral_slope_deg",
    "class_id",
    "v_cmd_mps",
    "v_act_mps",
    "outlier",
];
