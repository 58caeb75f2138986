//! A trained terrain slip model (paper Sec. II-C): per class a prior, a full-covariance
//! Gaussian over appearance features and a slip curve `G(y) theta_j` with residual variance;
//! optional outlier component; the basis and scaling; the feature spec; a training summary.
//! Serialised as versioned JSON; loading validates versions and shapes.

// Index loops mirror the matrix formulas of the numeric kernels.
#![allow(clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use crate::basis::{Basis, MAX_COEFS};
use crate::dataset::SlipDataset;
use crate::error::{LearnError, Result};
use crate::linalg::{cholesky_in_place, lower_inverse};
use crate::params::{Scenario, MAX_CLASSES, MAX_FEATURES};
use crate::predictive::{chi2_quantile, SlipDistribution};

/// Model JSON format version written and read by this build.
pub const MODEL_FORMAT_VERSION: u32 = 1;
const LOG_2PI: f64 = 1.837_877_066_409_345_3;

/// How the appearance features were computed (generic; the vision crate stores its state here).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureSpec {
    /// Feature kind (`given`, `rg`, `texton`, ...).
    pub kind: String,
    /// Number of features per sample.
    pub dim: usize,
    /// Kind-specific state (e.g. texton dictionary, Isomap embedding).
    pub state: serde_json::Value,
}

/// One terrain class.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TerrainClass {
    /// Prior probability pi_j.
    pub prior: f64,
    /// Mean of the appearance features (d values).
    pub mean: Vec<f64>,
    /// Covariance of the appearance features, row-major d x d.
    pub cov: Vec<f64>,
    /// Slip-curve coefficients theta_j (one per basis function, then the constant; slip in %).
    pub theta: Vec<f64>,
    /// Slip residual variance sigma_j^2 (%^2).
    pub slip_var_pct2: f64,
    /// Slopes (deg, [min, max]) of the training samples of this class: the curve is read at the
    /// nearest slope in this range, never extrapolated (`None`: no limit, e.g. older models).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slope_range_deg: Option<[f64; 2]>,
    /// Covariance (%^2, row-major n_coefs x n_coefs) of the curve coefficients theta_j: how well
    /// the class's samples pin its curve down at each slope (`None`: unknown, e.g. older models;
    /// the predictive interval then has only the residual noise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curve_cov_pct2: Option<Vec<f64>>,
}

/// The slip trend shared by all terrains: one least-squares curve fit on every training sample,
/// used to carry a class's curve beyond the slopes that class was driven on:
/// terrains differ in level more reliably than a few samples at one end tell their shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlipTrend {
    /// Curve coefficients (one per basis function, then the constant; slip in %).
    pub theta: Vec<f64>,
    /// Slopes (deg, [min, max]) of all training samples: the trend curve is read inside this
    /// range.
    pub slope_range_deg: [f64; 2],
    /// Mean rate (slip % per deg, >= 0) of all training samples: the least-squares line's
    /// gradient, floored at 0. Beyond `slope_range_deg` the trend goes on at this rate (0 in
    /// models saved before it existed: held flat there).
    #[serde(default)]
    pub rate_pct_per_deg: f64,
}

impl SlipTrend {
    /// Change of the trend's slip (%) from `from_deg` to `to_deg`, kept only in the direction
    /// slip goes on real ground: up as a climb steepens, down as a descent steepens. Inside the
    /// trend's range it is the trend curve; beyond it, the curve's edge value plus the mean rate
    /// times the distance (a curve fitted on few slopes is not read where it has no samples, and
    /// slip keeps changing with slope there). A trend that falls uphill or rises downhill is
    /// usually the fitted curve's edge swinging, so the class's curve is held flat there (0).
    pub fn rise_pct(&self, basis: &Basis, from_deg: f64, to_deg: f64) -> f64 {
        let [lo, hi] = self.slope_range_deg;
        let rate = self.rate_pct_per_deg;
        let at = |s: f64| {
            let edge = s.clamp(lo, hi);
            basis.eval(edge, &self.theta) + rate * (s - edge)
        };
        let change = at(to_deg) - at(from_deg);
        if to_deg > from_deg {
            change.max(0.0)
        } else {
            change.min(0.0)
        }
    }

    fn is_valid(&self, p: usize) -> bool {
        let [lo, hi] = self.slope_range_deg;
        self.theta.len() == p
            && self.theta.iter().all(|v| v.is_finite())
            && lo.is_finite()
            && hi.is_finite()
            && lo <= hi
            && self.rate_pct_per_deg.is_finite()
            && self.rate_pct_per_deg >= 0.0
    }
}

/// Uniform outlier component over the training slip range, for non-modelled slip events.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutlierModel {
    /// Fraction of samples whose slip is an outlier.
    pub weight: f64,
    /// Lower end of the uniform slip range (%).
    pub slip_min_pct: f64,
    /// Upper end of the uniform slip range (%).
    pub slip_max_pct: f64,
}

