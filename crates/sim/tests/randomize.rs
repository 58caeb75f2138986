//! Randomized worlds (`slipmap sim --randomize N`): determinism, drawn ranges, the photo
//! split, truth in the odom frame, bgr8, turning in place; and the unchanged output of the
//! bundled worlds.
//!
//! Tests that need `../shared/data` skip with a message when it is absent, and fail when the
//! environment says `CI=true`.
#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use slipmap_msgs::geometry_msgs::Pose;
use slipmap_sim::config::SlipCurve;
use slipmap_sim::randomize::{randomize_world, summary, to_yaml};
use slipmap_sim::{Encoding, Payload, SimParams, Simulator, World, WorldConfig};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The shared data folder, or None (with a message) when it is absent; panics under CI=true.
fn data_dir() -> Option<PathBuf> {
    let p = workspace().join("../shared/data");
    if p.join("textures/deep_pavements").is_dir() && p.join("mars").is_dir() {
        return Some(p);
    }
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    assert!(
        !ci,
        "CI=true but the shared data {} is missing: randomized-world tests cannot run",
        p.display()
    );
    eprintln!("skipping: shared data {} not found", p.display());
    None
}

fn fnv1a(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= *b as u64;
        *h = h.wrapping_mul(0x0100_0000_01b3);
    }
}

/// FNV-1a over every message's topic, stamp and CDR bytes.
fn stream_hash(sim: Simulator) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for m in sim {
        fnv1a(&mut hash, m.topic.as_bytes());
        fnv1a(&mut hash, &m.stamp_ns.to_le_bytes());
        fnv1a(&mut hash, &m.payload.encode_cdr().unwrap());
    }
    hash
}

/// The bundled worlds (no odom offset, physics at 100 Hz) give the same messages, bit for bit,
/// as before randomized worlds existed (hashes recorded with the simulator of commit 8817090).
#[test]
fn bundled_worlds_stream_the_pinned_bytes() {
    if data_dir().is_none() {
        return;
    }
    for (name, seconds, expected) in [
        ("config/worlds/tiny.yaml", 3.0, 0xf8ed_50a5_b728_9276u64),
        ("config/worlds/park.yaml", 4.0, 0xa0eb_0e14_78fd_61df),
        ("config/worlds/field.yaml", 3.0, 0xbce9_7d23_7ca3_9e76),
    ] {
        let world = Arc::new(World::load(workspace().join(name)).unwrap());
        let mut params = SimParams::from_world(&world, seconds);
        params.sensors.camera.width = 64;
        params.sensors.camera.height = 48;
        let sim = Simulator::new(world, params, 5).unwrap();
        let got = stream_hash(sim);
        eprintln!("{name}: {got:#x}");
        assert_eq!(got, expected, "{name} output changed");
    }
}

fn small_camera(cfg: &mut WorldConfig) {
    cfg.sensors.camera.width = 96;
    cfg.sensors.camera.height = 72;
}

fn build(cfg: WorldConfig) -> Arc<World> {
    Arc::new(World::from_config(cfg, Path::new("/")).unwrap())
}

