//! The LAGR-like rover: a differential drive following a waypoint path by pure pursuit, whose
//! true forward speed is the commanded speed reduced by the terrain's slip at the current
//! longitudinal slope (slip_pct = 100 (v_cmd - v_act) / v_cmd, DESIGN.md section 4).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::{RoverConfig, SlipNoiseConfig};
use crate::world::World;

/// Commanded motion of the rover.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Commanded forward speed (m/s).
    pub speed_mps: f64,
    /// Commanded yaw rate (rad/s).
    pub yaw_rate_rps: f64,
}

impl Command {
    /// Wheel angular speeds (left, right) (rad/s) of this command.
    pub fn wheel_speeds_rps(&self, rover: &RoverConfig) -> (f64, f64) {
        let half = 0.5 * rover.track_width_m * self.yaw_rate_rps;
        (
            (self.speed_mps - half) / rover.wheel_radius_m,
            (self.speed_mps + half) / rover.wheel_radius_m,
        )
    }
}

/// The rover's true state at one physics tick.
#[derive(Debug, Clone, PartialEq)]
pub struct RoverState {
    /// Stamp (ns).
    pub stamp_ns: u64,
    /// True pose of `base_link` (on the ground, x forward, z up) in the world frame of the
    /// yaml (the same as `odom` unless the world sets `odom_frame`; the simulator converts
    /// every published pose to odom).
    pub odom_from_base: Isometry3<f64>,
    /// Heading (rad from world x) the rover steers by.
    pub yaw_rad: f64,
    /// True linear velocity of base_link expressed in base_link (m/s).
    pub velocity_in_base_mps: Vector3<f64>,
    /// True angular velocity expressed in base_link (rad/s).
    pub angular_velocity_in_base_rps: Vector3<f64>,
    /// True acceleration of base_link expressed in odom (m/s^2).
    pub acceleration_in_odom_mps2: Vector3<f64>,
    /// Commanded motion during the last tick.
    pub command: Command,
    /// True slip (%) during the last tick (curve + noise, or an outlier).
    pub slip_pct: f64,
    /// Noise-free slip (%) of the terrain curve at the current slope.
    pub slip_curve_pct: f64,
    /// True longitudinal slope under the rover (deg, uphill positive) = body pitch up.
    pub slope_deg: f64,
    /// True lateral slope (deg, left side up positive).
    pub lateral_slope_deg: f64,
    /// Terrain class id under base_link.
    pub class_id: usize,
    /// True while an outlier (non-modelled slip event) is active.
    pub outlier: bool,
    /// Distance driven over ground (m).
    pub odometer_m: f64,
    /// True while the rover turns on the spot at a sharp corner (zero forward speed).
    pub turning_in_place: bool,
}

/// Pure-pursuit follower over a polyline of waypoints.
#[derive(Debug, Clone)]
struct PathFollower {
    points: Vec<[f64; 2]>,
    looped: bool,
    segment: usize,
    /// Per waypoint: a sharp corner where the rover stops and turns in place (all false
    /// without `turn_in_place_deg`).
    sharp: Vec<bool>,
}

impl PathFollower {
    /// A follower from the first segment of `points`, with the corners sharper than
    /// `turn_in_place_deg` (if set) marked for turning on the spot.
    fn new(points: Vec<[f64; 2]>, looped: bool, turn_in_place_deg: Option<f64>) -> Self {
        let mut follower = Self {
            points,
            looped,
            segment: 0,
            sharp: Vec::new(),
        };
        if let Some(t) = turn_in_place_deg {
            follower.mark_sharp_corners(t);
        }
        follower
    }

    fn n_segments(&self) -> usize {
        if self.looped {
            self.points.len()
        } else {
            self.points.len() - 1
        }
    }
    fn seg(&self, k: usize) -> ([f64; 2], [f64; 2]) {
        let n = self.points.len();
        (self.points[k % n], self.points[(k + 1) % n])
    }
    /// Projection parameter of p on segment k (0..1 inside), and the segment length.
    fn project(&self, k: usize, p: [f64; 2]) -> (f64, f64) {
        let (a, b) = self.seg(k);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        (
            ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2,
            len2.sqrt(),
        )
    }
    /// Marks the waypoints where the path turns by more than `threshold_deg`.
    fn mark_sharp_corners(&mut self, threshold_deg: f64) {
        let n = self.points.len();
        self.sharp = (0..n)
            .map(|k| {
                if !self.looped && (k == 0 || k + 1 == n) {
                    return false;
                }
                turn_angle_deg(
                    self.points[(k + n - 1) % n],
                    self.points[k],
                    self.points[(k + 1) % n],
                ) > threshold_deg
            })
            .collect();
    }

