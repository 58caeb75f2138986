//! Training parameters (linfa style): [`SlipEmParams`] holds the documented defaults and
//! builder setters, `check()` validates it into [`SlipEmValidParams`], and `fit(&dataset)`
//! trains a [`SlipModel`].

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::basis::Basis;
use crate::dataset::SlipDataset;
use crate::error::{ParamError, Result};
use crate::model::{FeatureSpec, SlipModel};

/// Largest number of terrain classes.
pub const MAX_CLASSES: usize = 12;
/// Largest number of appearance features per sample.
pub const MAX_FEATURES: usize = 6;

/// The three training scenarios of paper Table I.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, Default,
)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// EM on vision only, then one slip curve per hard-assigned cluster.
    Unsupervised,
    /// Joint vision + slip EM: automatic mechanical supervision (the paper's method).
    #[default]
    Automatic,
    /// True labels (the paper's "human supervision").
    Supervised,
}

impl Scenario {
    /// All scenarios in Table I order.
    pub const ALL: [Scenario; 3] = [
        Scenario::Unsupervised,
        Scenario::Automatic,
        Scenario::Supervised,
    ];
    /// Lower-case name (`unsupervised`, `automatic`, `supervised`).
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Unsupervised => "unsupervised",
            Scenario::Automatic => "automatic",
            Scenario::Supervised => "supervised",
        }
    }
}

impl fmt::Display for Scenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scenario {
    type Err = ParamError;
    fn from_str(s: &str) -> std::result::Result<Self, ParamError> {
        match s.trim() {
            "unsupervised" => Ok(Scenario::Unsupervised),
            "automatic" => Ok(Scenario::Automatic),
            "supervised" | "human" => Ok(Scenario::Supervised),
            other => Err(ParamError::OutOfRange {
                field: "scenario",
                value: other.to_string(),
                rule: "one of unsupervised, automatic, supervised",
            }),
        }
    }
}

/// Number of terrain classes: fixed, or chosen by BIC over a range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassCount {
    /// Exactly this many classes.
    Fixed(usize),
    /// Chosen by the Bayesian information criterion among `min..=max`.
    Auto {
        /// Smallest candidate.
        min: usize,
        /// Largest candidate.
        max: usize,
    },
}

impl Default for ClassCount {
    fn default() -> Self {
        ClassCount::Fixed(3)
    }
}

impl FromStr for ClassCount {
    type Err = ParamError;
    /// Parses `N`, `auto` (1..=6) or `auto:MIN-MAX`.
    fn from_str(s: &str) -> std::result::Result<Self, ParamError> {
        let s = s.trim();
        let bad = || ParamError::OutOfRange {
            field: "classes",
            value: s.to_string(),
            rule: "a positive integer, `auto` or `auto:MIN-MAX`",
        };
        if s == "auto" {
            return Ok(ClassCount::Auto { min: 1, max: 6 });
        }
        if let Some(r) = s.strip_prefix("auto:") {
            let (a, b) = r.split_once('-').ok_or_else(bad)?;
            return Ok(ClassCount::Auto {
                min: a.parse().map_err(|_| bad())?,
                max: b.parse().map_err(|_| bad())?,
            });
        }
        s.parse().map(ClassCount::Fixed).map_err(|_| bad())
    }
}

/// How `classes: auto` chooses the class count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClassSelection {
    /// Lowest Bayesian information criterion of the fits with every candidate K.
    #[default]
    Bic,
    /// Smallest K within one standard error of the best time-blocked cross-validated slip MAE
    /// of the paper's EM (the `em` module's `cv` docs); the chosen K is then fitted as usual.
    SlipCv,
}

impl ClassSelection {
    /// The name used in parameters and reports (`bic`, `slip_cv`).
    pub fn name(self) -> &'static str {
        match self {
            ClassSelection::Bic => "bic",
            ClassSelection::SlipCv => "slip_cv",
        }
    }
}

