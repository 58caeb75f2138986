//! Runs the matcher on the shared Middlebury Motorcycle pair and prints metrics and time.
//! `cargo run --release -p slipmap-geometry --example motorcycle [-- paths p1 p2 repeat]`

use slipmap_geometry::stereo::{metrics, pfm};
use slipmap_geometry::{SgmMatcher, SgmParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/stereo/middlebury2014_motorcycle_quarter");
    let left = image::open(dir.join("motorcycle_left.png"))?.to_luma8();
    let right = image::open(dir.join("motorcycle_right.png"))?.to_luma8();
    let gt = pfm::decode_disparity(&std::fs::read(dir.join("disp0GT.pfm"))?)?;
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, d: usize| a.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let def = SgmParams::default();
    let params = SgmParams {
        paths: get(0, def.paths),
        p1: get(1, def.p1 as usize) as u16,
        p2: get(2, def.p2 as usize) as u16,
        ..def
    };
    let mut m = SgmMatcher::new(params)?;
    let mut times = Vec::new();
    let mut disp = None;
    for _ in 0..get(3, 3) {
        let t0 = std::time::Instant::now();
        disp = Some(m.compute(&left, &right)?);
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let disp = disp.ok_or("no run")?;
    let r = metrics::evaluate(&disp, &gt)?;
    println!(
        "{params:?}\nmedian {:.4} s  bad1 {:.2} bad2 {:.2} bad4 {:.2} avg {:.3} density {:.2}",
        times[times.len() / 2],
        r.bad_1_pct,
        r.bad_2_pct,
        r.bad_4_pct,
        r.avg_err_px,
        r.density_pct
    );
    Ok(())
}