    /// Whether segment k ends at a sharp corner.
    fn ends_sharp(&self, k: usize) -> bool {
        let n = self.points.len();
        self.sharp.get((k + 1) % n).copied().unwrap_or(false)
            && (self.looped || k + 1 < self.n_segments())
    }

    /// Advances the segment index and returns the look-ahead point, or None at the path's end.
    /// The look-ahead never walks past a sharp corner (the rover drives onto it).
    fn target(&mut self, p: [f64; 2], lookahead_m: f64) -> Option<[f64; 2]> {
        loop {
            let (s, _) = self.project(self.segment, p);
            if s < 1.0 || self.ends_sharp(self.segment) {
                break;
            }
            if self.segment + 1 >= self.n_segments() {
                if self.looped {
                    self.segment = 0;
                    continue;
                }
                return None;
            }
            self.segment += 1;
        }
        // Walk `lookahead_m` along the path from the projection.
        let mut k = self.segment;
        let (s, len) = self.project(k, p);
        let mut remaining = lookahead_m + s.max(0.0) * len;
        let mut steps = 0;
        loop {
            let (a, b) = self.seg(k);
            let (_, len) = self.project(k, p);
            if self.ends_sharp(k) && remaining > len {
                return Some(b);
            }
            if remaining <= len || (!self.looped && k + 1 >= self.n_segments()) || steps > 1000 {
                let f = (remaining / len).min(1.0);
                return Some([a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f]);
            }
            remaining -= len;
            k = (k + 1) % self.n_segments();
            steps += 1;
        }
    }
}

/// Rover dynamics and slip process.
#[derive(Debug, Clone)]
pub struct Rover {
    cfg: RoverConfig,
    noise: SlipNoiseConfig,
    follower: PathFollower,
    x: f64,
    y: f64,
    yaw: f64,
    slip_noise_pct: f64,
    /// Heading (rad) the rover turns to on the spot, while it turns in place.
    turning_to: Option<f64>,
    outlier_left_s: f64,
    outlier_pct: f64,
    prev_velocity_in_odom: Vector3<f64>,
    /// Upper bound (m/s) on the commanded forward speed (a speed filter), if any.
    speed_limit_mps: Option<f64>,
    state: RoverState,
}

/// Heading error (rad) below which an on-the-spot turn is done.
const TURN_DONE_RAD: f64 = 0.01;
/// Proportional gain of the on-the-spot turn (1/s), before the yaw-rate limit.
const TURN_GAIN: f64 = 3.0;
/// Distance (m) to a turn-in-place corner at which the rover counts as on it.
const CORNER_REACHED_M: f64 = 0.1;
/// Distance (m) before a turn-in-place corner over which the rover slows down.
const CORNER_SLOWDOWN_M: f64 = 1.0;

/// Angle (deg, 0..180) by which a path turns at `b` going from `a` through `b` to `c`.
pub fn turn_angle_deg(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let h1 = (b[1] - a[1]).atan2(b[0] - a[0]);
    let h2 = (c[1] - b[1]).atan2(c[0] - b[0]);
    wrap_angle(h2 - h1).abs().to_degrees()
}

/// Rotation of base_link in the world from the ground normal (from the gradient) and the heading.
fn base_rotation(grad: [f64; 2], yaw: f64) -> Rotation3<f64> {
    let n = Vector3::new(-grad[0], -grad[1], 1.0).normalize();
    let h = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let x = (h - n * h.dot(&n)).normalize();
    let y = n.cross(&x);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, n]))
}