impl FromStr for ClassSelection {
    type Err = ParamError;
    /// Parses `bic` or `slip_cv`.
    fn from_str(s: &str) -> std::result::Result<Self, ParamError> {
        let s = s.trim();
        match [ClassSelection::Bic, ClassSelection::SlipCv]
            .into_iter()
            .find(|c| c.name() == s)
        {
            Some(c) => Ok(c),
            None => Err(ParamError::OutOfRange {
                field: "class_selection",
                value: s.to_string(),
                rule: "bic or slip_cv",
            }),
        }
    }
}

/// Unchecked training parameters with the documented defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlipEmParams {
    /// Number of terrain classes (default 3).
    pub classes: ClassCount,
    /// How `classes: auto` chooses K (default BIC).
    pub class_selection: ClassSelection,
    /// Training scenario (default automatic).
    pub scenario: Scenario,
    /// EM iteration cap (default 200).
    pub max_iters: usize,
    /// Stop when the per-sample log-likelihood gains less than this (default 1e-6; <= 0 runs `max_iters`).
    pub tol: f64,
    /// Number of k-means++ restarts, run in parallel (default 10).
    pub n_restarts: usize,
    /// Lloyd iterations per k-means initialisation (default 50).
    pub kmeans_iters: usize,
    /// Seed of every random choice (default 0).
    pub seed: u64,
    /// Constrain slip-curve coefficients to be >= 0 (weighted NNLS; default off).
    pub nonneg: bool,
    /// Relative ridge of the slip least squares, times max(N_j, 1) (default 1e-6).
    pub ridge: f64,
    /// Partial pooling of the slip curves (samples): each class's curve is fit as if it also had
    /// this many samples lying on the curve of all classes pooled, spread over the pooled slopes
    /// (default 0: the paper's independent curves).
    pub curve_pool_samples: f64,
    /// Partial pooling of the FINAL slip curves only (samples): once the classes are found (by
    /// independent curves, so slip can still tell look-alike terrains apart), each class's curve
    /// is refit on its samples as if it also had this many on the pooled shape, keeping its own
    /// level (default 0: the paper's curves).
    pub final_curve_pool_samples: f64,
    /// Carry each class's curve beyond its own training slopes along the trend of all classes
    /// (a curve fit on every sample; followed where it rises uphill or falls downhill) instead of
    /// holding it flat (default on; training is unchanged, only the model's curves beyond).
    pub curve_trend: bool,
    /// Added to the diagonal of every feature covariance (default 1e-6).
    pub cov_reg: f64,
    /// Floor of every slip residual variance (%^2, default 1e-2).
    pub var_floor_pct2: f64,
    /// Model non-modelled slip events by a uniform outlier component over the slip range (default on;
    /// off reproduces shared/ref/em_ref.py exactly).
    pub outlier: bool,
    /// Initial outlier fraction when `outlier` is on (default 0.05).
    pub outlier_init_frac: f64,
    /// Slip-curve basis and slope scaling (default: the paper's).
    pub basis: Basis,
    /// Appearance components per class in the automatic scenario's search for its classes
    /// (default 8; 1 runs the paper's joint EM with one Gaussian per class). The saved model
    /// keeps one Gaussian per class either way; see the `em` module docs.
    pub sub_components: usize,
    /// Feature description stored in the model (e.g. the vision crate's dictionary).
    pub feature_spec: Option<FeatureSpec>,
    /// Start EM from this model instead of k-means restarts (re-training as samples arrive).
    #[serde(skip)]
    pub warm_start: Option<Box<SlipModel>>,
    /// Start EM from these hard labels instead of k-means restarts (benchmarks, tests).
    #[serde(skip)]
    pub init_labels: Option<Vec<usize>>,
}