#[test]
fn same_seed_draws_the_same_world_and_the_same_bag() {
    let Some(data) = data_dir() else { return };
    let a = randomize_world(17, &data).unwrap();
    let b = randomize_world(17, &data).unwrap();
    assert_eq!(a, b);
    let yaml = to_yaml(&a, 17).unwrap();
    assert_eq!(yaml, to_yaml(&b, 17).unwrap());
    // The yaml is a valid world file that parses back to the drawn config.
    let parsed = WorldConfig::from_yaml_str(&yaml, Path::new("world.yaml")).unwrap();
    assert_eq!(parsed, a);
    assert_ne!(randomize_world(18, &data).unwrap(), a);

    let dir = tempfile::tempdir().unwrap();
    let yaml_path = dir.path().join("world.yaml");
    let mut small = a.clone();
    small_camera(&mut small);
    std::fs::write(&yaml_path, to_yaml(&small, 17).unwrap()).unwrap();
    let mut bytes = Vec::new();
    for k in 0..3 {
        let world = if k < 2 {
            build(small.clone())
        } else {
            // Loaded back from the written yaml.
            Arc::new(World::load(&yaml_path).unwrap())
        };
        let params = SimParams::from_world(&world, 1.0);
        let mut sim = Simulator::new(world, params, 17).unwrap();
        let out = dir.path().join(format!("run{k}")).join("bag");
        let s = slipmap_sim::bag::write_bag(&mut sim, &out, Default::default(), |_, _| {}).unwrap();
        assert_eq!(s.stereo_frames, small.sensors.camera.rate_hz as u64);
        bytes.push(std::fs::read(&s.mcap_path).unwrap());
    }
    assert!(bytes[0].len() > 10_000);
    assert!(
        bytes[0] == bytes[1],
        "same seed must give the same bag bytes"
    );
    assert!(
        bytes[0] == bytes[2],
        "the written world.yaml must reproduce the bag"
    );
}

#[test]
fn different_seeds_draw_different_cameras_and_encodings() {
    let Some(data) = data_dir() else { return };
    let mut encodings = BTreeSet::new();
    let mut sizes = BTreeSet::new();
    let mut fx = BTreeSet::new();
    let mut baselines = BTreeSet::new();
    let mut rates = BTreeSet::new();
    for seed in 0..30 {
        let c = randomize_world(seed, &data).unwrap().sensors;
        encodings.insert(c.camera.encoding.ros_name());
        sizes.insert((c.camera.width, c.camera.height));
        fx.insert((c.camera.fx_px() * 10.0).round() as i64);
        baselines.insert((c.camera.baseline_m * 1000.0).round() as i64);
        rates.insert((c.camera.rate_hz, c.imu.rate_hz, c.wheel_odom.rate_hz));
    }
    assert_eq!(encodings.len(), 3, "{encodings:?}");
    assert!(sizes.len() >= 5, "{sizes:?}");
    assert!(fx.len() >= 25, "{} focal lengths", fx.len());
    assert!(baselines.len() >= 25, "{} baselines", baselines.len());
    assert!(rates.len() >= 20, "{} rate triples", rates.len());
}

fn in_range(v: f64, lo: f64, hi: f64) -> bool {
    v >= lo - 1e-9 && v <= hi + 1e-9
}

fn turn_deg(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let h1 = (b[1] - a[1]).atan2(b[0] - a[0]);
    let h2 = (c[1] - b[1]).atan2(c[0] - b[0]);
    let mut d = (h2 - h1).to_degrees() % 360.0;
    if d > 180.0 {
        d -= 360.0;
    } else if d < -180.0 {
        d += 360.0;
    }
    d.abs()
}

