//! Prints the rover's path through a world (terrain, slope, slip per second) and, with `--render`,
//! saves left images at a few stamps and times the renderer.
//!
//! `cargo run --release -p slipmap-sim --example probe -- config/worlds/park.yaml 120 [--render]`

use std::sync::Arc;
use std::time::Instant;

use slipmap_sim::{Payload, SimParams, Simulator, World};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "config/worlds/park.yaml".into());
    let secs: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(120.0);
    let render = args.iter().any(|a| a == "--render");
    let snap_at: Option<f64> = args
        .iter()
        .position(|a| a == "--snap")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.parse())
        .transpose()?;
    let world = Arc::new(World::load(&path)?);
    let mut params = SimParams::from_world(&world, secs);
    params.sensors.camera.enabled = render;
    let names: Vec<String> = world.terrains.iter().map(|t| t.name.clone()).collect();
    let mut sim = Simulator::new(world, params, 1)?;
    let mut stats: Vec<(f64, f64, usize)> =
        vec![(f64::INFINITY, f64::NEG_INFINITY, 0); names.len()];
    let t0 = Instant::now();
    let mut frames = 0;
    let mut snapped = false;
    while let Some(m) = sim.next_message() {
        if let (Some(at), false) = (snap_at, snapped) {
            if m.stamp_ns as f64 * 1e-9 - 1.0 >= at {
                snapped = true;
                let mut cam = sim.params().sensors.camera.clone();
                cam.enabled = true;
                let r = slipmap_sim::Renderer::new(sim.world(), &cam);
                let pose = sim.rover_state().odom_from_base * sim.base_from_left_optical();
                let img = r.render(
                    sim.world(),
                    &sim.intrinsics(),
                    &pose,
                    slipmap_sim::Encoding::Rgb8,
                    1,
                    false,
                );
                image::save_buffer(
                    "/tmp/snap.png",
                    &img.data,
                    img.width,
                    img.height,
                    image::ColorType::Rgb8,
                )?;
            }
        }
        match (&m.topic, &m.payload) {
            (&"/sim/truth/slip", Payload::Float32MultiArray(a)) => {
                let c = a.data[4] as usize;
                let s = a.data[2] as f64;
                stats[c].0 = stats[c].0.min(s);
                stats[c].1 = stats[c].1.max(s);
                stats[c].2 += 1;
                if (m.stamp_ns / 50_000_000) % 20 == 0 {
                    let st = sim.rover_state();
                    let p = st.odom_from_base.translation.vector;
                    println!(
                        "t={:6.1} x={:6.2} y={:6.2} z={:5.2} {:8} slope={:6.1} slip={:6.1} curve={:6.1}",
                        (m.stamp_ns - 1_000_000_000) as f64 * 1e-9, p.x, p.y, p.z, names[c], s, a.data[0], a.data[1]
                    );
                }
            }
            (&"/stereo/left/image_rect", Payload::Image(img)) => {
                frames += 1;
                if frames % 100 == 1 {
                    let out = format!("/tmp/probe_{:04}.png", frames);
                    let enc = if img.encoding == "mono8" {
                        image::ColorType::L8
                    } else {
                        image::ColorType::Rgb8
                    };
                    image::save_buffer(&out, &img.data, img.width, img.height, enc)?;
                }
            }
            _ => {}
        }
    }
    for (k, n) in names.iter().enumerate() {
        println!(
            "{n:8}: slope {:6.1} .. {:6.1} deg over {:.1} s",
            stats[k].0,
            stats[k].1,
            stats[k].2 as f64 / 20.0
        );
    }
    println!("{} frames in {:.2} s", frames, t0.elapsed().as_secs_f64());
    Ok(())
}
