//! Ground-patch appearance: range-robust statistics of a ground-plane-rectified cell.
//!
//! The pipeline rectifies a cell's 0.4 m square into an `n x n` lattice of image boxes whose
//! ground footprint is the same at every range (slipmap-geometry `rectify`). This module averages
//! the image over those boxes with an [`IntegralImage`] (exact for fractional boxes) into a
//! [`GroundPatch`] and computes [`ground_features`]: mean brightness, texture contrast at the
//! lattice scale, coarse blotchiness at a quarter of the cell, and (colour cameras) normalised
//! chromaticity of the mean colour. None of them needs a fit, so the features of a sample never
//! change as the log grows, and the same numbers come out at 1.5 m and at 6 m.

use crate::error::{Result, VisionError};
use crate::patch::PatchRef;

/// Lattice samples per side of a rectified cell (0.4 m / 32 = 1.25 cm).
pub const GROUND_N_SIDE: usize = 32;
/// Floor (grey level, 0..1) added to the mean before contrasts are normalised by it.
const CONTRAST_FLOOR: f64 = 0.02;
/// Floor of a normalised contrast before its logarithm.
const LOG_FLOOR: f64 = 1e-3;

/// Summed-area tables of one image: luma and, for colour images, R, G and B (8-bit sums).
#[derive(Debug, Clone)]
pub struct IntegralImage {
    width_px: usize,
    height_px: usize,
    /// Channels: luma, then R, G, B when colour; each `(w + 1) * (h + 1)`, row-major.
    tables: Vec<Vec<u32>>,
}

/// A channel of an [`IntegralImage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Brightness (Rec. 601 luma of colour images; the grey value of mono images).
    Luma,
    /// Red.
    Red,
    /// Green.
    Green,
    /// Blue.
    Blue,
}

impl IntegralImage {
    /// Builds the tables of a whole image (grey: luma only; RGB: luma, R, G, B).
    pub fn new(image: PatchRef<'_>) -> Result<Self> {
        image.check_nonempty()?;
        let (w, h) = image.size_px();
        let (w, h) = (w as usize, h as usize);
        let n_ch = match image {
            PatchRef::Gray(_) => 1,
            PatchRef::Rgb(_) => 4,
        };
        let mut tables = vec![vec![0u32; (w + 1) * (h + 1)]; n_ch];
        let mut row = vec![0u32; n_ch];
        for y in 0..h {
            row.iter_mut().for_each(|r| *r = 0);
            for x in 0..w {
                match image {
                    PatchRef::Gray(g) => row[0] += u32::from(g.get_pixel(x as u32, y as u32)[0]),
                    PatchRef::Rgb(c) => {
                        let p = c.get_pixel(x as u32, y as u32);
                        let (r, g, b) = (u32::from(p[0]), u32::from(p[1]), u32::from(p[2]));
                        row[0] += (299 * r + 587 * g + 114 * b + 500) / 1000;
                        row[1] += r;
                        row[2] += g;
                        row[3] += b;
                    }
                }
                let i = (y + 1) * (w + 1) + x + 1;
                for (t, r) in tables.iter_mut().zip(&row) {
                    t[i] = t[i - (w + 1)] + r;
                }
            }
        }
        Ok(Self {
            width_px: w,
            height_px: h,
            tables,
        })
    }

    /// True when the tables hold colour channels.
    pub fn has_colour(&self) -> bool {
        self.tables.len() == 4
    }

    /// Image width and height (px).
    pub fn size_px(&self) -> (usize, usize) {
        (self.width_px, self.height_px)
    }

    /// Summed value over `[0, x] x [0, y]` (px, fractional): bilinear in the table, which is the
    /// exact integral of the pixel-wise constant image.
    fn integral(&self, t: &[u32], x: f64, y: f64) -> f64 {
        let x = x.clamp(0.0, self.width_px as f64);
        let y = y.clamp(0.0, self.height_px as f64);
        let (x0, y0) = (
            (x.floor() as usize).min(self.width_px.saturating_sub(1)),
            (y.floor() as usize).min(self.height_px.saturating_sub(1)),
        );
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let s = self.width_px + 1;
        let at = |xi: usize, yi: usize| f64::from(t[yi * s + xi]);
        let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
        let bot = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
        top * (1.0 - fy) + bot * fy
    }

    /// Mean of a channel (8-bit units) over the box `[u0, v0, u1, v1]` (px, fractional, clipped
    /// to the image); `None` for an empty box or a colour channel of a grey image.
    pub fn box_mean(&self, channel: Channel, b: [f32; 4]) -> Option<f64> {
        let t = self.tables.get(match channel {
            Channel::Luma => 0,
            Channel::Red => 1,
            Channel::Green => 2,
            Channel::Blue => 3,
        })?;
        let (w, h) = (self.width_px as f64, self.height_px as f64);
        let (u0, v0) = (f64::from(b[0]).clamp(0.0, w), f64::from(b[1]).clamp(0.0, h));
        let (u1, v1) = (f64::from(b[2]).clamp(0.0, w), f64::from(b[3]).clamp(0.0, h));
        let area = (u1 - u0) * (v1 - v0);
        if area.is_nan() || area <= 1e-9 {
            return None;
        }
        let s = self.integral(t, u1, v1) - self.integral(t, u0, v1) - self.integral(t, u1, v0)
            + self.integral(t, u0, v0);
        Some(s / area)
    }
}

