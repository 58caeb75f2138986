//! Look-ahead appearance: a ground cell rectified through the plane fit and the camera model has
//! the same ground features at 1.5 m and at 5 m (slipmap-geometry `rectify` + slipmap-vision
//! `ground`), and different features for a different terrain texture.
//!
//! The scene is rendered by ray casting a flat textured ground, each pixel the mean of 8 x 8
//! sub-pixel rays (an area-averaging camera, as a real sensor is).

#![allow(clippy::unwrap_used)] // test helpers

use image::{GrayImage, Luma};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use slipmap_geometry::patch::base_from_optical_looking_forward;
use slipmap_geometry::{
    rectify_cell, reference_footprint, CellGrid, CellIdx, Lattice, PinholeCamera, PlaneFit,
    RectifyParams,
};
use slipmap_vision::ground::{ground_features, GroundPatch, IntegralImage};

/// Grey level (0..1) of a procedural terrain at ground point (x, y): a few octaves of smooth
/// value noise (blobs of 2-16 cm) whose scale and contrast depend on `kind`.
fn texture(kind: u32, x: f64, y: f64) -> f64 {
    let hash = |i: i64, j: i64, o: u32| -> f64 {
        let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ u64::from(o * 7 + kind * 131).wrapping_mul(0x1656_67B1_9E37_79F9);
        h ^= h >> 29;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 32;
        (h % 10_000) as f64 / 10_000.0
    };
    let noise = |x: f64, y: f64, o: u32| {
        let (i, j) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = (x - x.floor(), y - y.floor());
        let s = |t: f64| t * t * (3.0 - 2.0 * t);
        let (sx, sy) = (s(fx), s(fy));
        let a = hash(i, j, o) * (1.0 - sx) + hash(i + 1, j, o) * sx;
        let b = hash(i, j + 1, o) * (1.0 - sx) + hash(i + 1, j + 1, o) * sx;
        a * (1.0 - sy) + b * sy
    };
    let (base, scale_m, amp) = match kind {
        0 => (0.45, 0.04, 0.5),  // gravel-like: fine, contrasted
        _ => (0.55, 0.12, 0.25), // soil-like: coarse, soft
    };
    let mut v = 0.0;
    let mut a = 1.0;
    let mut total = 0.0;
    for o in 0..3 {
        let f = 2f64.powi(o as i32) / scale_m;
        v += a * (noise(x * f, y * f, o) - 0.5);
        total += a;
        a *= 0.5;
    }
    (base + amp * v / total).clamp(0.0, 1.0)
}

struct Scene {
    camera: PinholeCamera,
    base_from_optical: Isometry3<f64>,
}

impl Scene {
    fn new() -> Self {
        Self {
            camera: PinholeCamera::new(450.0, 450.0, 319.5, 239.5, 640, 480).unwrap(),
            base_from_optical: base_from_optical_looking_forward(
                Vector3::new(0.2, 0.0, 1.0),
                20f64.to_radians(),
            ),
        }
    }

    /// Renders the flat ground (z = 0) seen from a robot at `odom_from_base`.
    fn render(&self, kind: u32, odom_from_base: &Isometry3<f64>) -> GrayImage {
        let odom_from_optical = odom_from_base * self.base_from_optical;
        let o = odom_from_optical.translation.vector;
        let ss = 8;
        GrayImage::from_fn(self.camera.width_px, self.camera.height_px, |u, v| {
            let mut acc = 0.0;
            for sy in 0..ss {
                for sx in 0..ss {
                    let px = nalgebra::Point2::new(
                        f64::from(u) + (sx as f64 + 0.5) / ss as f64 - 0.5,
                        f64::from(v) + (sy as f64 + 0.5) / ss as f64 - 0.5,
                    );
                    let d = odom_from_optical.rotation * self.camera.ray_in_optical(&px);
                    acc += if d.z < -1e-6 {
                        let t = -o.z / d.z;
                        texture(kind, o.x + t * d.x, o.y + t * d.y)
                    } else {
                        1.0 // sky
                    };
                }
            }
            Luma([(255.0 * acc / (ss * ss) as f64).round() as u8])
        })
    }