impl Default for SlipEmParams {
    fn default() -> Self {
        SlipEmParams {
            classes: ClassCount::Fixed(3),
            class_selection: ClassSelection::Bic,
            scenario: Scenario::Automatic,
            max_iters: 200,
            tol: 1e-6,
            n_restarts: 10,
            kmeans_iters: 50,
            seed: 0,
            nonneg: false,
            ridge: 1e-6,
            curve_pool_samples: 0.0,
            final_curve_pool_samples: 0.0,
            curve_trend: true,
            cov_reg: 1e-6,
            var_floor_pct2: 1e-2,
            outlier: true,
            outlier_init_frac: 0.05,
            basis: Basis::paper(),
            sub_components: 8,
            feature_spec: None,
            warm_start: None,
            init_labels: None,
        }
    }
}

/// Entry point of the learner: `SlipEm::params(3).seed(7).fit(&dataset)`.
pub struct SlipEm;

impl SlipEm {
    /// Default parameters with `n_classes` terrain classes.
    pub fn params(n_classes: usize) -> SlipEmParams {
        SlipEmParams {
            classes: ClassCount::Fixed(n_classes),
            ..Default::default()
        }
    }
}

macro_rules! setter {
    ($(#[$doc:meta] $name:ident : $ty:ty),* $(,)?) => {
        $( #[$doc] pub fn $name(mut self, v: $ty) -> Self { self.$name = v; self } )*
    };
}

impl SlipEmParams {
    setter! {
        /// Sets the class count (fixed or auto).
        classes: ClassCount,
        /// Sets how `classes: auto` chooses K.
        class_selection: ClassSelection,
        /// Sets the scenario.
        scenario: Scenario,
        /// Sets the EM iteration cap.
        max_iters: usize,
        /// Sets the convergence tolerance (per-sample log-likelihood gain).
        tol: f64,
        /// Sets the number of restarts.
        n_restarts: usize,
        /// Sets the Lloyd iterations per k-means initialisation.
        kmeans_iters: usize,
        /// Sets the seed.
        seed: u64,
        /// Turns the theta >= 0 constraint on or off.
        nonneg: bool,
        /// Sets the relative slip ridge.
        ridge: f64,
        /// Sets the partial pooling of the slip curves (samples).
        curve_pool_samples: f64,
        /// Sets the partial pooling of the final slip curves (samples).
        final_curve_pool_samples: f64,
        /// Turns the shared-trend extension of the curves on or off.
        curve_trend: bool,
        /// Sets the covariance regulariser.
        cov_reg: f64,
        /// Sets the slip variance floor (%^2).
        var_floor_pct2: f64,
        /// Turns the outlier component on or off.
        outlier: bool,
        /// Sets the initial outlier fraction.
        outlier_init_frac: f64,
        /// Sets the basis and slope scaling.
        basis: Basis,
        /// Sets the appearance components per class of the automatic search (1 = the paper's EM).
        sub_components: usize,
        /// Sets the feature description saved in the model.
        feature_spec: Option<FeatureSpec>,
        /// Sets explicit initial hard labels.
        init_labels: Option<Vec<usize>>,
    }

    /// Warm-starts EM from an existing model.
    pub fn warm_start(mut self, model: Option<SlipModel>) -> Self {
        self.warm_start = model.map(Box::new);
        self
    }

    /// Validates every parameter; the error names the field, value and rule.
    pub fn check(&self) -> std::result::Result<SlipEmValidParams, ParamError> {
        let range = |field: &'static str, value: String, rule: &'static str| {
            Err(ParamError::OutOfRange { field, value, rule })
        };
        match self.classes {
            ClassCount::Fixed(k) if k == 0 || k > MAX_CLASSES => {
                return range("classes", k.to_string(), "in 1..=12")
            }
            ClassCount::Auto { min, max } if min == 0 || max < min || max > MAX_CLASSES => {
                return range(
                    "classes",
                    format!("auto:{min}-{max}"),
                    "auto:MIN-MAX with 1 <= MIN <= MAX <= 12",
                )
            }
            _ => {}
        }
        if self.max_iters == 0 {
            return range("max_iters", "0".into(), ">= 1");
        }
        if self.tol.is_nan() {
            return range("tol", "NaN".into(), "a number (<= 0 runs max_iters)");
        }
        let needs_restarts = self.scenario != Scenario::Supervised
            && self.warm_start.is_none()
            && self.init_labels.is_none();
        if needs_restarts && self.n_restarts == 0 {
            return range("n_restarts", "0".into(), ">= 1");
        }
        if self.kmeans_iters == 0 {
            return range("kmeans_iters", "0".into(), ">= 1");
        }
        if !(1..=8).contains(&self.sub_components) {
            return range(
                "sub_components",
                self.sub_components.to_string(),
                "in 1..=8",
            );
        }
        if !(self.ridge.is_finite() && self.ridge >= 0.0) {
            return range("ridge", self.ridge.to_string(), "finite and >= 0");
        }
        if !(self.curve_pool_samples.is_finite() && self.curve_pool_samples >= 0.0) {
            return range(
                "curve_pool_samples",
                self.curve_pool_samples.to_string(),
                "finite and >= 0",
            );
        }
        if !(self.final_curve_pool_samples.is_finite() && self.final_curve_pool_samples >= 0.0) {
            return range(
                "final_curve_pool_samples",
                self.final_curve_pool_samples.to_string(),
                "finite and >= 0",
            );
        }
        if !(self.cov_reg.is_finite() && self.cov_reg > 0.0) {
            return range("cov_reg", self.cov_reg.to_string(), "finite and > 0");
        }
        if !(self.var_floor_pct2.is_finite() && self.var_floor_pct2 > 0.0) {
            return range(
                "var_floor_pct2",
                self.var_floor_pct2.to_string(),
                "finite and > 0",
            );
        }
        if !(self.outlier_init_frac > 0.0 && self.outlier_init_frac < 0.5) {
            return range(
                "outlier_init_frac",
                self.outlier_init_frac.to_string(),
                "in (0, 0.5)",
            );
        }
        self.basis.check()?;
        if self.warm_start.is_some() && self.init_labels.is_some() {
            return Err(ParamError::Conflict(
                "warm_start and init_labels both set: choose one initialisation".into(),
            ));
        }
        if self.warm_start.is_some() && matches!(self.classes, ClassCount::Auto { .. }) {
            return Err(ParamError::Conflict(
                "warm_start needs a fixed class count (the warm model's)".into(),
            ));
        }
        if self.init_labels.is_some() && matches!(self.classes, ClassCount::Auto { .. }) {
            return Err(ParamError::Conflict(
                "init_labels needs a fixed class count".into(),
            ));
        }
        Ok(SlipEmValidParams(self.clone()))
    }

    /// Checks the parameters and trains a model on `dataset`.
    pub fn fit(&self, dataset: &SlipDataset) -> Result<SlipModel> {
        self.check()?.fit(dataset)
    }
}

/// Parameters that passed [`SlipEmParams::check`].
#[derive(Clone, Debug, PartialEq)]
pub struct SlipEmValidParams(pub(crate) SlipEmParams);

impl SlipEmValidParams {
    /// The checked parameters.
    pub fn params(&self) -> &SlipEmParams {
        &self.0
    }

    /// Trains a model on `dataset` (see [`crate::em`] for the algorithm).
    ///
    /// ```
    /// use slipmap_learn::{SlipDataset, SlipEm};
    /// let n = 60;
    /// let feats: Vec<f64> = (0..n).flat_map(|i| [(i % 2) as f64 + 0.01 * (i as f64).sin(), 0.3]).collect();
    /// let slope: Vec<f64> = (0..n).map(|i| (i % 20) as f64).collect();
    /// let slip: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 2.0 } * slope[i]).collect();
    /// let ds = SlipDataset::new(2, feats, slope, slip).unwrap();
    /// let model = SlipEm::params(2).seed(7).fit(&ds).unwrap();
    /// let p = model.predict(&[1.0, 0.3], 10.0).unwrap();
    /// assert!((p.slip_pct - 20.0).abs() < 1.0);
    /// ```
    pub fn fit(&self, dataset: &SlipDataset) -> Result<SlipModel> {
        crate::em::fit(&self.0, dataset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rejects(p: SlipEmParams, field: &str) {
        match p.check() {
            Err(ParamError::OutOfRange { field: f, .. }) => assert_eq!(f, field),
            other => panic!("expected rejection of {field}, got {other:?}"),
        }
    }

    #[test]
    fn test_invalid_classes_zero() {
        rejects(SlipEm::params(0), "classes");
    }
    #[test]
    fn test_invalid_classes_too_many() {
        rejects(SlipEm::params(13), "classes");
    }
    #[test]
    fn test_invalid_classes_auto_range() {
        rejects(
            SlipEm::params(3).classes(ClassCount::Auto { min: 4, max: 2 }),
            "classes",
        );
    }
    #[test]
    fn test_invalid_max_iters() {
        rejects(SlipEm::params(3).max_iters(0), "max_iters");
    }
    #[test]
    fn test_invalid_tol() {
        rejects(SlipEm::params(3).tol(f64::NAN), "tol");
    }
    #[test]
    fn test_invalid_restarts() {
        rejects(SlipEm::params(3).n_restarts(0), "n_restarts");
        rejects(SlipEm::params(3).sub_components(0), "sub_components");
        rejects(SlipEm::params(3).sub_components(9), "sub_components");
    }
    #[test]
    fn test_invalid_kmeans_iters() {
        rejects(SlipEm::params(3).kmeans_iters(0), "kmeans_iters");
    }
    #[test]
    fn test_invalid_ridge() {
        rejects(SlipEm::params(3).ridge(-1.0), "ridge");
        rejects(
            SlipEm::params(3).curve_pool_samples(f64::NAN),
            "curve_pool_samples",
        );
        rejects(
            SlipEm::params(3).curve_pool_samples(-1.0),
            "curve_pool_samples",
        );
        rejects(
            SlipEm::params(3).final_curve_pool_samples(f64::INFINITY),
            "final_curve_pool_samples",
        );
    }
    #[test]
    fn test_invalid_cov_reg() {
        rejects(SlipEm::params(3).cov_reg(0.0), "cov_reg");
    }
    #[test]
    fn test_invalid_var_floor() {
        rejects(
            SlipEm::params(3).var_floor_pct2(f64::INFINITY),
            "var_floor_pct2",
        );
    }
    #[test]
    fn test_invalid_outlier_init() {
        rejects(
            SlipEm::params(3).outlier_init_frac(0.7),
            "outlier_init_frac",
        );
    }
    #[test]
    fn test_invalid_basis_scale() {
        let mut b = Basis::paper();
        b.scaling.scale_deg = 0.0;
        rejects(SlipEm::params(3).basis(b), "basis.scaling.scale_deg");
    }
    #[test]
    fn test_invalid_basis_u_min() {
        let mut b = Basis::paper();
        b.scaling.u_min = 0.0;
        rejects(SlipEm::params(3).basis(b), "basis.scaling.u_min");
    }
    #[test]
    fn test_invalid_basis_too_long() {
        let mut b = Basis::paper();
        b.functions.extend([
            crate::basis::BasisFn::Cube,
            crate::basis::BasisFn::Sqrt,
            crate::basis::BasisFn::Cube,
        ]);
        rejects(SlipEm::params(3).basis(b), "basis.functions");
    }
    #[test]
    fn test_invalid_conflicting_inits() {
        let p = SlipEm::params(2)
            .init_labels(Some(vec![0, 1]))
            .classes(ClassCount::Auto { min: 1, max: 3 });
        assert!(matches!(p.check(), Err(ParamError::Conflict(_))));
    }
    #[test]
    fn parses_class_counts_and_scenarios() {
        assert_eq!("4".parse::<ClassCount>().unwrap(), ClassCount::Fixed(4));
        assert_eq!(
            "auto:2-5".parse::<ClassCount>().unwrap(),
            ClassCount::Auto { min: 2, max: 5 }
        );
        assert!("x".parse::<ClassCount>().is_err());
        assert_eq!("human".parse::<Scenario>().unwrap(), Scenario::Supervised);
        assert!("magic".parse::<Scenario>().is_err());
    }
}