impl Rover {
    /// Places the rover on the first waypoint facing the second.
    pub fn new(world: &World, start_stamp_ns: u64) -> Self {
        let cfg = world.config.rover.clone();
        let p0 = cfg.waypoints_m[0];
        let p1 = cfg.waypoints_m[1];
        let yaw = (p1[1] - p0[1]).atan2(p1[0] - p0[0]);
        let follower = PathFollower::new(
            cfg.waypoints_m.clone(),
            cfg.loop_path,
            cfg.turn_in_place_deg,
        );
        let mut rover = Self {
            noise: world.config.slip_noise.clone(),
            follower,
            x: p0[0],
            y: p0[1],
            yaw,
            slip_noise_pct: 0.0,
            turning_to: None,
            outlier_left_s: 0.0,
            outlier_pct: 0.0,
            prev_velocity_in_odom: Vector3::zeros(),
            speed_limit_mps: None,
            state: RoverState {
                stamp_ns: start_stamp_ns,
                odom_from_base: Isometry3::identity(),
                yaw_rad: yaw,
                velocity_in_base_mps: Vector3::zeros(),
                angular_velocity_in_base_rps: Vector3::zeros(),
                acceleration_in_odom_mps2: Vector3::zeros(),
                command: Command::default(),
                slip_pct: 0.0,
                slip_curve_pct: 0.0,
                slope_deg: 0.0,
                lateral_slope_deg: 0.0,
                class_id: 0,
                outlier: false,
                odometer_m: 0.0,
                turning_in_place: false,
            },
            cfg,
        };
        let (pose, slope, lat) = rover.pose_at(world, rover.x, rover.y, rover.yaw);
        rover.state.odom_from_base = pose;
        rover.state.slope_deg = slope;
        rover.state.lateral_slope_deg = lat;
        rover.state.class_id = world.class_at(rover.x, rover.y);
        rover.state.slip_curve_pct = world.terrains[rover.state.class_id].slip.slip_pct_at(slope);
        rover
    }

    /// The current true state.
    pub fn state(&self) -> &RoverState {
        &self.state
    }

    /// Replaces the path by `points` (world frame, m; not looped), followed from its first
    /// segment; sharp corners turn in place as the world's rover does. With fewer than two
    /// points the rover stops.
    pub fn set_path(&mut self, points: Vec<[f64; 2]>) {
        self.turning_to = None;
        self.follower = PathFollower::new(points, false, self.cfg.turn_in_place_deg);
    }

    /// Caps the commanded forward speed at `limit_mps` (None: the world's `speed_mps` only),
    /// as Nav2's SpeedFilter does with a speed mask.
    pub fn set_speed_limit_mps(&mut self, limit_mps: Option<f64>) {
        self.speed_limit_mps = limit_mps.filter(|v| v.is_finite()).map(|v| v.max(0.0));
    }

    fn pose_at(&self, world: &World, x: f64, y: f64, yaw: f64) -> (Isometry3<f64>, f64, f64) {
        let half = 0.5 * self.cfg.footprint_length_m;
        let grad = world.heightmap.gradient(x, y, half);
        let rot = base_rotation(grad, yaw);
        let z = world.heightmap.height_m(x, y);
        let m = rot.matrix();
        let slope_deg = m[(2, 0)].clamp(-1.0, 1.0).asin().to_degrees();
        let lateral_deg = m[(2, 1)].clamp(-1.0, 1.0).asin().to_degrees();
        let pose = Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        (pose, slope_deg, lateral_deg)
    }

    /// The on-the-spot turn towards `turning_to`, or None when it is done (or not turning).
    fn turn_command(&mut self) -> Option<Command> {
        let goal = self.turning_to?;
        let err = wrap_angle(goal - self.yaw);
        if err.abs() < TURN_DONE_RAD {
            self.turning_to = None;
            return None;
        }
        let w = (TURN_GAIN * err).clamp(-self.cfg.max_yaw_rate_rps, self.cfg.max_yaw_rate_rps);
        Some(Command {
            speed_mps: 0.0,
            yaw_rate_rps: w,
        })
    }

    /// With turn-in-place corners: starts the turn when the rover reaches the sharp corner
    /// its segment ends at. Returns the distance left to that corner (None if it is not sharp).
    fn approach_corner(&mut self, p: [f64; 2]) -> Option<f64> {
        let k = self.follower.segment;
        if !self.follower.ends_sharp(k) {
            return None;
        }
        let (_, b) = self.follower.seg(k);
        let (s, _) = self.follower.project(k, p);
        let dist = ((b[0] - p[0]).powi(2) + (b[1] - p[1]).powi(2)).sqrt();
        if s >= 1.0 || dist < CORNER_REACHED_M {
            self.follower.segment = (k + 1) % self.follower.n_segments();
            let (a2, b2) = self.follower.seg(self.follower.segment);
            self.turning_to = Some((b2[1] - a2[1]).atan2(b2[0] - a2[0]));
            return Some(0.0);
        }
        Some(dist)
    }