/// Every drawn value within the ranges of the randomized-world brief, over 200 seeds.
#[test]
fn drawn_values_stay_in_their_ranges() {
    let Some(data) = data_dir() else { return };
    let mut max_slip_20: f64 = 0.0;
    let mut min_slip_20: f64 = 100.0;
    let mut families = BTreeSet::new();
    let mut dems = 0;
    for seed in (0..100).chain(1000..1100) {
        let w = randomize_world(seed, &data).unwrap();
        let s = &w.sensors;
        let c = &s.camera;
        let ctx = format!("seed {seed}: {}", summary(&w));
        assert!(
            matches!(
                c.encoding,
                Encoding::Mono8 | Encoding::Rgb8 | Encoding::Bgr8
            ),
            "{ctx}"
        );
        assert!(
            (320..=1024).contains(&c.width) && c.width * 3 == c.height * 4,
            "{ctx}"
        );
        assert!(in_range(c.hfov_deg, 50.0, 90.0), "{ctx}");
        assert!(in_range(c.baseline_m, 0.09, 0.3), "{ctx}");
        assert!(in_range(c.mount_xyz_m[2], 0.6, 1.5), "{ctx}");
        assert!(in_range(c.pitch_down_deg, 5.0, 25.0), "{ctx}");
        assert!((5..=15).contains(&c.rate_hz), "{ctx}");
        assert!((50..=200).contains(&s.imu.rate_hz), "{ctx}");
        assert!((10..=50).contains(&s.wheel_odom.rate_hz), "{ctx}");
        assert_eq!(s.vo.rate_hz, c.rate_hz, "{ctx}");
        for r in [
            c.rate_hz,
            s.imu.rate_hz,
            s.wheel_odom.rate_hz,
            s.truth_rate_hz,
        ] {
            assert_eq!(s.physics_rate_hz % r, 0, "{ctx}");
        }
        assert!(
            s.vo.translation_noise_frac > 0.0 && s.vo.rotation_noise_deg > 0.0,
            "{ctx}"
        );
        assert!(s.vo.scale_bias_frac > 0.0, "{ctx}");
        assert!(s.imu.yaw_offset_deg.abs() >= 5.0, "{ctx}");
        // Terrains: 3-5, different photos, curves within 0-70 % over 0-20 deg.
        let k = w.terrains.len();
        assert!((3..=5).contains(&k), "{ctx}");
        let photos: BTreeSet<_> = w
            .terrains
            .iter()
            .map(|t| (t.texture.path.clone(), t.texture.crop_px))
            .collect();
        let folders: BTreeSet<_> = w
            .terrains
            .iter()
            .map(|t| t.texture.path.parent().unwrap().to_path_buf())
            .collect();
        assert_eq!(photos.len(), k, "{ctx}");
        assert_eq!(folders.len(), k, "terrains from different sources: {ctx}");
        for t in &w.terrains {
            for i in 0..=40 {
                let v = t.slip.slip_pct_at(i as f64 * 0.5);
                assert!(
                    in_range(v, 0.0, 70.0),
                    "{} at {} deg: {v} ({ctx})",
                    t.name,
                    i / 2
                );
            }
            families.insert(match &t.slip {
                SlipCurve::Logistic { .. } => "logistic",
                SlipCurve::Polynomial { coeffs_pct } if coeffs_pct.len() == 2 => "linear",
                SlipCurve::Polynomial { coeffs_pct } if coeffs_pct.len() == 3 => "quadratic",
                SlipCurve::Polynomial { .. } => panic!("{ctx}"),
            });
            let s20 = t.slip.slip_pct_at(20.0);
            max_slip_20 = max_slip_20.max(s20);
            min_slip_20 = min_slip_20.min(s20);
        }
        // Some pair agrees at low slope and differs uphill.
        let twin = (0..k).any(|i| {
            (0..k).any(|j| {
                let (f, g) = (&w.terrains[i].slip, &w.terrains[j].slip);
                i != j
                    && (0..=12).all(|q| {
                        (f.slip_pct_at(q as f64 * 0.5) - g.slip_pct_at(q as f64 * 0.5)).abs() <= 3.5
                    })
                    && (f.slip_pct_at(20.0) - g.slip_pct_at(20.0)).abs() >= 20.0
            })
        });
        assert!(twin, "no low-slope twin pair: {ctx}");
        // Outliers on 0-5 % of the traversals (an event covers its duration plus one cell).
        let n = &w.slip_noise;
        let frac = n.outlier_rate_hz * (n.outlier_duration_s + 0.4 / w.rover.speed_mps);
        assert!(in_range(frac, 0.0, 0.05), "outlier fraction {frac}: {ctx}");
        // Odom far from the start pose and turned; start yaw in odom not 0.
        let o = w.odom_frame.as_ref().unwrap();
        let (sn, cs) = o.yaw_deg.to_radians().sin_cos();
        let p0 = w.rover.waypoints_m[0];
        let start = [
            cs * p0[0] - sn * p0[1] + o.translation_m[0],
            sn * p0[0] + cs * p0[1] + o.translation_m[1],
        ];
        let dist = (start[0].powi(2) + start[1].powi(2)).sqrt();
        assert!(dist >= 49.0, "start {dist} m from the odom origin: {ctx}");
        let p1 = w.rover.waypoints_m[1];
        let yaw0 = (p1[1] - p0[1]).atan2(p1[0] - p0[0]) + o.yaw_deg.to_radians();
        assert!(
            yaw0.sin().abs() > 0.2 || yaw0.cos() < 0.0,
            "start yaw in odom ~0: {ctx}"
        );
        // A looped path with at least two turn-in-place corners, inside the world.
        assert!(w.rover.loop_path, "{ctx}");
        let t = w.rover.turn_in_place_deg.unwrap();
        let wp = &w.rover.waypoints_m;
        let nw = wp.len();
        let sharp = (0..nw)
            .filter(|&i| turn_deg(wp[(i + nw - 1) % nw], wp[i], wp[(i + 1) % nw]) > t)
            .count();
        assert!(sharp >= 2, "{sharp} sharp corners: {ctx}");
        for p in wp {
            assert!(p[0] > w.origin_m[0] + 6.0 && p[0] < w.origin_m[0] + w.size_m[0] - 6.0);
            assert!(p[1] > w.origin_m[1] + 6.0 && p[1] < w.origin_m[1] + w.size_m[1] - 6.0);
        }
        // Patches of a few metres.
        assert!(w.class_map.patches.len() >= 30, "{ctx}");
        for p in &w.class_map.patches {
            let poly = p.polygon_m.as_ref().unwrap();
            let xs = poly.iter().map(|q| q[0]);
            let span = xs.clone().fold(f64::MIN, f64::max) - xs.fold(f64::MAX, f64::min);
            assert!(span < 8.0, "patch {span} m wide: {ctx}");
        }
        dems += usize::from(w.heightmap.dem.is_some());
    }
    assert_eq!(families.len(), 3, "{families:?}");
    assert!(
        max_slip_20 >= 60.0 && min_slip_20 <= 15.0,
        "{min_slip_20}..{max_slip_20}"
    );
    assert!(
        (30..=120).contains(&dems),
        "{dems} of 200 worlds on the DEM"
    );
}

