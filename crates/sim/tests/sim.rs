//! Integration tests of the simulator: determinism, slip physics, stereo geometry, bad worlds.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use slipmap_sim::config::{SlipCurve, WorldConfig};
use slipmap_sim::render::{Intrinsics, Renderer};
use slipmap_sim::terrain::{ClassMap, Heightmap};
use slipmap_sim::texture::Texture;
use slipmap_sim::world::Terrain;
use slipmap_sim::{Encoding, Payload, SimError, SimParams, Simulator, World};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn shared_present() -> bool {
    let p = workspace().join("../shared/data/textures/deep_pavements");
    if !p.exists() {
        eprintln!("skipping: shared data {} not found", p.display());
        return false;
    }
    true
}

fn tiny() -> World {
    World::load(workspace().join("config/worlds/tiny.yaml")).unwrap()
}

#[test]
fn same_seed_gives_byte_identical_bags_and_other_seed_differs() {
    if !shared_present() {
        return;
    }
    let world = Arc::new(tiny());
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = Vec::new();
    for (k, seed) in [(0, 5u64), (1, 5), (2, 6)] {
        let mut params = SimParams::from_world(&world, 1.5);
        params.sensors.camera.width = 64;
        params.sensors.camera.height = 48;
        let mut sim = Simulator::new(world.clone(), params, seed).unwrap();
        // Same folder name: the bag's file name is part of its metadata.
        let out = dir.path().join(format!("run{k}")).join("bag");
        let summary =
            slipmap_sim::bag::write_bag(&mut sim, &out, Default::default(), |_, _| {}).unwrap();
        assert_eq!(summary.stereo_frames, 15);
        bytes.push(std::fs::read(&summary.mcap_path).unwrap());
    }
    assert!(bytes[0].len() > 10_000);
    assert!(bytes[0] == bytes[1], "same seed must give the same bytes");
    assert!(bytes[0] != bytes[2], "another seed must change the noise");
}

#[test]
fn topics_come_in_stamp_order_at_their_rates() {
    if !shared_present() {
        return;
    }
    let world = Arc::new(tiny());
    let mut params = SimParams::from_world(&world, 2.0);
    params.sensors.camera.width = 32;
    params.sensors.camera.height = 24;
    let sim = Simulator::new(world, params, 1).unwrap();
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    let mut last = 0;
    for m in sim {
        assert!(m.stamp_ns >= last, "{} out of order", m.topic);
        last = m.stamp_ns;
        *counts.entry(m.topic).or_default() += 1;
        if let Payload::CameraInfo(ci) = &m.payload {
            if m.topic == "/stereo/right/camera_info" {
                assert!(
                    (ci.p[3] + ci.p[0] * 0.12).abs() < 1e-9,
                    "right P[3] = -fx B"
                );
            }
        }
    }
    assert_eq!(counts["/imu/data"], 200);
    assert_eq!(counts["/odom/wheel"], 40);
    assert_eq!(counts["/vo/odom"], 20);
    assert_eq!(counts["/stereo/left/image_rect"], 20);
    assert_eq!(counts["/stereo/right/image_rect"], 20);
    assert_eq!(counts["/clock"], 200);
    assert_eq!(counts["/tf_static"], 1);
    assert_eq!(counts["/sim/truth/curves"], 1);
    assert_eq!(counts["/sim/truth/grid"], 1);
    assert_eq!(counts["/sim/truth/slip"], 40);
    assert!(counts["/sim/truth/samples"] >= 2);
}

