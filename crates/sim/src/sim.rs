//! The streaming simulator: advances the world at the physics rate and yields ROS messages in
//! stamp order (ties in a fixed topic order), deterministically for a seed.
//!
//! The rover moves in the world frame of the yaml; every published pose (VO, tf, wheel
//! odometry, truth) is expressed in `odom`, which is the world frame moved by the world's
//! `odom_frame` (identity by default). Sensor models are in `sim/sensors.rs`, ground truth in
//! `sim/truth.rs`, message building in `sim/ros.rs`.

mod ros;
mod sensors;
mod truth;

use std::collections::VecDeque;
use std::sync::mpsc;
use std::sync::Arc;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use slipmap_msgs::grid_map_msgs::GridMap;
use slipmap_msgs::nav_msgs::Odometry;
use slipmap_msgs::rosgraph_msgs::Clock;
use slipmap_msgs::sensor_msgs::{CameraInfo, Image, Imu};
use slipmap_msgs::slipmap_msgs::{SlipSample, TerrainCurve, TerrainCurves};
use slipmap_msgs::std_msgs::{Float32MultiArray, MultiArrayDimension, MultiArrayLayout};
use slipmap_msgs::tf2_msgs::TFMessage;
use slipmap_msgs::RosMessage;

pub use self::ros::camera_info;
use self::ros::{chan, gauss, gauss3, header, image_msg, odometry, ros_transform, time};
use self::truth::CellTrace;
use crate::config::{Encoding, OdomFrameConfig, SensorsConfig};
use crate::error::{invalid, Result, SimError};
use crate::render::{Intrinsics, RenderedImage, Renderer};
use crate::rover::{Rover, RoverState};
use crate::terrain::mix64;
use crate::topics;
use crate::world::World;

/// Standard gravity (m/s^2).
pub const GRAVITY_MPS2: f64 = 9.80665;

/// Run parameters: duration and the sensor models (from the world yaml, possibly overridden).
#[derive(Debug, Clone, PartialEq)]
pub struct SimParams {
    /// Simulated duration (s).
    pub duration_s: f64,
    /// Sensor models and rates.
    pub sensors: SensorsConfig,
}

impl SimParams {
    /// The world's sensors for a run of `duration_s` seconds.
    pub fn from_world(world: &World, duration_s: f64) -> Self {
        Self {
            duration_s,
            sensors: world.config.sensors.clone(),
        }
    }

    /// Checks the duration and the sensors.
    pub fn check(&self) -> Result<()> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 86_400.0) {
            return Err(invalid("duration_s", self.duration_s, "in (0, 86400] s"));
        }
        self.sensors.check()
    }
}

/// One message of the simulation, typed.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Payload {
    /// rosgraph_msgs/Clock.
    Clock(Clock),
    /// tf2_msgs/TFMessage.
    Tf(TFMessage),
    /// sensor_msgs/Imu.
    Imu(Imu),
    /// nav_msgs/Odometry.
    Odometry(Odometry),
    /// sensor_msgs/CameraInfo.
    CameraInfo(CameraInfo),
    /// sensor_msgs/Image.
    Image(Image),
    /// slipmap_msgs/TerrainCurves.
    TerrainCurves(TerrainCurves),
    /// grid_map_msgs/GridMap.
    GridMap(GridMap),
    /// slipmap_msgs/SlipSample.
    SlipSample(SlipSample),
    /// std_msgs/Float32MultiArray.
    Float32MultiArray(Float32MultiArray),
}

macro_rules! payload_dispatch {
    ($self:expr, $m:ident => $e:expr) => {
        match $self {
            Payload::Clock($m) => $e,
            Payload::Tf($m) => $e,
            Payload::Imu($m) => $e,
            Payload::Odometry($m) => $e,
            Payload::CameraInfo($m) => $e,
            Payload::Image($m) => $e,
            Payload::TerrainCurves($m) => $e,
            Payload::GridMap($m) => $e,
            Payload::SlipSample($m) => $e,
            Payload::Float32MultiArray($m) => $e,
        }
    };
}

fn type_name_of<T: RosMessage>(_: &T) -> &'static str {
    T::TYPE_NAME
}
fn schema_of<T: RosMessage>(_: &T) -> &'static str {
    T::SCHEMA_TEXT
}

