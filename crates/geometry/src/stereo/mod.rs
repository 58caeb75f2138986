//! Stereo disparity on rectified pairs: semi-global matching ([`SgmMatcher`]) with a census
//! cost, PFM encoding ([`pfm`]) and Middlebury-style evaluation ([`metrics`]).
//!
//! Disparity `d` (px) relates a left pixel `(u, v)` to the right pixel `(u - d, v)`. Maps store
//! `f32` disparities with `NaN` for invalid pixels (no match, failed checks).

pub mod metrics;
pub mod pfm;
mod sgm;
#[cfg(test)]
mod sgm_reference;

use image::{GrayImage, Luma};
use serde::{Deserialize, Serialize};

use crate::error::{GeometryError, Result};

pub use sgm::{SgmMatcher, SgmParams};

/// Pixel encoding of a raw image buffer (sensor_msgs/Image encodings the matcher accepts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PixelEncoding {
    /// 8-bit grey.
    Mono8,
    /// 8-bit red, green, blue.
    Rgb8,
    /// 8-bit blue, green, red.
    Bgr8,
}

impl PixelEncoding {
    /// Bytes per pixel.
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelEncoding::Mono8 => 1,
            PixelEncoding::Rgb8 | PixelEncoding::Bgr8 => 3,
        }
    }

    /// The sensor_msgs/Image encoding name.
    pub fn name(self) -> &'static str {
        match self {
            PixelEncoding::Mono8 => "mono8",
            PixelEncoding::Rgb8 => "rgb8",
            PixelEncoding::Bgr8 => "bgr8",
        }
    }
}

/// Converts a raw buffer (rows `step` bytes apart) to an 8-bit grey image (BT.601 luma for colour).
pub fn gray_from_bytes(
    data: &[u8],
    width: u32,
    height: u32,
    step: usize,
    encoding: PixelEncoding,
) -> Result<GrayImage> {
    let bpp = encoding.bytes_per_pixel();
    let w = width as usize;
    let h = height as usize;
    let row_bytes = w * bpp;
    let needed = if h == 0 {
        0
    } else {
        step * (h - 1) + row_bytes
    };
    if step < row_bytes || data.len() < needed || w == 0 || h == 0 {
        return Err(GeometryError::BufferSize {
            got: data.len(),
            needed,
            width,
            height,
            step,
            encoding: encoding.name(),
        });
    }
    let mut out = vec![0u8; w * h];
    for (y, out_row) in out.chunks_exact_mut(w).enumerate() {
        let row = &data[y * step..y * step + row_bytes];
        match encoding {
            PixelEncoding::Mono8 => out_row.copy_from_slice(row),
            PixelEncoding::Rgb8 | PixelEncoding::Bgr8 => {
                let (ri, bi) = if encoding == PixelEncoding::Rgb8 {
                    (0, 2)
                } else {
                    (2, 0)
                };
                for (o, px) in out_row.iter_mut().zip(row.chunks_exact(3)) {
                    let l =
                        77 * u32::from(px[ri]) + 150 * u32::from(px[1]) + 29 * u32::from(px[bi]);
                    *o = ((l + 128) >> 8) as u8;
                }
            }
        }
    }
    GrayImage::from_raw(width, height, out).ok_or(GeometryError::BufferSize {
        got: data.len(),
        needed,
        width,
        height,
        step,
        encoding: encoding.name(),
    })
}

