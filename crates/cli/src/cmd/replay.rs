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
//!
//! Files: this one runs the bag through the pipeline; `replay/truth.rs` holds the simulator's
//! truth per sample and the scenario scores, `replay/report.rs` report.json and the summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use slipmap_bag::{BagReader, BagWriter, QosProfile, WriterOptions};
use slipmap_msgs::grid_map_msgs::GridMap;
use slipmap_msgs::slipmap_msgs::{SlipSample, TerrainCurves};
use slipmap_msgs::std_msgs::Float32MultiArray;
use slipmap_pipeline::{DropReason, Input, Output, OutputMsg, Params, Pipeline};
// Ground truth topics written by the simulator.
use slipmap_sim::topics::{TRUTH_CURVES, TRUTH_GRID, TRUTH_SAMPLES, TRUTH_SLIP};

use crate::plots;

mod report;
mod truth;

pub use report::build_report;
use report::print_summary;
pub use truth::truth_of;
use truth::{class_id, percentile, scenarios, BadTick, TruthTick};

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

#[cfg(test)]
mod tests {
    use super::truth::score_predictions;
    use super::*;
    use slipmap_sim::topics::TRUTH_SLIP_LABELS;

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
