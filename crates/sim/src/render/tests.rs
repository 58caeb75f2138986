//! Unit tests of the renderer: thread independence, march accuracy, pixel noise, bgr8.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

use super::*;
use crate::config::{SlipCurve, WorldConfig};
use crate::terrain::ClassMap;
use crate::texture::Texture;
use crate::world::Terrain;

fn pattern_texture(seed: u64, flat: Option<u8>) -> Texture {
    let (w, h) = (128, 128);
    let data: Vec<u8> = (0..w * h * 3)
        .map(|i| flat.unwrap_or((mix64(seed ^ i as u64) >> 56) as u8))
        .collect();
    Texture::from_rgb8(w, h, &data, 0.5, 1.0).unwrap()
}

/// A 20 m x 20 m world of rolling hills (up to ~17 deg) with two terrains in stripes.
fn hilly_world(flat_texture: Option<u8>) -> World {
    let (nx, res) = (201, 0.1);
    let heights: Vec<f32> = (0..nx * nx)
        .map(|k| {
            let (x, y) = ((k % nx) as f32 * 0.1, (k / nx) as f32 * 0.1);
            if flat_texture.is_some() {
                0.0
            } else {
                0.5 * (0.6 * x).sin() * (0.4 * y).cos() + 0.05 * (3.0 * x + 2.0 * y).sin()
            }
        })
        .collect();
    let hm = Heightmap::from_heights([-10.0, -10.0], res, nx, nx, heights);
    let classes: Vec<u8> = (0..200 * 200).map(|k| ((k % 200) / 40 % 2) as u8).collect();
    let terrain = |name: &str, seed| Terrain {
        name: name.into(),
        texture: pattern_texture(seed, flat_texture),
        slip: SlipCurve::Polynomial {
            coeffs_pct: vec![0.0],
        },
    };
    World {
        config: WorldConfig::default(),
        base_dir: PathBuf::from("."),
        heightmap: hm,
        class_map: ClassMap {
            origin_m: [-10.0, -10.0],
            resolution_m: 0.1,
            nx: 200,
            ny: 200,
            classes,
        },
        terrains: vec![terrain("a", 1), terrain("b", 2)],
    }
}

/// The rover's camera (1 m up, pitched 35 deg down) at (x, y), looking along +x rotated by
/// `yaw_rad`.
fn camera_pose(x: f64, y: f64, z: f64, yaw_rad: f64) -> Isometry3<f64> {
    let r_opt = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), 35f64.to_radians())
        * r_opt;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn camera(width: u32, height: u32, noise_std_dn: f64) -> CameraConfig {
    CameraConfig {
        width,
        height,
        noise_std_dn,
        ..Default::default()
    }
}

#[test]
fn output_does_not_depend_on_the_thread_count() {
    let world = hilly_world(None);
    let cam = camera(97, 61, 2.0);
    let renderer = Renderer::new(&world, &cam);
    let intr = Intrinsics::from_config(&cam);
    let pose = camera_pose(-2.0, 1.0, 1.3, 0.3);
    let render = |threads: usize, enc: Encoding| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| renderer.render(&world, &intr, &pose, enc, 42, true))
    };
    for enc in [Encoding::Rgb8, Encoding::Mono8, Encoding::Bgr8] {
        let one = render(1, enc);
        let three = render(3, enc);
        assert_eq!(one, three, "{enc:?}");
        assert_eq!(one.data.len(), 97 * 61 * enc.channels());
    }
    // Another noise key changes the pixels.
    let other = renderer.render(&world, &intr, &pose, Encoding::Mono8, 43, false);
    assert_ne!(other.data, render(1, Encoding::Mono8).data);
}

