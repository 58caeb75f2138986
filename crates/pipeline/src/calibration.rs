//! Online calibration of the slip intervals (DESIGN.md section 3, issue 15), from the robot's
//! own traversals.
//!
//! As a cell comes closer, the pipeline keeps the prediction made for it in each 1 m range band
//! from base_link when it is mid-band (the first at most half a band in; [`NominalQuantiles`]):
//! the costmap shows a cell all through a band, refined on the way, so the band's middle
//! stands for it (its entry, the worst, over-covered: held-out seeds 1000-1009 at 240 s,
//! 92.0 % ahead, mean width 24.1 points, against 91.7 %, 23.3 mid-band); when base_link's
//! traverse of the cell becomes a sample, the measured slip tests every one of them: a
//! prediction from 5 m ahead is as much a prediction "before the wheels reached it" as one
//! from 1 m, and a worse one (stereo slope and appearance are noisier far away). The test is a conformal score: with the
//! prediction's nominal central interval `[lo, hi]` at coverage `c` (the model's predictive
//! distribution, [`slipmap_learn::SlipDistribution`]), `s = max(lo - z, z - hi)` (points;
//! `s <= 0` exactly when the nominal interval holds the slip `z`). A cell's published interval
//! is its nominal one widened on both sides by its range band's margin `e_b`, the weighted `c`
//! quantile of the band's recent scores: `[lo - e_b, hi + e_b]` (conformalized quantile
//! regression, Romano et al. 2019, split by range), so an over-confident model gets wider
//! intervals and an under-confident one narrower (`e < 0`), keeping the shape (class mixture,
//! skew, extrapolation) the model gives each cell. An additive margin, not a stretch of the
//! interval or a re-reading of the model at calibrated levels: the measured errors are
//! heavy-tailed (a misclassified cell), and those would multiply the already wide intervals of
//! uncertain cells (measured on tuning seed 4 with one pooled band: mean width ahead 53 points
//! stretched, 37 re-read at calibrated levels, 31 with the margin).
//!
//! Recent traversals weigh more (half-life [`HALF_LIFE_PAIRS`]: the model and the terrain
//! change, and consecutive samples are correlated). Each band's margin is shrunk towards the
//! margin of all bands pooled as if that had [`PRIOR_PAIRS`] pairs, and the pooled one towards 0
//! (the nominal interval), so a band with few pairs borrows from the others. The
//! `cost_quantile` `q` is calibrated the same way, one-sided: `s = z - Q(q)`. Pooled over
//! classes: the learnt class ids change with every retraining, so per-class scores would mix
//! terrains; each class's own spread is already in the model.
//!
//! Every pair is appended to `data_dir/calibration.jsonl` as it is made (one JSON line, flushed:
//! a kill -9 loses none; a torn last line is skipped and counted), reloaded with
//! `load_on_start`, deleted by `reset`. Each pair also records whether the intervals in use when
//! it was made (nominal 50/80/90/95 % and `interval_coverage`) held its slip: the prequential
//! coverage the status, /diagnostics and report.json give.

use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use slipmap_learn::SlipDistribution;

use crate::error::{PipelineError, Result};

/// File of the calibration pairs in the data directory.
pub const FILE_NAME: &str = "calibration.jsonl";
/// Half-life (pairs of a band) of a pair's weight in the calibration.
pub const HALF_LIFE_PAIRS: f64 = 300.0;
/// Pairs' worth of weight the pooled margin has in a band's margin (and 0, the nominal
/// interval, in the pooled one).
pub const PRIOR_PAIRS: f64 = 10.0;
/// Pairs kept in memory (older ones weigh little against the newest).
pub const MAX_PAIRS: usize = 8000;
/// Nominal coverages of the reliability diagram.
pub const RELIABILITY_LEVELS: [f64; 4] = [0.5, 0.8, 0.9, 0.95];
/// Width (m) of a range band.
pub const BAND_M: f64 = 1.0;
/// Range bands: 0-1 m, 1-2 m, ..., the last one open-ended.
pub const N_BANDS: usize = 8;

