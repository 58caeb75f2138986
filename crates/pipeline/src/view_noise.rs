//! Look-ahead view noise (DESIGN.md section 3): how a cell's features seen far ahead differ from
//! the features of its training patch (seen 1-2 m ahead), learnt from the robot's own data.
//!
//! A cell's rectified view at 5 m covers fewer pixels than at 1.5 m, so its texture statistics
//! are noisier (on the tuning worlds the far-minus-near difference at 5-6 m has half the spread
//! of the whole feature cloud), and class Gaussians fit on training patches are too narrow to
//! classify it: a narrow class's far views fall to a broad neighbour. Every traversed cell was
//! seen first at every range band on the way, so each new sample gives, per 1 m band, one pair
//! (earliest view in the band, training patch). Per band the pairs' differences are summed; once
//! a band has [`MIN_PAIRS`], prediction from a view in that band uses the model convolved with the
//! band's noise `N(mean, cov)` ([`slipmap_learn::SlipModel::with_feature_noise`]). No labels are
//! needed: the pairs are the same cell seen twice.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use slipmap_learn::SlipModel;

use crate::error::{PipelineError, Result};
use crate::state::CellInfo;

/// Width of a range band (m): views are grouped by horizontal range from base_link.
pub const BAND_M: f64 = 1.0;
/// Pairs a band needs before its noise is used (the covariance of up to ~10 features).
pub const MIN_PAIRS: u64 = 30;
/// File of the noise sums in the data directory.
pub const FILE_NAME: &str = "view_noise.json";

/// Band index of a view at horizontal range `range_m` (m); `None` for a non-finite or negative range.
pub fn band_of(range_m: f64) -> Option<usize> {
    (range_m.is_finite() && range_m >= 0.0).then(|| (range_m / BAND_M) as usize)
}

/// Sums of (view - training patch) feature differences for one range band.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct BandSums {
    /// Pairs summed.
    n: u64,
    /// Sum of the differences (length dim).
    sum: Vec<f64>,
    /// Sum of their outer products (dim x dim, row-major).
    sum_outer: Vec<f64>,
}

/// Per-band feature noise of look-ahead views relative to training patches.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewNoise {
    /// Feature dimension of the pairs (0 before the first).
    dim: usize,
    /// One entry per band from 0 m, grown as far bands get pairs.
    bands: Vec<BandSums>,
    /// Changes whenever a pair is added or the sums are replaced (for caches; not saved).
    #[serde(skip)]
    generation: u64,
}

impl ViewNoise {
    /// Adds one pair: features of a view at `range_m` and of the same cell's training patch.
    /// Returns false (nothing added) for an unknown band, a dimension mismatch or a non-finite
    /// value. A pair of another dimension than the sums' restarts the sums (a new featurizer).
    pub fn record(&mut self, range_m: f64, view: &[f64], patch: &[f64]) -> bool {
        let Some(b) = band_of(range_m) else {
            return false;
        };
        let d = view.len();
        if d == 0 || patch.len() != d || view.iter().chain(patch).any(|v| !v.is_finite()) {
            return false;
        }
        if d != self.dim {
            self.bands.clear();
            self.dim = d;
        }
        if self.bands.len() <= b {
            self.bands.resize_with(b + 1, BandSums::default);
        }
        let s = &mut self.bands[b];
        if s.sum.len() != d {
            s.sum = vec![0.0; d];
            s.sum_outer = vec![0.0; d * d];
        }
        s.n += 1;
        let diff: Vec<f64> = view.iter().zip(patch).map(|(v, p)| v - p).collect();
        for (i, di) in diff.iter().enumerate() {
            s.sum[i] += di;
            for (o, dj) in s.sum_outer[i * d..(i + 1) * d].iter_mut().zip(&diff) {
                *o += di * dj;
            }
        }
        self.generation += 1;
        true
    }

    /// Adds the pairs of a cell traversed for the first time: each of its band views against
    /// the training patch's features `patch`. Returns the number of pairs added.
    pub(crate) fn record_cell(&mut self, cell: &CellInfo, patch: &[f64]) -> usize {
        if cell.n_samples > 0 {
            return 0;
        }
        cell.band_views
            .iter()
            .filter(|v| self.record(v.range_m, &v.features, patch))
            .count()
    }