/// How the model was trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct TrainingSummary {
    /// Scenario used.
    pub scenario: Scenario,
    /// Number of training samples.
    pub n_samples: usize,
    /// Restarts run.
    pub n_restarts: usize,
    /// Index of the restart kept (best log-likelihood).
    pub best_restart: usize,
    /// EM iterations of the kept restart.
    pub n_iters: usize,
    /// Whether the kept restart met the tolerance before the cap.
    pub converged: bool,
    /// Final total log-likelihood of the kept restart (nats).
    pub log_likelihood: f64,
    /// Total log-likelihood at every EM iteration of the kept restart (nats).
    pub log_likelihood_trace: Vec<f64>,
    /// BIC of the chosen model (when `classes: auto`).
    pub bic: Option<f64>,
    /// BIC per candidate class count (when `classes: auto`), sorted by class count.
    pub bic_by_classes: Vec<(usize, f64)>,
    /// Cross-validated slip MAE (%) per candidate class count (when `classes: auto` chose K by
    /// `slip_cv`), sorted by class count.
    #[serde(default)]
    pub cv_mae_by_classes: Vec<(usize, f64)>,
    /// Seed used.
    pub seed: u64,
    /// Fraction of training samples whose slip was judged an outlier (outlier component on).
    pub outlier_frac: Option<f64>,
    /// Names of the classes when known (supervised training), by class index.
    #[serde(default)]
    pub class_names: Vec<String>,
    /// Appearance components per class of the fit that found the classes (1: the paper's joint
    /// EM; more: the sub-mixture search, chosen by BIC; 0 in models saved before this field).
    #[serde(default)]
    pub appearance_components: usize,
    /// BIC of that fit, -2 log-likelihood + free parameters x ln(samples) (nats); lower is
    /// better, comparable between fits of the same samples (0 when not computed).
    #[serde(default)]
    pub fit_bic: f64,
}

/// Prediction for one query (appearance features and slope).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipPrediction {
    /// Terrain class from vision only (paper: argmax_j pi_j N(x; mu_j, Sigma_j)).
    pub class: usize,
    /// Posterior probability of that class given the features.
    pub class_prob: f64,
    /// Slip (%) from that class's curve (paper's hard rule).
    pub slip_pct: f64,
    /// Mixture-of-experts slip mean (%): sum_j P(j|x) G(y) theta_j.
    pub slip_mean_pct: f64,
    /// Predictive standard deviation (%) of the mixture (includes each class's sigma_j).
    pub slip_std_pct: f64,
    /// How far (deg) the slope lies above the steepest slopes the classes were trained on,
    /// averaged over P(j|x): 0 within every likely class's range (or below it, where slip
    /// falls), large for an extrapolation uphill.
    pub beyond_range_deg: f64,
    /// Predictive distribution of the slip (%) the rover would measure on the cell: the
    /// mixture over P(j|x) (moved towards the class priors when the appearance is unlike every
    /// class), each class with its residual noise, curve uncertainty at this slope and growing
    /// spread beyond its driven slopes, and the outlier component.
    pub distribution: SlipDistribution,
}

#[derive(Clone, Debug, PartialEq)]
struct ClassCache {
    log_norm: f64,
    linv: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SlipModelFile {
    version: u32,
    n_features: usize,
    basis: Basis,
    classes: Vec<TerrainClass>,
    outlier: Option<OutlierModel>,
    feature_spec: Option<FeatureSpec>,
    summary: TrainingSummary,
    /// Shared slip trend (absent in models saved before it existed: curves are held flat).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    trend: Option<SlipTrend>,
}

/// A trained terrain slip model (`Clone + Send + Sync`); serialises as versioned JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SlipModelFile", into = "SlipModelFile")]
pub struct SlipModel {
    file: SlipModelFile,
    cache: Vec<ClassCache>,
}

impl From<SlipModel> for SlipModelFile {
    fn from(m: SlipModel) -> Self {
        m.file
    }
}

impl TryFrom<SlipModelFile> for SlipModel {
    type Error = LearnError;
    fn try_from(f: SlipModelFile) -> Result<Self> {
        if f.version != MODEL_FORMAT_VERSION {
            return Err(LearnError::ModelVersion {
                found: f.version,
                supported: MODEL_FORMAT_VERSION,
            });
        }
        let mut m = SlipModel::build(
            f.n_features,
            f.basis,
            f.classes,
            f.outlier,
            f.feature_spec,
            f.summary,
        )?;
        m.set_trend(f.trend)?;
        Ok(m)
    }
}

fn shape(what: String) -> LearnError {
    LearnError::ModelShape { what }
}

impl TerrainClass {
    /// The slope (deg) at which this class's curve is read: `slope_deg` clamped to the class's
    /// training slope range when known.
    pub fn clamp_slope_deg(&self, slope_deg: f64) -> f64 {
        match self.slope_range_deg {
            Some([lo, hi]) if lo <= hi => slope_deg.clamp(lo, hi),
            _ => slope_deg,
        }
    }

