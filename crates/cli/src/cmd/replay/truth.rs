//! The simulator's truth per slip sample (`/sim/truth/*` topics) and the scores of the learning
//! scenarios (automatic, unsupervised, supervised) on the run's samples.

use std::collections::BTreeMap;

use serde_json::json;
use slipmap_learn::{matched_class_error_pct, slip_mae_pct, Scenario, SlipDataset};
use slipmap_msgs::slipmap_msgs::SlipSample;
use slipmap_pipeline::{em_params, Params};
use slipmap_sim::topics::TRUTH_SLIP_LABELS;

use super::{round, ReplayRun};

/// One instantaneous simulator truth record (`/sim/truth/slip`).
#[derive(Debug, Clone, Copy)]
pub struct TruthTick {
    /// Sim time (ns).
    pub stamp_ns: i64,
    /// True slip (%) including noise and outlier events.
    pub slip_pct: f64,
    /// Noise-free curve slip (%) of the terrain at the true slope.
    pub curve_pct: f64,
    /// True longitudinal slope (deg) under the rover along its heading.
    pub slope_deg: f64,
    /// True terrain class id.
    pub class: usize,
    /// Commanded forward speed (m/s).
    pub v_cmd_mps: f64,
    /// True forward speed (m/s).
    pub v_act_mps: f64,
}

/// Largest terrain class id taken from a bag; larger values are corrupt.
pub const MAX_CLASS_ID: usize = 255;

/// The terrain class id a bag float stands for: a non-negative integer up to
/// [`MAX_CLASS_ID`]; `None` for anything else (NaN, infinite, negative, fractional, huge).
pub fn class_id(v: f64) -> Option<usize> {
    (v.is_finite() && v >= 0.0 && v <= MAX_CLASS_ID as f64 && v.fract() == 0.0)
        .then_some(v as usize)
}

/// Why a truth record was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum BadTick {
    /// The class is not a valid id (counted).
    Class,
    /// A value is missing or not finite.
    Value,
}

impl TruthTick {
    /// From the values of one message, laid out as the simulator's `TRUTH_SLIP_LABELS`.
    pub(super) fn from_values(stamp_ns: i64, v: &[f32]) -> Result<Self, BadTick> {
        let raw = |label: &str| {
            let i = TRUTH_SLIP_LABELS.iter().position(|l| *l == label)?;
            v.get(i).copied().map(f64::from)
        };
        let get = |label: &str| raw(label).filter(|x| x.is_finite()).ok_or(BadTick::Value);
        let class = class_id(raw("class_id").ok_or(BadTick::Value)?).ok_or(BadTick::Class)?;
        Ok(Self {
            stamp_ns,
            slip_pct: get("slip_pct")?,
            curve_pct: get("slip_curve_pct")?,
            slope_deg: get("slope_deg")?,
            class,
            v_cmd_mps: get("v_cmd_mps")?,
            v_act_mps: get("v_act_mps")?,
        })
    }
}

/// What the simulator says about one measured sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// True slope (deg) under the rover while it traversed the sample's cell.
    pub slope_deg: f64,
    /// True slip (%) over the same time (distance-weighted, like the measurement).
    pub slip_pct: f64,
    /// Noise-free curve slip (%): what a perfect predictor would predict.
    pub curve_pct: f64,
    /// True terrain class (the most frequent during the traversal).
    pub class: usize,
}

/// The truth for a sample over exactly its traversal interval, from the 20 Hz truth ticks (VO
/// drift shifts odom cells against true cells, so matching by time is what compares like with
/// like); falls back to the truth sample whose traversal contains the sample's mid time.
pub fn truth_of(s: &SlipSample, run: &ReplayRun) -> Option<Truth> {
    let (a, b) = (
        s.traverse_start_stamp.to_nanos(),
        s.traverse_end_stamp.to_nanos(),
    );
    let ticks = &run.truth_ticks;
    let lo = ticks.partition_point(|t| t.stamp_ns < a);
    let hi = ticks.partition_point(|t| t.stamp_ns <= b);
    let span = &ticks[lo..hi.max(lo)];
    if !span.is_empty() {
        let n = span.len() as f64;
        let cmd: f64 = span.iter().map(|t| t.v_cmd_mps).sum();
        let act: f64 = span.iter().map(|t| t.v_act_mps).sum();
        let slip_pct = if cmd.abs() > 1e-9 {
            100.0 * (cmd - act) / cmd
        } else {
            span.iter().map(|t| t.slip_pct).sum::<f64>() / n
        };
        let mut votes = BTreeMap::new();
        for t in span {
            *votes.entry(t.class).or_insert(0usize) += 1;
        }
        let class = votes
            .iter()
            .max_by_key(|(c, v)| (**v, std::cmp::Reverse(**c)))
            .map_or(0, |(c, _)| *c);
        return Some(Truth {
            slope_deg: span.iter().map(|t| t.slope_deg).sum::<f64>() / n,
            slip_pct,
            curve_pct: span.iter().map(|t| t.curve_pct).sum::<f64>() / n,
            class,
        });
    }
    let mid = (a + b) / 2;
    let truth = &run.truth_samples;
    let i = truth.partition_point(|t| t.traverse_end_stamp.to_nanos() < mid);
    let t = truth
        .get(i)
        .filter(|t| t.traverse_start_stamp.to_nanos() <= mid)?;
    if t.features.len() < 2 {
        return None;
    }
    Some(Truth {
        slope_deg: t.slope_deg,
        slip_pct: t.slip_pct,
        curve_pct: t.features[1],
        class: class_id(t.features[0])?,
    })
}