    fn command(&mut self) -> Command {
        if self.follower.points.len() < 2 {
            return Command::default();
        }
        let p = [self.x, self.y];
        let mut corner_dist = None;
        if self.cfg.turn_in_place_deg.is_some() {
            if let Some(c) = self.turn_command() {
                return c;
            }
            corner_dist = self.approach_corner(p);
            if let Some(c) = self.turn_command() {
                return c;
            }
        }
        let Some(target) = self.follower.target(p, self.cfg.lookahead_m) else {
            return Command::default();
        };
        let dx = target[0] - self.x;
        let dy = target[1] - self.y;
        let dist = (dx * dx + dy * dy).sqrt().max(1e-6);
        let alpha = wrap_angle(dy.atan2(dx) - self.yaw);
        let mut v = self
            .speed_limit_mps
            .map_or(self.cfg.speed_mps, |limit| self.cfg.speed_mps.min(limit));
        if alpha.abs() > 0.5 {
            v *= alpha.cos().max(0.3);
        }
        if let Some(d) = corner_dist {
            // Slow down onto a turn-in-place corner.
            v *= (d / CORNER_SLOWDOWN_M).clamp(0.25, 1.0);
        }
        let curvature = 2.0 * alpha.sin() / dist;
        let w = (v * curvature).clamp(-self.cfg.max_yaw_rate_rps, self.cfg.max_yaw_rate_rps);
        Command {
            speed_mps: v,
            yaw_rate_rps: w,
        }
    }

    /// Advances the rover by one tick of `dt_s` ending at `stamp_ns`.
    pub fn step(&mut self, world: &World, dt_s: f64, stamp_ns: u64, rng: &mut ChaCha8Rng) {
        let cmd = self.command();
        let prev_pose = self.state.odom_from_base;
        // Slip at the current pose.
        let class_id = world.class_at(self.x, self.y);
        let curve = world.terrains[class_id]
            .slip
            .slip_pct_at(self.state.slope_deg);
        let tau = self.noise.correlation_s;
        let z: f64 = StandardNormal.sample(rng);
        self.slip_noise_pct +=
            -self.slip_noise_pct * dt_s / tau + self.noise.std_pct * (2.0 * dt_s / tau).sqrt() * z;
        let u: f64 = rng.gen();
        if self.outlier_left_s <= 0.0 && u < self.noise.outlier_rate_hz * dt_s {
            self.outlier_left_s = self.noise.outlier_duration_s;
            self.outlier_pct = rng.gen_range(0.0..100.0);
        }
        let outlier = self.outlier_left_s > 0.0;
        let slip = if outlier {
            self.outlier_left_s -= dt_s;
            self.outlier_pct
        } else {
            curve + self.slip_noise_pct
        }
        .clamp(self.noise.min_slip_pct, self.noise.max_slip_pct);
        let v_act = cmd.speed_mps * (1.0 - slip / 100.0);
        // Move along the ground's forward axis; the yaw rate is not slipped.
        let fwd = prev_pose.rotation * Vector3::x();
        let fwd_h = Vector3::new(fwd.x, fwd.y, 0.0);
        self.x += v_act * fwd_h.x * dt_s;
        self.y += v_act * fwd_h.y * dt_s;
        self.yaw = wrap_angle(self.yaw + cmd.yaw_rate_rps * dt_s);
        let (pose, slope, lat) = self.pose_at(world, self.x, self.y, self.yaw);
        let vel_odom = (pose.translation.vector - prev_pose.translation.vector) / dt_s;
        let acc = (vel_odom - self.prev_velocity_in_odom) / dt_s;
        self.prev_velocity_in_odom = vel_odom;
        let delta = prev_pose.rotation.inverse() * pose.rotation;
        let omega_base = delta.scaled_axis() / dt_s;
        let new_class = world.class_at(self.x, self.y);
        self.state = RoverState {
            stamp_ns,
            odom_from_base: pose,
            yaw_rad: self.yaw,
            velocity_in_base_mps: pose.rotation.inverse() * vel_odom,
            angular_velocity_in_base_rps: omega_base,
            acceleration_in_odom_mps2: acc,
            command: cmd,
            slip_pct: slip,
            slip_curve_pct: world.terrains[new_class].slip.slip_pct_at(slope),
            slope_deg: slope,
            lateral_slope_deg: lat,
            class_id: new_class,
            outlier,
            odometer_m: self.state.odometer_m + v_act.abs() * dt_s,
            turning_in_place: self.turning_to.is_some(),
        };
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}