    /// Slip (%) of this class's curve at `slope_deg`: inside the class's training slope range
    /// the curve itself; beyond it, the curve's value at the nearest trained slope plus the
    /// shared `trend`'s rise from there (held flat without a trend).
    pub fn slip_at_pct(&self, basis: &Basis, trend: Option<&SlipTrend>, slope_deg: f64) -> f64 {
        let edge = self.clamp_slope_deg(slope_deg);
        let own = basis.eval(edge, &self.theta);
        match trend {
            Some(t) if edge != slope_deg => own + t.rise_pct(basis, edge, slope_deg),
            _ => own,
        }
    }
}

/// Floor (slip % per deg) of the rate at which the predictive spread grows beyond a class's
/// driven slopes (the trend's mean rate when larger): slip keeps changing with slope where no
/// sample says how.
const EXTRAPOLATION_SD_MIN: f64 = 0.5;

/// Squared Mahalanobis distance of `x` from `mean` given the inverse Cholesky factor `linv`.
fn mahalanobis_sq(linv: &[f64], mean: &[f64], x: &[f64], d: usize) -> f64 {
    let mut maha = 0.0;
    for i in 0..d {
        let mut s = 0.0;
        for k in 0..=i {
            s += linv[i * d + k] * (x[k] - mean[k]);
        }
        maha += s * s;
    }
    maha
}

impl TerrainClass {
    /// Variance (%^2) of this class's fitted curve value at `slope_deg` from its coefficients'
    /// uncertainty, `G(y)^T C G(y)` (0 without a covariance).
    pub fn curve_var_pct2(&self, basis: &Basis, slope_deg: f64) -> f64 {
        let Some(cov) = &self.curve_cov_pct2 else {
            return 0.0;
        };
        let p = basis.n_coefs();
        let mut g = [0.0; MAX_COEFS];
        basis.row(slope_deg, &mut g[..p]);
        let mut v = 0.0;
        for r in 0..p {
            for c in 0..p {
                v += g[r] * cov[r * p + c] * g[c];
            }
        }
        v.max(0.0)
    }
}

impl SlipModel {
    /// Sets (or clears) the shared slip trend; refused when its shape or values are invalid.
    pub fn set_trend(&mut self, trend: Option<SlipTrend>) -> Result<()> {
        if let Some(t) = &trend {
            if !t.is_valid(self.file.basis.n_coefs()) {
                return Err(shape(format!(
                    "trend: {} coefficients (want {}), finite values and a [min, max] range",
                    t.theta.len(),
                    self.file.basis.n_coefs()
                )));
            }
        }
        self.file.trend = trend;
        Ok(())
    }

    /// The shared slip trend, when the model has one.
    pub fn trend(&self) -> Option<&SlipTrend> {
        self.file.trend.as_ref()
    }

    /// Sets each class's training slope range (deg); `ranges` has one `[min, max]` per class.
    pub(crate) fn set_slope_ranges(&mut self, ranges: &[[f64; 2]]) {
        for (c, r) in self.file.classes.iter_mut().zip(ranges) {
            c.slope_range_deg =
                (r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]).then_some(*r);
        }
    }

    /// Sets each class's curve-coefficient covariance (%^2, n_coefs x n_coefs row-major).
    pub(crate) fn set_curve_covs(&mut self, covs: Vec<Option<Vec<f64>>>) {
        let p = self.file.basis.n_coefs();
        for (c, v) in self.file.classes.iter_mut().zip(covs) {
            c.curve_cov_pct2 = v.filter(|v| v.len() == p * p && v.iter().all(|x| x.is_finite()));
        }
    }

    /// Replaces every class's slip curve: `theta` (n_classes x n_coefs, row-major) and residual
    /// variances (%^2); the appearance part and the slope ranges are kept.
    pub(crate) fn set_class_curves(&mut self, theta: &[f64], s2: &[f64]) -> Result<()> {
        let p = self.file.basis.n_coefs();
        let k = self.file.classes.len();
        if theta.len() != k * p || s2.len() != k {
            return Err(LearnError::Shape {
                what: format!(
                    "{} curve coefficients and {} variances for {k} classes of {p} coefficients",
                    theta.len(),
                    s2.len()
                ),
            });
        }
        if theta.iter().chain(s2).any(|v| !v.is_finite()) || s2.iter().any(|v| *v <= 0.0) {
            return Err(LearnError::NonFinite {
                what: "pooled slip curves",
                index: 0,
            });
        }
        for (j, c) in self.file.classes.iter_mut().enumerate() {
            c.theta.copy_from_slice(&theta[j * p..(j + 1) * p]);
            c.slip_var_pct2 = s2[j];
        }
        Ok(())
    }