/// Position of a file in its folder's sorted photo list.
fn sorted_position(path: &Path) -> usize {
    let mut names: Vec<String> = std::fs::read_dir(path.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".png") || n.ends_with(".jpg") || n.ends_with(".jpeg"))
        .collect();
    names.sort();
    let name = path.file_name().unwrap().to_string_lossy().to_string();
    names.iter().position(|n| *n == name).unwrap()
}

/// Seeds 0-999 draw only tuning photos (even sorted positions; the left half of the Mars
/// panorama), seeds 1000+ only held-out photos (odd positions; its right half).
#[test]
fn tuning_seeds_never_use_held_out_photos_and_judging_seeds_never_tuning() {
    let Some(data) = data_dir() else { return };
    let mut used = [BTreeSet::new(), BTreeSet::new()];
    let mut mars = [0, 0];
    for seed in (0..150).chain(1000..1150) {
        let held_out = seed >= 1000;
        for t in randomize_world(seed, &data).unwrap().terrains {
            let p = &t.texture.path;
            if p.to_string_lossy().contains("/mars/") {
                let [x, _, w, _] = t.texture.crop_px.unwrap();
                if held_out {
                    assert!(x >= 1024, "seed {seed}: held-out Mars crop at x {x}");
                } else {
                    assert!(x + w <= 1024, "seed {seed}: tuning Mars crop {x}+{w}");
                }
                mars[usize::from(held_out)] += 1;
                continue;
            }
            let pos = sorted_position(p);
            assert_eq!(
                pos % 2 == 1,
                held_out,
                "seed {seed}: {} is at sorted position {pos}",
                p.display()
            );
            used[usize::from(held_out)].insert(p.clone());
        }
    }
    assert!(
        used[0].len() > 40 && used[1].len() > 40,
        "{} / {}",
        used[0].len(),
        used[1].len()
    );
    assert!(used[0].is_disjoint(&used[1]));
    assert!(mars[0] > 10 && mars[1] > 10, "{mars:?}");
}