    /// Ground features of `cell` seen from `odom_from_base`.
    fn features(&self, kind: u32, cell: CellIdx, odom_from_base: &Isometry3<f64>) -> Vec<f64> {
        let img = self.render(kind, odom_from_base);
        let ii = IntegralImage::new((&img).into()).unwrap();
        let params = RectifyParams::default();
        let fp =
            reference_footprint(&self.camera, &self.base_from_optical, params.ref_range_m).unwrap();
        let plane = PlaneFit {
            normal: Vector3::z(),
            centroid: Point3::origin(),
            n_points: 100,
            n_inliers: 100,
            rms_residual_m: 0.0,
        };
        let grid = CellGrid::new(0.4).unwrap();
        let r = rectify_cell(
            &grid,
            cell,
            &plane,
            odom_from_base,
            &self.base_from_optical,
            &self.camera,
            &Lattice {
                params,
                footprint: fp,
            },
        )
        .expect("cell in view");
        let patch = GroundPatch::from_boxes(&ii, r.n_side, &r.boxes).unwrap();
        ground_features(&patch, false).unwrap()
    }
}

fn pose(x: f64, y: f64, yaw_deg: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
    )
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn rectified_cell_has_the_same_features_at_1_5_m_and_5_m() {
    let scene = Scene::new();
    // cell centre (10.2, 0.2); the camera sits 0.2 m ahead of base_link
    let cell = CellIdx::new(25, 0);
    for kind in [0u32, 1] {
        let near = scene.features(kind, cell, &pose(10.2 - 1.5, 0.2, 0.0));
        let far = scene.features(kind, cell, &pose(10.2 - 5.0, 0.2, 0.0));
        let other = scene.features(1 - kind, cell, &pose(10.2 - 1.5, 0.2, 0.0));
        let d_range = dist(&near, &far);
        let d_terrain = dist(&near, &other);
        println!("kind {kind}: near {near:.3?}\n        far  {far:.3?}\n        other {other:.3?}\n        |near-far| {d_range:.3} |near-other| {d_terrain:.3}");
        // brightness within 0.02 grey (1/50 of the range) and the log-contrasts within 0.08
        // (a factor 1.08). The lattice boxes make up for the camera's own pixel blur (geometry
        // `rectify`): with boxes of the bare reference footprint the contrasts at 5 m were
        // 0.10-0.13 lower than at 1.5 m (|near - far| 0.18 and 0.11), now 0.01-0.04 (0.05, 0.04).
        assert!(
            (near[0] - far[0]).abs() < 0.02,
            "brightness {near:?} {far:?}"
        );
        for k in 1..4 {
            assert!(
                (near[k] - far[k]).abs() < 0.08,
                "feature {k} differs with range: {near:?} vs {far:?}"
            );
        }
        // and a different terrain is many times farther away than the same one at 5 m (35 x;
        // 10 x without the pixel blur made up)
        assert!(
            d_terrain > 20.0 * d_range,
            "range change {d_range:.3} vs terrain change {d_terrain:.3}"
        );
    }
}

#[test]
fn a_turned_robot_sees_the_same_cell_alike() {
    // the lattice follows the viewing direction, so a cell seen obliquely (30 deg to the side)
    // keeps its features
    let scene = Scene::new();
    let cell = CellIdx::new(25, 0);
    let ahead = scene.features(0, cell, &pose(10.2 - 3.0, 0.2, 0.0));
    let (dx, dy) = (
        3.0 * 30f64.to_radians().cos(),
        3.0 * 30f64.to_radians().sin(),
    );
    let oblique = scene.features(0, cell, &pose(10.2 - dx, 0.2 - dy, 30.0 - 20.0));
    for k in 0..4 {
        let tol = if k == 0 { 0.02 } else { 0.25 };
        assert!(
            (ahead[k] - oblique[k]).abs() < tol,
            "feature {k}: {ahead:?} vs {oblique:?}"
        );
    }
}