    /// Mean and covariance (row-major) of the band's differences, once it has [`MIN_PAIRS`].
    pub fn noise(&self, band: usize) -> Option<(Vec<f64>, Vec<f64>)> {
        let s = self.bands.get(band).filter(|s| s.n >= MIN_PAIRS)?;
        let d = self.dim;
        let n = s.n as f64;
        let mean: Vec<f64> = s.sum.iter().map(|v| v / n).collect();
        let mut cov = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..d {
                cov[i * d + j] = (s.sum_outer[i * d + j] - n * mean[i] * mean[j]) / (n - 1.0);
            }
        }
        Some((mean, cov))
    }

    /// Pairs summed over every band.
    pub fn n_pairs(&self) -> u64 {
        self.bands.iter().map(|b| b.n).sum()
    }

    /// Pairs summed per band (index = band, [`BAND_M`] wide).
    pub fn pairs_per_band(&self) -> Vec<u64> {
        self.bands.iter().map(|b| b.n).collect()
    }

    /// Forgets every pair, here and in `data_dir` (`reset`).
    pub fn forget(&mut self, data_dir: &Path) -> Result<()> {
        self.dim = 0;
        self.bands.clear();
        self.generation += 1;
        crate::persist::remove_if_present(&Self::path(data_dir))
    }

    /// The file of the sums in `data_dir`.
    pub fn path(data_dir: &Path) -> PathBuf {
        data_dir.join(FILE_NAME)
    }

    /// Writes the sums to `data_dir` (atomically).
    pub fn save(&self, data_dir: &Path) -> Result<()> {
        let path = Self::path(data_dir);
        let text = serde_json::to_string(self).map_err(|e| PipelineError::ViewNoise {
            path: path.display().to_string(),
            source: e.into(),
        })?;
        crate::persist::write_atomic(&path, &text)
    }

    /// Reads the sums saved in `data_dir`; `Ok(None)` when there are none.
    pub fn load(data_dir: &Path) -> Result<Option<Self>> {
        let path = Self::path(data_dir);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(PipelineError::File {
                    path: path.display().to_string(),
                    source,
                })
            }
        };
        let v: Self = serde_json::from_str(&text).map_err(|e| PipelineError::ViewNoise {
            path: path.display().to_string(),
            source: e.into(),
        })?;
        let d = v.dim;
        let consistent = v.bands.iter().all(|b| {
            (b.n == 0 || (b.sum.len() == d && b.sum_outer.len() == d * d))
                && b.sum.iter().chain(&b.sum_outer).all(|x| x.is_finite())
        });
        if !consistent {
            return Err(PipelineError::ViewNoise {
                path: path.display().to_string(),
                source: "sums of the wrong length or not finite".into(),
            });
        }
        Ok(Some(v))
    }
}

/// Models convolved with each band's view noise, rebuilt when the model or the sums change.
#[derive(Debug, Default)]
pub(crate) struct BlurredModels {
    /// The model and the sums' generation the cache was built from.
    built_from: Option<(Arc<SlipModel>, u64)>,
    /// One model per band (`None`: the band has too few pairs, or the convolution failed).
    per_band: Vec<Option<SlipModel>>,
}

impl BlurredModels {
    /// Rebuilds the per-band models from `base` and `noise` unless they were built from these.
    pub fn refresh(&mut self, base: &Arc<SlipModel>, noise: &ViewNoise) {
        let fresh = self
            .built_from
            .as_ref()
            .is_some_and(|(m, g)| Arc::ptr_eq(m, base) && *g == noise.generation);
        if fresh {
            return;
        }
        self.per_band = (0..noise.bands.len())
            .map(|b| {
                let (mean, cov) = noise.noise(b)?;
                base.with_feature_noise(&mean, &cov)
                    .map_err(|e| tracing::debug!(band = b, "view noise not applied: {e}"))
                    .ok()
            })
            .collect();
        self.built_from = Some((base.clone(), noise.generation));
    }

    /// The model for a view seen at `range_m`, as of the last [`BlurredModels::refresh`]: the
    /// base convolved with the band's noise, `None` when the band has none (use the base).
    pub fn for_range(&self, range_m: f64) -> Option<&SlipModel> {
        band_of(range_m).and_then(|b| self.per_band.get(b)?.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_sums_give_the_mean_and_covariance_of_the_differences() {
        let mut v = ViewNoise::default();
        assert!(v.noise(5).is_none());
        // differences (1, 0), (3, 2) alternating in band 5 (5.0..6.0 m)
        for i in 0..MIN_PAIRS {
            let d = if i % 2 == 0 { [1.0, 0.0] } else { [3.0, 2.0] };
            assert!(v.record(5.5, &[10.0 + d[0], d[1]], &[10.0, 0.0]));
        }
        let (mean, cov) = v.noise(5).expect("enough pairs");
        assert!((mean[0] - 2.0).abs() < 1e-12 && (mean[1] - 1.0).abs() < 1e-12);
        let var = MIN_PAIRS as f64 / (MIN_PAIRS as f64 - 1.0);
        for c in &cov {
            assert!((c - var).abs() < 1e-9, "{cov:?}");
        }
        assert!(v.noise(4).is_none() && v.noise(6).is_none());
        assert_eq!(v.pairs_per_band()[5], MIN_PAIRS);
        // refused pairs leave the sums alone
        assert!(!v.record(f64::NAN, &[0.0, 0.0], &[0.0, 0.0]));
        assert!(!v.record(2.0, &[0.0, f64::NAN], &[0.0, 0.0]));
        assert!(!v.record(2.0, &[0.0], &[0.0, 0.0]));
        assert_eq!(v.n_pairs(), MIN_PAIRS);
        // another featurizer's dimension restarts the sums
        assert!(v.record(2.0, &[1.0, 2.0, 3.0], &[0.0; 3]));
        assert_eq!(v.n_pairs(), 1);
    }

    #[test]
    fn sums_survive_a_save_and_a_corrupt_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(ViewNoise::load(dir.path()).unwrap(), None);
        let mut v = ViewNoise::default();
        for i in 0..40 {
            let x = i as f64 * 0.1;
            v.record(3.2, &[x, 1.0 - x], &[0.5, 0.5]);
        }
        v.save(dir.path()).unwrap();
        let back = ViewNoise::load(dir.path()).unwrap().unwrap();
        assert_eq!(back.noise(3), v.noise(3));
        assert_eq!(back.n_pairs(), 40);
        std::fs::write(
            ViewNoise::path(dir.path()),
            r#"{"dim":2,"bands":[{"n":3,"sum":[1.0],"sum_outer":[]}]}"#,
        )
        .unwrap();
        assert!(ViewNoise::load(dir.path()).is_err());
        std::fs::write(ViewNoise::path(dir.path()), "{not json").unwrap();
        assert!(ViewNoise::load(dir.path()).is_err());
    }
}