/// A rectified cell: brightness (0..1) per lattice sample and the cell's mean colour.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundPatch {
    /// Lattice samples per side.
    pub n_side: usize,
    /// Brightness (0..1) per sample, row-major; `None` where the sample left the image.
    pub grey: Vec<Option<f32>>,
    /// Mean (R, G, B) over the valid samples (0..1), for colour images.
    pub rgb_mean: Option<[f64; 3]>,
}

impl GroundPatch {
    /// Averages `image` over the lattice boxes of a rectified cell (row-major, `n_side^2`).
    pub fn from_boxes(
        image: &IntegralImage,
        n_side: usize,
        boxes: &[Option<[f32; 4]>],
    ) -> Result<Self> {
        if boxes.len() != n_side * n_side || n_side < 2 {
            return Err(VisionError::DimMismatch {
                expected: n_side * n_side,
                got: boxes.len(),
            });
        }
        let mut grey = Vec::with_capacity(boxes.len());
        let mut rgb = [0.0f64; 3];
        let mut n = 0usize;
        for b in boxes {
            let g = b.and_then(|b| image.box_mean(Channel::Luma, b));
            if let (Some(b), true) = (b, g.is_some() && image.has_colour()) {
                for (k, ch) in [Channel::Red, Channel::Green, Channel::Blue]
                    .into_iter()
                    .enumerate()
                {
                    rgb[k] += image.box_mean(ch, *b).unwrap_or(0.0);
                }
                n += 1;
            }
            grey.push(g.map(|v| (v / 255.0) as f32));
        }
        let rgb_mean = (image.has_colour() && n > 0).then(|| rgb.map(|v| v / (255.0 * n as f64)));
        Ok(Self {
            n_side,
            grey,
            rgb_mean,
        })
    }

    /// Treats a whole crop as a fronto-parallel rectified cell: box-averages it to `n_side^2`.
    pub fn from_crop(crop: PatchRef<'_>, n_side: usize) -> Result<Self> {
        let ii = IntegralImage::new(crop)?;
        let (w, h) = ii.size_px();
        let (sw, sh) = (w as f32 / n_side as f32, h as f32 / n_side as f32);
        let boxes: Vec<Option<[f32; 4]>> = (0..n_side * n_side)
            .map(|i| {
                let (r, c) = ((i / n_side) as f32, (i % n_side) as f32);
                Some([c * sw, r * sh, (c + 1.0) * sw, (r + 1.0) * sh])
            })
            .collect();
        Self::from_boxes(&ii, n_side, &boxes)
    }
}

/// Number of ground features: 5 on grey, 6 with colour.
pub fn ground_dim(colour: bool) -> usize {
    if colour {
        6
    } else {
        5
    }
}

/// Mean absolute difference of samples `step` apart along rows (`lateral`) or columns and rows.
fn contrast(patch: &GroundPatch, step: usize, lateral_only: bool) -> f64 {
    let (n, g) = (patch.n_side, &patch.grey);
    let (mut sum, mut k) = (0.0, 0usize);
    for r in 0..n {
        for c in 0..n {
            let Some(a) = g[r * n + c] else { continue };
            let mut pair = |rr: usize, cc: usize| {
                if rr < n && cc < n {
                    if let Some(b) = g[rr * n + cc] {
                        sum += f64::from((a - b).abs());
                        k += 1;
                    }
                }
            };
            pair(r, c + step);
            if !lateral_only {
                pair(r + step, c);
            }
        }
    }
    if k > 0 {
        sum / k as f64
    } else {
        0.0
    }
}

/// Standard deviation of the means of the 4 x 4 quarter-cell blocks.
fn blotchiness(patch: &GroundPatch) -> f64 {
    let (n, g) = (patch.n_side, &patch.grey);
    let q = (n / 4).max(1);
    let nb = n / q;
    let mut blocks = Vec::with_capacity(nb * nb);
    for br in 0..nb {
        for bc in 0..nb {
            let (mut s, mut k) = (0.0, 0usize);
            for r in br * q..(br + 1) * q {
                for c in bc * q..(bc + 1) * q {
                    if let Some(v) = g[r * n + c] {
                        s += f64::from(v);
                        k += 1;
                    }
                }
            }
            if k > 0 {
                blocks.push(s / k as f64);
            }
        }
    }
    let m = blocks.iter().sum::<f64>() / blocks.len().max(1) as f64;
    (blocks.iter().map(|b| (b - m) * (b - m)).sum::<f64>() / blocks.len().max(1) as f64).sqrt()
}

