//! The combined appearance featurizer the pipeline and `slipmap eval` call for every patch:
//! `rg` (2-D normalised colour) or `texton` (texton histogram reduced by Isomap, DESIGN.md §1).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, VisionError};
use crate::ground::{ground_dim, ground_features, GroundPatch, GROUND_N_SIDE};
use crate::isomap::{Isomap, IsomapParams};
use crate::patch::PatchRef;
use crate::rg::mean_rg;
use crate::texton::{TextonDictionary, TextonParams};

/// Which appearance features to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureKind {
    /// Mean normalised colour (r, g): 2 features, needs colour.
    Rg,
    /// Texton histogram embedded by Isomap (default 2 features); works on grey too.
    Texton,
    /// Range-robust statistics of a ground-rectified patch (3 features: brightness, contrast,
    /// blotchiness); no fit; works on grey and colour cameras ([`crate::ground`]).
    Ground,
    /// [`FeatureKind::Ground`] plus normalised chromaticity (r, g) of the mean colour (5
    /// features); needs colour.
    GroundColour,
}

impl FeatureKind {
    /// The name used in parameters, sample tables and reports (`rg`, `texton`, `ground`, `ground_colour`).
    pub fn name(self) -> &'static str {
        match self {
            FeatureKind::Rg => "rg",
            FeatureKind::Texton => "texton",
            FeatureKind::Ground => "ground",
            FeatureKind::GroundColour => "ground_colour",
        }
    }

    /// True for kinds that need no fit (features of a patch never change).
    pub fn is_fixed(self) -> bool {
        !matches!(self, FeatureKind::Texton)
    }
}

impl std::str::FromStr for FeatureKind {
    type Err = VisionError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "rg" => Ok(FeatureKind::Rg),
            "texton" => Ok(FeatureKind::Texton),
            "ground" => Ok(FeatureKind::Ground),
            "ground_colour" => Ok(FeatureKind::GroundColour),
            other => Err(VisionError::InvalidParam {
                field: "features",
                value: other.to_string(),
                rule: "rg, texton, ground or ground_colour",
            }),
        }
    }
}

/// Featurizer parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeaturizerParams {
    /// Feature kind.
    pub kind: FeatureKind,
    /// Texton dictionary parameters (texton only).
    pub texton: TextonParams,
    /// Isomap parameters (texton only).
    pub isomap: IsomapParams,
    /// Map histograms h to sqrt(h) before Isomap (Hellinger distance; texton only).
    pub hellinger: bool,
    /// Grow the k-NN graph with the training set: k = max(`isomap.n_neighbors`,
    /// round(2 sqrt(N))) for N training patches (texton only), so photo-sized clumps of crops
    /// do not fragment the graph and geodesics follow terrain appearance, not photos.
    pub adaptive_neighbors: bool,
    /// Standardise each embedding axis to zero mean, unit variance over the training set
    /// (texton only; applied identically out of sample).
    pub standardize: bool,
}

impl Default for FeaturizerParams {
    fn default() -> Self {
        FeaturizerParams {
            kind: FeatureKind::Texton,
            texton: TextonParams::default(),
            // at least 15 neighbours (grown to 2 sqrt(N) by `adaptive_neighbors`): patches cropped
            // from one photo form tight clumps of ~10, so a small k leaves the graph in many
            // photo-sized components joined by single bridges, and geodesics then follow photos,
            // not terrain
            isomap: IsomapParams {
                n_neighbors: 15,
                ..IsomapParams::default()
            },
            hellinger: true,
            adaptive_neighbors: true,
            standardize: true,
        }
    }
}

impl FeaturizerParams {
    /// Default parameters for a feature kind.
    pub fn new(kind: FeatureKind) -> Self {
        FeaturizerParams {
            kind,
            ..Default::default()
        }
    }

