//! Criterion benches of the stereo renderer on the park world (640x480): one view in rgb8 and
//! mono8 at poses along the rover's loop, and one full left + right stereo pair.
//!
//! `cargo bench -p slipmap-sim --bench render`. Skips (prints a message) when the shared
//! textures are absent. CPU time per image: run with `RAYON_NUM_THREADS=1`.

#![allow(missing_docs, clippy::unwrap_used)]

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use criterion::{criterion_group, Criterion};
use nalgebra::Isometry3;
use slipmap_sim::{Encoding, Renderer, SimParams, Simulator, World};

/// Images rendered by all benches (printed at the end: with `--profile-time` and
/// `perf stat -e task-clock`, CPU time per image = task-clock / this count).
static IMAGES: AtomicU64 = AtomicU64::new(0);

/// Left and right optical poses at a few stamps of the park loop.
fn park_poses(world: &Arc<World>) -> Vec<(Isometry3<f64>, Isometry3<f64>)> {
    let mut params = SimParams::from_world(world, 60.0);
    params.sensors.camera.enabled = false;
    let mut sim = Simulator::new(world.clone(), params, 1).unwrap();
    let baseline = sim.params().sensors.camera.baseline_m;
    let left_from_right = Isometry3::translation(baseline, 0.0, 0.0);
    let mut poses = Vec::new();
    let mut next_tick = 0;
    while sim.next_message().is_some() {
        if sim.ticks_done() >= next_tick {
            let left = sim.rover_state().odom_from_base * sim.base_from_left_optical();
            poses.push((left, left * left_from_right));
            next_tick += sim.n_ticks() / 6;
        }
    }
    poses
}

fn bench_render(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/worlds/park.yaml");
    let world = match World::load(&path) {
        Ok(w) => Arc::new(w),
        Err(e) => {
            eprintln!("skipping: park world not loadable ({e})");
            return;
        }
    };
    let poses = park_poses(&world);
    let cam = world.config.sensors.camera.clone();
    let renderer = Renderer::new(&world, &cam);
    let intr = slipmap_sim::render::Intrinsics::from_config(&cam);
    let mut g = c.benchmark_group("park_640x480");
    g.sample_size(20);
    for (name, enc) in [("rgb8", Encoding::Rgb8), ("mono8", Encoding::Mono8)] {
        let mut k = 0usize;
        g.bench_function(format!("view_{name}"), |b| {
            b.iter(|| {
                let (left, _) = &poses[k % poses.len()];
                k += 1;
                IMAGES.fetch_add(1, Ordering::Relaxed);
                renderer.render(&world, &intr, left, enc, k as u64, false)
            })
        });
    }
    let mut k = 0usize;
    g.bench_function("stereo_pair_rgb8", |b| {
        b.iter(|| {
            let (left, right) = &poses[k % poses.len()];
            k += 1;
            IMAGES.fetch_add(2, Ordering::Relaxed);
            let l = renderer.render(&world, &intr, left, Encoding::Rgb8, k as u64, false);
            let r = renderer.render(&world, &intr, right, Encoding::Rgb8, !(k as u64), false);
            (l, r)
        })
    });
    g.finish();
}

criterion_group!(benches, bench_render);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    eprintln!("images rendered: {}", IMAGES.load(Ordering::Relaxed));
}
