//! `slipmap replay BAG --params config/slipmap.yaml --out DIR`: runs a bag through the same
//! [`Pipeline`] the node uses, without DDS, and writes `DIR/outputs.mcap` (everything the node
//! would publish), `DIR/report.json` (metrics against the simulator's ground truth when the bag
//! has it) and PNG plots.
//!
//! Determinism: replay forces `deterministic_training`, so every model swap happens at a message
//! fixed by stamps (the trainer thread still runs in the background, and the pipeline waits for it
//! only at the swap point when it is late). Two replays of the same bag give byte-identical
//! outputs.mcap; report.json too except for the three wall-clock figures (`realtime_factor`,
//! `frame_ms_median`, `frame_ms_p99`), which `--no-timing` writes as null.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde_json::json;
use slipmap_bag::{BagReader, BagWriter, QosProfile, WriterOptions};
use slipmap_learn::{matched_class_error_pct, slip_mae_pct, Scenario, SlipDataset};
use slipmap_msgs::grid_map_msgs::GridMap;
use slipmap_msgs::slipmap_msgs::{SlipSample, TerrainCurves};
use slipmap_msgs::std_msgs::Float32MultiArray;
use slipmap_pipeline::{em_params, DropReason, Input, Output, OutputMsg, Params, Pipeline};
// Ground truth topics written by the simulator.
use slipmap_sim::topics::{TRUTH_CURVES, TRUTH_GRID, TRUTH_SAMPLES, TRUTH_SLIP, TRUTH_SLIP_LABELS};

use crate::plots;

/// Command-line arguments of `slipmap replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input bag (rosbag2 folder or .mcap file).
    pub bag: PathBuf,
    /// ROS 2 params file (`slipmap: ros__parameters: ...`); defaults when absent.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Parameter overrides `name:=value` (as `-p` on the ROS 2 command line).
    #[arg(short = 'p', long = "param")]
    pub overrides: Vec<String>,
    /// Output folder (outputs.mcap, report.json, plots).
    #[arg(long)]
    pub out: PathBuf,
    /// Play at this multiple of real time (0 = as fast as possible).
    #[arg(long, default_value_t = 0.0)]
    pub realtime_factor: f64,
    /// Data directory (sample log, model snapshots); default OUT/data. Reused across runs.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Write the wall-clock figures of report.json as null (byte-identical reports).
    #[arg(long)]
    pub no_timing: bool,
    /// Stop after this many seconds of bag time (0 = whole bag).
    #[arg(long, default_value_t = 0.0)]
    pub max_seconds: f64,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Also write the samples as a sample table (CSV for `slipmap eval`/`train`), with the true
    /// terrain and noise-free slip when the bag has the simulator's truth
    #[arg(long, value_name = "FILE")]
    pub table: Option<PathBuf>,
}

/// Loads params from a file plus overrides (shared with the bench).
pub fn load_params(path: Option<&Path>, overrides: &[String]) -> anyhow::Result<Params> {
    let mut p = match path {
        Some(p) => Params::from_ros_yaml_file(p)
            .with_context(|| format!("reading params {}", p.display()))?,
        None => Params::default(),
    };
    for o in overrides {
        let (k, v) = o
            .split_once(":=")
            .or_else(|| o.split_once('='))
            .with_context(|| format!("override `{o}`: expected name:=value"))?;
        p.set(k.trim(), v.trim())?;
    }
    p.check()?;
    Ok(p)
}

/// Everything a replay collects.
#[derive(Default)]
pub struct ReplayRun {
    /// Samples the pipeline created (this run).
    pub samples: Vec<SlipSample>,
    /// Simulator truth samples, one per cell left.
    pub truth_samples: Vec<SlipSample>,
    /// Simulator instantaneous truth (20 Hz), in stamp order.
    pub truth_ticks: Vec<TruthTick>,
    /// Simulator truth curves.
    pub truth_curves: Option<TerrainCurves>,
    /// Simulator truth grid.
    pub truth_grid: Option<GridMap>,
    /// Wall time per stereo frame handled (ms).
    pub frame_ms: Vec<f64>,
    /// Bag time span (s).
    pub bag_s: f64,
    /// Wall time (s).
    pub wall_s: f64,
    /// Number of outputs written.
    pub n_outputs: u64,
    /// Costmaps published.
    pub n_costmaps: u64,
    /// Models published.
    pub n_models: u64,
    /// Simulator truth records skipped because their class is not a valid id (see
    /// [`class_id`]): a corrupt or foreign bag.
    pub truth_bad_class: u64,
}