/// The marched depth agrees with a fine-step reference (step 2 mm, then bisection) on
/// rough hills: all but a few far grazing pixels (where the march's step floor skips thin
/// crests, as it always did) within 0.1 %; occlusion edges are skipped.
#[test]
fn depth_matches_a_fine_reference_march_on_hills() {
    let world = hilly_world(None);
    let hm = &world.heightmap;
    let cam = camera(160, 120, 0.0);
    let renderer = Renderer::new(&world, &cam);
    let intr = Intrinsics::from_config(&cam);
    for (k, pose) in [
        camera_pose(-6.0, 0.0, 1.4, 0.0),
        camera_pose(3.0, -4.0, 1.6, 2.0),
    ]
    .iter()
    .enumerate()
    {
        let img = renderer.render(&world, &intr, pose, Encoding::Mono8, 1, true);
        let depth = img.depth_m.unwrap();
        let (mut n, mut n_off, mut sum) = (0usize, 0usize, 0f64);
        for v in 0..120 {
            for u in 0..160 {
                // Reference in f64 from the public heightmap lookup.
                let dir_cam = Vector3::new(
                    (u as f64 - intr.cx_px) / intr.fx_px,
                    (v as f64 - intr.cy_px) / intr.fy_px,
                    1.0,
                );
                let inv_norm = 1.0 / dir_cam.norm();
                let d = pose.rotation * (dir_cam * inv_norm);
                let o = pose.translation.vector;
                let gap = |t: f64| {
                    let p = o + d * t;
                    p.z - hm.height_m(p.x, p.y)
                };
                let (mut t, step) = (0.01f64, 0.002f64);
                while t < 30.0 && gap(t + step) > 0.0 {
                    t += step;
                }
                let z = depth[v * 160 + u];
                if t >= 30.0 {
                    continue;
                }
                let (mut a, mut b) = (t, t + step);
                for _ in 0..30 {
                    let m = 0.5 * (a + b);
                    if gap(m) > 0.0 {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                let z_ref = (a * inv_norm) as f32;
                let err = (z - z_ref).abs() / z_ref;
                // Occlusion edges (the reference found a nearer crest) are skipped.
                if err > 0.05 {
                    continue;
                }
                n += 1;
                if err > 1e-3 {
                    n_off += 1;
                }
                sum += err as f64;
            }
        }
        let mean = sum / n as f64;
        eprintln!("pose {k}: {n} pixels, {n_off} off by > 0.1 %, mean error {mean:.2e}");
        assert!(
            n > 160 * 120 * 9 / 10,
            "pose {k}: only {n} comparable pixels"
        );
        assert!(
            n_off * 50 < n,
            "pose {k}: {n_off} of {n} pixels off by > 0.1 %"
        );
        assert!(mean < 3e-4, "pose {k}: mean relative depth error {mean}");
    }
}

/// On a flat uniform grey plane the pixel noise has the configured std and zero mean.
#[test]
fn pixel_noise_has_the_configured_std() {
    let world = hilly_world(Some(120));
    for (enc, ch) in [(Encoding::Rgb8, 3), (Encoding::Mono8, 1)] {
        let cam = camera(200, 150, 3.0);
        let mut renderer = Renderer::new(&world, &cam);
        renderer.sky_rgb = [120.0; 3];
        let intr = Intrinsics::from_config(&cam);
        let pose = camera_pose(0.0, 0.0, 1.0, 0.0);
        let img = renderer.render(&world, &intr, &pose, enc, 7, false);
        let n = img.data.len() as f64;
        assert_eq!(n as usize, 200 * 150 * ch);
        let mean = img.data.iter().map(|&p| p as f64).sum::<f64>() / n;
        let var = img
            .data
            .iter()
            .map(|&p| (p as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        // Flat ground is lit with shade 1; quantisation adds about 1/12.
        assert!((mean - 120.0).abs() < 0.1, "{enc:?} mean {mean}");
        assert!((var - 9.0 - 1.0 / 12.0).abs() < 0.4, "{enc:?} var {var}");
        if ch == 3 {
            // Channels carry independent noise.
            let cov = img
                .data
                .chunks_exact(3)
                .map(|p| (p[0] as f64 - mean) * (p[1] as f64 - mean))
                .sum::<f64>()
                / (n / 3.0);
            assert!(cov.abs() < 0.3, "covariance {cov}");
        }
    }
}

/// A bgr8 image is the rgb8 image of the same pose and noise key with R and B swapped.
#[test]
fn bgr8_is_rgb8_with_red_and_blue_swapped() {
    let world = hilly_world(None);
    let cam = camera(83, 47, 2.0);
    let renderer = Renderer::new(&world, &cam);
    let intr = Intrinsics::from_config(&cam);
    let pose = camera_pose(-1.0, 0.5, 1.1, -0.4);
    let rgb = renderer.render(&world, &intr, &pose, Encoding::Rgb8, 9, false);
    let bgr = renderer.render(&world, &intr, &pose, Encoding::Bgr8, 9, false);
    assert_eq!(bgr.encoding, Encoding::Bgr8);
    assert_eq!(rgb.data.len(), bgr.data.len());
    let swapped: Vec<u8> = rgb
        .data
        .chunks_exact(3)
        .flat_map(|p| [p[2], p[1], p[0]])
        .collect();
    assert_eq!(swapped, bgr.data);
    assert_ne!(rgb.data, bgr.data, "the test scene must have colour");
}