/// Range-robust appearance of a rectified cell (all contrasts divided by the brightness, then
/// logarithms):
/// `[brightness, ln contrast at the lattice step (both axes), ln lateral contrast at two steps,
/// ln blotchiness of the quarter-cell blocks]`, then on grey the skew `(mean - median) / std`
/// of the samples (dark or bright speckle), on colour the normalised chromaticity `[r, g]` of
/// the mean colour instead.
///
/// ```
/// use slipmap_vision::ground::{ground_features, GroundPatch};
/// let img = image::GrayImage::from_fn(32, 32, |x, y| image::Luma([if (x / 4 + y / 4) % 2 == 0 { 200 } else { 50 }]));
/// let p = GroundPatch::from_crop((&img).into(), 8).unwrap();
/// let f = ground_features(&p, false).unwrap();
/// assert!((f[0] - 125.0 / 255.0).abs() < 1e-6 && f.len() == 5);
/// ```
pub fn ground_features(patch: &GroundPatch, colour: bool) -> Result<Vec<f64>> {
    let n = patch.n_side;
    let mut valid: Vec<f64> = patch.grey.iter().flatten().map(|v| f64::from(*v)).collect();
    if valid.len() < n.max(4) {
        return Err(VisionError::EmptyPatch {
            width_px: n as u32,
            height_px: n as u32,
        });
    }
    let mean = valid.iter().sum::<f64>() / valid.len() as f64;
    let norm = mean + CONTRAST_FLOOR;
    let ln = |v: f64| (v / norm + LOG_FLOOR).ln();
    let mut f = vec![
        mean,
        ln(contrast(patch, 1, false)),
        ln(contrast(patch, 2, true)),
        ln(blotchiness(patch)),
    ];
    if colour {
        let [r, g, b] = patch.rgb_mean.ok_or(VisionError::NeedsColour)?;
        let s = r + g + b;
        if s.is_nan() || s <= 1e-6 || (r - g).abs() + (g - b).abs() < 1e-9 {
            return Err(VisionError::NeedsColour);
        }
        f.push(r / s);
        f.push(g / s);
    } else {
        valid.sort_by(f64::total_cmp);
        let median = valid[valid.len() / 2];
        let sd = (valid.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / valid.len() as f64)
            .sqrt();
        f.push(if sd > 1e-6 { (mean - median) / sd } else { 0.0 });
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    #[test]
    fn box_mean_is_exact_for_fractional_boxes() {
        let img = GrayImage::from_fn(4, 4, |x, _| Luma([if x < 2 { 0 } else { 100 }]));
        let ii = IntegralImage::new((&img).into()).unwrap();
        // half a pixel of 0 and half of 100
        let m = ii.box_mean(Channel::Luma, [1.5, 0.0, 2.5, 4.0]).unwrap();
        assert!((m - 50.0).abs() < 1e-9, "{m}");
        let m = ii.box_mean(Channel::Luma, [2.0, 1.25, 3.75, 2.5]).unwrap();
        assert!((m - 100.0).abs() < 1e-9, "{m}");
        assert!(ii.box_mean(Channel::Red, [0.0, 0.0, 1.0, 1.0]).is_none());
        assert!(ii.box_mean(Channel::Luma, [1.0, 1.0, 1.0, 2.0]).is_none());
    }

    #[test]
    fn colour_tables_and_features() {
        let img = RgbImage::from_fn(16, 16, |x, y| {
            if (x + y) % 2 == 0 {
                Rgb([200, 100, 50])
            } else {
                Rgb([100, 50, 25])
            }
        });
        let p = GroundPatch::from_crop((&img).into(), 16).unwrap();
        let f = ground_features(&p, true).unwrap();
        assert_eq!(f.len(), ground_dim(true));
        assert!((f[4] - 200.0 / 350.0).abs() < 1e-3 && (f[5] - 100.0 / 350.0).abs() < 1e-3);
        // a checkerboard at the lattice scale has high contrast and no blotchiness
        assert!(f[1] > f[3] + 3.0, "{f:?}");
        let grey = GrayImage::from_pixel(8, 8, Luma([90]));
        let g = GroundPatch::from_crop((&grey).into(), 8).unwrap();
        assert!(matches!(
            ground_features(&g, true),
            Err(VisionError::NeedsColour)
        ));
        let f = ground_features(&g, false).unwrap();
        assert!((f[1] - LOG_FLOOR.ln()).abs() < 1e-9);
    }

    #[test]
    fn too_few_valid_samples_is_an_error_and_bad_lengths_are_refused() {
        let grey = GrayImage::from_pixel(8, 8, Luma([90]));
        let ii = IntegralImage::new((&grey).into()).unwrap();
        let boxes = vec![None; 64];
        let p = GroundPatch::from_boxes(&ii, 8, &boxes).unwrap();
        assert!(ground_features(&p, false).is_err());
        assert!(GroundPatch::from_boxes(&ii, 8, &boxes[..10]).is_err());
    }
}