fn iso(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.position.x, p.position.y, p.position.z),
        UnitQuaternion::from_quaternion(Quaternion::new(
            p.orientation.w,
            p.orientation.x,
            p.orientation.y,
            p.orientation.z,
        )),
    )
}

/// Truth pose, VO, tf, wheel odometry, truth samples and the truth grid are all in the odom
/// frame that the world's odom_frame places 50+ m from the start and turned; noise-free VO
/// equals the truth pose; the IMU's yaw is offset while its roll and pitch are true.
#[test]
fn truth_and_odometry_share_the_offset_odom_frame() {
    let Some(data) = data_dir() else { return };
    let mut cfg = randomize_world(1004, &data).unwrap();
    cfg.sensors.camera.enabled = false;
    cfg.sensors.vo.translation_noise_frac = 0.0;
    cfg.sensors.vo.translation_noise_m = 0.0;
    cfg.sensors.vo.rotation_noise_deg = 0.0;
    cfg.sensors.vo.scale_bias_frac = 0.0;
    let o = cfg.odom_frame.clone().unwrap();
    let world = build(cfg);
    let params = SimParams::from_world(&world, 40.0);
    let sim = Simulator::new(world.clone(), params, 3).unwrap();
    let mut truth = BTreeMap::new();
    let mut truth_class = BTreeMap::new();
    let mut vo = BTreeMap::new();
    let mut tf = BTreeMap::new();
    let mut wheel = Vec::new();
    let mut imu = Vec::new();
    let mut samples = Vec::new();
    let mut grid = None;
    for m in sim {
        match (m.topic, m.payload) {
            ("/sim/truth/pose", Payload::Odometry(od)) => {
                assert_eq!(od.header.frame_id, "odom");
                truth.insert(m.stamp_ns, iso(&od.pose.pose));
            }
            ("/sim/truth/slip", Payload::Float32MultiArray(a)) => {
                truth_class.insert(m.stamp_ns, a.data[4] as i64);
            }
            ("/vo/odom", Payload::Odometry(od)) => {
                vo.insert(m.stamp_ns, iso(&od.pose.pose));
            }
            ("/tf", Payload::Tf(t)) => {
                let tr = &t.transforms[0].transform;
                tf.insert(
                    m.stamp_ns,
                    [tr.translation.x, tr.translation.y, tr.translation.z],
                );
            }
            ("/odom/wheel", Payload::Odometry(od)) => wheel.push((m.stamp_ns, iso(&od.pose.pose))),
            ("/imu/data", Payload::Imu(i)) => {
                let q = &i.orientation;
                imu.push((
                    m.stamp_ns,
                    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
                ));
            }
            ("/sim/truth/samples", Payload::SlipSample(s)) => samples.push(s),
            ("/sim/truth/grid", Payload::GridMap(g)) => grid = Some(g),
            _ => {}
        }
    }
    // The odom frame is not the world frame: the start lies 50+ m from the odom origin.
    let first = truth.values().next().unwrap();
    assert!(first.translation.vector.xy().norm() >= 49.0, "{first}");
    let w0 = world.config.rover.waypoints_m[0];
    let (sn, cs) = o.yaw_deg.to_radians().sin_cos();
    let expect = [
        cs * w0[0] - sn * w0[1] + o.translation_m[0],
        sn * w0[0] + cs * w0[1] + o.translation_m[1],
    ];
    assert!((first.translation.x - expect[0]).abs() < 1e-6);
    assert!((first.translation.y - expect[1]).abs() < 1e-6);
    // Noise-free VO (and its tf) equals the truth pose at common stamps.
    let mut common = 0;
    for (stamp, v) in &vo {
        let Some(t) = truth.get(stamp) else { continue };
        let d = (v.translation.vector - t.translation.vector).norm();
        assert!(d < 1e-6, "VO vs truth {d} m at {stamp}");
        assert!(v.rotation.angle_to(&t.rotation) < 1e-6);
        let tr = tf[stamp];
        assert!((tr[0] - v.translation.x).abs() < 1e-12);
        common += 1;
    }
    assert!(common >= 10, "{common} common stamps");
    // Wheel odometry starts at the truth start pose in odom.
    let w = &wheel[0].1;
    assert!((w.translation.x - first.translation.x).abs() < 1e-9);
    let w1 = world.config.rover.waypoints_m[1];
    let yaw0 = (w1[1] - w0[1]).atan2(w1[0] - w0[0]) + o.yaw_deg.to_radians();
    assert!(
        w.rotation
            .angle_to(&UnitQuaternion::from_euler_angles(0.0, 0.0, yaw0))
            < 1e-9
    );
    // ... which is about the heading of the truth pose (its x axis on the odom plane; the
    // ground tilt turns it slightly).
    let x = first.rotation * nalgebra::Vector3::x();
    assert!((x.y.atan2(x.x) - yaw0).sin().abs() < 0.05);
    // IMU: roll and pitch true, yaw offset by the configured constant (plus a small drift).
    let off = world.config.sensors.imu.yaw_offset_deg;
    let mut n_imu = 0;
    for (stamp, q) in &imu {
        let Some(t) = truth.get(stamp) else { continue };
        let (r1, p1, y1) = q.euler_angles();
        let (r0, p0, y0) = t.rotation.euler_angles();
        assert!((r1 - r0).abs().to_degrees() < 1.5 && (p1 - p0).abs().to_degrees() < 1.5);
        let dy = (y1 - y0 - off.to_radians()).sin().asin().to_degrees();
        assert!(dy.abs() < 2.0, "IMU yaw vs truth + offset: {dy} deg");
        n_imu += 1;
    }
    assert!(n_imu > 100);
    // Truth samples: cells of the odom positions.
    assert!(samples.len() > 20);
    for s in &samples {
        let near = truth
            .range(
                s.traverse_start_stamp.to_nanos() as u64..=s.traverse_end_stamp.to_nanos() as u64,
            )
            .any(|(_, p)| {
                (p.translation.x / 0.4).floor() as i32 == s.cell_ix
                    && (p.translation.y / 0.4).floor() as i32 == s.cell_iy
            });
        assert!(
            near || s.n_slip_measurements < 10,
            "sample cell ({}, {})",
            s.cell_ix,
            s.cell_iy
        );
    }
    // Truth grid: pose = odom_from_grid (yaw included); the class under the truth pose,
    // looked up through that pose, is the class the rover reports.
    let g = grid.unwrap();
    assert_eq!(g.header.frame_id, "odom");
    let grid_pose = iso(&g.info.pose);
    assert!((grid_pose.rotation.euler_angles().2.to_degrees() - o.yaw_deg).abs() < 1e-6);
    let rows = (g.info.length_x / g.info.resolution).round() as i64;
    let cols = (g.info.length_y / g.info.resolution).round() as i64;
    let ci = g.layers.iter().position(|l| l == "terrain_class").unwrap();
    let (mut agree, mut total) = (0, 0);
    for (stamp, p) in &truth {
        let q = grid_pose.inverse() * Point3::from(p.translation.vector);
        let i = ((q.x + 0.5 * g.info.length_x) / g.info.resolution).floor() as i64;
        let j = ((q.y + 0.5 * g.info.length_y) / g.info.resolution).floor() as i64;
        assert!((0..rows).contains(&i) && (0..cols).contains(&j));
        let k = ((cols - 1 - j) * rows + (rows - 1 - i)) as usize;
        total += 1;
        agree += usize::from(g.data[ci].data[k] as i64 == truth_class[stamp]);
    }
    assert!(
        agree * 10 >= total * 8,
        "grid class agrees on {agree} of {total}"
    );
}