/// Runs a bag through a pipeline, writing outputs to `writer` if given.
pub fn run_bag(
    bag: &Path,
    pipeline: &mut Pipeline,
    mut writer: Option<&mut BagWriter>,
    realtime_factor: f64,
    max_seconds: f64,
    progress: bool,
) -> anyhow::Result<ReplayRun> {
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let total = reader.metadata().map(|m| m.message_count).unwrap_or(0);
    let bar = if progress && total > 0 {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} msgs ({per_sec}, eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(b)
    } else {
        None
    };
    let mut run = ReplayRun::default();
    let mut topics_added: BTreeMap<String, ()> = BTreeMap::new();
    let t_wall = Instant::now();
    let mut t0_bag: Option<u64> = None;
    let mut last_bag = 0u64;
    let params = pipeline.params().clone();
    let mut emit = |outs: Vec<Output>,
                    run: &mut ReplayRun,
                    writer: &mut Option<&mut BagWriter>|
     -> anyhow::Result<()> {
        for o in outs {
            run.n_outputs += 1;
            match &o.message {
                OutputMsg::Sample(s) => run.samples.push(s.clone()),
                OutputMsg::Costmap(_) => run.n_costmaps += 1,
                OutputMsg::Model(_) => run.n_models += 1,
                _ => {}
            }
            if let Some(w) = writer.as_deref_mut() {
                if !topics_added.contains_key(&o.topic) {
                    let qos = if o.message.latched() {
                        QosProfile::latched()
                    } else {
                        QosProfile::default()
                    };
                    w.add_topic_raw(
                        &o.topic,
                        o.message.type_name(),
                        o.message.schema_text(),
                        qos,
                    )?;
                    topics_added.insert(o.topic.clone(), ());
                }
                let bytes = o.message.encode_cdr()?;
                w.write_raw(&o.topic, o.stamp_ns.max(0) as u64, &bytes)?;
            }
        }
        Ok(())
    };
    for msg in reader.messages(None)? {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("bag ends with an error (truncated?): {e}");
                break;
            }
        };
        if let Some(b) = &bar {
            b.inc(1);
        }
        let t = msg.log_time_ns;
        let t0 = *t0_bag.get_or_insert(t);
        if max_seconds > 0.0 && (t.saturating_sub(t0)) as f64 * 1e-9 > max_seconds {
            break;
        }
        last_bag = last_bag.max(t);
        if realtime_factor > 0.0 {
            let due = Duration::from_secs_f64(t.saturating_sub(t0) as f64 * 1e-9 / realtime_factor);
            let el = t_wall.elapsed();
            if due > el {
                std::thread::sleep(due - el);
            }
        }
        match &*msg.topic {
            TRUTH_SAMPLES => {
                if let Ok(s) = msg.decode::<SlipSample>() {
                    if s.features.len() >= 2 && class_id(s.features[0]).is_none() {
                        run.truth_bad_class += 1;
                    } else {
                        run.truth_samples.push(s);
                    }
                }
                continue;
            }
            TRUTH_SLIP => {
                if let Ok(a) = msg.decode::<Float32MultiArray>() {
                    match TruthTick::from_values(t as i64, &a.data) {
                        Ok(tick) => run.truth_ticks.push(tick),
                        Err(BadTick::Class) => run.truth_bad_class += 1,
                        Err(BadTick::Value) => {}
                    }
                }
                continue;
            }
            TRUTH_CURVES => {
                run.truth_curves = msg.decode::<TerrainCurves>().ok();
                continue;
            }
            TRUTH_GRID => {
                run.truth_grid = msg.decode::<GridMap>().ok();
                continue;
            }
            _ => {}
        }
        let input = match Input::decode(&params, &msg.topic, &msg.data) {
            Ok(i) => i,
            Err(DropReason::UnknownTopic) => continue,
            Err(r) => {
                pipeline.count_drop(r);
                continue;
            }
        };
        let is_frame = matches!(
            input,
            Input::LeftImage(_) | Input::RightImage(_) | Input::Disparity(_)
        );
        let t_msg = Instant::now();
        let outs = pipeline.handle(input, t as i64);
        let ms = t_msg.elapsed().as_secs_f64() * 1e3;
        if is_frame
            && outs
                .iter()
                .any(|o| matches!(o.message, OutputMsg::Costmap(_)))
        {
            run.frame_ms.push(ms);
        }
        emit(outs, &mut run, &mut writer)?;
    }
    let tail = pipeline.flush_training();
    emit(tail, &mut run, &mut writer)?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    run.wall_s = t_wall.elapsed().as_secs_f64();
    run.bag_s = t0_bag
        .map(|t0| last_bag.saturating_sub(t0) as f64 * 1e-9)
        .unwrap_or(0.0);
    Ok(run)
}