/// The range band of a cell at horizontal range `range_m` (m) from base_link.
pub fn band_of(range_m: f64) -> usize {
    if range_m.is_finite() && range_m > 0.0 {
        ((range_m / BAND_M) as usize).min(N_BANDS - 1)
    } else {
        0
    }
}

/// The quantiles of one prediction that a measured slip is later tested against.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NominalQuantiles {
    /// Range band the prediction was made in.
    pub band: u8,
    /// Nominal central intervals `[lo, hi]` (%) at `RELIABILITY_LEVELS`.
    pub reliability: [[f64; 2]; 4],
    /// Nominal central interval (%) at `interval_coverage`.
    pub interval: [f64; 2],
    /// The `cost_quantile` (%; 0 when the costmap publishes the mean).
    pub cost: f64,
    /// The median (%).
    pub median: f64,
}

/// One test of a prediction: a traversed cell's measured slip against a prediction made for it
/// on the way.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CalibrationPair {
    /// Sample id.
    pub sample_id: u64,
    /// Sample stamp (ns).
    pub stamp_ns: i64,
    /// Range band the prediction was made in.
    pub band: u8,
    /// Measured slip (%).
    pub slip_pct: f64,
    /// `interval_coverage` and `cost_quantile` the scores were computed for.
    pub levels: [f64; 2],
    /// Conformal scores (points): at `RELIABILITY_LEVELS`, at `interval_coverage`, and the
    /// one-sided score of the `cost_quantile` (0 when the costmap publishes the mean).
    pub scores: [f64; 6],
    /// Whether the calibrated intervals in use held the slip: bit i for
    /// `RELIABILITY_LEVELS[i]`, bit 4 for `interval_coverage`.
    pub covered: u8,
    /// Width (points) of the `interval_coverage` interval in use.
    pub width_pct: f64,
    /// Width (points) of the model's nominal `interval_coverage` interval.
    #[serde(default)]
    pub nominal_width_pct: f64,
    /// The model's nominal interval and median (%).
    #[serde(default)]
    pub nominal_pct: [f64; 3],
}

/// Margins (points) the model's nominal intervals are widened by, per range band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scales {
    /// `interval_coverage` (0..1).
    pub coverage: f64,
    /// `cost_quantile` (0: the mean).
    pub cost_quantile: f64,
    /// Margin of the `interval_coverage` interval per band.
    pub interval: [f64; N_BANDS],
    /// Margin added to the `cost_quantile` per band.
    pub cost: [f64; N_BANDS],
    /// Margins of the reliability diagram's nominal coverages per band.
    pub reliability: [[f64; 4]; N_BANDS],
}

/// Nominal central interval of `d` at `coverage`.
fn nominal(d: &SlipDistribution, coverage: f64) -> [f64; 2] {
    let tail = 0.5 * (1.0 - coverage);
    [d.quantile(tail), d.quantile(1.0 - tail)]
}

/// The interval widened by `e` on both sides (never narrower than a point at its centre).
fn widen([lo, hi]: [f64; 2], e: f64) -> [f64; 2] {
    let e = e.max(-0.5 * (hi - lo));
    [lo - e, hi + e]
}

fn score([lo, hi]: [f64; 2], z: f64) -> f64 {
    (lo - z).max(z - hi)
}

impl Scales {
    /// The quantiles of `d` to test later, for a prediction in range band `band`.
    pub fn nominal_quantiles(&self, d: &SlipDistribution, band: usize) -> NominalQuantiles {
        NominalQuantiles {
            band: band.min(N_BANDS - 1) as u8,
            reliability: RELIABILITY_LEVELS.map(|c| nominal(d, c)),
            interval: nominal(d, self.coverage),
            cost: if self.cost_quantile > 0.0 {
                d.quantile(self.cost_quantile)
            } else {
                0.0
            },
            median: d.quantile(0.5),
        }
    }