/// bgr8 images are the rgb8 images with the first and third channel swapped.
#[test]
fn bgr8_images_are_rgb8_images_with_channels_swapped() {
    let Some(data) = data_dir() else { return };
    let mut images = Vec::new();
    for enc in [Encoding::Rgb8, Encoding::Bgr8] {
        let mut cfg = randomize_world(5, &data).unwrap();
        small_camera(&mut cfg);
        cfg.sensors.camera.encoding = enc;
        let world = build(cfg);
        let params = SimParams::from_world(&world, 0.5);
        let sim = Simulator::new(world, params, 5).unwrap();
        images.push(
            sim.filter_map(|m| match m.payload {
                Payload::Image(i) => Some(i),
                _ => None,
            })
            .collect::<Vec<_>>(),
        );
    }
    assert!(!images[0].is_empty());
    assert_eq!(images[0].len(), images[1].len());
    for (rgb, bgr) in images[0].iter().zip(&images[1]) {
        assert_eq!(rgb.encoding, "rgb8");
        assert_eq!(bgr.encoding, "bgr8");
        assert_eq!(bgr.step, rgb.step);
        let swapped: Vec<u8> = rgb
            .data
            .chunks_exact(3)
            .flat_map(|p| [p[2], p[1], p[0]])
            .collect();
        assert!(swapped == bgr.data);
        assert!(rgb.data != bgr.data);
    }
}

