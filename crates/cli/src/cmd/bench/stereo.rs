//! `slipmap bench stereo`: times our semi-global matcher against OpenCV StereoBM and StereoSGBM
//! (python3 + opencv-python-headless, when available) on the Middlebury Motorcycle pair, at full
//! size (741x500) and on a 640x480 crop, 64 disparities, and prints error and time ratios.
//! Every method is scored with the same Middlebury metrics (invalid = bad, density reported).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};
use image::GrayImage;
use slipmap_geometry::stereo::metrics::{self, StereoMetrics};
use slipmap_geometry::{DisparityMap, SgmMatcher, SgmParams};

use crate::cmd::stereo::{load_gray, load_gt, run_timed};

/// Command-line arguments of `slipmap bench stereo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder with motorcycle_left.png, motorcycle_right.png and disp0GT.pfm.
    #[arg(
        long,
        default_value = "../shared/data/stereo/middlebury2014_motorcycle_quarter"
    )]
    pub data: PathBuf,
    /// Python interpreter with numpy and opencv-python-headless (skipped when it cannot import cv2).
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Timed runs per method (median reported), after one warm-up run.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Number of disparities.
    #[arg(long, default_value_t = 64)]
    pub num_disparities: usize,
    /// Write all rows as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

const CV_SCRIPT: &str = r#"
import sys, time, json
import numpy as np, cv2
left_p, right_p, nd, repeat, out_prefix = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
l = cv2.imread(left_p, cv2.IMREAD_GRAYSCALE); r = cv2.imread(right_p, cv2.IMREAD_GRAYSCALE)
# Settings of OpenCV's samples/cpp/stereo_match.cpp (grey input, cn = 1).
bm = cv2.StereoBM_create(numDisparities=nd, blockSize=9)
bm.setPreFilterCap(31); bm.setTextureThreshold(10); bm.setUniquenessRatio(15)
bm.setSpeckleWindowSize(100); bm.setSpeckleRange(32); bm.setDisp12MaxDiff(1)
bs = 3
sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=nd, blockSize=bs, P1=8 * bs * bs, P2=32 * bs * bs,
    disp12MaxDiff=1, preFilterCap=63, uniquenessRatio=10, speckleWindowSize=100, speckleRange=32,
    mode=cv2.STEREO_SGBM_MODE_SGBM)