    /// The calibrated slip interval `[lo, hi]` (%) of `d` for a cell in range band `band`.
    pub fn interval_pct(&self, d: &SlipDistribution, band: usize) -> [f64; 2] {
        widen(
            nominal(d, self.coverage),
            self.interval[band.min(N_BANDS - 1)],
        )
    }

    /// The calibrated `cost_quantile` of `d` (%) for a cell in range band `band`.
    pub fn cost_pct(&self, d: &SlipDistribution, band: usize) -> f64 {
        d.quantile(self.cost_quantile) + self.cost[band.min(N_BANDS - 1)]
    }
}

/// Prequential counts of one band (or all).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Counts {
    n: u64,
    covered: [u64; 5],
    width_sum_pct: f64,
    /// Pairs the model's nominal `interval_coverage` interval held (before calibration).
    nominal: u64,
}

impl Counts {
    fn add(&mut self, p: &CalibrationPair) {
        self.n += 1;
        for (i, n) in self.covered.iter_mut().enumerate() {
            *n += u64::from((p.covered >> i) & 1);
        }
        self.width_sum_pct += p.width_pct;
        self.nominal += u64::from(p.scores[4] <= 0.0);
    }
}

/// Coverage so far of one range band's predictions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BandCoverage {
    /// Band index (`band * BAND_M` .. `(band + 1) * BAND_M` m).
    pub band: usize,
    /// Pairs of the band.
    pub traversals: u64,
    /// Share (%) the `interval_coverage` interval in use held.
    pub coverage_pct: Option<f64>,
    /// Mean width (points) of those intervals.
    pub mean_width_pct: Option<f64>,
    /// The band's margin now (points).
    pub margin_pct: f64,
}

/// The calibration pairs and the margins they give.
#[derive(Debug, Clone)]
pub struct Calibration {
    pairs: VecDeque<CalibrationPair>,
    scales: Scales,
    total: Counts,
    by_band: [Counts; N_BANDS],
}

impl Calibration {
    /// No pairs: the nominal intervals for `coverage` (0..1) and `cost_quantile` (0: the mean).
    pub fn new(coverage: f64, cost_quantile: f64) -> Self {
        Calibration {
            pairs: VecDeque::new(),
            scales: Scales {
                coverage,
                cost_quantile,
                interval: [0.0; N_BANDS],
                cost: [0.0; N_BANDS],
                reliability: [[0.0; 4]; N_BANDS],
            },
            total: Counts::default(),
            by_band: [Counts::default(); N_BANDS],
        }
    }

    /// The file of the pairs in `data_dir`.
    pub fn path(data_dir: &Path) -> PathBuf {
        data_dir.join(FILE_NAME)
    }

