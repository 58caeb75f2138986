//! Writes a bag like `slipmap sim` does (for timing the simulator without building the CLI).
//!
//! `cargo run --release -p slipmap-sim --example write_bag -- config/worlds/park.yaml 120 1 /tmp/park [WIDTH HEIGHT]`

use std::sync::Arc;
use std::time::Instant;

use slipmap_sim::{SimParams, Simulator, World};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        return Err("usage: write_bag WORLD.yaml SECONDS SEED OUT [WIDTH HEIGHT]".into());
    }
    let t0 = Instant::now();
    let world = Arc::new(World::load(&a[1])?);
    let mut params = SimParams::from_world(&world, a[2].parse()?);
    if let (Some(w), Some(h)) = (a.get(5), a.get(6)) {
        params.sensors.camera.width = w.parse()?;
        params.sensors.camera.height = h.parse()?;
    }
    let mut sim = Simulator::new(world, params, a[3].parse()?)?;
    let s = slipmap_sim::bag::write_bag(
        &mut sim,
        std::path::Path::new(&a[4]),
        Default::default(),
        |_, _| {},
    )?;
    println!(
        "{} messages, {} stereo frames, {:.1} MB in {:.1} s",
        s.messages,
        s.stereo_frames,
        s.mcap_bytes as f64 / 1e6,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