res = {"threads": cv2.getNumThreads(), "version": cv2.__version__}
for name, m in (("opencv_bm", bm), ("opencv_sgbm", sgbm)):
    m.compute(l, r)
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter(); d = m.compute(l, r); ts.append(time.perf_counter() - t0)
    ts.sort()
    d = d.astype(np.float32) / 16.0
    d[d < 0] = np.inf
    d.astype('<f4').tofile(out_prefix + name + ".f32")
    res[name] = ts[len(ts) // 2]
print(json.dumps(res))
"#;

struct Row {
    case: String,
    method: String,
    metrics: StereoMetrics,
    seconds: f64,
}

fn crop(img: &GrayImage, w: u32, h: u32) -> GrayImage {
    image::imageops::crop_imm(img, 0, 0, w, h).to_image()
}

fn crop_map(map: &DisparityMap, w: usize, h: usize) -> Result<DisparityMap> {
    let mut data = Vec::with_capacity(w * h);
    for v in 0..h {
        data.extend_from_slice(&map.as_slice()[v * map.width()..v * map.width() + w]);
    }
    Ok(DisparityMap::from_vec(w, h, data)?)
}

fn run_opencv(
    python: &str,
    dir: &Path,
    left: &GrayImage,
    right: &GrayImage,
    nd: usize,
    repeat: usize,
) -> Result<Vec<(String, DisparityMap, f64)>> {
    std::fs::create_dir_all(dir)?;
    let (lp, rp) = (dir.join("left.png"), dir.join("right.png"));
    left.save(&lp)?;
    right.save(&rp)?;
    let script = dir.join("cv_stereo.py");
    std::fs::write(&script, CV_SCRIPT)?;
    let prefix = format!("{}/", dir.display());
    let out = Command::new(python)
        .arg(&script)
        .arg(&lp)
        .arg(&rp)
        .arg(nd.to_string())
        .arg(repeat.to_string())
        .arg(&prefix)
        .output()
        .with_context(|| format!("running {python}"))?;
    if !out.status.success() {
        bail!(
            "{python} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let res: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("parsing OpenCV timing JSON")?;
    tracing::info!(threads = %res["threads"], version = %res["version"], "OpenCV");
    let (w, h) = (left.width() as usize, left.height() as usize);
    let mut rows = Vec::new();
    for name in ["opencv_bm", "opencv_sgbm"] {
        let bytes = std::fs::read(dir.join(format!("{name}.f32")))?;
        let data: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let map = DisparityMap::from_vec(w, h, data)?;
        let secs = res[name].as_f64().context("missing OpenCV time")?;
        rows.push((name.to_string(), map, secs));
    }
    Ok(rows)
}

/// Runs `slipmap bench stereo`.
pub fn run(args: Args) -> Result<()> {
    let left = load_gray(&args.data.join("motorcycle_left.png"))?;
    let right = load_gray(&args.data.join("motorcycle_right.png"))?;
    let gt = load_gt(&args.data.join("disp0GT.pfm"))?;
    let tmp = std::env::temp_dir().join(format!("slipmap-bench-stereo-{}", std::process::id()));
    let mut rows: Vec<Row> = Vec::new();
    let mut have_cv = true;
    for (case, w, h) in [
        ("741x500", left.width(), left.height()),
        ("640x480", 640, 480),
    ] {
        let (l, r) = (crop(&left, w, h), crop(&right, w, h));
        let g = crop_map(&gt, w as usize, h as usize)?;
        for paths in [8, 4] {
            let params = SgmParams::default()
                .num_disparities(args.num_disparities)
                .paths(paths);
            let mut m = SgmMatcher::new(params)?;
            m.compute(&l, &r)?; // warm-up (allocates buffers)
            let (d, secs) = run_timed(&mut m, &l, &r, args.repeat)?;
            rows.push(Row {
                case: case.into(),
                method: format!("slipmap_sgm{paths}"),
                metrics: metrics::evaluate(&d, &g)?,
                seconds: secs,
            });
        }
        if have_cv {
            match run_opencv(
                &args.python,
                &tmp.join(case),
                &l,
                &r,
                args.num_disparities,
                args.repeat,
            ) {
                Ok(cv) => {
                    for (name, d, secs) in cv {
                        rows.push(Row {
                            case: case.into(),
                            method: name,
                            metrics: metrics::evaluate(&d, &g)?,
                            seconds: secs,
                        });
                    }
                }
                Err(e) => {
                    println!("OpenCV anchor unavailable ({e:#}); pass --python with numpy + opencv-python-headless");
                    have_cv = false;
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    println!(
        "{:<8} {:<14} {:>7} {:>7} {:>7} {:>8} {:>8} {:>9} {:>9} {:>9}",
        "case",
        "method",
        "bad1%",
        "bad2%",
        "bad4%",
        "avg_px",
        "dens%",
        "seconds",
        "t/BM",
        "bad2/BM"
    );
    for r in &rows {
        let bm = rows
            .iter()
            .find(|b| b.case == r.case && b.method == "opencv_bm");
        let (tr, br) = match bm {
            Some(b) => (
                format!("{:.2}", r.seconds / b.seconds),
                format!("{:.2}", r.metrics.bad_2_pct / b.metrics.bad_2_pct),
            ),
            None => ("-".into(), "-".into()),
        };
        println!(
            "{:<8} {:<14} {:>7.2} {:>7.2} {:>7.2} {:>8.3} {:>8.2} {:>9.4} {:>9} {:>9}",
            r.case,
            r.method,
            r.metrics.bad_1_pct,
            r.metrics.bad_2_pct,
            r.metrics.bad_4_pct,
            r.metrics.avg_err_px,
            r.metrics.density_pct,
            r.seconds,
            tr,
            br
        );
    }
    for r in rows.iter().filter(|r| r.method.starts_with("slipmap")) {
        if let Some(s) = rows
            .iter()
            .find(|b| b.case == r.case && b.method == "opencv_sgbm")
        {
            println!(
                "{} {}: time {:.2}x StereoSGBM, bad-2.0 {:.2} vs {:.2} % (SGBM)",
                r.case,
                r.method,
                r.seconds / s.seconds,
                r.metrics.bad_2_pct,
                s.metrics.bad_2_pct
            );
        }
    }
    if let Some(path) = &args.json {
        let v: Vec<serde_json::Value> = rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "case": r.case, "method": r.method, "bad_1_pct": r.metrics.bad_1_pct, "bad_2_pct": r.metrics.bad_2_pct,
                    "bad_4_pct": r.metrics.bad_4_pct, "avg_err_px": r.metrics.avg_err_px, "density_pct": r.metrics.density_pct,
                    "seconds": r.seconds,
                })
            })
            .collect();
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