    /// Reloads the pairs from `data_dir` (none when there is no file). Lines that do not parse
    /// (a torn last line after a kill) are skipped: their count is returned.
    pub fn load(data_dir: &Path, coverage: f64, cost_quantile: f64) -> Result<(Self, u64)> {
        let mut c = Calibration::new(coverage, cost_quantile);
        let path = Self::path(data_dir);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((c, 0)),
            Err(source) => {
                return Err(PipelineError::File {
                    path: path.display().to_string(),
                    source,
                })
            }
        };
        let mut bad = 0u64;
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            match serde_json::from_str::<CalibrationPair>(line) {
                Ok(p)
                    if p.scores.iter().all(|s| !s.is_nan())
                        && p.slip_pct.is_finite()
                        && usize::from(p.band) < N_BANDS =>
                {
                    c.push(p)
                }
                _ => bad += 1,
            }
        }
        c.update_scales();
        Ok((c, bad))
    }

    /// The margins now in use.
    pub fn scales(&self) -> Scales {
        self.scales
    }

    /// The pairs kept (the newest [`MAX_PAIRS`]), oldest first.
    pub fn pairs(&self) -> impl Iterator<Item = &CalibrationPair> {
        self.pairs.iter()
    }

    /// Pairs made so far (including reloaded ones).
    pub fn n_pairs(&self) -> u64 {
        self.total.n
    }

    /// Percentage of pairs whose slip the `interval_coverage` interval in use held (None
    /// before the first pair).
    pub fn coverage_pct(&self) -> Option<f64> {
        let t = &self.total;
        (t.n > 0).then(|| 100.0 * t.covered[4] as f64 / t.n as f64)
    }

    /// Percentage of pairs whose slip the model's nominal (uncalibrated) `interval_coverage`
    /// interval held.
    pub fn nominal_coverage_pct(&self) -> Option<f64> {
        let t = &self.total;
        (t.n > 0).then(|| 100.0 * t.nominal as f64 / t.n as f64)
    }

    /// Mean width (points) of the `interval_coverage` intervals the pairs were tested with.
    pub fn mean_width_pct(&self) -> Option<f64> {
        let t = &self.total;
        (t.n > 0).then(|| t.width_sum_pct / t.n as f64)
    }

    /// Observed coverage (%) of each nominal coverage in [`RELIABILITY_LEVELS`].
    pub fn reliability_pct(&self) -> Option<[f64; 4]> {
        let t = &self.total;
        (t.n > 0).then(|| {
            let mut r = [0.0; 4];
            for (o, n) in r.iter_mut().zip(&t.covered) {
                *o = 100.0 * *n as f64 / t.n as f64;
            }
            r
        })
    }

    /// Coverage so far per range band (bands with pairs).
    pub fn by_band(&self) -> Vec<BandCoverage> {
        self.by_band
            .iter()
            .enumerate()
            .filter(|(_, c)| c.n > 0)
            .map(|(b, c)| BandCoverage {
                band: b,
                traversals: c.n,
                coverage_pct: Some(100.0 * c.covered[4] as f64 / c.n as f64),
                mean_width_pct: Some(c.width_sum_pct / c.n as f64),
                margin_pct: self.scales.interval[b],
            })
            .collect()
    }

    /// Tests the predictions `before` made for a cell on the way (one per range band) with the
    /// sample's measured slip, keeps the pairs, appends them to `data_dir`'s file and updates
    /// the margins. The pairs are kept in memory even when the file cannot be written (the
    /// error says why).
    pub fn record(
        &mut self,
        data_dir: &Path,
        sample_id: u64,
        stamp_ns: i64,
        before: &[NominalQuantiles],
        slip_pct: f64,
    ) -> Result<()> {
        if !slip_pct.is_finite() || before.is_empty() {
            return Ok(());
        }
        let sc = self.scales;
        let mut lines = String::new();
        for q in before {
            let b = usize::from(q.band).min(N_BANDS - 1);
            let mut scores = [0.0; 6];
            let mut covered = 0u8;
            for (i, iv) in q.reliability.iter().enumerate() {
                scores[i] = score(*iv, slip_pct);
                covered |= u8::from(scores[i] <= sc.reliability[b][i]) << i;
            }
            scores[4] = score(q.interval, slip_pct);
            covered |= u8::from(scores[4] <= sc.interval[b]) << 4;
            if sc.cost_quantile > 0.0 {
                scores[5] = slip_pct - q.cost;
            }
            let [lo, hi] = widen(q.interval, sc.interval[b]);
            let pair = CalibrationPair {
                sample_id,
                stamp_ns,
                band: b as u8,
                slip_pct,
                levels: [sc.coverage, sc.cost_quantile],
                scores,
                covered,
                width_pct: hi - lo,
                nominal_width_pct: q.interval[1] - q.interval[0],
                nominal_pct: [q.interval[0], q.median, q.interval[1]],
            };
            self.push(pair);
            if let Ok(l) = serde_json::to_string(&pair) {
                lines.push_str(&l);
                lines.push('\n');
            }
        }
        self.update_scales();
        append(&Self::path(data_dir), &lines)
    }

    /// Forgets every pair and deletes the file (a reset).
    pub fn forget(&mut self, data_dir: &Path) -> Result<()> {
        *self = Calibration::new(self.scales.coverage, self.scales.cost_quantile);
        crate::persist::remove_if_present(&Self::path(data_dir))
    }

    fn push(&mut self, p: CalibrationPair) {
        self.total.add(&p);
        self.by_band[usize::from(p.band).min(N_BANDS - 1)].add(&p);
        self.pairs.push_back(p);
        if self.pairs.len() > MAX_PAIRS {
            self.pairs.pop_front();
        }
    }

    /// The weighted `level` quantile of score `k` over the pairs of `band` (all bands: None),
    /// those of other levels left out for the level-dependent scores 4 and 5, with the
    /// conformal finite-sample correction, shrunk towards `prior` as if `prior` had
    /// [`PRIOR_PAIRS`] pairs (`prior` without pairs).
    fn margin(&self, band: Option<usize>, k: usize, level: f64, prior: f64) -> f64 {
        let [cov, q] = [self.scales.coverage, self.scales.cost_quantile];
        let mut w: Vec<(f64, f64)> = Vec::new();
        let mut age = 0.0;
        for p in self.pairs.iter().rev() {
            if band.is_some_and(|b| usize::from(p.band) != b) || (k >= 4 && p.levels != [cov, q]) {
                continue;
            }
            w.push((p.scores[k], 0.5f64.powf(age / HALF_LIFE_PAIRS)));
            age += 1.0;
        }
        if w.is_empty() {
            return prior;
        }
        w.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = w.iter().map(|x| x.1).sum();
        let sq: f64 = w.iter().map(|x| x.1 * x.1).sum();
        let n_eff = total * total / sq;
        let target = (level * (1.0 + 1.0 / n_eff)).min(1.0) * total;
        let mut acc = 0.0;
        let mut raw = w[w.len() - 1].0;
        for (s, wt) in &w {
            acc += wt;
            if acc >= target {
                raw = *s;
                break;
            }
        }
        (n_eff * raw + PRIOR_PAIRS * prior) / (n_eff + PRIOR_PAIRS)
    }

    fn update_scales(&mut self) {
        let mut s = self.scales;
        let q = s.cost_quantile;
        let pooled_rel: Vec<f64> = (0..4)
            .map(|i| self.margin(None, i, RELIABILITY_LEVELS[i], 0.0))
            .collect();
        let pooled_iv = self.margin(None, 4, s.coverage, 0.0);
        let pooled_cost = if q > 0.0 {
            self.margin(None, 5, q, 0.0)
        } else {
            0.0
        };
        for b in 0..N_BANDS {
            if self.by_band[b].n == 0 {
                s.reliability[b].copy_from_slice(&pooled_rel);
                s.interval[b] = pooled_iv;
                s.cost[b] = pooled_cost;
                continue;
            }
            for (i, c) in RELIABILITY_LEVELS.iter().enumerate() {
                s.reliability[b][i] = self.margin(Some(b), i, *c, pooled_rel[i]);
            }
            s.interval[b] = self.margin(Some(b), 4, s.coverage, pooled_iv);
            s.cost[b] = if q > 0.0 {
                self.margin(Some(b), 5, q, pooled_cost)
            } else {
                0.0
            };
        }
        self.scales = s;
    }
}

