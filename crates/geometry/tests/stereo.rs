//! Stereo matcher accuracy: a synthetic textured plane at known depth, and the real Middlebury
//! Motorcycle pair (skipped when ../shared is absent).

use image::{GrayImage, Luma};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slipmap_geometry::stereo::{metrics, pfm};
use slipmap_geometry::{PinholeCamera, SgmMatcher, SgmParams, StereoRig};

/// Smooth random texture (sum of a few octaves of bilinear value noise), sampled at real coordinates.
struct Texture {
    w: usize,
    h: usize,
    v: Vec<f64>,
}

impl Texture {
    fn new(seed: u64) -> Self {
        let (w, h) = (1024, 512);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let base: Vec<f64> = (0..w * h).map(|_| rng.gen_range(0.0..1.0)).collect();
        // 3x3 box blur so that sub-pixel shifts are well defined (band-limited texture).
        let mut v = vec![0.0; w * h];
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let mut s = 0.0;
                for dy in 0..3 {
                    for dx in 0..3 {
                        s += base[(y + dy - 1) * w + x + dx - 1];
                    }
                }
                v[y * w + x] = s / 9.0;
            }
        }
        Self { w, h, v }
    }

    fn sample(&self, x: f64, y: f64) -> f64 {
        let x = x.clamp(1.0, (self.w - 3) as f64);
        let y = y.clamp(1.0, (self.h - 3) as f64);
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let at = |xx: usize, yy: usize| self.v[yy * self.w + xx];
        (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x0 + 1, y0))
            + fy * ((1.0 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1))
    }
}

#[test]
fn synthetic_plane_median_disparity_error_below_quarter_pixel() {
    // Fronto-parallel textured plane at 2.5 m seen by a 320x240 rig: f = 300 px, B = 0.12 m.
    let cam = PinholeCamera::new(300.0, 300.0, 160.0, 120.0, 320, 240).unwrap();
    let rig = StereoRig::new(cam, 0.12, 0.0).unwrap();
    let depth_m = 2.5;
    let true_d = rig.disparity_px(depth_m).unwrap(); // 14.4 px
    let tex = Texture::new(7);
    let scale = 1.7; // texture px per image px
    let left = GrayImage::from_fn(320, 240, |x, y| {
        Luma([(255.0 * tex.sample(x as f64 * scale + 100.0, y as f64 * scale + 50.0)) as u8])
    });
    let right = GrayImage::from_fn(320, 240, |x, y| {
        Luma([
            (255.0 * tex.sample((x as f64 + true_d) * scale + 100.0, y as f64 * scale + 50.0))
                as u8,
        ])
    });
    let mut m = SgmMatcher::new(SgmParams::default().num_disparities(32)).unwrap();
    let disp = m.compute(&left, &right).unwrap();
    let mut errs: Vec<f64> = Vec::new();
    for v in 10..230 {
        for u in 40..310 {
            if let Some(d) = disp.get(u, v) {
                errs.push((f64::from(d) - true_d).abs());
            }
        }
    }
    assert!(
        errs.len() > 270 * 220 * 9 / 10,
        "density too low: {}",
        errs.len()
    );
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    assert!(median < 0.25, "median disparity error {median} px");
    // Reprojected depth agrees too.
    let pts = rig.reproject_map(&disp, 4, 10.0);
    let mut z: Vec<f64> = pts.iter().map(|p| p.z).collect();
    z.sort_by(f64::total_cmp);
    assert!(
        (z[z.len() / 2] - depth_m).abs() < 0.05,
        "median depth {}",
        z[z.len() / 2]
    );
}

#[test]
fn rgb_input_matches_mono_input() {
    let tex = Texture::new(3);
    let mk = |shift: f64| {
        let mut rgb = Vec::new();
        for y in 0..64 {
            for x in 0..128 {
                let g = (255.0 * tex.sample(x as f64 + shift + 10.0, y as f64 + 10.0)) as u8;
                rgb.extend_from_slice(&[g, g, g]);
            }
        }
        rgb
    };
    let (l, r) = (mk(0.0), mk(6.0));
    use slipmap_geometry::{gray_from_bytes, PixelEncoding};
    let lg = gray_from_bytes(&l, 128, 64, 128 * 3, PixelEncoding::Rgb8).unwrap();
    let rg = gray_from_bytes(&r, 128, 64, 128 * 3, PixelEncoding::Rgb8).unwrap();
    let mut m = SgmMatcher::new(SgmParams::default().num_disparities(16).paths(4)).unwrap();
    let d = m.compute(&lg, &rg).unwrap();
    let ok = (30..120)
        .filter(|&u| d.get(u, 32).is_some_and(|v| (v - 6.0).abs() < 0.5))
        .count();
    assert!(ok > 80, "{ok} of 90 pixels at 6 px");
}

