//! Ground-patch appearance: range-robust statistics of a ground-plane-rectified cell.
//!
//! The pipeline rectifies a cell's 0.4 m square into an `n x n` lattice of image boxes that,
//! with the pixel's own blur, smooth the ground alike at every range (slipmap-geometry
//! `rectify`). This module averages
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
    /// Channels per table entry: 1 (luma) or 4 (luma, R, G, B).
    n_ch: usize,
    /// `(w + 1) * (h + 1)` entries, row-major, the channels of an entry side by side (a box's
    /// four corners then read every channel from the same cache lines).
    tables: Vec<u32>,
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

impl Channel {
    /// Position of the channel in a table entry.
    fn index(self) -> usize {
        match self {
            Channel::Luma => 0,
            Channel::Red => 1,
            Channel::Green => 2,
            Channel::Blue => 3,
        }
    }
}

/// A fractional image position (px) resolved to its table cell and bilinear weights.
#[derive(Debug, Clone, Copy)]
struct Corner {
    /// Entry index of the cell's top-left table point.
    entry: usize,
    fx: f64,
    fy: f64,
}

/// Mean luma and, for colour images, mean (R, G, B) of one box (8-bit units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxMeans {
    /// Mean brightness.
    pub luma: f64,
    /// Mean red, green and blue (`None` for grey images).
    pub rgb: Option<[f64; 3]>,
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
        let stride = (w + 1) * n_ch;
        let mut tables = vec![0u32; stride * (h + 1)];
        for y in 0..h {
            let mut row = [0u32; 4];
            let (above, here) = tables.split_at_mut((y + 1) * stride);
            let above = &above[y * stride..];
            match image {
                PatchRef::Gray(g) => {
                    for (x, v) in g.as_raw()[y * w..(y + 1) * w].iter().enumerate() {
                        row[0] += u32::from(*v);
                        here[x + 1] = above[x + 1] + row[0];
                    }
                }
                PatchRef::Rgb(c) => {
                    for (x, p) in c.as_raw()[y * w * 3..(y + 1) * w * 3]
                        .chunks_exact(3)
                        .enumerate()
                    {
                        let (r, g, b) = (u32::from(p[0]), u32::from(p[1]), u32::from(p[2]));
                        row[0] += (299 * r + 587 * g + 114 * b + 500) / 1000;
                        row[1] += r;
                        row[2] += g;
                        row[3] += b;
                        let i = (x + 1) * 4;
                        for k in 0..4 {
                            here[i + k] = above[i + k] + row[k];
                        }
                    }
                }
            }
        }
        Ok(Self {
            width_px: w,
            height_px: h,
            n_ch,
            tables,
        })
    }

    /// True when the tables hold colour channels.
    pub fn has_colour(&self) -> bool {
        self.n_ch == 4
    }

    /// Image width and height (px).
    pub fn size_px(&self) -> (usize, usize) {
        (self.width_px, self.height_px)
    }

    /// The table cell and bilinear weights of `(x, y)` (px, fractional, clamped to the image).
    fn corner(&self, x: f64, y: f64) -> Corner {
        let x = x.clamp(0.0, self.width_px as f64);
        let y = y.clamp(0.0, self.height_px as f64);
        // non-negative after the clamp, so truncation is the floor
        let (x0, y0) = (
            (x as usize).min(self.width_px.saturating_sub(1)),
            (y as usize).min(self.height_px.saturating_sub(1)),
        );
        Corner {
            entry: y0 * (self.width_px + 1) + x0,
            fx: x - x0 as f64,
            fy: y - y0 as f64,
        }
    }

    /// Summed value of channel `ch` over `[0, x] x [0, y]` at a corner: bilinear in the table,
    /// which is the exact integral of the pixel-wise constant image.
    fn integral(&self, c: Corner, ch: usize) -> f64 {
        let n = self.n_ch;
        let s = (self.width_px + 1) * n;
        let i = c.entry * n + ch;
        let at = |k: usize| f64::from(self.tables[k]);
        let top = at(i) * (1.0 - c.fx) + at(i + n) * c.fx;
        let bot = at(i + s) * (1.0 - c.fx) + at(i + s + n) * c.fx;
        top * (1.0 - c.fy) + bot * c.fy
    }

    /// The four corners of the box `[u0, v0, u1, v1]` (clipped to the image) and its area (px^2);
    /// `None` for an empty box.
    fn box_corners(&self, b: [f32; 4]) -> Option<([Corner; 4], f64)> {
        let (w, h) = (self.width_px as f64, self.height_px as f64);
        let (u0, v0) = (f64::from(b[0]).clamp(0.0, w), f64::from(b[1]).clamp(0.0, h));
        let (u1, v1) = (f64::from(b[2]).clamp(0.0, w), f64::from(b[3]).clamp(0.0, h));
        let area = (u1 - u0) * (v1 - v0);
        if area.is_nan() || area <= 1e-9 {
            return None;
        }
        Some((
            [
                self.corner(u1, v1),
                self.corner(u0, v1),
                self.corner(u1, v0),
                self.corner(u0, v0),
            ],
            area,
        ))
    }

    /// Mean of channel `ch` over a box from its corners.
    fn mean_at(&self, c: &[Corner; 4], area: f64, ch: usize) -> f64 {
        let s = self.integral(c[0], ch) - self.integral(c[1], ch) - self.integral(c[2], ch)
            + self.integral(c[3], ch);
        s / area
    }

    /// Mean of a channel (8-bit units) over the box `[u0, v0, u1, v1]` (px, fractional, clipped
    /// to the image); `None` for an empty box or a colour channel of a grey image.
    pub fn box_mean(&self, channel: Channel, b: [f32; 4]) -> Option<f64> {
        let ch = channel.index();
        if ch >= self.n_ch {
            return None;
        }
        let (c, area) = self.box_corners(b)?;
        Some(self.mean_at(&c, area, ch))
    }

    /// Means of every channel (8-bit units) over the box `[u0, v0, u1, v1]` (px, fractional,
    /// clipped to the image), the box's corners resolved once; `None` for an empty box.
    pub fn box_means(&self, b: [f32; 4]) -> Option<BoxMeans> {
        let (c, area) = self.box_corners(b)?;
        Some(BoxMeans {
            luma: self.mean_at(&c, area, 0),
            rgb: self
                .has_colour()
                .then(|| [1, 2, 3].map(|ch| self.mean_at(&c, area, ch))),
        })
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
            let m = b.and_then(|b| image.box_means(b));
            if let Some(c) = m.and_then(|m| m.rgb) {
                for (acc, v) in rgb.iter_mut().zip(c) {
                    *acc += v;
                }
                n += 1;
            }
            grey.push(m.map(|m| (m.luma / 255.0) as f32));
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
        if !s.is_finite() {
            return Err(VisionError::NeedsColour);
        }
        // A black cell has no chromaticity: it is read as neutral, as a grey one is.
        let (cr, cg) = if s > 1e-6 {
            (r / s, g / s)
        } else {
            (1.0 / 3.0, 1.0 / 3.0)
        };
        f.push(cr);
        f.push(cg);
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
    fn box_means_match_single_channels_and_a_pixel_sum() {
        // a colour image with no structure to hide an indexing slip (odd size, every pixel differs)
        let img = RgbImage::from_fn(13, 7, |x, y| {
            let v = x * 31 + y * 17;
            Rgb([
                (v % 251) as u8,
                ((v * 7) % 253) as u8,
                ((v * 13) % 255) as u8,
            ])
        });
        let ii = IntegralImage::new((&img).into()).unwrap();
        for b in [
            [0.0, 0.0, 13.0, 7.0],
            [2.0, 1.0, 5.0, 6.0],
            [1.25, 0.5, 11.75, 3.5],
        ] {
            let m = ii.box_means(b).unwrap();
            let rgb = m.rgb.unwrap();
            assert_eq!(Some(m.luma), ii.box_mean(Channel::Luma, b));
            for (k, ch) in [Channel::Red, Channel::Green, Channel::Blue]
                .into_iter()
                .enumerate()
            {
                assert_eq!(Some(rgb[k]), ii.box_mean(ch, b));
            }
            if b.iter().all(|v| v.fract() == 0.0) {
                // whole-pixel boxes: the plain mean of the pixels, per channel and for luma
                let (mut sum, mut n) = ([0.0f64; 4], 0.0);
                for y in b[1] as u32..b[3] as u32 {
                    for x in b[0] as u32..b[2] as u32 {
                        let p = img.get_pixel(x, y).0.map(f64::from);
                        let luma =
                            ((299.0 * p[0] + 587.0 * p[1] + 114.0 * p[2] + 500.0) / 1000.0).floor();
                        for (s, v) in sum.iter_mut().zip([luma, p[0], p[1], p[2]]) {
                            *s += v;
                        }
                        n += 1.0;
                    }
                }
                let got = [m.luma, rgb[0], rgb[1], rgb[2]];
                for (g, s) in got.iter().zip(sum) {
                    assert!((g - s / n).abs() < 1e-9, "{b:?}: {got:?} vs {sum:?} / {n}");
                }
            }
        }
        let grey = GrayImage::from_fn(5, 3, |x, y| Luma([(x * 40 + y * 9) as u8]));
        let gi = IntegralImage::new((&grey).into()).unwrap();
        let m = gi.box_means([0.0, 0.0, 5.0, 3.0]).unwrap();
        let mean = grey.pixels().map(|p| f64::from(p[0])).sum::<f64>() / 15.0;
        assert!(
            m.rgb.is_none() && (m.luma - mean).abs() < 1e-9,
            "{m:?} vs {mean}"
        );
        assert!(gi.box_means([1.0, 1.0, 1.0, 2.0]).is_none());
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
        // A neutral grey (or black) cell of a colour image is a colour: chromaticity 1/3, 1/3
        // (a bright asphalt patch without sensor noise was dropped as `feature_failed`).
        for level in [90u8, 0] {
            let neutral = RgbImage::from_pixel(8, 8, Rgb([level; 3]));
            let p = GroundPatch::from_crop((&neutral).into(), 8).unwrap();
            let f = ground_features(&p, true).unwrap();
            assert!(
                (f[4] - 1.0 / 3.0).abs() < 1e-12 && (f[5] - 1.0 / 3.0).abs() < 1e-12,
                "{f:?}"
            );
        }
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