fn append(path: &Path, lines: &str) -> Result<()> {
    let file_err = |source| PipelineError::File {
        path: path.display().to_string(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(file_err)?;
    f.write_all(lines.as_bytes()).map_err(file_err)?;
    f.flush().map_err(file_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gauss(mean: f64, sd: f64) -> SlipDistribution {
        SlipDistribution::new([(1.0, mean, sd)], 0.0, [0.0, 0.0])
    }

    /// Deterministic standard normal draws (Box-Muller on a fixed LCG).
    fn normals(n: usize) -> Vec<f64> {
        let mut s: u64 = 12345;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| (-2.0 * u().ln()).sqrt() * (2.0 * std::f64::consts::PI * u()).cos())
            .collect()
    }

    #[test]
    fn an_over_confident_model_gets_wider_intervals_that_cover() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Calibration::new(0.9, 0.0);
        // The model says sd 2, the truth has sd 5.
        let before = gauss(10.0, 2.0);
        let nominal = c.scales().interval_pct(&before, 0);
        for (i, z) in normals(1500).into_iter().enumerate() {
            let q = [c.scales().nominal_quantiles(&before, 0)];
            c.record(dir.path(), i as u64, i as i64, &q, 10.0 + 5.0 * z)
                .unwrap();
        }
        let [lo, hi] = c.scales().interval_pct(&before, 0);
        // A band without pairs takes the pooled margin (here all pairs are band 0's).
        let [lo5, hi5] = c.scales().interval_pct(&before, 5);
        assert!(
            (lo5 - lo).abs() < 0.2 && (hi5 - hi).abs() < 0.2,
            "{lo5} {hi5}"
        );
        // A calibrated 90 % interval of N(10, 5^2) is 10 +- 8.2.
        assert!((nominal[1] - nominal[0] - 6.6).abs() < 0.1, "{nominal:?}");
        assert!((hi - lo - 16.4).abs() < 2.0, "{lo} {hi}");
        // The prequential coverage is near 90 % (the first pairs were tested uncalibrated).
        let cov = c.coverage_pct().unwrap();
        assert!((85.0..=92.0).contains(&cov), "{cov}");
        let rel = c.reliability_pct().unwrap();
        assert!(
            rel[0] < rel[1] && rel[1] < rel[2] && rel[2] < rel[3],
            "{rel:?}"
        );
    }

    #[test]
    fn pairs_survive_a_reload_and_a_torn_line_is_counted() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = Calibration::new(0.9, 0.9);
        let g = gauss(0.0, 1.0);
        let zs = normals(400);
        for i in 0..200 {
            // band 1 sees slips of sd 3, band 4 of sd 6 (one sample tests both)
            let q = [
                c.scales().nominal_quantiles(&g, 1),
                c.scales().nominal_quantiles(&g, 4),
            ];
            c.record(dir.path(), i as u64, 0, &q[..1], 3.0 * zs[i])
                .unwrap();
            c.record(dir.path(), i as u64, 0, &q[1..], 6.0 * zs[200 + i])
                .unwrap();
        }
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(Calibration::path(dir.path()))
            .unwrap();
        f.write_all(b"{\"sample_id\": 200, \"stamp_").unwrap();
        let (back, bad) = Calibration::load(dir.path(), 0.9, 0.9).unwrap();
        assert_eq!(bad, 1);
        assert_eq!(back.n_pairs(), 400);
        assert_eq!(back.scales(), c.scales());
        assert_eq!(back.coverage_pct(), c.coverage_pct());
        // Slips of sd 3 where the model says 1: the 90 % interval (+-1.64) needs +-4.93, the
        // 90 % quantile (1.28) needs 3.84; of sd 6: +-9.87 and 7.69.
        let sc = back.scales();
        assert!((sc.interval[1] - 3.29).abs() < 0.8, "{sc:?}");
        assert!((sc.cost[1] - 2.56).abs() < 0.8, "{sc:?}");
        assert!((sc.interval[4] - 8.22).abs() < 1.6, "{sc:?}");
        assert!((sc.cost[4] - 6.41).abs() < 1.6, "{sc:?}");
        let bands = back.by_band();
        assert_eq!(bands.iter().map(|b| b.band).collect::<Vec<_>>(), [1, 4]);
        let mut back = back;
        back.forget(dir.path()).unwrap();
        assert_eq!(back.n_pairs(), 0);
        assert!(!Calibration::path(dir.path()).exists());
    }
}
