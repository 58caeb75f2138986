//! Training samples (paper Sec. II): appearance features `x` (d values), slope `y` (degrees,
//! uphill positive), measured slip `z` (percent), and optionally the true terrain label.
//! Stored as columns (struct of arrays) for the EM's cache-friendly passes.

use crate::error::{LearnError, Result};

/// One sample: what the robot saw of a cell, its slope and the slip it measured there.
#[derive(Clone, Debug, PartialEq)]
pub struct SlipSample {
    /// Appearance features of the cell's patch (d values).
    pub features: Vec<f64>,
    /// Longitudinal slope of the cell (degrees, uphill positive).
    pub slope_deg: f64,
    /// Measured slip on the cell (%).
    pub slip_pct: f64,
    /// True terrain class index, when known (supervised scenario and scoring only).
    pub label: Option<usize>,
}

/// A set of samples stored column-wise; features row-major `n x n_features`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SlipDataset {
    n_features: usize,
    features: Vec<f64>,
    slope_deg: Vec<f64>,
    slip_pct: Vec<f64>,
    labels: Option<Vec<usize>>,
}

fn check_finite(what: &'static str, v: &[f64], per: usize) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(LearnError::NonFinite {
            what,
            index: i / per.max(1),
        }),
        None => Ok(()),
    }
}

impl SlipDataset {
    /// Builds a data set from columns: `features` row-major (`n * n_features` values), slopes (deg), slips (%).
    pub fn new(
        n_features: usize,
        features: Vec<f64>,
        slope_deg: Vec<f64>,
        slip_pct: Vec<f64>,
    ) -> Result<Self> {
        if n_features == 0 {
            return Err(LearnError::Shape {
                what: "n_features must be at least 1".into(),
            });
        }
        let n = slope_deg.len();
        if slip_pct.len() != n || features.len() != n * n_features {
            return Err(LearnError::Shape {
                what: format!(
                    "{} slopes, {} slips, {} feature values for {} features per sample",
                    n,
                    slip_pct.len(),
                    features.len(),
                    n_features
                ),
            });
        }
        check_finite("features", &features, n_features)?;
        check_finite("slope_deg", &slope_deg, 1)?;
        check_finite("slip_pct", &slip_pct, 1)?;
        Ok(SlipDataset {
            n_features,
            features,
            slope_deg,
            slip_pct,
            labels: None,
        })
    }

    /// An empty data set for samples with `n_features` features (fill it with [`SlipDataset::push`]).
    pub fn empty(n_features: usize) -> Self {
        SlipDataset {
            n_features,
            ..Default::default()
        }
    }

    /// Attaches true class labels (one per sample).
    pub fn with_labels(mut self, labels: Vec<usize>) -> Result<Self> {
        if labels.len() != self.len() {
            return Err(LearnError::Shape {
                what: format!("{} labels for {} samples", labels.len(), self.len()),
            });
        }
        self.labels = Some(labels);
        Ok(self)
    }

    /// Builds a data set from samples; labels are kept only if every sample has one.
    pub fn from_samples(samples: &[SlipSample]) -> Result<Self> {
        let d = samples
            .first()
            .map(|s| s.features.len())
            .ok_or(LearnError::EmptyDataset)?;
        let mut ds = SlipDataset::empty(d);
        for s in samples {
            ds.push(s)?;
        }
        Ok(ds)
    }

    /// Appends one sample (validated: feature length, finite values). Labels are kept only while every sample has one.
    pub fn push(&mut self, sample: &SlipSample) -> Result<()> {
        if self.n_features == 0 {
            self.n_features = sample.features.len();
        }
        if sample.features.len() != self.n_features || self.n_features == 0 {
            return Err(LearnError::FeatureDim {
                expected: self.n_features,
                got: sample.features.len(),
            });
        }
        let index = self.len();
        check_finite("features", &sample.features, self.n_features).map_err(|_| {
            LearnError::NonFinite {
                what: "features",
                index,
            }
        })?;
        if !sample.slope_deg.is_finite() {
            return Err(LearnError::NonFinite {
                what: "slope_deg",
                index,
            });
        }
        if !sample.slip_pct.is_finite() {
            return Err(LearnError::NonFinite {
                what: "slip_pct",
                index,
            });
        }
        match (&mut self.labels, sample.label) {
            (Some(l), Some(v)) => l.push(v),
            (None, Some(v)) if index == 0 => self.labels = Some(vec![v]),
            (Some(_), None) => self.labels = None,
            _ => {}
        }
        self.features.extend_from_slice(&sample.features);
        self.slope_deg.push(sample.slope_deg);
        self.slip_pct.push(sample.slip_pct);
        Ok(())
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.slope_deg.len()
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.slope_deg.is_empty()
    }
    /// Number of appearance features per sample.
    pub fn n_features(&self) -> usize {
        self.n_features
    }
    /// All features, row-major `len() x n_features()`.
    pub fn features(&self) -> &[f64] {
        &self.features
    }
    /// Features of sample `i`.
    pub fn features_of(&self, i: usize) -> &[f64] {
        &self.features[i * self.n_features..(i + 1) * self.n_features]
    }
    /// Slopes (degrees, uphill positive).
    pub fn slope_deg(&self) -> &[f64] {
        &self.slope_deg
    }
    /// Measured slips (%).
    pub fn slip_pct(&self) -> &[f64] {
        &self.slip_pct
    }
    /// True class labels, when every sample has one.
    pub fn labels(&self) -> Option<&[usize]> {
        self.labels.as_deref()
    }

    /// Samples `idx` (each below [`SlipDataset::len`]), in that order, labels kept.
    pub fn subset(&self, idx: &[usize]) -> SlipDataset {
        let d = self.n_features;
        let mut features = Vec::with_capacity(idx.len() * d);
        for &i in idx {
            features.extend_from_slice(self.features_of(i));
        }
        SlipDataset {
            n_features: d,
            features,
            slope_deg: idx.iter().map(|&i| self.slope_deg[i]).collect(),
            slip_pct: idx.iter().map(|&i| self.slip_pct[i]).collect(),
            labels: self
                .labels
                .as_ref()
                .map(|l| idx.iter().map(|&i| l[i]).collect()),
        }
    }
}
