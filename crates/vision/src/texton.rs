//! Texton dictionary and texton-histogram patch descriptor (Varma and Zisserman, paper ref. \[24\]).
//!
//! Per pixel (on a grid every `stride_px` px): the [`FilterBank`] responses of the Weber-normalised
//! intensity (I / mean(I) - 1, so a global illumination change cancels), contrast-normalised as in
//! Varma-Zisserman, plus, for colour patches, the smoothed chromaticity (r, g). Every dimension is
//! standardised with the mean and spread of the training pixels (colour dimensions then weighted
//! by `colour_weight`); k-means on pixels sampled from the training patches gives the textons;
//! a patch descriptor is the normalised histogram of nearest textons over its grid pixels.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, VisionError};
use crate::filters::{contrast_normalise, smooth_on_grid, FilterBank};
use crate::kmeans::{kmeans, CentreBlocks};
use crate::patch::{to_planes, PatchRef};

/// Parameters of the texton dictionary (defaults: 90 textons, MR8-like bank at 1, 2, 4 px).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TextonParams {
    /// Number of textons (k-means centres).
    pub n_textons: usize,
    /// Filter bank.
    pub bank: FilterBank,
    /// Grid step (px) at which pixels are described.
    pub stride_px: usize,
    /// Pixels sampled from each training patch for k-means.
    pub samples_per_patch: usize,
    /// Cap on the total number of k-means samples.
    pub max_samples: usize,
    /// Lloyd iterations of k-means.
    pub kmeans_iters: usize,
    /// Weight of the two chromaticity dimensions relative to one standardised filter dimension.
    pub colour_weight: f64,
    /// Use colour channels when every training patch has colour.
    pub use_colour: bool,
    /// Seed of pixel sampling and k-means.
    pub seed: u64,
}

impl Default for TextonParams {
    fn default() -> Self {
        TextonParams {
            n_textons: 90,
            bank: FilterBank::default(),
            stride_px: 2,
            samples_per_patch: 200,
            max_samples: 40_000,
            kmeans_iters: 30,
            colour_weight: 2.0,
            use_colour: true,
            seed: 7,
        }
    }
}