    /// Assembles and validates a model (shapes, finite values, SPD covariances, priors).
    pub fn build(
        n_features: usize,
        basis: Basis,
        classes: Vec<TerrainClass>,
        outlier: Option<OutlierModel>,
        feature_spec: Option<FeatureSpec>,
        summary: TrainingSummary,
    ) -> Result<Self> {
        let d = n_features;
        if d == 0 || d > MAX_FEATURES {
            return Err(shape(format!(
                "n_features = {d}, must be in 1..={MAX_FEATURES}"
            )));
        }
        basis.check().map_err(|e| shape(e.to_string()))?;
        let p = basis.n_coefs();
        if p > MAX_COEFS {
            return Err(shape(format!(
                "{p} curve coefficients, at most {MAX_COEFS}"
            )));
        }
        if classes.is_empty() || classes.len() > MAX_CLASSES {
            return Err(shape(format!(
                "{} classes, must be in 1..={MAX_CLASSES}",
                classes.len()
            )));
        }
        let mut cache = Vec::with_capacity(classes.len());
        let mut prior_sum = 0.0;
        for (j, c) in classes.iter().enumerate() {
            if c.mean.len() != d || c.cov.len() != d * d || c.theta.len() != p {
                return Err(shape(format!(
                    "class {j}: mean {} (want {d}), cov {} (want {}), theta {} (want {p})",
                    c.mean.len(),
                    c.cov.len(),
                    d * d,
                    c.theta.len()
                )));
            }
            let finite = c
                .mean
                .iter()
                .chain(&c.cov)
                .chain(&c.theta)
                .all(|v| v.is_finite());
            let cov_ok = c
                .curve_cov_pct2
                .as_ref()
                .is_none_or(|v| v.len() == p * p && v.iter().all(|x| x.is_finite()));
            if !cov_ok {
                return Err(shape(format!(
                    "class {j}: curve_cov_pct2 must have {} finite values",
                    p * p
                )));
            }
            let prior_ok = c.prior.is_finite() && c.prior >= 0.0;
            let var_ok = c.slip_var_pct2.is_finite() && c.slip_var_pct2 > 0.0;
            if !(finite && prior_ok && var_ok) {
                return Err(shape(format!(
                    "class {j}: non-finite or out-of-range values (prior >= 0, slip_var_pct2 > 0)"
                )));
            }
            prior_sum += c.prior;
            let mut l = c.cov.clone();
            if !cholesky_in_place(&mut l, d) {
                return Err(shape(format!(
                    "class {j}: covariance is not positive definite"
                )));
            }
            let logdet: f64 = (0..d).map(|i| l[i * d + i].ln()).sum::<f64>() * 2.0;
            let mut linv = vec![0.0; d * d];
            lower_inverse(&l, d, &mut linv);
            let log_norm = c.prior.max(1e-300).ln() - 0.5 * (d as f64 * LOG_2PI + logdet);
            cache.push(ClassCache { log_norm, linv });
        }
        if (prior_sum - 1.0).abs() > 1e-6 {
            return Err(shape(format!("class priors sum to {prior_sum}, not 1")));
        }
        if let Some(o) = &outlier {
            if !(o.weight >= 0.0
                && o.weight < 1.0
                && o.slip_min_pct.is_finite()
                && o.slip_max_pct > o.slip_min_pct)
            {
                return Err(shape(
                    "outlier component: need 0 <= weight < 1 and slip_min_pct < slip_max_pct"
                        .into(),
                ));
            }
        }
        if let Some(fs) = &feature_spec {
            if fs.dim != d {
                return Err(shape(format!(
                    "feature spec dim {} but model has {d} features",
                    fs.dim
                )));
            }
        }
        let file = SlipModelFile {
            version: MODEL_FORMAT_VERSION,
            n_features: d,
            basis,
            classes,
            outlier,
            feature_spec,
            summary,
            trend: None,
        };
        Ok(SlipModel { file, cache })
    }

    /// Number of terrain classes.
    pub fn n_classes(&self) -> usize {
        self.file.classes.len()
    }
    /// Number of appearance features per sample.
    pub fn n_features(&self) -> usize {
        self.file.n_features
    }
    /// The slip-curve basis and slope scaling.
    pub fn basis(&self) -> &Basis {
        &self.file.basis
    }
    /// The terrain classes.
    pub fn classes(&self) -> &[TerrainClass] {
        &self.file.classes
    }
    /// The outlier component, if trained with one.
    pub fn outlier(&self) -> Option<&OutlierModel> {
        self.file.outlier.as_ref()
    }
    /// How the features were computed, if recorded.
    pub fn feature_spec(&self) -> Option<&FeatureSpec> {
        self.file.feature_spec.as_ref()
    }
    /// Records how the features were computed (dim must match).
    pub fn set_feature_spec(&mut self, spec: Option<FeatureSpec>) -> Result<()> {
        if let Some(s) = &spec {
            if s.dim != self.n_features() {
                return Err(shape(format!(
                    "feature spec dim {} but model has {} features",
                    s.dim,
                    self.n_features()
                )));
            }
        }
        self.file.feature_spec = spec;
        Ok(())
    }
    /// How the model was trained.
    pub fn summary(&self) -> &TrainingSummary {
        &self.file.summary
    }
    /// Mutable training summary (e.g. to record class names).
    pub fn summary_mut(&mut self) -> &mut TrainingSummary {
        &mut self.file.summary
    }

