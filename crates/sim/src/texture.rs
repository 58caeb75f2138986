//! Ground textures: a real photo tiled with mirrored repeat over the `odom` plane, with a box
//! mip pyramid so distant ground does not alias.

use std::path::Path;

use crate::error::{Result, SimError};

/// One mip level: RGB in 0..255 as f32, row-major.
#[derive(Debug, Clone)]
struct Level {
    w: usize,
    h: usize,
    rgb: Vec<[f32; 3]>,
    grey: Vec<f32>,
    /// 1 / (2 w) and 1 / (2 h): the mirrored-repeat periods' inverses.
    inv_period: [f32; 2],
}

impl Level {
    fn new(w: usize, h: usize, rgb: Vec<[f32; 3]>) -> Self {
        Self {
            w,
            h,
            grey: grey_of(&rgb),
            rgb,
            inv_period: [1.0 / (2 * w) as f32, 1.0 / (2 * h) as f32],
        }
    }
}

/// A tiled ground texture.
#[derive(Debug, Clone)]
pub struct Texture {
    levels: Vec<Level>,
    /// Texels per metre of ground at level 0.
    texels_per_m: f32,
    /// Mean colour (0..255) of the photo.
    pub mean_rgb: [f32; 3],
}

impl Texture {
    /// Builds a texture from an RGB8 buffer covering `tile_m` metres along x.
    pub fn from_rgb8(w: usize, h: usize, data: &[u8], tile_m: f64, gain: f64) -> Result<Self> {
        if w < 2 || h < 2 || data.len() != w * h * 3 {
            return Err(SimError::LoadData {
                what: "texture".into(),
                path: Default::default(),
                message: format!(
                    "image {w}x{h} with {} bytes is not a usable RGB8 image",
                    data.len()
                ),
            });
        }
        let g = gain as f32;
        let rgb: Vec<[f32; 3]> = data
            .chunks_exact(3)
            .map(|p| {
                [
                    (p[0] as f32 * g).min(255.0),
                    (p[1] as f32 * g).min(255.0),
                    (p[2] as f32 * g).min(255.0),
                ]
            })
            .collect();
        let mut mean = [0f32; 3];
        for p in &rgb {
            for c in 0..3 {
                mean[c] += p[c];
            }
        }
        for m in &mut mean {
            *m /= rgb.len() as f32;
        }
        let mut levels = vec![Level::new(w, h, rgb)];
        while let Some(last) = levels.last() {
            if last.w < 4 || last.h < 4 {
                break;
            }
            let (nw, nh) = (last.w / 2, last.h / 2);
            let mut out = Vec::with_capacity(nw * nh);
            for y in 0..nh {
                for x in 0..nw {
                    let mut acc = [0f32; 3];
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let p = last.rgb[(2 * y + dy) * last.w + 2 * x + dx];
                        for c in 0..3 {
                            acc[c] += 0.25 * p[c];
                        }
                    }
                    out.push(acc);
                }
            }
            levels.push(Level::new(nw, nh, out));
        }
        Ok(Self {
            levels,
            texels_per_m: (w as f64 / tile_m) as f32,
            mean_rgb: mean,
        })
    }

    /// Loads a photo (PNG/JPEG), crops it, and tiles it over `tile_m` metres.
    pub fn load(
        path: &Path,
        crop_px: Option<[u32; 4]>,
        tile_m: f64,
        gain: f64,
        what: &str,
    ) -> Result<Self> {
        let err = |message: String| SimError::LoadData {
            what: what.to_string(),
            path: path.to_path_buf(),
            message,
        };
        if !path.exists() {
            return Err(err("file not found".into()));
        }
        let img = image::open(path).map_err(|e| err(e.to_string()))?.to_rgb8();
        let img = match crop_px {
            Some([x, y, w, h]) => {
                if w < 2 || h < 2 || x + w > img.width() || y + h > img.height() {
                    return Err(err(format!(
                        "crop [{x}, {y}, {w}, {h}] does not fit the {}x{} image",
                        img.width(),
                        img.height()
                    )));
                }
                image::imageops::crop_imm(&img, x, y, w, h).to_image()
            }
            None => img,
        };
        Self::from_rgb8(
            img.width() as usize,
            img.height() as usize,
            img.as_raw(),
            tile_m,
            gain,
        )
        .map_err(|e| err(e.to_string()))
    }

    /// Mip level and bilinear taps (4 texel indices, fractions) for a ground point.
    #[inline]
    fn taps(&self, x_m: f32, y_m: f32, footprint_m: f32) -> (&Level, [usize; 4], f32, f32) {
        // The finest level whose texel covers the footprint (up to 1.5 texels): the number of
        // halvings of the footprint in texels down to 1.5, from the exponent of its ratio.
        let q = footprint_m * self.texels_per_m * (1.0 / 1.5);
        let lvl = if q > 1.0 {
            let bits = q.to_bits();
            let exp = ((bits >> 23) & 0xff) as usize;
            // ceil(log2(q)): the exponent, plus one unless q is a power of two.
            let k = exp.saturating_sub(127) + usize::from(bits & 0x7f_ffff != 0);
            k.min(self.levels.len() - 1)
        } else {
            0
        };
        let scale = f32::from_bits((127 - lvl as u32) << 23);
        let l = &self.levels[lvl];
        // Level coordinates; level texel k covers level-0 texels [k/scale, (k+1)/scale).
        let u = x_m * self.texels_per_m * scale - 0.5;
        let v = -y_m * self.texels_per_m * scale - 0.5;
        let (iu0, iu1, tu) = mirror_pair(u, l.w, l.inv_period[0]);
        let (iv0, iv1, tv) = mirror_pair(v, l.h, l.inv_period[1]);
        (
            l,
            [
                iv0 * l.w + iu0,
                iv0 * l.w + iu1,
                iv1 * l.w + iu0,
                iv1 * l.w + iu1,
            ],
            tu,
            tv,
        )
    }

    /// Colour (0..255) at a ground point, for a pixel footprint of `footprint_m` metres.
    #[inline]
    pub fn sample(&self, x_m: f32, y_m: f32, footprint_m: f32) -> [f32; 3] {
        let (l, i, tu, tv) = self.taps(x_m, y_m, footprint_m);
        let (a, b, c, d) = (l.rgb[i[0]], l.rgb[i[1]], l.rgb[i[2]], l.rgb[i[3]]);
        let mut out = [0f32; 3];
        for k in 0..3 {
            let ab = a[k] + (b[k] - a[k]) * tu;
            let cd = c[k] + (d[k] - c[k]) * tu;
            out[k] = ab + (cd - ab) * tv;
        }
        out
    }

    /// Grey level (0..255, Rec. 601 luma) at a ground point, for a pixel footprint (m).
    #[inline]
    pub fn sample_grey(&self, x_m: f32, y_m: f32, footprint_m: f32) -> f32 {
        let (l, i, tu, tv) = self.taps(x_m, y_m, footprint_m);
        let (a, b, c, d) = (l.grey[i[0]], l.grey[i[1]], l.grey[i[2]], l.grey[i[3]]);
        let ab = a + (b - a) * tu;
        let cd = c + (d - c) * tu;
        ab + (cd - ab) * tv
    }
}

