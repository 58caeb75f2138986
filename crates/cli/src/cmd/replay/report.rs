//! report.json of a replay (metrics, scenario and costmap scores, timing) and its printed summary.

use serde_json::json;
use slipmap_pipeline::{Params, Pipeline};

use super::{mean, percentile, rms, round, scenarios, truth_of, ReplayRun};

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
        "view_noise_pairs_per_band": pipeline.view_noise().pairs_per_band(),
        "interval": interval_json(pipeline),
        "plots": {
            "slip_curves.png": "left: measured slip (%, y, -20..100) vs slope (deg, x, -20..20) per sample, coloured by learnt class, with the learnt curves; right: the same samples coloured by true terrain with the true curves",
            "costmap.png": "left: predicted slip of the final window (0 % black .. 100 % white, unknown blue); right: true slip-curve value at the true slope per cell, same scale, odom x to the right, y up",
            "clusters.png": "appearance features (f0 on x, f1 on y) of every sample, coloured by learnt class, with each class's mean",
            "reliability.png": "reliability diagram of the slip intervals on the rover's traversals: nominal coverage (x, 0..100 %; grey lines at 50, 80, 90, 95) against the share of traversals whose measured slip the calibrated interval in use held (y, 0..100 %), the diagonal is calibrated",
        },
    })
}

/// The slip intervals tested on the rover's own traversals (prequential: each traversal against
/// the calibrated interval in use when base_link entered its cell).
fn interval_json(pipeline: &Pipeline) -> serde_json::Value {
    let c = pipeline.calibration();
    let levels = slipmap_pipeline::calibration::RELIABILITY_LEVELS;
    let reliability = c.reliability_pct().map(|r| {
        levels
            .iter()
            .zip(r)
            .map(|(n, o)| json!({"nominal_pct": round(100.0 * n, 1), "observed_pct": round(o, 2)}))
            .collect::<Vec<_>>()
    });
    json!({
        "nominal_pct": round(100.0 * pipeline.params().interval_coverage, 1),
        "traversals": c.n_pairs(),
        "coverage_pct": c.coverage_pct().map(|v| round(v, 2)),
        "uncalibrated_coverage_pct": c.nominal_coverage_pct().map(|v| round(v, 2)),
        "mean_width_pct": c.mean_width_pct().map(|v| round(v, 2)),
        "reliability": reliability,
        "by_range_band": c.by_band().iter().map(|b| json!({
            "min_m": b.band as f64 * slipmap_pipeline::calibration::BAND_M,
            "traversals": b.traversals,
            "coverage_pct": b.coverage_pct.map(|v| round(v, 2)),
            "mean_width_pct": b.mean_width_pct.map(|v| round(v, 2)),
            "margin_pct": round(b.margin_pct, 2),
        })).collect::<Vec<_>>(),
    })
}

pub(super) fn print_summary(r: &serde_json::Value) {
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