    /// The same model seen through additive feature noise: every class's appearance Gaussian
    /// convolved with `N(shift, noise_cov)` (mean `mu_j + shift`, covariance `Sigma_j + noise_cov`,
    /// `noise_cov` row-major d x d, symmetric positive semi-definite). Slip curves, priors and
    /// the rest are kept. Used to classify features measured with more noise than the training
    /// patches (a cell seen far ahead).
    pub fn with_feature_noise(&self, shift: &[f64], noise_cov: &[f64]) -> Result<Self> {
        let d = self.n_features();
        if shift.len() != d || noise_cov.len() != d * d {
            return Err(LearnError::Shape {
                what: format!(
                    "feature noise of {} means and {} covariances for {d} features",
                    shift.len(),
                    noise_cov.len()
                ),
            });
        }
        if let Some(i) = shift.iter().chain(noise_cov).position(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite {
                what: "feature noise",
                index: i,
            });
        }
        let mut file = self.file.clone();
        for c in &mut file.classes {
            for (m, s) in c.mean.iter_mut().zip(shift) {
                *m += s;
            }
            for (v, n) in c.cov.iter_mut().zip(noise_cov) {
                *v += n;
            }
        }
        SlipModel::try_from(file)
    }

    /// Slip (%) of class `class`'s curve at `slope_deg`, read at the nearest slope of the
    /// class's training range (0 for an unknown class).
    pub fn slip_curve_pct(&self, class: usize, slope_deg: f64) -> f64 {
        self.file.classes.get(class).map_or(0.0, |c| {
            c.slip_at_pct(&self.file.basis, self.file.trend.as_ref(), slope_deg)
        })
    }

    /// Writes `log pi_j + log N(x; mu_j, Sigma_j)` for every class into `out`.
    pub fn vision_log_joint(&self, features: &[f64], out: &mut [f64]) -> Result<()> {
        let d = self.n_features();
        if features.len() != d {
            return Err(LearnError::FeatureDim {
                expected: d,
                got: features.len(),
            });
        }
        if out.len() < self.n_classes() {
            return Err(LearnError::Shape {
                what: format!(
                    "output has {} slots for {} classes",
                    out.len(),
                    self.n_classes()
                ),
            });
        }
        if features.iter().any(|v| !v.is_finite()) {
            return Err(LearnError::NonFinite {
                what: "features",
                index: 0,
            });
        }
        for ((c, cc), o) in self
            .file
            .classes
            .iter()
            .zip(&self.cache)
            .zip(out.iter_mut())
        {
            *o = cc.log_norm - 0.5 * mahalanobis_sq(&cc.linv, &c.mean, features, d);
        }
        Ok(())
    }

    /// Posterior class probabilities P(j | x) from vision only, into `out` (length n_classes).
    pub fn class_probs(&self, features: &[f64], out: &mut [f64]) -> Result<()> {
        self.vision_log_joint(features, out)?;
        let k = self.n_classes();
        let m = out[..k].iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b));
        let mut s = 0.0;
        for v in &mut out[..k] {
            *v = (*v - m).exp();
            s += *v;
        }
        for v in &mut out[..k] {
            *v /= s;
        }
        Ok(())
    }

    /// Predicts terrain class and slip for features `features` on a cell of slope `slope_deg`.
    ///
    /// ```
    /// # use slipmap_learn::{SlipDataset, SlipEm};
    /// # let ds = SlipDataset::new(1, vec![0.0, 0.1, 1.0, 1.1], vec![0.0, 10.0, 0.0, 10.0], vec![0.0, 10.0, 0.0, 30.0]).unwrap();
    /// # let model = SlipEm::params(2).fit(&ds).unwrap();
    /// let p = model.predict(&[1.05], 5.0).unwrap();
    /// assert!(p.class_prob > 0.5 && p.slip_std_pct >= 0.0);
    /// ```
    pub fn predict(&self, features: &[f64], slope_deg: f64) -> Result<SlipPrediction> {
        if !slope_deg.is_finite() {
            return Err(LearnError::NonFinite {
                what: "slope_deg",
                index: 0,
            });
        }
        let mut probs = [0.0; MAX_CLASSES];
        self.class_probs(features, &mut probs)?;
        let k = self.n_classes();
        let mut class = 0;
        for j in 1..k {
            if probs[j] > probs[class] {
                class = j;
            }
        }
        let mut mean = 0.0;
        let mut second = 0.0;
        let mut curve_class = 0.0;
        let mut beyond = 0.0;
        let mut curves = [0.0; MAX_CLASSES];
        for (j, c) in self.file.classes.iter().enumerate() {
            beyond += probs[j] * (slope_deg - c.clamp_slope_deg(slope_deg)).max(0.0);
            let s = c.slip_at_pct(&self.file.basis, self.file.trend.as_ref(), slope_deg);
            curves[j] = s;
            if j == class {
                curve_class = s;
            }
            mean += probs[j] * s;
            second += probs[j] * (c.slip_var_pct2 + s * s);
        }
        let var = (second - mean * mean).max(0.0);
        Ok(SlipPrediction {
            class,
            class_prob: probs[class],
            slip_pct: curve_class,
            slip_mean_pct: mean,
            slip_std_pct: var.sqrt(),
            beyond_range_deg: beyond,
            distribution: self.distribution(features, slope_deg, &probs[..k], &curves[..k]),
        })
    }

    /// The predictive slip distribution for features `features` (finite, checked by the
    /// caller) at `slope_deg`, given their class posterior `probs`. When the features lie
    /// further from every class than 99.9 % of that class's own samples would (squared
    /// Mahalanobis distance `m2` above the chi-square point `q`), the class weights move
    /// towards the priors by `1 - q / m2`: an unfamiliar appearance gets the spread of all
    /// terrains, not the confidence of the nearest. `curves` are the classes' curve values at
    /// `slope_deg` (computed once by `predict`).
    fn distribution(
        &self,
        features: &[f64],
        slope_deg: f64,
        probs: &[f64],
        curves: &[f64],
    ) -> SlipDistribution {
        let d = self.n_features();
        let mut m2_min = f64::INFINITY;
        for (c, cc) in self.file.classes.iter().zip(&self.cache) {
            m2_min = m2_min.min(mahalanobis_sq(&cc.linv, &c.mean, features, d));
        }
        let q = chi2_quantile(d, 3.090_232);
        let unfamiliar = if m2_min > q { 1.0 - q / m2_min } else { 0.0 };
        let basis = &self.file.basis;
        let rate = self
            .file
            .trend
            .as_ref()
            .map_or(0.0, |t| t.rate_pct_per_deg)
            .max(EXTRAPOLATION_SD_MIN);
        let comps = self
            .file
            .classes
            .iter()
            .zip(probs)
            .zip(curves)
            .map(|((c, &pj), &curve)| {
                let w = (1.0 - unfamiliar) * pj + unfamiliar * c.prior;
                let edge = c.clamp_slope_deg(slope_deg);
                let mut var = c.slip_var_pct2 + c.curve_var_pct2(basis, edge);
                let beyond = (slope_deg - edge).abs();
                var += (rate * beyond).powi(2);
                (w, curve, var.sqrt())
            });
        let (ow, range) = self.file.outlier.as_ref().map_or((0.0, [0.0, 0.0]), |o| {
            (o.weight, [o.slip_min_pct, o.slip_max_pct])
        });
        SlipDistribution::new(comps, ow, range)
    }

    /// Joint posterior P(j | x, y, z) of a labelled training-style sample (vision and slip,
    /// including the outlier component when present), into `out` (length n_classes).
    pub fn responsibilities(
        &self,
        features: &[f64],
        slope_deg: f64,
        slip_pct: f64,
        out: &mut [f64],
    ) -> Result<()> {
        if !(slope_deg.is_finite() && slip_pct.is_finite()) {
            return Err(LearnError::NonFinite {
                what: "slope_deg/slip_pct",
                index: 0,
            });
        }
        self.vision_log_joint(features, out)?;
        let k = self.n_classes();
        for (o, c) in out[..k].iter_mut().zip(&self.file.classes) {
            let r = slip_pct - self.file.basis.eval(slope_deg, &c.theta);
            let ls = -0.5 * (LOG_2PI + c.slip_var_pct2.ln()) - 0.5 * r * r / c.slip_var_pct2;
            *o += match &self.file.outlier {
                None => ls,
                Some(ou) => {
                    let a = (1.0 - ou.weight).ln() + ls;
                    let b = ou.weight.max(1e-300).ln() - (ou.slip_max_pct - ou.slip_min_pct).ln();
                    let m = a.max(b);
                    m + ((a - m).exp() + (b - m).exp()).ln()
                }
            };
        }
        let m = out[..k].iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b));
        let mut s = 0.0;
        for v in &mut out[..k] {
            *v = (*v - m).exp();
            s += *v;
        }
        for v in &mut out[..k] {
            *v /= s;
        }
        Ok(())
    }

    /// Predicts every sample of a data set.
    pub fn predict_dataset(&self, dataset: &SlipDataset) -> Result<Vec<SlipPrediction>> {
        (0..dataset.len())
            .map(|i| self.predict(dataset.features_of(i), dataset.slope_deg()[i]))
            .collect()
    }

    /// Model as pretty JSON text (format version [`MODEL_FORMAT_VERSION`]).
    pub fn to_json(&self) -> Result<String> {
        serde_json::to_string_pretty(&self.file).map_err(LearnError::Json)
    }

    /// Parses and validates a model from JSON text (rejects wrong version or shapes).
    pub fn from_json(text: &str) -> Result<Self> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(LearnError::Json)?;
        if let Some(found) = v.get("version").and_then(|x| x.as_u64()) {
            if found != u64::from(MODEL_FORMAT_VERSION) {
                return Err(LearnError::ModelVersion {
                    found: found.min(u64::from(u32::MAX)) as u32,
                    supported: MODEL_FORMAT_VERSION,
                });
            }
        }
        let f: SlipModelFile = serde_json::from_value(v).map_err(LearnError::Json)?;
        SlipModel::try_from(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_json_error_keeps_the_parser_error_as_its_source() {
        let e = SlipModel::from_json("{not json").unwrap_err();
        assert!(matches!(e, LearnError::Json(_)), "{e:?}");
        let src = std::error::Error::source(&e).expect("the serde_json error");
        assert!(src.to_string().contains("line 1"), "{src}");
    }

    fn toy() -> SlipModel {
        let classes = vec![
            TerrainClass {
                prior: 0.5,
                mean: vec![0.0, 0.0],
                cov: vec![1.0, 0.0, 0.0, 1.0],
                theta: vec![0.0, 0.0, 0.0, 0.0, 0.0, 5.0],
                slip_var_pct2: 4.0,
                slope_range_deg: None,
                curve_cov_pct2: None,
            },
            TerrainClass {
                prior: 0.5,
                mean: vec![3.0, 0.0],
                cov: vec![1.0, 0.2, 0.2, 1.0],
                theta: vec![0.0, 0.0, 0.0, 0.0, 0.0, 25.0],
                slip_var_pct2: 9.0,
                slope_range_deg: None,
                curve_cov_pct2: None,
            },
        ];
        SlipModel::build(
            2,
            Basis::paper(),
            classes,
            None,
            None,
            TrainingSummary::default(),
        )
        .unwrap()
    }

    #[test]
    fn feature_noise_widens_and_shifts_every_class_gaussian() {
        let m = toy();
        // A narrow class next to a wide one: a point 3.5 sd from the narrow class's mean is the
        // wide class's without noise, the narrow one's once both are widened by the noise.
        let mut narrow = m.file.clone();
        narrow.classes[0].cov = vec![0.04, 0.0, 0.0, 0.04];
        narrow.classes[1].cov = vec![4.0, 0.0, 0.0, 4.0];
        let m = SlipModel::try_from(narrow).unwrap();
        let x = [0.7, 0.0];
        assert_eq!(m.predict(&x, 0.0).unwrap().class, 1);
        let noisy = m
            .with_feature_noise(&[0.0, 0.0], &[0.25, 0.0, 0.0, 0.25])
            .unwrap();
        assert_eq!(noisy.predict(&x, 0.0).unwrap().class, 0);
        assert_eq!(noisy.classes()[0].cov, vec![0.29, 0.0, 0.0, 0.29]);
        // the shift moves the means, the curves stay
        let shifted = m.with_feature_noise(&[1.0, -2.0], &[0.0; 4]).unwrap();
        assert_eq!(shifted.classes()[1].mean, vec![4.0, -2.0]);
        assert_eq!(shifted.classes()[1].theta, m.classes()[1].theta);
        assert_eq!(shifted.slip_curve_pct(1, 5.0), m.slip_curve_pct(1, 5.0));
        // wrong shapes and NaN are refused
        assert!(m.with_feature_noise(&[0.0], &[0.0; 4]).is_err());
        assert!(m.with_feature_noise(&[0.0, f64::NAN], &[0.0; 4]).is_err());
    }

    #[test]
    fn beyond_its_slopes_a_curve_follows_the_trend_only_where_it_falls_downhill() {
        let mut m = toy();
        // Class 0: slip = 2 * slope over [-4, 8] deg; trend: slip = 3 * slope over [-9, 20].
        m.file.classes[0].theta = vec![60.0, 0.0, 0.0, 0.0, 0.0, -20.0];
        m.set_slope_ranges(&[[-4.0, 8.0], [0.0, 1.0]]);
        let rising = SlipTrend {
            theta: vec![90.0, 0.0, 0.0, 0.0, 0.0, -30.0],
            slope_range_deg: [-9.0, 20.0],
            rate_pct_per_deg: 0.0,
        };
        m.set_trend(Some(rising)).unwrap();
        let at = |m: &SlipModel, s: f64| m.slip_curve_pct(0, s);
        assert!((at(&m, 5.0) - 10.0).abs() < 1e-9, "inside: the class's own");
        assert!((at(&m, 12.0) - 28.0).abs() < 1e-9, "16 + 3 x 4");
        assert!(
            (at(&m, 25.0) - 52.0).abs() < 1e-9,
            "trend read up to 20 deg"
        );
        assert!(
            (at(&m, -20.0) + 23.0).abs() < 1e-9,
            "-8 - 3 x 5: falls downhill"
        );
        // Beyond the trend's own slopes it goes on at its mean rate.
        let mut rate = m.trend().cloned().unwrap();
        rate.rate_pct_per_deg = 2.0;
        m.set_trend(Some(rate)).unwrap();
        assert!((at(&m, 25.0) - 62.0).abs() < 1e-9, "52 + 2 x 5");
        assert!((at(&m, -20.0) + 45.0).abs() < 1e-9, "-23 - 2 x 11");
        assert!(
            (at(&m, 12.0) - 28.0).abs() < 1e-9,
            "inside the trend: its curve"
        );
        // A trend that falls uphill (rises downhill) is not followed: held.
        let falling = SlipTrend {
            theta: vec![-90.0, 0.0, 0.0, 0.0, 0.0, 30.0],
            slope_range_deg: [-10.0, 20.0],
            rate_pct_per_deg: 0.0,
        };
        m.set_trend(Some(falling)).unwrap();
        assert!((at(&m, 12.0) - 16.0).abs() < 1e-9);
        assert!((at(&m, -6.0) + 8.0).abs() < 1e-9);
        // Invalid trends are refused and leave the model as it was.
        let bad = SlipTrend {
            theta: vec![f64::NAN; 6],
            slope_range_deg: [-10.0, 20.0],
            rate_pct_per_deg: 0.0,
        };
        assert!(m.set_trend(Some(bad)).is_err());
        let negative_rate = SlipTrend {
            theta: vec![0.0; 6],
            slope_range_deg: [-10.0, 20.0],
            rate_pct_per_deg: -1.0,
        };
        assert!(m.set_trend(Some(negative_rate)).is_err());
        assert!((at(&m, 12.0) - 16.0).abs() < 1e-9);
    }

    #[test]
    fn beyond_range_is_the_posterior_weighted_distance_above_the_trained_slopes() {
        let mut m = toy();
        m.set_slope_ranges(&[[-4.0, 8.0], [0.0, 12.0]]);
        // Features at class 0's mean: P(0 | x) close to 1 (class 1 is 3 sigma away).
        let inside = m.predict(&[0.0, 0.0], 5.0).unwrap();
        assert_eq!(inside.beyond_range_deg, 0.0);
        let p = m.predict(&[0.0, 0.0], 11.0).unwrap();
        let mut probs = [0.0; 2];
        m.class_probs(&[0.0, 0.0], &mut probs).unwrap();
        assert!((p.beyond_range_deg - probs[0] * 3.0).abs() < 1e-9, "{p:?}");
        assert!(p.beyond_range_deg > 2.9);
        let above = m.predict(&[3.0, 0.0], 14.0).unwrap();
        m.class_probs(&[3.0, 0.0], &mut probs).unwrap();
        let want = probs[0] * 6.0 + probs[1] * 2.0;
        assert!((above.beyond_range_deg - want).abs() < 1e-9, "{above:?}");
        // Below the trained slopes slip falls: not counted.
        assert_eq!(m.predict(&[3.0, 0.0], -20.0).unwrap().beyond_range_deg, 0.0);
        // Without ranges (models saved before them) nothing counts as beyond.
        assert_eq!(
            toy().predict(&[0.0, 0.0], 40.0).unwrap().beyond_range_deg,
            0.0
        );
    }

    #[test]
    fn curves_are_not_extrapolated_beyond_the_training_slopes() {
        let mut m = toy();
        // Class 0: slip = 2 * slope (linear in u = (y + 10) / 30 => theta_u = 60, const = 20).
        m.file.classes[0].theta = vec![60.0, 0.0, 0.0, 0.0, 0.0, -20.0];
        assert!((m.slip_curve_pct(0, 12.0) - 24.0).abs() < 1e-9);
        m.set_slope_ranges(&[[-4.0, 8.0], [0.0, 1.0]]);
        assert!(
            (m.slip_curve_pct(0, 5.0) - 10.0).abs() < 1e-9,
            "inside the range"
        );
        assert!(
            (m.slip_curve_pct(0, 12.0) - 16.0).abs() < 1e-9,
            "above: read at 8 deg"
        );
        assert!(
            (m.slip_curve_pct(0, -20.0) + 8.0).abs() < 1e-9,
            "below: read at -4 deg"
        );
        let p = m.predict(&[0.0, 0.0], 30.0).unwrap();
        assert_eq!(p.class, 0);
        assert!((p.slip_pct - 16.0).abs() < 1e-9);
        // The range survives JSON; a model file without it still loads (no limit).
        let back = SlipModel::from_json(&m.to_json().unwrap()).unwrap();
        assert_eq!(back.classes()[0].slope_range_deg, Some([-4.0, 8.0]));
        assert_eq!(toy().classes()[0].slope_range_deg, None);
    }

    #[test]
    fn json_round_trip() {
        let m = toy();
        let back = SlipModel::from_json(&m.to_json().unwrap()).unwrap();
        assert_eq!(m, back);
        let p = back.predict(&[3.0, 0.0], 4.0).unwrap();
        assert_eq!(p.class, 1);
        assert!((p.slip_pct - 25.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_wrong_version() {
        let text = toy()
            .to_json()
            .unwrap()
            .replace("\"version\": 1", "\"version\": 2");
        assert!(matches!(
            SlipModel::from_json(&text),
            Err(LearnError::ModelVersion {
                found: 2,
                supported: 1
            })
        ));
    }

    #[test]
    fn rejects_wrong_shape() {
        let mut v: serde_json::Value = serde_json::from_str(&toy().to_json().unwrap()).unwrap();
        v["classes"][0]["theta"] = serde_json::json!([1.0, 2.0]);
        let err = SlipModel::from_json(&v.to_string()).unwrap_err();
        assert!(matches!(err, LearnError::ModelShape { .. }), "{err}");
        assert!(err.to_string().contains("theta 2 (want 6)"), "{err}");
        let mut v: serde_json::Value = serde_json::from_str(&toy().to_json().unwrap()).unwrap();
        v["classes"][1]["cov"] = serde_json::json!([1.0, 2.0, 2.0, 1.0]);
        assert!(matches!(
            SlipModel::from_json(&v.to_string()),
            Err(LearnError::ModelShape { .. })
        ));
        assert!(matches!(
            SlipModel::from_json("{not json"),
            Err(LearnError::Json(_))
        ));
    }

    #[test]
    fn predictive_std_is_mixture_std() {
        let m = toy();
        // Half-way between the classes: P = 1/2 each by symmetry in x0 only if covs equal; use class probs.
        let mut pr = [0.0; 2];
        m.class_probs(&[1.5, 0.0], &mut pr).unwrap();
        let p = m.predict(&[1.5, 0.0], 0.0).unwrap();
        let mean = pr[0] * 5.0 + pr[1] * 25.0;
        let var = pr[0] * (4.0 + 25.0) + pr[1] * (9.0 + 625.0) - mean * mean;
        assert!((p.slip_mean_pct - mean).abs() < 1e-9);
        assert!((p.slip_std_pct - var.sqrt()).abs() < 1e-9);
        assert!((pr[0] + pr[1] - 1.0).abs() < 1e-12);
        assert!(m.predict(&[1.0], 0.0).is_err());
    }
}
