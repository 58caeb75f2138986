//! Normalised colour (paper Sec. III): mean of (r, g) = (R, G) / (R + G + B) over a patch.

use crate::error::{Result, VisionError};
use crate::patch::{PatchRef, BLACK_SUM};

/// Mean normalised (r, g) of a patch, each in 0..1.
///
/// Pixels with R + G + B below [`BLACK_SUM`] (black or nearly, where chromaticity is noise)
/// are skipped. Grey patches (mono, or RGB with R = G = B everywhere) are an error: normalised
/// colour of a grey camera is a constant (1/3, 1/3) and would carry no information.
///
/// ```
/// let img = image::RgbImage::from_pixel(4, 4, image::Rgb([100, 50, 50]));
/// let rg = slipmap_vision::mean_rg((&img).into()).unwrap();
/// assert!((rg[0] - 0.5).abs() < 1e-12 && (rg[1] - 0.25).abs() < 1e-12);
/// ```
pub fn mean_rg(patch: PatchRef<'_>) -> Result<[f64; 2]> {
    patch.check_nonempty()?;
    let img = match patch {
        PatchRef::Gray(_) => return Err(VisionError::NeedsColour),
        PatchRef::Rgb(img) => img,
    };
    if !patch.has_colour() {
        return Err(VisionError::NeedsColour);
    }
    let (mut sr, mut sg, mut n) = (0.0f64, 0.0f64, 0usize);
    for px in img.pixels() {
        let (r, g, b) = (u32::from(px[0]), u32::from(px[1]), u32::from(px[2]));
        let s = r + g + b;
        if s < BLACK_SUM {
            continue;
        }
        sr += f64::from(r) / f64::from(s);
        sg += f64::from(g) / f64::from(s);
        n += 1;
    }
    if n == 0 {
        return Err(VisionError::AllBlack {
            n_pixels: img.pixels().len(),
            min_sum: BLACK_SUM,
        });
    }
    Ok([sr / n as f64, sg / n as f64])
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Rgb, RgbImage};

    #[test]
    fn black_pixels_are_ignored() {
        let mut img = RgbImage::from_pixel(10, 10, Rgb([0, 0, 0]));
        for x in 0..10 {
            img.put_pixel(x, 0, Rgb([30, 60, 10]));
        }
        let rg = mean_rg((&img).into()).unwrap();
        assert!((rg[0] - 0.3).abs() < 1e-12);
        assert!((rg[1] - 0.6).abs() < 1e-12);
    }

    #[test]
    fn all_black_is_an_error() {
        let img = RgbImage::from_pixel(5, 5, Rgb([1, 1, 2]));
        assert!(matches!(
            mean_rg((&img).into()),
            Err(VisionError::AllBlack { n_pixels: 25, .. })
        ));
    }

    #[test]
    fn grey_needs_colour() {
        let g = GrayImage::from_pixel(5, 5, image::Luma([120]));
        let e = mean_rg((&g).into()).unwrap_err();
        assert!(e.to_string().contains("rg needs colour"));
        let replicated = RgbImage::from_pixel(5, 5, Rgb([90, 90, 90]));
        assert!(matches!(
            mean_rg((&replicated).into()),
            Err(VisionError::NeedsColour)
        ));
    }

    #[test]
    fn empty_patch_is_an_error() {
        let img = RgbImage::new(0, 4);
        assert!(matches!(
            mean_rg((&img).into()),
            Err(VisionError::EmptyPatch { .. })
        ));
    }
}