#[test]
fn middlebury_motorcycle_bad2_below_measured_threshold() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/stereo/middlebury2014_motorcycle_quarter");
    if !dir.join("disp0GT.pfm").exists() {
        eprintln!("skipping: {} not found", dir.display());
        return;
    }
    let left = image::open(dir.join("motorcycle_left.png"))
        .unwrap()
        .to_luma8();
    let right = image::open(dir.join("motorcycle_right.png"))
        .unwrap()
        .to_luma8();
    let gt = pfm::decode_disparity(&std::fs::read(dir.join("disp0GT.pfm")).unwrap()).unwrap();
    let mut m = SgmMatcher::new(SgmParams::default()).unwrap();
    let disp = m.compute(&left, &right).unwrap();
    let r = metrics::evaluate(&disp, &gt).unwrap();
    eprintln!("motorcycle: {r:?}");
    // Measured with the defaults (4 paths, census 9x7, P1 10, P2 120, 64 disparities):
    // bad-2.0 14.79 %, density 89.31 %, avg err 0.877 px with image::to_luma8 grey (the CLI BT.601
    // grey gives 14.69 %; 8 paths 14.64 %),
    // 2026-12-12, `slipmap bench stereo`. Thresholds leave ~1 point of margin.
    assert!(r.bad_2_pct < 15.7, "bad-2.0 {:.2} %", r.bad_2_pct);
    assert!(r.density_pct > 88.0, "density {:.2} %", r.density_pct);
    assert!(r.avg_err_px < 1.1, "avg err {:.3} px", r.avg_err_px);
}

/// Share (%) of valid matches more than 1 px off, and density (%), on a brick-like pattern: a
/// mortar line every `period` px across and every 8 px down (bricks offset by half a period on
/// alternate rows), each brick its own shade plus pixel noise, shifted `d_px` between the views.
fn brick_wrong_and_density(uniqueness_pct: u32, period: usize, d_px: usize) -> (f64, f64) {
    let (w, h) = (320u32, 240u32);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let shades: Vec<f64> = (0..4096).map(|_| rng.gen_range(0.55..0.75)).collect();
    let value = |x: i64, y: i64, rng: &mut ChaCha8Rng| -> u8 {
        let row = y.div_euclid(8);
        let xs = x + if row % 2 == 0 { 0 } else { period as i64 / 2 };
        let col = xs.div_euclid(period as i64);
        let mortar = xs.rem_euclid(period as i64) < 2 || y.rem_euclid(8) < 2;
        let base = if mortar {
            0.25
        } else {
            shades[((row * 64 + col).rem_euclid(4096)) as usize]
        };
        ((base + rng.gen_range(-0.03..0.03)) * 255.0).clamp(0.0, 255.0) as u8
    };
    let mut left = GrayImage::new(w, h);
    let mut right = GrayImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            left.put_pixel(x, y, Luma([value(i64::from(x), i64::from(y), &mut rng)]));
            // The right view sees the same surface point d px further left.
            let xr = i64::from(x) + d_px as i64;
            right.put_pixel(x, y, Luma([value(xr, i64::from(y), &mut rng)]));
        }
    }
    let p = SgmParams::default()
        .num_disparities(48)
        .uniqueness_pct(uniqueness_pct);
    let disp = SgmMatcher::new(p)
        .expect("valid matcher parameters")
        .compute(&left, &right)
        .expect("same-size images");
    let (mut valid, mut wrong, mut all) = (0usize, 0usize, 0usize);
    for v in 8..h as usize - 8 {
        for u in 60..w as usize - 8 {
            all += 1;
            if let Some(d) = disp.get(u, v).filter(|d| d.is_finite()) {
                valid += 1;
                if (f64::from(d) - d_px as f64).abs() > 1.0 {
                    wrong += 1;
                }
            }
        }
    }
    (
        100.0 * wrong as f64 / valid.max(1) as f64,
        100.0 * valid as f64 / all as f64,
    )
}

/// The ground matcher's 15 % margin (crates/pipeline terrain.rs) against the default 5 % on
/// near-periodic texture, where a wrong match at one brick's offset costs almost as little as
/// the right one. Measured (2026-12-22): wrong 4.05 -> 3.35 %, 8.77 -> 7.13 %, 13.61 -> 10.75 %
/// of the valid matches (ratios 0.83, 0.81, 0.79), density 83.3 -> 77.2, 78.7 -> 70.2,
/// 66.9 -> 51.7 %.
#[test]
fn a_stricter_uniqueness_margin_leaves_fewer_wrong_matches_on_bricks() {
    for (period, d) in [(12, 20), (16, 9), (20, 30)] {
        let loose = brick_wrong_and_density(5, period, d);
        let strict = brick_wrong_and_density(15, period, d);
        eprintln!(
            "bricks every {period} px, d {d} px: uniqueness 5 % wrong {:.2} % of {:.1} % valid; \
             15 % wrong {:.2} % of {:.1} %",
            loose.0, loose.1, strict.0, strict.1
        );
        assert!(
            loose.0 > 2.0 && strict.0 <= 0.88 * loose.0,
            "period {period}: wrong {:.2} % -> {:.2} %",
            loose.0,
            strict.0
        );
        assert!(
            strict.1 >= 45.0 && strict.1 < loose.1,
            "period {period}: density {:.1} % -> {:.1} %",
            loose.1,
            strict.1
        );
    }
}