/// Slip measured as DESIGN.md section 4 defines it (wheel-odometry v_cmd vs VO v_act) follows the
/// terrain's curve at the true slope, within the noise of the slip process and of VO.
#[test]
fn measured_slip_follows_the_terrain_curve_at_the_true_slope() {
    if !shared_present() {
        return;
    }
    let mut cfg: WorldConfig = {
        let path = workspace().join("config/worlds/tiny.yaml");
        let text = std::fs::read_to_string(&path).unwrap();
        WorldConfig::from_yaml_str(&text, &path).unwrap()
    };
    cfg.slip_noise.outlier_rate_hz = 0.0;
    cfg.sensors.camera.enabled = false;
    let world = Arc::new(World::from_config(cfg, &workspace().join("config/worlds")).unwrap());
    let params = SimParams::from_world(&world, 30.0);
    let sim = Simulator::new(world.clone(), params, 3).unwrap();
    let mut wheel = std::collections::BTreeMap::new();
    let mut vo = std::collections::BTreeMap::new();
    let mut truth = std::collections::BTreeMap::new();
    for m in sim {
        match (m.topic, m.payload) {
            ("/odom/wheel", Payload::Odometry(o)) => {
                wheel.insert(m.stamp_ns, o.twist.twist.linear.x);
            }
            ("/vo/odom", Payload::Odometry(o)) => {
                vo.insert(m.stamp_ns, o.twist.twist.linear.x);
            }
            ("/sim/truth/slip", Payload::Float32MultiArray(a)) => {
                truth.insert(m.stamp_ns, a.data.clone());
            }
            _ => {}
        }
    }
    // Per terrain and 2-degree slope bin: mean measured slip vs mean curve value.
    let mut bins = std::collections::BTreeMap::<(usize, i64), (f64, f64, usize)>::new();
    let mut sq_err_truth = 0.0;
    let mut n = 0usize;
    for (stamp, v_act) in &vo {
        let (Some(v_cmd), Some(t)) = (wheel.get(stamp), truth.get(stamp)) else {
            continue;
        };
        if *v_cmd < 0.2 {
            continue;
        }
        let slip = 100.0 * (v_cmd - v_act) / v_cmd;
        let slope = t[2] as f64;
        let class = t[4] as usize;
        let curve = world.terrains[class].slip.slip_pct_at(slope);
        let e = bins
            .entry((class, (slope / 2.0).floor() as i64))
            .or_default();
        e.0 += slip;
        e.1 += curve;
        e.2 += 1;
        sq_err_truth += (slip - t[0] as f64).powi(2);
        n += 1;
    }
    assert!(n > 150, "{n} paired samples");
    let rms_vs_truth = (sq_err_truth / n as f64).sqrt();
    assert!(
        rms_vs_truth < 4.0,
        "measured vs true slip RMS {rms_vs_truth}"
    );
    let mut checked = 0;
    let mut max_sand_slip: f64 = 0.0;
    for ((class, bin), (s, c, k)) in &bins {
        if *k < 8 {
            continue;
        }
        let (ms, mc) = (s / *k as f64, c / *k as f64);
        assert!(
            (ms - mc).abs() < 4.0,
            "terrain {class} slope bin {bin}: measured {ms:.1} vs curve {mc:.1} over {k}"
        );
        if *class == 1 {
            max_sand_slip = max_sand_slip.max(ms);
        }
        checked += 1;
    }
    assert!(checked >= 4, "only {checked} populated bins");
    assert!(
        max_sand_slip > 30.0,
        "sand climb must slip a lot: {max_sand_slip}"
    );
}

fn flat_world(texture: Texture) -> World {
    let cfg = WorldConfig::default();
    let nx = 201;
    let hm = Heightmap::from_heights([-10.0, -10.0], 0.1, nx, nx, vec![0.0; nx * nx]);
    let class_map = ClassMap {
        origin_m: [-10.0, -10.0],
        resolution_m: 0.1,
        nx: 200,
        ny: 200,
        classes: vec![0; 200 * 200],
    };
    World {
        config: cfg,
        base_dir: PathBuf::from("."),
        heightmap: hm,
        class_map,
        terrains: vec![Terrain {
            name: "pattern".into(),
            texture,
            slip: SlipCurve::Polynomial {
                coeffs_pct: vec![0.0],
            },
        }],
    }
}

fn random_texture() -> Texture {
    let (w, h) = (256, 256);
    let mut data = vec![0u8; w * h * 3];
    let mut s = 12345u64;
    for p in data.chunks_exact_mut(3) {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let v = (s >> 56) as u8;
        p.copy_from_slice(&[v, v, v]);
    }
    Texture::from_rgb8(w, h, &data, 1.0, 1.0).unwrap()
}

/// A camera 2 m above a flat textured plane, looking straight down: every pixel's depth is 2 m
/// and the right image is the left shifted by fx * B / Z = 100 * 0.12 / 2 = 6 px.
#[test]
fn flat_plane_stereo_has_the_expected_depth_and_disparity() {
    let world = flat_world(random_texture());
    let mut cam = slipmap_sim::config::CameraConfig {
        width: 161,
        height: 121,
        noise_std_dn: 0.0,
        ..Default::default()
    };
    cam.hfov_deg = 2.0 * (80.5f64 / 100.0).atan().to_degrees(); // fx = 100 px
    let intr = Intrinsics::from_config(&cam);
    assert!((intr.fx_px - 100.0).abs() < 1e-9 && intr.cx_px == 80.0 && intr.cy_px == 60.0);
    let renderer = Renderer::new(&world, &cam);
    // Optical z down (-z odom), x along odom x, y along -y odom.
    let rot = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    let left = Isometry3::from_parts(
        Translation3::new(0.3, 0.2, 2.0),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    let right = left * Isometry3::translation(0.12, 0.0, 0.0);
    let l = renderer.render(&world, &intr, &left, Encoding::Mono8, 1, true);
    let r = renderer.render(&world, &intr, &right, Encoding::Mono8, 2, false);
    let depth = l.depth_m.as_ref().unwrap();
    for (u, v) in [(80usize, 60usize), (10, 10), (150, 110)] {
        let z = depth[v * 161 + u];
        assert!((z - 2.0).abs() < 1e-3, "depth at ({u},{v}) = {z}");
    }
    // SAD block match of a 9x9 block around (80, 60) along the row.
    let px = |img: &[u8], u: i64, v: i64| img[(v * 161 + u) as usize] as i64;
    let mut best = (i64::MAX, -1);
    for d in 0..20 {
        let mut sad = 0;
        for dv in -4..=4 {
            for du in -4..=4 {
                sad += (px(&l.data, 80 + du, 60 + dv) - px(&r.data, 80 + du - d, 60 + dv)).abs();
            }
        }
        if sad < best.0 {
            best = (sad, d);
        }
    }
    assert_eq!(best.1, 6, "disparity (px) at the image centre");
    assert!(
        best.0 < 9 * 9 * 3,
        "matching block must agree, SAD {}",
        best.0
    );
}

/// The default camera on the rover: the centre pixel of the (pitched) left camera sees flat
/// ground at Z = h / sin(pitch) along its optical axis.
#[test]
fn pitched_camera_centre_depth_on_flat_ground() {
    let world = flat_world(random_texture());
    let cam = slipmap_sim::config::CameraConfig {
        width: 161,
        height: 121,
        ..Default::default()
    };
    let intr = Intrinsics::from_config(&cam);
    let renderer = Renderer::new(&world, &cam);
    let pitch = cam.pitch_down_deg.to_radians();
    let r_opt = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch) * r_opt;
    let pose = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.0),
        UnitQuaternion::from_rotation_matrix(&r),
    );
    let img = renderer.render(&world, &intr, &pose, Encoding::Rgb8, 1, true);
    assert_eq!(img.data.len(), 161 * 121 * 3);
    let z = img.depth_m.unwrap()[60 * 161 + 80] as f64;
    assert!((z - 1.0 / pitch.sin()).abs() < 2e-3, "{z}");
}