/// Runs `slipmap replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut params = load_params(args.params.as_deref(), &args.overrides)?;
    params.deterministic_training = true;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let data_dir = args
        .data_dir
        .clone()
        .unwrap_or_else(|| args.out.join("data"));
    let mut pipeline = Pipeline::new(params.clone(), &data_dir).context("starting the pipeline")?;
    let n_reloaded = pipeline.samples().len();
    let out_bag = args.out.join("outputs.mcap");
    if out_bag.exists() {
        std::fs::remove_file(&out_bag)
            .with_context(|| format!("removing old {}", out_bag.display()))?;
    }
    let mut writer = BagWriter::create(&out_bag, WriterOptions::default())?;
    let run = run_bag(
        &args.bag,
        &mut pipeline,
        Some(&mut writer),
        args.realtime_factor,
        args.max_seconds,
        !args.quiet,
    )?;
    writer.finish()?;
    if let Some(path) = &args.table {
        let n = super::replay_table::write_table(path, &run)?;
        tracing::info!("wrote {n} samples to {}", path.display());
    }
    let costmap = score_costmaps(&args.bag, &out_bag, &params, &run);
    let mut report = build_report(&params, &pipeline, &run, n_reloaded, !args.no_timing);
    if let Some(r) = report.as_object_mut() {
        let v = costmap.as_ref().map(|s| s.to_json());
        r.insert("costmap".into(), v.unwrap_or(serde_json::Value::Null));
    }
    let text = serde_json::to_string_pretty(&report)? + "\n";
    std::fs::write(args.out.join("report.json"), &text).context("writing report.json")?;
    if let Err(e) = plots::write_all(&args.out, &pipeline, &run) {
        tracing::warn!("plots not written: {e:#}");
    }
    print_summary(&report);
    if let Some(s) = &costmap {
        print!("{}", s.table());
    }
    Ok(())
}

/// The costmap score (`slipmap score`) of this replay's costmaps when the bag has the truth
/// grid and curves; a failure is logged, not fatal (the report's `costmap` is then null).
fn score_costmaps(
    bag: &Path,
    outputs: &Path,
    params: &Params,
    run: &ReplayRun,
) -> Option<crate::score::CostmapScore> {
    if run.truth_grid.is_none() || run.truth_curves.is_none() || run.n_costmaps == 0 {
        return None;
    }
    crate::cmd::score::score_bags(outputs, bag, params, None)
        .map_err(|e| tracing::warn!("costmap score not computed: {e:#}"))
        .ok()
}