impl Payload {
    /// ROS 2 type name, e.g. `sensor_msgs/msg/Image`.
    pub fn type_name(&self) -> &'static str {
        payload_dispatch!(self, m => type_name_of(m))
    }
    /// Full ros2msg schema text of the type.
    pub fn schema_text(&self) -> &'static str {
        payload_dispatch!(self, m => schema_of(m))
    }
    /// CDR bytes with the 4-byte encapsulation header (what MCAP and DDS carry).
    pub fn encode_cdr(&self) -> std::result::Result<Vec<u8>, slipmap_msgs::MsgError> {
        payload_dispatch!(self, m => slipmap_msgs::encode_cdr(m))
    }
}

/// One message with its topic and stamp (ns, the header stamp and the bag log time).
#[derive(Debug, Clone, PartialEq)]
pub struct SimMessage {
    /// Topic name (see [`crate::topics`]).
    pub topic: &'static str,
    /// Stamp (ns).
    pub stamp_ns: u64,
    /// True for latched topics (transient-local QoS): /tf_static and the once-only truth.
    pub latched: bool,
    /// The message.
    pub payload: Payload,
}

/// A topic the simulator writes: name, type and QoS durability.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// Topic name.
    pub topic: &'static str,
    /// ROS 2 type name.
    pub type_name: &'static str,
    /// ros2msg schema text.
    pub schema_text: &'static str,
    /// Transient local (latched) rather than volatile.
    pub latched: bool,
    /// Offered with the sensor-data QoS (best effort) rather than reliable.
    pub sensor_data: bool,
    /// Messages per second (0 for once-only topics).
    pub rate_hz: f64,
}

/// Stereo frames rendered ahead of the message stream: while the consumer encodes and writes
/// one frame, the next ones render on the rayon pool.
const RENDER_AHEAD: usize = 2;

/// Which image of a pending stereo frame a queued message waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// A stereo frame being rendered on the rayon pool, then its pixels until both are taken.
struct PendingFrame {
    rx: mpsc::Receiver<[RenderedImage; 2]>,
    images: Option<[Vec<u8>; 2]>,
}

/// Renders the left and right views of a frame (each parallel over the image, the two side by
/// side).
fn render_pair(
    renderer: &Renderer,
    world: &World,
    intr: &Intrinsics,
    poses: &[Isometry3<f64>; 2],
    keys: [u64; 2],
    encoding: Encoding,
) -> [RenderedImage; 2] {
    let (left, right) = rayon::join(
        || renderer.render(world, intr, &poses[0], encoding, keys[0], false),
        || renderer.render(world, intr, &poses[1], encoding, keys[1], false),
    );
    [left, right]
}

/// The simulator: world, rover, sensor models; yields messages in stamp order.
///
/// With the camera on, the simulation runs up to `RENDER_AHEAD` (2) stereo frames ahead of the
/// returned messages so that rendering overlaps writing; the images are pure functions of the
/// seed, frame and pose, so the output does not depend on the thread schedule.
pub struct Simulator {
    world: Arc<World>,
    params: SimParams,
    renderer: Option<Arc<Renderer>>,
    intr: Intrinsics,
    base_from_left: Isometry3<f64>,
    base_from_right: Isometry3<f64>,
    rover: Rover,
    rng_rover: ChaCha8Rng,
    rng_imu: ChaCha8Rng,
    rng_wheel: ChaCha8Rng,
    rng_vo: ChaCha8Rng,
    image_seed: u64,
    tick: u64,
    n_ticks: u64,
    /// Physics period (s).
    dt_s: f64,
    /// `odom_from_world` when the world sets a non-identity `odom_frame`.
    odom_from_world: Option<Isometry3<f64>>,
    queue: VecDeque<(SimMessage, Option<Side>)>,
    pending: VecDeque<PendingFrame>,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
    imu_yaw_err: f64,
    wheel_pose: (f64, f64, f64),
    vo_pose: Isometry3<f64>,
    vo_prev_true: Isometry3<f64>,
    vo_scale: f64,
    frame: u64,
    cell: Option<CellTrace>,
    sample_id: u64,
}