    /// Checks every sub-parameter.
    pub fn check(&self) -> Result<()> {
        if self.kind == FeatureKind::Texton {
            self.texton.check()?;
            self.isomap.check()?;
        }
        Ok(())
    }

    /// Fits the featurizer on training patches (see [`Featurizer::fit`]).
    pub fn fit(&self, patches: &[PatchRef<'_>]) -> Result<Featurizer> {
        Featurizer::fit(self, patches)
    }
}

/// A fitted featurizer: nothing for `rg`, texton dictionary plus Isomap for `texton`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Featurizer {
    /// Parameters it was fitted with.
    pub params: FeaturizerParams,
    /// Texton dictionary (texton only).
    pub dictionary: Option<TextonDictionary>,
    /// Isomap of the training histograms (texton only).
    pub isomap: Option<Isomap>,
}

impl Featurizer {
    /// Fits on training patches: texton dictionary from their pixels, Isomap on their histograms.
    ///
    /// ```
    /// use slipmap_vision::{FeatureKind, FeaturizerParams, PatchRef};
    /// let imgs: Vec<image::RgbImage> = (0..30u32)
    ///     .map(|k| image::RgbImage::from_fn(24, 24, |x, y| {
    ///         let on = (x / (1 + k % 3) + y) % 2 == 0;
    ///         image::Rgb([if on { 200 } else { 60 }, 80 + (k % 5) as u8 * 20, 70])
    ///     }))
    ///     .collect();
    /// let patches: Vec<PatchRef> = imgs.iter().map(Into::into).collect();
    /// let mut params = FeaturizerParams::new(FeatureKind::Texton);
    /// params.texton.n_textons = 10;
    /// let (f, train) = params.fit(&patches).map(|f| { let t = f.train_features(); (f, t) }).unwrap();
    /// assert_eq!(train.len(), 30);
    /// assert_eq!(f.transform(patches[0]).unwrap().len(), f.dim());
    /// ```
    pub fn fit(params: &FeaturizerParams, patches: &[PatchRef<'_>]) -> Result<Self> {
        params.check()?;
        if patches.is_empty() {
            return Err(VisionError::EmptyTraining {
                what: "no training patches for the featurizer",
            });
        }
        match params.kind {
            FeatureKind::Rg | FeatureKind::Ground | FeatureKind::GroundColour => {
                // validate: every training patch must give features
                let f = Featurizer {
                    params: params.clone(),
                    dictionary: None,
                    isomap: None,
                };
                patches
                    .par_iter()
                    .map(|p| f.transform(*p).map(|_| ()))
                    .collect::<Result<Vec<()>>>()?;
                Ok(f)
            }
            FeatureKind::Texton => {
                let dict = TextonDictionary::fit(&params.texton, patches)?;
                let hists = patches
                    .par_iter()
                    .map(|p| dict.histogram(*p).map(|h| hist_map(params.hellinger, h)))
                    .collect::<Result<Vec<_>>>()?;
                let mut iso_params = params.isomap.clone();
                if params.adaptive_neighbors {
                    let k_n = (2.0 * (hists.len() as f64).sqrt()).round() as usize;
                    // never so many that Isomap has fewer points than neighbours
                    let cap = hists.len().saturating_sub(1).max(1);
                    iso_params.n_neighbors = iso_params.n_neighbors.max(k_n).min(cap);
                }
                let mut iso = iso_params.fit(&hists)?;
                if params.standardize {
                    iso.standardize_output();
                }
                Ok(Featurizer {
                    params: params.clone(),
                    dictionary: Some(dict),
                    isomap: Some(iso),
                })
            }
        }
    }

    /// Number of features per patch.
    pub fn dim(&self) -> usize {
        match (&self.isomap, self.params.kind) {
            (Some(iso), _) => iso.dim_out,
            (None, FeatureKind::Ground) => ground_dim(false),
            (None, FeatureKind::GroundColour) => ground_dim(true),
            (None, _) => 2,
        }
    }

    /// A featurizer of a kind that needs no fit (`rg`, `ground`, `ground_colour`).
    pub fn fixed(kind: FeatureKind) -> Result<Self> {
        if !kind.is_fixed() {
            return Err(VisionError::InvalidParam {
                field: "kind",
                value: kind.name().into(),
                rule: "a kind that needs no fit (rg, ground, ground_colour)",
            });
        }
        Ok(Featurizer {
            params: FeaturizerParams::new(kind),
            dictionary: None,
            isomap: None,
        })
    }

    /// Features of a ground-rectified cell (`ground` kinds; an error for the others, whose
    /// features come from image crops).
    pub fn transform_ground(&self, patch: &GroundPatch) -> Result<Vec<f64>> {
        match self.params.kind {
            FeatureKind::Ground => ground_features(patch, false),
            FeatureKind::GroundColour => ground_features(patch, true),
            k => Err(VisionError::InvalidParam {
                field: "kind",
                value: k.name().into(),
                rule: "ground or ground_colour for rectified cells",
            }),
        }
    }

    /// Features of the training patches as fitted (Isomap's own embedding for texton; empty for
    /// rg, whose features need no fit: call [`Featurizer::transform`]).
    pub fn train_features(&self) -> Vec<Vec<f64>> {
        self.isomap
            .as_ref()
            .map(Isomap::embedding)
            .unwrap_or_default()
    }

    /// Texton histogram (before Isomap) of a patch; an error for `rg` featurizers.
    pub fn histogram(&self, patch: PatchRef<'_>) -> Result<Vec<f64>> {
        match &self.dictionary {
            Some(d) => d.histogram(patch),
            None => Err(VisionError::InvalidParam {
                field: "kind",
                value: "rg".into(),
                rule: "texton for histograms",
            }),
        }
    }

    /// Features of one new patch (out-of-sample for texton: no refit).
    pub fn transform(&self, patch: PatchRef<'_>) -> Result<Vec<f64>> {
        match (&self.dictionary, &self.isomap) {
            (Some(d), Some(iso)) => {
                let h = hist_map(self.params.hellinger, d.histogram(patch)?);
                iso.transform(&h)
            }
            _ => match self.params.kind {
                FeatureKind::Ground | FeatureKind::GroundColour => {
                    self.transform_ground(&GroundPatch::from_crop(patch, GROUND_N_SIDE)?)
                }
                _ => mean_rg(patch).map(|v| v.to_vec()),
            },
        }
    }

    /// Features of many patches in parallel (input order kept).
    pub fn transform_batch(&self, patches: &[PatchRef<'_>]) -> Result<Vec<Vec<f64>>> {
        patches.par_iter().map(|p| self.transform(*p)).collect()
    }
}

fn hist_map(hellinger: bool, h: Vec<f64>) -> Vec<f64> {
    if hellinger {
        h.into_iter().map(f64::sqrt).collect()
    } else {
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    fn assert_send_sync<T: Send + Sync + Clone>() {}

    #[test]
    fn featurizer_is_send_sync_clone() {
        assert_send_sync::<Featurizer>();
    }

    #[test]
    fn rg_featurizer_refuses_grey() {
        let g = GrayImage::from_pixel(8, 8, Luma([100]));
        let e = FeaturizerParams::new(FeatureKind::Rg)
            .fit(&[(&g).into()])
            .unwrap_err();
        assert!(e.to_string().contains("rg needs colour"));
        let c = RgbImage::from_pixel(8, 8, Rgb([100, 50, 50]));
        let f = FeaturizerParams::new(FeatureKind::Rg)
            .fit(&[(&c).into()])
            .unwrap();
        assert_eq!(f.transform((&c).into()).unwrap(), vec![0.5, 0.25]);
        assert!(f.transform((&g).into()).is_err());
        assert!("lbp".parse::<FeatureKind>().is_err());
        assert_eq!(
            "texton".parse::<FeatureKind>().unwrap(),
            FeatureKind::Texton
        );
    }

    #[test]
    fn neighbours_grow_with_sqrt_n_and_output_is_standardised() {
        let imgs: Vec<RgbImage> = (0..400u32)
            .map(|k| {
                RgbImage::from_fn(16, 16, |x, y| {
                    let on = (x / (1 + k % 4) + y * (k % 3)) % 2 == 0;
                    Rgb([if on { 190 } else { 50 }, 70 + (k % 7) as u8 * 15, 60])
                })
            })
            .collect();
        let tp: Vec<PatchRef> = imgs.iter().map(Into::into).collect();
        let mut params = FeaturizerParams::new(FeatureKind::Texton);
        params.texton.n_textons = 8;
        let f = params.fit(&tp).unwrap();
        // 15 configured, 2 sqrt(400) = 40 used, and kept for out-of-sample embedding
        assert_eq!(f.isomap.as_ref().unwrap().params.n_neighbors, 40);
        let emb = f.train_features();
        for c in 0..f.dim() {
            let m = emb.iter().map(|e| e[c]).sum::<f64>() / 400.0;
            let v = emb.iter().map(|e| (e[c] - m).powi(2)).sum::<f64>() / 400.0;
            assert!(
                m.abs() < 1e-9 && (v - 1.0).abs() < 1e-9,
                "axis {c}: {m} {v}"
            );
        }
        params.adaptive_neighbors = false;
        params.standardize = false;
        let g = params.fit(&tp).unwrap();
        assert_eq!(g.isomap.as_ref().unwrap().params.n_neighbors, 15);
        let v0 = g.train_features().iter().map(|e| e[0] * e[0]).sum::<f64>() / 400.0;
        assert!((v0 - 1.0).abs() > 1e-3, "raw MDS axis variance {v0}");
    }

    #[test]
    fn texton_featurizer_separates_two_textures_out_of_sample() {
        // two textures with per-patch jitter; out-of-sample patches land near their own kind
        let make = |kind: u32, k: u32| {
            RgbImage::from_fn(32, 32, |x, y| {
                let v = if kind == 0 {
                    ((x + k) / 2 + y / 2) % 2
                } else {
                    ((x + k) / 6) % 2
                };
                let base = if kind == 0 {
                    [150, 120, 90]
                } else {
                    [90, 100, 120]
                };
                let s = if v == 0 { 40 } else { 0 };
                Rgb([base[0] + s, base[1] + s, base[2] + s])
            })
        };
        let train: Vec<RgbImage> = (0..40).map(|i| make(i % 2, i)).collect();
        let test: Vec<RgbImage> = (0..10).map(|i| make(i % 2, i + 100)).collect();
        let tp: Vec<PatchRef> = train.iter().map(Into::into).collect();
        let mut params = FeaturizerParams::new(FeatureKind::Texton);
        params.texton.n_textons = 12;
        params.isomap.n_neighbors = 5;
        let f = params.fit(&tp).unwrap();
        let emb = f.train_features();
        let mean = |kind: u32| -> Vec<f64> {
            let sel: Vec<&Vec<f64>> = emb
                .iter()
                .enumerate()
                .filter(|(i, _)| *i as u32 % 2 == kind)
                .map(|(_, e)| e)
                .collect();
            (0..2)
                .map(|c| sel.iter().map(|e| e[c]).sum::<f64>() / sel.len() as f64)
                .collect()
        };
        let (m0, m1) = (mean(0), mean(1));
        let d = |a: &[f64], b: &[f64]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        for (i, img) in test.iter().enumerate() {
            let y = f.transform(img.into()).unwrap();
            let (own, other) = if i % 2 == 0 { (&m0, &m1) } else { (&m1, &m0) };
            assert!(d(&y, own) < d(&y, other), "test patch {i} at {y:?}");
        }
    }
}