/// A dense disparity map (px), row-major, `NaN` where invalid.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl DisparityMap {
    /// A map with every pixel invalid.
    pub fn invalid(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![f32::NAN; width * height],
        }
    }

    /// Wraps row-major disparities (px); non-finite or negative values become invalid.
    pub fn from_vec(width: usize, height: usize, mut data: Vec<f32>) -> Result<Self> {
        if data.len() != width * height {
            return Err(GeometryError::MapSizeMismatch {
                a_w: width,
                a_h: height,
                b_w: data.len(),
                b_h: 1,
            });
        }
        for d in &mut data {
            if !(d.is_finite() && *d >= 0.0) {
                *d = f32::NAN;
            }
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Wraps row-major disparities (px) already holding only `NaN` or finite values >= 0.
    pub(crate) fn from_checked_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        debug_assert_eq!(data.len(), width * height);
        Self {
            width,
            height,
            data,
        }
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Disparity (px) at column `u`, row `v`; `None` when invalid or outside.
    pub fn get(&self, u: usize, v: usize) -> Option<f32> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let d = self.data[v * self.width + u];
        d.is_finite().then_some(d)
    }

    /// Row-major disparities (px), `NaN` where invalid.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Mutable row-major disparities (px).
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Percentage of valid pixels.
    pub fn density_pct(&self) -> f64 {
        if self.data.is_empty() {
            return 0.0;
        }
        100.0 * self.data.iter().filter(|d| d.is_finite()).count() as f64 / self.data.len() as f64
    }

    /// 16-bit image with disparity * 256 (0 = invalid), as KITTI stores disparities.
    pub fn to_png16(&self) -> image::ImageBuffer<Luma<u16>, Vec<u16>> {
        let buf: Vec<u16> = self
            .data
            .iter()
            .map(|d| {
                if d.is_finite() {
                    (d * 256.0).round().clamp(1.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect();
        image::ImageBuffer::from_raw(self.width as u32, self.height as u32, buf)
            .unwrap_or_else(|| image::ImageBuffer::new(self.width as u32, self.height as u32))
    }

    /// 8-bit preview: disparity scaled so `max_disparity_px` is white, invalid black.
    pub fn to_preview(&self, max_disparity_px: f32) -> GrayImage {
        let s = if max_disparity_px > 0.0 {
            255.0 / max_disparity_px
        } else {
            1.0
        };
        let buf: Vec<u8> = self
            .data
            .iter()
            .map(|d| {
                if d.is_finite() {
                    (d * s).round().clamp(1.0, 255.0) as u8
                } else {
                    0
                }
            })
            .collect();
        GrayImage::from_raw(self.width as u32, self.height as u32, buf)
            .unwrap_or_else(|| GrayImage::new(self.width as u32, self.height as u32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_and_bgr_to_gray() {
        let rgb = [255u8, 0, 0, 0, 0, 255];
        let g = gray_from_bytes(&rgb, 2, 1, 6, PixelEncoding::Rgb8).unwrap();
        let b = gray_from_bytes(&rgb, 2, 1, 6, PixelEncoding::Bgr8).unwrap();
        assert_eq!(g.as_raw(), &vec![77, 29]);
        assert_eq!(b.as_raw(), &vec![29, 77]);
        let mono = [1u8, 2, 9, 3, 4, 9];
        assert_eq!(
            gray_from_bytes(&mono, 2, 2, 3, PixelEncoding::Mono8)
                .unwrap()
                .as_raw(),
            &vec![1, 2, 3, 4]
        );
        assert!(gray_from_bytes(&mono, 3, 3, 3, PixelEncoding::Mono8).is_err());
        assert!(gray_from_bytes(&mono, 2, 2, 1, PixelEncoding::Mono8).is_err());
    }

    #[test]
    fn map_invalid_handling() {
        let m = DisparityMap::from_vec(2, 2, vec![1.0, f32::INFINITY, -3.0, 2.5]).unwrap();
        assert_eq!(m.get(0, 0), Some(1.0));
        assert_eq!(m.get(1, 0), None);
        assert_eq!(m.get(0, 1), None);
        assert_eq!(m.get(5, 0), None);
        assert!((m.density_pct() - 50.0).abs() < 1e-12);
        assert_eq!(m.to_png16().as_raw(), &vec![256, 0, 0, 640]);
        assert!(DisparityMap::from_vec(2, 2, vec![1.0]).is_err());
    }
}