fn rms(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

/// Mean of `v` (the signed bias of an error list); `None` when empty.
fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn round(x: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (x * f).round() / f
}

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
enum BadTick {
    /// The class is not a valid id (counted).
    Class,
    /// A value is missing or not finite.
    Value,
}

impl TruthTick {
    /// From the values of one message, laid out as the simulator's `TRUTH_SLIP_LABELS`.
    fn from_values(stamp_ns: i64, v: &[f32]) -> Result<Self, BadTick> {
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

fn percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let i = ((s.len() - 1) as f64 * q).round() as usize;
    Some(s[i.min(s.len() - 1)])
}

/// Smallest unsupervised - supervised difference (percentage points) for which
/// `gap_closed_pct` is reported; below it there is no gap to close and the ratio is noise.
pub const MIN_GAP_POINTS: f64 = 0.5;

/// report.json.
pub fn build_report(
    params: &Params,
    pipeline: &Pipeline,
    run: &ReplayRun,
    n_reloaded: usize,
    timing: bool,
) -> serde_json::Value {
    let mut slope_err = Vec::new();
    let mut slip_err = Vec::new();
    let mut curve_err = Vec::new();
    for s in &run.samples {
        if let Some(t) = truth_of(s, run) {
            tracing::debug!(
                target: "slipmap::truth",
                sample = s.sample_id,
                cell_ix = s.cell_ix,
                cell_iy = s.cell_iy,
                slope_deg = s.slope_deg,
                true_slope_deg = t.slope_deg,
                true_class = t.class,
                lateral_slope_deg = s.lateral_slope_deg,
                traverse_s = (s.traverse_end_stamp.to_nanos() - s.traverse_start_stamp.to_nanos())
                    as f64
                    * 1e-9,
                n_slip = s.n_slip_measurements,
                traverse_start_ns = s.traverse_start_stamp.to_nanos(),
                "sample against the simulator's truth"
            );
            slope_err.push(s.slope_deg - t.slope_deg);
            slip_err.push(s.slip_pct - t.slip_pct);
            curve_err.push(s.slip_pct - t.curve_pct);
        }
    }
    let all = pipeline.samples();
    let sc = if run.truth_samples.is_empty() && run.truth_ticks.is_empty() {
        None
    } else {
        scenarios(params, run)
    };
    let metric = |v: &serde_json::Value, k: &str| -> Option<(f64, f64, f64)> {
        let u = v.get("unsupervised")?.get(k)?.as_f64()?;
        let a = v.get("automatic")?.get(k)?.as_f64()?;
        let s = v.get("supervised")?.get(k)?.as_f64()?;
        Some((u, a, s))
    };
    let gap = sc.as_ref().map(|v| {
        let g = |k: &str| {
            metric(v, k).and_then(|(u, a, s)| {
                (u - s > MIN_GAP_POINTS).then(|| round(100.0 * (u - a) / (u - s), 2))
            })
        };
        json!({"slip_mae": g("slip_mae_pct"), "class_error": g("class_error_pct")})
    });
    let gap_points = sc.as_ref().map(|v| {
        let g = |k: &str| metric(v, k).map(|(u, _, s)| round(u - s, 3));
        json!({"slip_mae": g("slip_mae_pct"), "class_error": g("class_error_pct")})
    });
    let st = pipeline.status();
    let rt = (run.wall_s > 0.0).then(|| round(run.bag_s / run.wall_s, 2));
    let med = percentile(&run.frame_ms, 0.5).map(|x| round(x, 2));
    let p99 = percentile(&run.frame_ms, 0.99).map(|x| round(x, 2));
    json!({
        "slope_rms_deg": rms(&slope_err).map(|x| round(x, 3)),
        "slope_bias_deg": mean(&slope_err).map(|x| round(x, 3)),
        "slip_measurement_rms_pct": rms(&slip_err).map(|x| round(x, 3)),
        "slip_measurement_bias_pct": mean(&slip_err).map(|x| round(x, 3)),
        "slip_vs_curve_bias_pct": mean(&curve_err).map(|x| round(x, 3)),
        "samples": run.samples.len(),
        "samples_total": all.len(),
        "samples_reloaded": n_reloaded,
        "samples_matched_to_truth": slope_err.len(),
        "truth_bad_class": run.truth_bad_class,
        "scenarios": sc,
        "gap_closed_pct": gap,
        "gap_points": gap_points,
        "realtime_factor": if timing { json!(rt) } else { json!(null) },
        "frame_ms_median": if timing { json!(med) } else { json!(null) },
        "frame_ms_p99": if timing { json!(p99) } else { json!(null) },
        "frames": st.n_frames,
        "costmaps": run.n_costmaps,
        "models": run.n_models,
        "model_version": st.model_version,
        "bag_seconds": round(run.bag_s, 3),
        "drops": st.drops,
        "features": st.feature_kind,
        "plots": {
            "slip_curves.png": "left: measured slip (%, y, -20..100) vs slope (deg, x, -20..20) per sample, coloured by learnt class, with the learnt curves; right: the same samples coloured by true terrain with the true curves",
            "costmap.png": "left: predicted slip of the final window (0 % black .. 100 % white, unknown blue); right: true slip-curve value at the true slope per cell, same scale, odom x to the right, y up",
            "clusters.png": "appearance features (f0 on x, f1 on y) of every sample, coloured by learnt class, with each class's mean",
        },
    })
}

fn print_summary(r: &serde_json::Value) {
    let f = |v: &serde_json::Value| {
        v.as_f64()
            .map(|x| format!("{x:.2}"))
            .unwrap_or_else(|| "n/a".into())
    };
    println!(
        "samples: {}  frames: {}  models: {}  features: {}",
        r["samples"],
        r["frames"],
        r["models"],
        r["features"].as_str().unwrap_or("?")
    );
    println!(
        "slope RMS: {} deg (bias {})   slip measurement RMS: {} %",
        f(&r["slope_rms_deg"]),
        f(&r["slope_bias_deg"]),
        f(&r["slip_measurement_rms_pct"])
    );
    if let Some(sc) = r["scenarios"].as_object() {
        for (k, v) in sc {
            println!(
                "  {k:<13} class error {:>6} %   slip MAE {:>6} %",
                f(&v["class_error_pct"]),
                f(&v["slip_mae_pct"])
            );
        }
        match (
            r["gap_closed_pct"]["slip_mae"].as_f64(),
            r["gap_points"]["slip_mae"].as_f64(),
        ) {
            (Some(g), _) => println!("gap closed (slip MAE): {g:.2} %"),
            (None, Some(p)) => println!(
                "gap closed (slip MAE): n/a (supervised is only {p:.2} points better than \
                 unsupervised: no gap to close)"
            ),
            (None, None) => println!("gap closed (slip MAE): n/a"),
        }
    }
    println!(
        "speed: {}x real time, frame median {} ms, p99 {} ms",
        f(&r["realtime_factor"]),
        f(&r["frame_ms_median"]),
        f(&r["frame_ms_p99"])
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_ids_are_small_non_negative_integers() {
        assert_eq!(class_id(0.0), Some(0));
        assert_eq!(class_id(3.0), Some(3));
        assert_eq!(class_id(255.0), Some(255));
        for bad in [
            256.0,
            1e9,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -1.0,
            -0.5,
            2.5,
            f64::from(f32::MAX),
        ] {
            assert_eq!(class_id(bad), None, "{bad}");
        }
    }

    #[test]
    fn truth_ticks_with_corrupt_classes_are_refused() {
        let at = |label: &str| TRUTH_SLIP_LABELS.iter().position(|l| *l == label);
        let mut v = vec![1.0f32; TRUTH_SLIP_LABELS.len()];
        let ci = at("class_id").expect("the simulator writes class_id");
        v[ci] = 2.0;
        assert_eq!(TruthTick::from_values(0, &v).map(|t| t.class), Ok(2));
        for bad in [1e9, f32::NAN, -1.0, 0.5, 256.0] {
            v[ci] = bad;
            assert_eq!(
                TruthTick::from_values(0, &v).map(|t| t.class),
                Err(BadTick::Class),
                "{bad}"
            );
        }
        v[ci] = 1.0;
        v[at("slip_pct").expect("slip_pct")] = f32::NAN;
        assert_eq!(
            TruthTick::from_values(0, &v).map(|t| t.class),
            Err(BadTick::Value)
        );
        assert_eq!(
            TruthTick::from_values(0, &[]).map(|t| t.class),
            Err(BadTick::Value)
        );
    }

    #[test]
    fn failed_predictions_are_counted_and_left_out() {
        let truth = [(0, 10.0), (0, 20.0), (1, 30.0), (1, 40.0)];
        let predicted = [Some((1, 12.0)), None, Some((0, 30.0)), Some((0, f64::NAN))];
        for matched in [true, false] {
            let s = score_predictions(&truth, &predicted, matched);
            assert_eq!((s.n_scored, s.n_failed, s.n_bad_truth), (2, 2, 0));
            assert_eq!(s.slip_mae_pct, Some(1.0));
            let want = if matched { 0.0 } else { 100.0 };
            assert_eq!(s.class_error_pct, Some(want), "matched {matched}");
        }
        // A failed prediction carrying the old usize::MAX marker is not a panic either.
        let s = score_predictions(&truth, &[Some((usize::MAX, 1.0)); 4], true);
        assert_eq!((s.n_scored, s.n_failed), (0, 4));
        assert_eq!((s.class_error_pct, s.slip_mae_pct), (None, None));
    }

    #[test]
    fn corrupt_truth_classes_are_counted_and_left_out() {
        let truth = [
            (0, 10.0),
            (1_000_000_000, 20.0),
            (usize::MAX, 30.0),
            (1, f64::NAN),
            (1, 40.0),
        ];
        let predicted = [Some((0, 10.0)); 5];
        for matched in [true, false] {
            let s = score_predictions(&truth, &predicted, matched);
            assert_eq!((s.n_scored, s.n_failed, s.n_bad_truth), (2, 0, 3));
            assert_eq!(s.class_error_pct, Some(50.0));
            assert_eq!(s.slip_mae_pct, Some(15.0));
        }
        let s = score_predictions(&[], &[], true);
        assert_eq!((s.n_scored, s.class_error_pct), (0, None));
    }

    #[test]
    fn scenarios_of_a_run_with_corrupt_truth_do_not_panic() {
        use slipmap_msgs::builtin_interfaces::Time;
        let sample = |k: i64, class: f64| SlipSample {
            traverse_start_stamp: Time::from_nanos(k * 1_000_000_000),
            traverse_end_stamp: Time::from_nanos(k * 1_000_000_000 + 500_000_000),
            features: vec![class, 5.0 + k as f64],
            slope_deg: k as f64 % 7.0,
            slip_pct: 10.0,
            ..Default::default()
        };
        let mut run = ReplayRun::default();
        for k in 0..40 {
            run.samples.push(sample(k, 0.0));
            // corrupt class values in the truth (as a foreign simulator might write)
            let c = [1e9, f64::NAN, -1.0, 2.5, 0.0][k as usize % 5];
            run.truth_samples.push(sample(k, c));
        }
        let params = Params {
            min_train_samples: 2,
            ..Default::default()
        };
        // Only the valid truths (one in five) are used; whatever the learner makes of them,
        // no panic, and every scenario scored reports its failed predictions.
        if let Some(sc) = scenarios(&params, &run) {
            for (name, v) in sc.as_object().expect("an object") {
                assert_eq!(v["n_test"], 4, "{name}");
                assert!(v["failed_predictions"].is_u64(), "{name}");
            }
        }
        let dir = tempfile::tempdir().expect("tmp");
        let pipeline = Pipeline::new(params.clone(), dir.path()).expect("pipeline");
        let report = build_report(&params, &pipeline, &run, 0, false);
        assert_eq!(report["samples"], 40);
        assert!(truth_of(&run.samples[0], &run).is_none());
        assert_eq!(truth_of(&run.samples[4], &run).map(|t| t.class), Some(0));
    }
}