#[test]
fn unknown_yaml_field_is_a_clear_error() {
    let path = Path::new("bad.yaml");
    let err = WorldConfig::from_yaml_str("name: x\nsize_m: [10, 10]\nbogus_field: 3\n", path)
        .unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, SimError::ParseWorld { .. }));
    assert!(
        text.contains("bogus_field") && text.contains("bad.yaml"),
        "{text}"
    );
    let err = WorldConfig::from_yaml_str(
        "terrains:\n  - name: a\n    texture: {path: a.png, tile_mm: 1}\n    slip: {model: logistic, max_pct: 1, center_deg: 1, scale_deg: 1}\n",
        path,
    )
    .unwrap_err();
    assert!(err.to_string().contains("tile_mm"), "{err}");
}

#[test]
fn missing_texture_and_bad_values_are_clear_errors() {
    let yaml = "name: x\nterrains:\n  - name: soil\n    texture: {path: no/such/photo.png}\n    slip: {model: polynomial, coeffs_pct: [0, 1]}\n";
    let cfg = WorldConfig::from_yaml_str(yaml, Path::new("w.yaml")).unwrap();
    let err = World::from_config(cfg.clone(), Path::new("/tmp")).unwrap_err();
    let text = err.to_string();
    assert!(matches!(err, SimError::LoadData { .. }), "{text}");
    assert!(
        text.contains("/tmp/no/such/photo.png") && text.contains("not found"),
        "{text}"
    );

    let mut bad = cfg.clone();
    bad.sensors.imu.rate_hz = 30;
    let err = World::from_config(bad, Path::new("/tmp"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("sensors.imu.rate_hz") && err.contains("divisor"),
        "{err}"
    );

    let mut bad = cfg.clone();
    bad.class_map
        .patches
        .push(slipmap_sim::config::PatchConfig {
            terrain: "lava".into(),
            circle: Some(slipmap_sim::config::CircleConfig {
                center_m: [0.0, 0.0],
                radius_m: 1.0,
            }),
            rect: None,
            polygon_m: None,
        });
    let err = World::from_config(bad, Path::new("/tmp"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("lava") && err.contains("soil"), "{err}");

    let mut bad = cfg;
    bad.rover.waypoints_m = vec![[0.0, 0.0]];
    let err = World::from_config(bad, Path::new("/tmp"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("rover.waypoints_m"), "{err}");
}

#[test]
fn missing_world_file_is_a_clear_error() {
    let err = World::load("/no/such/world.yaml").unwrap_err().to_string();
    assert!(err.contains("/no/such/world.yaml"), "{err}");
}

#[test]
fn park_world_loads_and_its_truth_grid_matches_the_heightmap() {
    if !shared_present() {
        return;
    }
    let world = World::load(workspace().join("config/worlds/park.yaml")).unwrap();
    assert_eq!(world.terrains.len(), 4);
    let g = world.truth_grid();
    assert_eq!(g.nx, 90);
    // Every terrain appears in the class layer.
    for c in 0..4u8 {
        assert!(g.class_id.contains(&c), "class {c} missing");
    }
    // Gravel climb face (heading -x near (16.5, 20)): steep, about 15-22 deg.
    let i = ((16.6 / 0.4) as i32 - g.ix0) as usize;
    let j = ((20.1 / 0.4) as i32 - g.iy0) as usize;
    let s = g.slope_deg[j * g.nx + i];
    assert!((14.0..24.0).contains(&s), "slope {s}");
    assert!(
        g.dzdx[j * g.nx + i] < -0.25,
        "uphill towards -x means dz/dx < 0"
    );
    assert_eq!(
        world.terrains[g.class_id[j * g.nx + i] as usize].name,
        "gravel"
    );
}
