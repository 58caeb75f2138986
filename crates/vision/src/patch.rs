//! Borrowed image patches (the crate's input) and their conversion to float planes.

use image::{GrayImage, RgbImage};

use crate::error::{Result, VisionError};

/// A borrowed terrain patch: 8-bit RGB or 8-bit grey (mono camera), already cropped.
#[derive(Debug, Clone, Copy)]
pub enum PatchRef<'a> {
    /// 8-bit RGB patch.
    Rgb(&'a RgbImage),
    /// 8-bit grey patch (mono camera).
    Gray(&'a GrayImage),
}

impl<'a> From<&'a RgbImage> for PatchRef<'a> {
    fn from(img: &'a RgbImage) -> Self {
        PatchRef::Rgb(img)
    }
}

impl<'a> From<&'a GrayImage> for PatchRef<'a> {
    fn from(img: &'a GrayImage) -> Self {
        PatchRef::Gray(img)
    }
}

/// An owned patch (RGB or grey), handy for callers that crop images themselves.
#[derive(Debug, Clone)]
pub enum Patch {
    /// 8-bit RGB patch.
    Rgb(RgbImage),
    /// 8-bit grey patch.
    Gray(GrayImage),
}

impl Patch {
    /// Borrowed view of this patch.
    pub fn view(&self) -> PatchRef<'_> {
        match self {
            Patch::Rgb(i) => PatchRef::Rgb(i),
            Patch::Gray(i) => PatchRef::Gray(i),
        }
    }
}

impl PatchRef<'_> {
    /// Patch width and height (px).
    pub fn size_px(&self) -> (u32, u32) {
        match self {
            PatchRef::Rgb(i) => i.dimensions(),
            PatchRef::Gray(i) => i.dimensions(),
        }
    }

    /// True when the patch carries colour (RGB with at least one pixel where R, G, B differ).
    pub fn has_colour(&self) -> bool {
        match self {
            PatchRef::Gray(_) => false,
            PatchRef::Rgb(i) => i.pixels().any(|p| p[0] != p[1] || p[1] != p[2]),
        }
    }

    pub(crate) fn check_nonempty(&self) -> Result<()> {
        let (w, h) = self.size_px();
        if w == 0 || h == 0 {
            return Err(VisionError::EmptyPatch {
                width_px: w,
                height_px: h,
            });
        }
        Ok(())
    }
}

/// A single-channel float image, row-major.
#[derive(Debug, Clone)]
pub struct Plane {
    /// Width (px).
    pub width_px: usize,
    /// Height (px).
    pub height_px: usize,
    /// Row-major values, `width_px * height_px` of them.
    pub data: Vec<f32>,
}

impl Plane {
    /// Plane of the given size filled with `value`.
    pub fn filled(width_px: usize, height_px: usize, value: f32) -> Self {
        Plane {
            width_px,
            height_px,
            data: vec![value; width_px * height_px],
        }
    }

    /// Value at column `x`, row `y`.
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width_px + x]
    }
}

/// Sum R + G + B (8-bit units) below which a pixel counts as black (chromaticity undefined).
pub const BLACK_SUM: u32 = 6;

/// Intensity plane (mean of channels, 0..1) and, for colour patches, chromaticity planes r, g.
pub(crate) struct Planes {
    pub intensity: Plane,
    pub chroma: Option<(Plane, Plane)>,
}

pub(crate) fn to_planes(patch: PatchRef<'_>, want_colour: bool) -> Result<Planes> {
    patch.check_nonempty()?;
    let (w, h) = patch.size_px();
    let (w, h) = (w as usize, h as usize);
    match patch {
        PatchRef::Gray(img) => {
            if want_colour {
                return Err(VisionError::ChannelMismatch);
            }
            let data = img.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect();
            Ok(Planes {
                intensity: Plane {
                    width_px: w,
                    height_px: h,
                    data,
                },
                chroma: None,
            })
        }
        PatchRef::Rgb(img) => {
            let raw = img.as_raw();
            let mut inten = Vec::with_capacity(w * h);
            let mut rp = Vec::with_capacity(if want_colour { w * h } else { 0 });
            let mut gp = Vec::with_capacity(if want_colour { w * h } else { 0 });
            for px in raw.chunks_exact(3) {
                let (r, g, b) = (u32::from(px[0]), u32::from(px[1]), u32::from(px[2]));
                let s = r + g + b;
                inten.push(s as f32 / (3.0 * 255.0));
                if want_colour {
                    if s < BLACK_SUM {
                        rp.push(1.0 / 3.0);
                        gp.push(1.0 / 3.0);
                    } else {
                        rp.push(r as f32 / s as f32);
                        gp.push(g as f32 / s as f32);
                    }
                }
            }
            let mk = |data| Plane {
                width_px: w,
                height_px: h,
                data,
            };
            Ok(Planes {
                intensity: mk(inten),
                chroma: if want_colour {
                    Some((mk(rp), mk(gp)))
                } else {
                    None
                },
            })
        }
    }
}