/// Class error and slip MAE of one scenario on its test cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenarioScore {
    /// Class error (%) over the scored cells (after matching unless supervised); `None` when
    /// none was scored.
    pub class_error_pct: Option<f64>,
    /// Mean absolute slip error (percentage points) over the scored cells.
    pub slip_mae_pct: Option<f64>,
    /// Cells scored.
    pub n_scored: usize,
    /// Cells whose prediction failed (or gave a class or slip that cannot be scored): left
    /// out of the metrics.
    pub n_failed: usize,
    /// Cells whose truth cannot be scored (class above [`MAX_CLASS_ID`], non-finite slip):
    /// left out of the metrics.
    pub n_bad_truth: usize,
}

/// Scores predictions (`None` = failed) against the truth (class, curve slip %) of the same
/// cells: failed predictions and unusable truths are counted and left out, never a panic.
/// `matched`: best one-to-one class matching (unsupervised scenarios) instead of plain labels.
pub fn score_predictions(
    truth: &[(usize, f64)],
    predicted: &[Option<(usize, f64)>],
    matched: bool,
) -> ScenarioScore {
    let (mut tc, mut ts, mut pc, mut ps) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut n_failed, mut n_bad_truth) = (0, 0);
    for (t, p) in truth.iter().zip(predicted) {
        if t.0 > MAX_CLASS_ID || !t.1.is_finite() {
            n_bad_truth += 1;
            continue;
        }
        match p {
            Some((c, slip)) if *c <= MAX_CLASS_ID && slip.is_finite() => {
                tc.push(t.0);
                ts.push(t.1);
                pc.push(*c);
                ps.push(*slip);
            }
            _ => n_failed += 1,
        }
    }
    let n_scored = tc.len();
    let scored = n_scored > 0;
    let ce = if matched {
        matched_class_error_pct(&tc, &pc, 0)
    } else {
        slipmap_learn::class_error_pct(&tc, &pc)
    };
    ScenarioScore {
        class_error_pct: scored.then_some(ce),
        slip_mae_pct: scored.then(|| slip_mae_pct(&ts, &ps)),
        n_scored,
        n_failed,
        n_bad_truth,
    }
}

/// Scores the three scenarios on the samples: train on the first half (stamp order), test on
/// the cells traversed later; labels and true slip from the simulator.
pub fn scenarios(params: &Params, run: &ReplayRun) -> Option<serde_json::Value> {
    let mut rows = Vec::new();
    for s in &run.samples {
        // Samples without a usable truth (a corrupt truth record was skipped) are left out.
        let Some(t) = truth_of(s, run) else {
            continue;
        };
        if s.features.iter().all(|v| v.is_finite()) && t.class <= MAX_CLASS_ID {
            rows.push((s, t.class, t.curve_pct));
        }
    }
    if rows.is_empty() || rows.len() < 2 * params.min_train_samples as usize {
        return None;
    }
    let d = rows[0].0.features.len();
    let split = rows.len() / 2;
    let build = |r: &[(&SlipSample, usize, f64)]| -> Option<SlipDataset> {
        let feats: Vec<f64> = r
            .iter()
            .flat_map(|x| x.0.features.iter().copied())
            .collect();
        let ds = SlipDataset::new(
            d,
            feats,
            r.iter().map(|x| x.0.slope_deg).collect(),
            r.iter().map(|x| x.0.slip_pct).collect(),
        )
        .ok()?;
        ds.with_labels(r.iter().map(|x| x.1).collect()).ok()
    };
    let train = build(&rows[..split])?;
    let test = &rows[split..];
    let n_classes = rows.iter().map(|r| r.1).max().unwrap_or(0) + 1;
    let mut out = serde_json::Map::new();
    for sc in Scenario::ALL {
        let mut p = em_params(params, sc);
        if sc == Scenario::Supervised {
            p.classes = slipmap_learn::ClassCount::Fixed(n_classes);
        }
        let model = match p.fit(&train) {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("scenario {sc}: {e}");
                continue;
            }
        };
        let predicted: Vec<Option<(usize, f64)>> = test
            .iter()
            .map(|r| {
                model
                    .predict(&r.0.features, r.0.slope_deg)
                    .ok()
                    .map(|pr| (pr.class, pr.slip_pct))
            })
            .collect();
        let truth: Vec<(usize, f64)> = test.iter().map(|r| (r.1, r.2)).collect();
        let score = score_predictions(&truth, &predicted, sc != Scenario::Supervised);
        if score.n_failed > 0 {
            tracing::warn!(
                "scenario {sc}: {} of {} predictions failed (left out of the metrics)",
                score.n_failed,
                test.len()
            );
        }
        out.insert(
            sc.name().to_string(),
            json!({
                "class_error_pct": score.class_error_pct.map(|x| round(x, 3)),
                "slip_mae_pct": score.slip_mae_pct.map(|x| round(x, 3)),
                "n_train": split,
                "n_test": test.len(),
                "failed_predictions": score.n_failed,
            }),
        );
    }
    Some(serde_json::Value::Object(out))
}

pub(super) fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let i = ((s.len() - 1) as f64 * q).round() as usize;
    Some(s[i.min(s.len() - 1)])
}