/// On a randomized world the rover loops over every terrain several times, climbs 12-24 deg
/// at its steepest, and turns on the spot (zero commanded speed, yaw changing) at corners.
#[test]
fn rover_crosses_every_terrain_and_turns_in_place() {
    let Some(data) = data_dir() else { return };
    for seed in [2u64, 9, 1001] {
        let mut cfg = randomize_world(seed, &data).unwrap();
        cfg.sensors.camera.enabled = false;
        let ctx = summary(&cfg);
        let k = cfg.terrains.len();
        let world = build(cfg);
        let params = SimParams::from_world(&world, 120.0);
        let sim = Simulator::new(world, params, seed).unwrap();
        let mut classes = Vec::new();
        let mut slopes = Vec::new();
        let mut v_cmd = BTreeMap::new();
        let mut yaw_rate = BTreeMap::new();
        for m in sim {
            match (m.topic, m.payload) {
                ("/sim/truth/slip", Payload::Float32MultiArray(a)) => {
                    classes.push(a.data[4] as usize);
                    slopes.push(a.data[2] as f64);
                    v_cmd.insert(m.stamp_ns, a.data[5] as f64);
                }
                ("/sim/truth/pose", Payload::Odometry(o)) => {
                    yaw_rate.insert(m.stamp_ns, o.twist.twist.angular.z);
                }
                _ => {}
            }
        }
        // Crossings of at least 1 s (20 truth ticks) per terrain.
        let mut runs = vec![0; k];
        let mut len = 0;
        for i in 0..classes.len() {
            len += 1;
            if i + 1 == classes.len() || classes[i + 1] != classes[i] {
                if len >= 20 {
                    runs[classes[i]] += 1;
                }
                len = 0;
            }
        }
        assert!(runs.iter().all(|r| *r >= 2), "crossings {runs:?}: {ctx}");
        let steepest = slopes.iter().map(|s| s.abs()).fold(0.0, f64::max);
        assert!(
            (12.0..=24.0).contains(&steepest),
            "steepest {steepest}: {ctx}"
        );
        let steep = slopes.iter().filter(|s| s.abs() > 6.0).count();
        assert!(
            steep * 10 >= slopes.len(),
            "{steep} of {} ticks steeper than 6 deg",
            slopes.len()
        );
        let turning = v_cmd
            .iter()
            .filter(|(t, v)| **v == 0.0 && yaw_rate.get(*t).is_some_and(|w| w.abs() > 0.05))
            .count();
        assert!(
            turning >= 20,
            "{turning} truth ticks turning in place: {ctx}"
        );
    }
}