fn grey_of(rgb: &[[f32; 3]]) -> Vec<f32> {
    rgb.iter()
        .map(|p| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2])
        .collect()
}

/// floor() without a libm call (baseline x86-64 has no SSE4.1 roundss).
#[inline]
fn fast_floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// Mirrored-repeat texel pair (floor(u), floor(u)+1) in 0..n and the fraction, without
/// integer division.
#[inline]
fn mirror_pair(u: f32, n: usize, inv_period: f32) -> (usize, usize, f32) {
    let period = (2 * n) as f32;
    let m = u - fast_floor(u * inv_period) * period; // about [0, 2n); clamped below
    let m = m.max(0.0);
    let f = fast_floor(m);
    let t = m - f;
    let mut i0 = f as usize;
    if i0 >= 2 * n {
        i0 = 2 * n - 1;
    }
    let mut i1 = i0 + 1;
    if i1 >= 2 * n {
        i1 = 0;
    }
    let map = |p: usize| if p < n { p } else { 2 * n - 1 - p };
    (map(i0), map(i1), t)
}

/// Mirrored-repeat index into 0..n.
#[cfg(test)]
fn mirror(i: i64, n: usize) -> usize {
    let n = n as i64;
    let p = i.rem_euclid(2 * n);
    (if p < n { p } else { 2 * n - 1 - p }) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_pair_matches_integer_mirror() {
        for k in -40..40 {
            let u = k as f32 * 0.37 + 0.1;
            let (a, b, t) = mirror_pair(u, 5, 0.1);
            let f = u.floor() as i64;
            assert_eq!((a, b), (mirror(f, 5), mirror(f + 1, 5)), "u={u}");
            assert!((t - (u - u.floor())).abs() < 1e-4);
        }
    }

    #[test]
    fn mirror_repeat_is_continuous() {
        let v: Vec<usize> = (-3..8).map(|i| mirror(i, 3)).collect();
        assert_eq!(v, vec![2, 1, 0, 0, 1, 2, 2, 1, 0, 0, 1]);
    }

    #[test]
    fn far_footprint_averages_to_the_mean_colour() {
        let (w, h) = (64, 64);
        let mut data = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let v = if (x + y) % 2 == 0 { 200 } else { 0 };
                data[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[v, v, v]);
            }
        }
        let t = Texture::from_rgb8(w, h, &data, 1.0, 1.0).unwrap();
        let far = t.sample(0.3, 0.3, 1.0);
        assert!((far[0] - 100.0).abs() < 1.0, "{far:?}");
        let near = t.sample(0.5 / 64.0 + 0.25, -0.5 / 64.0 - 0.25, 0.001);
        assert!(near[0] < 1.0 || near[0] > 199.0, "{near:?}");
    }
}