impl TextonParams {
    /// Checks every field, naming the first bad one.
    pub fn check(&self) -> Result<()> {
        self.bank.check()?;
        let bad = |field, value: String, rule| VisionError::InvalidParam { field, value, rule };
        if self.n_textons < 2 || self.n_textons > 4096 {
            return Err(bad("n_textons", self.n_textons.to_string(), "in 2..=4096"));
        }
        if self.stride_px == 0 || self.stride_px > 16 {
            return Err(bad("stride_px", self.stride_px.to_string(), "in 1..=16"));
        }
        if self.samples_per_patch == 0 {
            return Err(bad("samples_per_patch", "0".into(), ">= 1"));
        }
        if self.max_samples < self.n_textons {
            return Err(bad(
                "max_samples",
                self.max_samples.to_string(),
                ">= n_textons",
            ));
        }
        if !(self.colour_weight.is_finite() && self.colour_weight >= 0.0) {
            return Err(bad(
                "colour_weight",
                self.colour_weight.to_string(),
                "finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// A learnt texton dictionary; serialisable so prediction uses the training textons.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TextonDictionary {
    /// Parameters it was learnt with.
    pub params: TextonParams,
    /// Whether the per-pixel vector holds the two chromaticity dimensions.
    pub colour: bool,
    /// Per-pixel vector length.
    pub dim: usize,
    /// Per-dimension mean of the training pixels (before standardisation).
    pub mean: Vec<f32>,
    /// Per-dimension multiplier (weight / standard deviation).
    pub scale: Vec<f32>,
    /// Textons, row-major `n_textons x dim`, in standardised units.
    pub centres: Vec<f32>,
}

/// Raw per-pixel vectors of one patch on the stride grid (row-major, `n x dim`).
fn pixel_vectors(params: &TextonParams, patch: PatchRef<'_>, colour: bool) -> Result<Vec<f32>> {
    let planes = to_planes(patch, colour)?;
    let mut inten = planes.intensity;
    let mean = inten.data.iter().map(|&v| f64::from(v)).sum::<f64>() / inten.data.len() as f64;
    let inv = if mean > 1e-6 {
        (1.0 / mean) as f32
    } else {
        0.0
    };
    inten.data.iter_mut().for_each(|v| *v = *v * inv - 1.0);
    let r = params.bank.responses(&inten, params.stride_px)?;
    let nf = r.n_features;
    let dim = nf + if colour { 2 } else { 0 };
    let n = r.nx * r.ny;
    let chroma = planes.chroma.map(|(rp, gp)| {
        let s = params.bank.scales_px[0];
        (
            smooth_on_grid(&rp, s, params.stride_px),
            smooth_on_grid(&gp, s, params.stride_px),
        )
    });
    let mut out = vec![0.0f32; n * dim];
    for i in 0..n {
        let o = &mut out[i * dim..(i + 1) * dim];
        o[..nf].copy_from_slice(&r.data[i * nf..(i + 1) * nf]);
        contrast_normalise(&mut o[..nf]);
        if let Some((rr, gg)) = &chroma {
            o[nf] = rr[i];
            o[nf + 1] = gg[i];
        }
    }
    Ok(out)
}

impl TextonDictionary {
    /// Learns the dictionary from training patches (all colour: colour textons; otherwise
    /// intensity only).
    ///
    /// ```
    /// use slipmap_vision::{TextonDictionary, TextonParams};
    /// let imgs: Vec<image::RgbImage> = (0..4u8)
    ///     .map(|k| image::RgbImage::from_fn(32, 32, |x, y| image::Rgb([((x * 7 + y * k as u32) % 200) as u8 + 20, 60 + k * 30, 90])))
    ///     .collect();
    /// let patches: Vec<_> = imgs.iter().map(Into::into).collect();
    /// let params = TextonParams { n_textons: 8, ..TextonParams::default() };
    /// let dict = TextonDictionary::fit(&params, &patches).unwrap();
    /// let h = dict.histogram(patches[0]).unwrap();
    /// assert_eq!(h.len(), 8);
    /// assert!((h.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    /// ```
    pub fn fit(params: &TextonParams, patches: &[PatchRef<'_>]) -> Result<Self> {
        params.check()?;
        if patches.is_empty() {
            return Err(VisionError::EmptyTraining {
                what: "no training patches for the texton dictionary",
            });
        }
        let colour = params.use_colour && patches.iter().all(|p| p.has_colour());
        let per_patch = params
            .samples_per_patch
            .min(params.max_samples.div_ceil(patches.len()).max(1));
        let samples: Vec<Result<Vec<f32>>> = patches
            .par_iter()
            .enumerate()
            .map(|(pi, p)| {
                let v = pixel_vectors(params, *p, colour)?;
                let dim = params.bank.n_responses() + if colour { 2 } else { 0 };
                let n = v.len() / dim;
                let mut idx: Vec<usize> = (0..n).collect();
                let mut rng = ChaCha8Rng::seed_from_u64(
                    params.seed ^ (pi as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                idx.shuffle(&mut rng);
                idx.truncate(per_patch);
                idx.sort_unstable();
                Ok(idx
                    .iter()
                    .flat_map(|&i| v[i * dim..(i + 1) * dim].iter().copied())
                    .collect())
            })
            .collect();
        let dim = params.bank.n_responses() + if colour { 2 } else { 0 };
        let mut data = Vec::new();
        for s in samples {
            data.extend(s?);
        }
        let n = data.len() / dim;
        if n < params.n_textons {
            return Err(VisionError::EmptyTraining {
                what: "fewer sampled pixels than textons (give more or larger patches)",
            });
        }
        let nf = params.bank.n_responses();
        let mut mean = vec![0.0f32; dim];
        let mut scale = vec![1.0f32; dim];
        for t in 0..dim {
            let m = (0..n).map(|i| f64::from(data[i * dim + t])).sum::<f64>() / n as f64;
            let var = (0..n)
                .map(|i| (f64::from(data[i * dim + t]) - m).powi(2))
                .sum::<f64>()
                / n as f64;
            let w = if t >= nf { params.colour_weight } else { 1.0 };
            mean[t] = m as f32;
            scale[t] = (w / var.sqrt().max(1e-6)) as f32;
        }
        for row in data.chunks_exact_mut(dim) {
            for ((x, m), sc) in row.iter_mut().zip(&mean).zip(&scale) {
                *x = (*x - m) * sc;
            }
        }
        let centres = kmeans(
            &data,
            dim,
            params.n_textons,
            params.kmeans_iters,
            params.seed,
        );
        Ok(TextonDictionary {
            params: params.clone(),
            colour,
            dim,
            mean,
            scale,
            centres,
        })
    }

    /// Number of textons (descriptor length).
    pub fn n_textons(&self) -> usize {
        self.centres.len() / self.dim.max(1)
    }

    /// Normalised texton histogram of a patch (sums to 1).
    pub fn histogram(&self, patch: PatchRef<'_>) -> Result<Vec<f64>> {
        let mut v = pixel_vectors(&self.params, patch, self.colour)?;
        let dim = self.dim;
        let mut counts = vec![0u32; self.n_textons()];
        let blocks = CentreBlocks::new(&self.centres, dim);
        for row in v.chunks_exact_mut(dim) {
            for ((x, m), sc) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *x = (*x - m) * sc;
            }
            counts[blocks.nearest(row).0] += 1;
        }
        let total = f64::from(counts.iter().sum::<u32>().max(1));
        Ok(counts.iter().map(|&c| f64::from(c) / total).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    fn checker(period: u32, a: [u8; 3], b: [u8; 3]) -> RgbImage {
        RgbImage::from_fn(48, 48, |x, y| {
            if ((x / period) + (y / period)).is_multiple_of(2) {
                Rgb(a)
            } else {
                Rgb(b)
            }
        })
    }

    #[test]
    fn histograms_separate_textures_and_are_deterministic() {
        let fine = checker(2, [200, 200, 190], [40, 40, 40]);
        let coarse = checker(8, [200, 200, 190], [40, 40, 40]);
        let brown = RgbImage::from_fn(48, 48, |x, _| Rgb([140 + (x % 3) as u8, 90, 40]));
        let imgs = [fine, coarse, brown];
        let patches: Vec<PatchRef> = imgs.iter().map(Into::into).collect();
        let params = TextonParams {
            n_textons: 12,
            ..TextonParams::default()
        };
        let d1 = TextonDictionary::fit(&params, &patches).unwrap();
        let d2 = TextonDictionary::fit(&params, &patches).unwrap();
        assert_eq!(d1, d2);
        assert!(d1.colour);
        let h: Vec<Vec<f64>> = patches.iter().map(|p| d1.histogram(*p).unwrap()).collect();
        let l1 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>();
        // distinct textures share little histogram mass
        assert!(l1(&h[0], &h[1]) > 1.0, "{}", l1(&h[0], &h[1]));
        assert!(l1(&h[0], &h[2]) > 1.5, "{}", l1(&h[0], &h[2]));
        // the same texture, shifted, keeps its histogram
        let shifted = RgbImage::from_fn(48, 48, |x, y| *imgs[1].get_pixel((x + 3) % 48, y));
        let hs = d1.histogram((&shifted).into()).unwrap();
        assert!(l1(&hs, &h[1]) < 0.6, "{}", l1(&hs, &h[1]));
        // serde round trip keeps the textons
        let js = serde_json_roundtrip(&d1);
        assert_eq!(js.histogram(patches[0]).unwrap(), h[0]);
    }

    fn serde_json_roundtrip(d: &TextonDictionary) -> TextonDictionary {
        let s = serde_json::to_string(d).unwrap();
        serde_json::from_str(&s).unwrap()
    }

    #[test]
    fn grey_patches_use_intensity_only() {
        let a = GrayImage::from_fn(40, 40, |x, _| Luma([if x % 4 < 2 { 30 } else { 200 }]));
        let b = GrayImage::from_pixel(40, 40, Luma([120]));
        let patches = [PatchRef::Gray(&a), PatchRef::Gray(&b)];
        let d = TextonDictionary::fit(
            &TextonParams {
                n_textons: 4,
                ..TextonParams::default()
            },
            &patches,
        )
        .unwrap();
        assert!(!d.colour);
        assert_eq!(d.dim, d.params.bank.n_responses());
        // a colour patch is described by its intensity
        let c = RgbImage::from_pixel(40, 40, Rgb([120, 120, 120]));
        let hc = d.histogram((&c).into()).unwrap();
        let hb = d.histogram(patches[1]).unwrap();
        assert_eq!(hc, hb);
        // a colour dictionary refuses grey patches
        let col = checker(2, [200, 100, 50], [20, 60, 90]);
        let dc = TextonDictionary::fit(
            &TextonParams {
                n_textons: 4,
                ..TextonParams::default()
            },
            &[(&col).into()],
        )
        .unwrap();
        assert!(matches!(
            dc.histogram(patches[0]),
            Err(VisionError::ChannelMismatch)
        ));
    }

    #[test]
    fn invalid_params_are_rejected() {
        let p = TextonParams {
            n_textons: 1,
            ..TextonParams::default()
        };
        assert!(matches!(
            p.check(),
            Err(VisionError::InvalidParam {
                field: "n_textons",
                ..
            })
        ));
        let p = TextonParams {
            stride_px: 0,
            ..TextonParams::default()
        };
        assert!(matches!(
            p.check(),
            Err(VisionError::InvalidParam {
                field: "stride_px",
                ..
            })
        ));
        let p = TextonParams {
            colour_weight: f64::NAN,
            ..TextonParams::default()
        };
        assert!(p.check().is_err());
        assert!(matches!(
            TextonDictionary::fit(&TextonParams::default(), &[]),
            Err(VisionError::EmptyTraining { .. })
        ));
    }
}