impl Simulator {
    /// Builds a simulator for a world; all randomness comes from `seed`.
    pub fn new(world: Arc<World>, params: SimParams, seed: u64) -> Result<Self> {
        params.check()?;
        let s = &params.sensors;
        // Exact (the same bits as the whole-ns period of rates dividing 1e9).
        let dt_s = (1e9 / s.physics_rate_hz as f64) * 1e-9;
        let n_ticks = (params.duration_s * s.physics_rate_hz as f64).round() as u64;
        if n_ticks == 0 {
            return Err(invalid(
                "duration_s",
                params.duration_s,
                "at least one physics tick",
            ));
        }
        let cam = &s.camera;
        let intr = Intrinsics::from_config(cam);
        let pitch = cam.pitch_down_deg.to_radians();
        // Optical (x right, y down, z forward) -> body (x forward, y left, z up), then pitch down.
        let r_opt = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        let r_pitch = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
        let m = cam.mount_xyz_m;
        let base_from_left = Isometry3::from_parts(
            Translation3::new(m[0], m[1], m[2]),
            UnitQuaternion::from_rotation_matrix(&(r_pitch * r_opt)),
        );
        let base_from_right = base_from_left * Isometry3::translation(cam.baseline_m, 0.0, 0.0);
        let renderer = if cam.enabled {
            Some(Arc::new(Renderer::new(&world, cam)))
        } else {
            None
        };
        let mut rng_imu = ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x1111));
        let gyro_bias = gauss3(&mut rng_imu, s.imu.gyro_bias_rps);
        let accel_bias = gauss3(&mut rng_imu, s.imu.accel_bias_mps2);
        let mut rng_vo = ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x3333));
        let vo_scale = 1.0 + gauss(&mut rng_vo) * s.vo.scale_bias_frac;
        let rover = Rover::new(&world, s.start_stamp_ns);
        let st = rover.state().clone();
        let odom_frame = world
            .config
            .odom_frame
            .as_ref()
            .filter(|o| !o.is_identity());
        let odom_from_world = odom_frame.map(odom_from_world_of);
        let (start, yaw) = match (odom_frame, &odom_from_world) {
            (Some(o), Some(t)) => (t * st.odom_from_base, st.yaw_rad + o.yaw_deg.to_radians()),
            _ => (st.odom_from_base, st.yaw_rad),
        };
        Ok(Self {
            rng_rover: ChaCha8Rng::seed_from_u64(mix64(seed)),
            rng_imu,
            rng_wheel: ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x2222)),
            rng_vo,
            image_seed: mix64(seed ^ 0x4444),
            tick: 0,
            n_ticks,
            dt_s,
            odom_from_world,
            queue: VecDeque::new(),
            pending: VecDeque::new(),
            gyro_bias,
            accel_bias,
            imu_yaw_err: 0.0,
            wheel_pose: (start.translation.vector.x, start.translation.vector.y, yaw),
            vo_pose: start,
            vo_prev_true: st.odom_from_base,
            vo_scale,
            frame: 0,
            cell: None,
            sample_id: 0,
            rover,
            world,
            params,
            renderer,
            intr,
            base_from_left,
            base_from_right,
        })
    }

    /// The world being simulated.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The run parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// Total physics ticks of the run.
    pub fn n_ticks(&self) -> u64 {
        self.n_ticks
    }

    /// Physics ticks processed so far.
    pub fn ticks_done(&self) -> u64 {
        self.tick
    }

    /// The rover's true state at the latest simulated tick, in the world frame (with the
    /// camera on, the simulation runs a few frames ahead of the messages returned so far).
    pub fn rover_state(&self) -> &RoverState {
        self.rover.state()
    }

    /// Replaces the rover's path (world frame, m), e.g. by a planner's; takes effect from the
    /// latest simulated tick (with the camera on, up to two stereo frames after the messages
    /// returned so far: a control latency, deterministic for a seed).
    pub fn set_path(&mut self, points: Vec<[f64; 2]>) {
        self.rover.set_path(points);
    }

    /// Caps the rover's commanded forward speed (m/s; None: the world's speed), from the
    /// latest simulated tick on.
    pub fn set_speed_limit_mps(&mut self, limit_mps: Option<f64>) {
        self.rover.set_speed_limit_mps(limit_mps);
    }

    /// `odom_from_world`: where the world frame of the yaml (the rover's true poses, the
    /// rendering) lies in `odom` (identity unless the world sets `odom_frame`).
    pub fn odom_from_world(&self) -> Isometry3<f64> {
        self.odom_from_world.unwrap_or_else(Isometry3::identity)
    }

    /// Left camera pose in base_link.
    pub fn base_from_left_optical(&self) -> Isometry3<f64> {
        self.base_from_left
    }

    /// Left camera intrinsics.
    pub fn intrinsics(&self) -> Intrinsics {
        self.intr
    }

    /// Every topic this run writes, with type, schema, durability and rate, sorted by topic.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        let s = &self.params.sensors;
        let mut v = vec![
            chan::<Clock>(topics::CLOCK, false, s.clock_rate_hz as f64),
            chan::<TFMessage>(topics::TF_STATIC, true, 0.0),
            chan::<TFMessage>(topics::TF, false, s.vo.rate_hz as f64),
            chan::<Imu>(topics::IMU, false, s.imu.rate_hz as f64),
            chan::<Odometry>(topics::WHEEL_ODOM, false, s.wheel_odom.rate_hz as f64),
            chan::<Odometry>(topics::VO_ODOM, false, s.vo.rate_hz as f64),
            chan::<Odometry>(topics::TRUTH_POSE, false, s.truth_rate_hz as f64),
            chan::<Float32MultiArray>(topics::TRUTH_SLIP, false, s.truth_rate_hz as f64),
            chan::<SlipSample>(topics::TRUTH_SAMPLES, false, 0.0),
            chan::<TerrainCurves>(topics::TRUTH_CURVES, true, 0.0),
            chan::<GridMap>(topics::TRUTH_GRID, true, 0.0),
        ];
        if s.camera.enabled {
            let r = s.camera.rate_hz as f64;
            v.push(chan::<CameraInfo>(topics::LEFT_INFO, false, r));
            v.push(chan::<CameraInfo>(topics::RIGHT_INFO, false, r));
            v.push(chan::<Image>(topics::LEFT_IMAGE, false, r));
            v.push(chan::<Image>(topics::RIGHT_IMAGE, false, r));
        }
        v.sort_by(|a, b| a.topic.cmp(b.topic));
        v
    }

    /// The next message in stamp order, or None when the run is over.
    pub fn next_message(&mut self) -> Option<SimMessage> {
        // Run ahead so that the next frames render while earlier messages are written.
        while self.pending.len() < RENDER_AHEAD
            && self.renderer.is_some()
            && self.tick < self.n_ticks
        {
            self.run_tick();
        }
        while self.queue.is_empty() {
            if self.tick >= self.n_ticks {
                return self.flush_cell();
            }
            self.run_tick();
        }
        let (mut msg, side) = self.queue.pop_front()?;
        if let (Some(side), Payload::Image(img)) = (side, &mut msg.payload) {
            img.data = self.take_image(side);
        }
        Some(msg)
    }

    /// The pixels of the oldest pending frame's image on `side` (waits for its rendering).
    fn take_image(&mut self, side: Side) -> Vec<u8> {
        let Some(frame) = self.pending.front_mut() else {
            return Vec::new();
        };
        // The job always sends: a panic inside a `rayon::spawn` job aborts the process.
        let images = frame.images.get_or_insert_with(|| {
            frame
                .rx
                .recv()
                .map(|[l, r]| [l.data, r.data])
                .unwrap_or_default()
        });
        match side {
            Side::Left => std::mem::take(&mut images[0]),
            Side::Right => {
                let data = std::mem::take(&mut images[1]);
                self.pending.pop_front();
                data
            }
        }
    }

    fn push(&mut self, topic: &'static str, stamp_ns: u64, latched: bool, payload: Payload) {
        self.push_slot(topic, stamp_ns, latched, payload, None);
    }

    fn push_slot(
        &mut self,
        topic: &'static str,
        stamp_ns: u64,
        latched: bool,
        payload: Payload,
        side: Option<Side>,
    ) {
        let msg = SimMessage {
            topic,
            stamp_ns,
            latched,
            payload,
        };
        self.queue.push_back((msg, side));
    }

    fn every(&self, rate_hz: u32) -> bool {
        let k = (self.params.sensors.physics_rate_hz / rate_hz.max(1)) as u64;
        self.tick.is_multiple_of(k.max(1))
    }

    /// Stamp (ns) of physics tick `tick`: exact multiples of the period when the rate divides
    /// 1e9, else rounded down to the ns.
    fn stamp_of(&self, tick: u64) -> u64 {
        let s = &self.params.sensors;
        s.start_stamp_ns + (tick as u128 * 1_000_000_000 / s.physics_rate_hz as u128) as u64
    }

    /// A true world-frame pose of base_link in `odom`.
    fn to_odom(&self, world_from_base: &Isometry3<f64>) -> Isometry3<f64> {
        match &self.odom_from_world {
            Some(t) => t * world_from_base,
            None => *world_from_base,
        }
    }

    fn run_tick(&mut self) {
        let s = self.params.sensors.clone();
        let dt_s = self.dt_s;
        let stamp = self.stamp_of(self.tick);
        if self.tick > 0 {
            self.rover
                .step(&self.world, dt_s, stamp, &mut self.rng_rover);
        }
        let st = self.rover.state().clone();
        if self.every(s.clock_rate_hz) {
            self.push(
                topics::CLOCK,
                stamp,
                false,
                Payload::Clock(Clock { clock: time(stamp) }),
            );
        }
        if self.tick == 0 {
            self.emit_static(stamp);
        }
        self.trace_cell(&st);
        if self.every(s.imu.rate_hz) {
            let imu = self.imu(&st, &s, (s.physics_rate_hz / s.imu.rate_hz) as f64 * dt_s);
            self.push(topics::IMU, stamp, false, Payload::Imu(imu));
        }
        if self.every(s.wheel_odom.rate_hz) {
            let period = (s.physics_rate_hz / s.wheel_odom.rate_hz) as f64 * dt_s;
            let odo = self.wheel_odom(&st, &s, period);
            self.push(topics::WHEEL_ODOM, stamp, false, Payload::Odometry(odo));
        }
        if self.every(s.vo.rate_hz) {
            let period = (s.physics_rate_hz / s.vo.rate_hz) as f64 * dt_s;
            let (odo, tf) = self.visual_odom(&st, &s, period);
            self.push(topics::VO_ODOM, stamp, false, Payload::Odometry(odo));
            self.push(topics::TF, stamp, false, Payload::Tf(tf));
        }
        if self.every(s.truth_rate_hz) {
            let truth = odometry(
                stamp,
                &self.to_odom(&st.odom_from_base),
                &st.velocity_in_base_mps,
                &st.angular_velocity_in_base_rps,
                [0.0; 6],
                [0.0; 6],
            );
            self.push(topics::TRUTH_POSE, stamp, false, Payload::Odometry(truth));
            let v_act = st.command.speed_mps * (1.0 - st.slip_pct / 100.0);
            let values = [
                st.slip_pct,
                st.slip_curve_pct,
                st.slope_deg,
                st.lateral_slope_deg,
                st.class_id as f64,
                st.command.speed_mps,
                v_act,
                if st.outlier { 1.0 } else { 0.0 },
            ];
            let msg = Float32MultiArray {
                layout: MultiArrayLayout {
                    dim: vec![MultiArrayDimension {
                        label: topics::TRUTH_SLIP_LABELS.join(","),
                        size: values.len() as u32,
                        stride: values.len() as u32,
                    }],
                    data_offset: 0,
                },
                data: values.iter().map(|v| *v as f32).collect(),
            };
            self.push(
                topics::TRUTH_SLIP,
                stamp,
                false,
                Payload::Float32MultiArray(msg),
            );
        }
        if s.camera.enabled && self.every(s.camera.rate_hz) {
            self.emit_stereo(&st, &s, stamp);
        }
        self.tick += 1;
    }

    fn emit_static(&mut self, stamp: u64) {
        let tf = TFMessage {
            transforms: vec![
                ros_transform(
                    stamp,
                    topics::BASE_FRAME,
                    topics::LEFT_OPTICAL_FRAME,
                    &self.base_from_left,
                ),
                ros_transform(
                    stamp,
                    topics::BASE_FRAME,
                    topics::RIGHT_OPTICAL_FRAME,
                    &self.base_from_right,
                ),
            ],
        };
        self.push(topics::TF_STATIC, stamp, true, Payload::Tf(tf));
        let curves = TerrainCurves {
            header: header(stamp, topics::ODOM_FRAME),
            curves: self
                .world
                .terrains
                .iter()
                .enumerate()
                .map(|(k, t)| {
                    let slopes: Vec<f64> = (0..=80).map(|i| -10.0 + 0.5 * i as f64).collect();
                    TerrainCurve {
                        terrain: t.name.clone(),
                        class_id: k as u8,
                        slip_pct: slopes
                            .iter()
                            .map(|s| {
                                t.slip.slip_pct_at(*s).clamp(
                                    self.world.config.slip_noise.min_slip_pct,
                                    self.world.config.slip_noise.max_slip_pct,
                                )
                            })
                            .collect(),
                        slope_deg: slopes,
                    }
                })
                .collect(),
        };
        self.push(
            topics::TRUTH_CURVES,
            stamp,
            true,
            Payload::TerrainCurves(curves),
        );
        let grid = self.truth_grid_msg(stamp);
        self.push(topics::TRUTH_GRID, stamp, true, Payload::GridMap(grid));
    }

    fn emit_stereo(&mut self, st: &RoverState, s: &SensorsConfig, stamp: u64) {
        let Some(renderer) = self.renderer.clone() else {
            return;
        };
        let cam = &s.camera;
        let poses = [
            st.odom_from_base * self.base_from_left,
            st.odom_from_base * self.base_from_right,
        ];
        let key = mix64(self.image_seed ^ self.frame.wrapping_mul(0x2545_F491_4F6C_DD1D));
        let keys = [key, mix64(key ^ 0x77)];
        self.frame += 1;
        // Render on the rayon pool; the image messages below wait for it when popped.
        let (tx, rx) = mpsc::sync_channel(1);
        let world = self.world.clone();
        let intr = self.intr;
        let encoding = cam.encoding;
        rayon::spawn(move || {
            let pair = render_pair(&renderer, &world, &intr, &poses, keys, encoding);
            // The receiver is gone only when the simulator was dropped mid-run.
            let _ = tx.send(pair);
        });
        self.pending.push_back(PendingFrame { rx, images: None });
        let info_l = camera_info(stamp, topics::LEFT_OPTICAL_FRAME, &self.intr, 0.0);
        let info_r = camera_info(
            stamp,
            topics::RIGHT_OPTICAL_FRAME,
            &self.intr,
            cam.baseline_m,
        );
        self.push(topics::LEFT_INFO, stamp, false, Payload::CameraInfo(info_l));
        let left = image_msg(
            stamp,
            topics::LEFT_OPTICAL_FRAME,
            Vec::new(),
            &self.intr,
            cam.encoding,
        );
        self.push_slot(
            topics::LEFT_IMAGE,
            stamp,
            false,
            Payload::Image(left),
            Some(Side::Left),
        );
        self.push(
            topics::RIGHT_INFO,
            stamp,
            false,
            Payload::CameraInfo(info_r),
        );
        let right = image_msg(
            stamp,
            topics::RIGHT_OPTICAL_FRAME,
            Vec::new(),
            &self.intr,
            cam.encoding,
        );
        self.push_slot(
            topics::RIGHT_IMAGE,
            stamp,
            false,
            Payload::Image(right),
            Some(Side::Right),
        );
    }
}

impl Iterator for Simulator {
    type Item = SimMessage;
    fn next(&mut self) -> Option<SimMessage> {
        self.next_message()
    }
}

/// `odom_from_world` of a world's `odom_frame`.
pub fn odom_from_world_of(o: &OdomFrameConfig) -> Isometry3<f64> {
    let t = o.translation_m;
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_euler_angles(0.0, 0.0, o.yaw_deg.to_radians()),
    )
}

/// Converts an output error into a [`SimError::Output`].
pub fn output_error(topic: &str, e: impl std::fmt::Display) -> SimError {
    SimError::Output {
        topic: topic.to_string(),
        message: e.to_string(),
    }
}
