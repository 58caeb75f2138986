//! `slipmap stereo`: runs the semi-global matcher on a rectified pair and, with ground truth,
//! prints the Middlebury metrics (invalid estimates count as bad; density reported).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use image::GrayImage;
use slipmap_geometry::stereo::{metrics, pfm};
use slipmap_geometry::{
    gray_from_bytes, DisparityMap, PixelEncoding, SgmMatcher, SgmParams, StereoCalib,
};

/// Command-line arguments of `slipmap stereo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Left rectified image (PNG/JPEG; grey or colour).
    pub left: PathBuf,
    /// Right rectified image.
    pub right: PathBuf,
    /// Calibration (key=value: Middlebury calib.txt, or focal_length_px/cx_px/cy_px/doffs_px/baseline_mm).
    #[arg(long)]
    pub calib: PathBuf,
    /// Ground-truth disparity (Middlebury PFM, inf = unknown).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Number of disparities searched, [0, N) px (default: calib ndisp rounded up to 16, else 64).
    #[arg(long)]
    pub max_disp: Option<usize>,
    /// Census window (block) width (px, odd).
    #[arg(long, default_value_t = SgmParams::default().census_width)]
    pub block_width: usize,
    /// Census window (block) height (px, odd).
    #[arg(long, default_value_t = SgmParams::default().census_height)]
    pub block_height: usize,
    /// Aggregation paths (4 or 8).
    #[arg(long, default_value_t = SgmParams::default().paths)]
    pub paths: usize,
    /// SGM small-step penalty P1.
    #[arg(long, default_value_t = SgmParams::default().p1)]
    pub p1: u16,
    /// SGM large-jump penalty P2.
    #[arg(long, default_value_t = SgmParams::default().p2)]
    pub p2: u16,
    /// Uniqueness margin (%), 0 disables.
    #[arg(long, default_value_t = SgmParams::default().uniqueness_pct)]
    pub uniqueness_pct: u32,
    /// Runs of the matcher; the reported time is the median.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Write metrics as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the disparity: `.pfm` as Middlebury PFM, otherwise a 16-bit PNG of disparity * 256 (0 = invalid).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Loads an image file as 8-bit grey (mono8 as is, colour through BT.601 luma).
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    let img = image::open(path).with_context(|| format!("reading image {}", path.display()))?;
    let gray = match img {
        image::DynamicImage::ImageLuma8(g) => g,
        other => {
            let rgb = other.to_rgb8();
            gray_from_bytes(
                rgb.as_raw(),
                rgb.width(),
                rgb.height(),
                rgb.width() as usize * 3,
                PixelEncoding::Rgb8,
            )?
        }
    };
    Ok(gray)
}

/// Loads a calibration file for an image of the given size.
pub fn load_calib(path: &Path, width: u32, height: u32) -> Result<StereoCalib> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading calibration {}", path.display()))?;
    StereoCalib::parse(&text, width, height)
        .with_context(|| format!("parsing calibration {}", path.display()))
}

/// Loads a ground-truth PFM disparity map.
pub fn load_gt(path: &Path) -> Result<DisparityMap> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading ground truth {}", path.display()))?;
    pfm::decode_disparity(&bytes).with_context(|| format!("decoding PFM {}", path.display()))
}

/// Runs the matcher `repeat` times; returns the last map and the median time (s).
pub fn run_timed(
    matcher: &mut SgmMatcher,
    left: &GrayImage,
    right: &GrayImage,
    repeat: usize,
) -> Result<(DisparityMap, f64)> {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let t0 = Instant::now();
        let d = matcher.compute(left, right)?;
        times.push(t0.elapsed().as_secs_f64());
        last = Some(d);
    }
    times.sort_by(f64::total_cmp);
    let map = last.context("matcher produced no output")?;
    Ok((map, times[times.len() / 2]))
}

/// Runs `slipmap stereo`.
pub fn run(args: Args) -> Result<()> {
    let left = load_gray(&args.left)?;
    let right = load_gray(&args.right)?;
    let calib = load_calib(&args.calib, left.width(), left.height())?;
    let num_disparities = args
        .max_disp
        .or(calib.ndisp.map(|n| n.div_ceil(16) * 16))
        .unwrap_or(64);
    let params = SgmParams {
        num_disparities,
        census_width: args.block_width,
        census_height: args.block_height,
        paths: args.paths,
        p1: args.p1,
        p2: args.p2,
        uniqueness_pct: args.uniqueness_pct,
        ..SgmParams::default()
    };
    let mut matcher = SgmMatcher::new(params)?;
    let (disp, seconds) = run_timed(&mut matcher, &left, &right, args.repeat)?;
    println!(
        "stereo: {}x{} px, {} disparities, {} paths, census {}x{}: {:.4} s, density {:.2} %",
        left.width(),
        left.height(),
        num_disparities,
        params.paths,
        params.census_width,
        params.census_height,
        seconds,
        disp.density_pct()
    );
    let mut json = serde_json::json!({ "seconds": seconds, "density_pct": disp.density_pct(), "num_disparities": num_disparities });
    if let Some(gt_path) = &args.gt {
        let gt = load_gt(gt_path)?;
        let m = metrics::evaluate(&disp, &gt)?;
        println!(
            "metrics (all GT pixels, invalid = bad): bad-1.0 {:.2} %  bad-2.0 {:.2} %  bad-4.0 {:.2} %  avg err {:.3} px  density {:.2} %  ({} GT px)",
            m.bad_1_pct, m.bad_2_pct, m.bad_4_pct, m.avg_err_px, m.density_pct, m.n_gt
        );
        json = serde_json::json!({
            "bad_1_pct": m.bad_1_pct,
            "bad_2_pct": m.bad_2_pct,
            "bad_4_pct": m.bad_4_pct,
            "avg_err_px": m.avg_err_px,
            "density_pct": m.density_pct,
            "seconds": seconds,
            "num_disparities": num_disparities,
        });
    }
    if let Some(out) = &args.out {
        if out
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("pfm"))
        {
            std::fs::write(out, pfm::encode_disparity(&disp)?)
                .with_context(|| format!("writing {}", out.display()))?;
        } else {
            disp.to_png16()
                .save(out)
                .with_context(|| format!("writing {}", out.display()))?;
        }
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
