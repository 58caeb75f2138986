//! `slipmap score OUTPUTS --truth BAG [--json OUT]`: scores the predicted-slip costmaps that
//! `slipmap replay` wrote (OUTPUTS = DIR/outputs.mcap or DIR) against the simulator's truth in
//! BAG. This file reads the bags and turns messages into the domain types of `crate::score`,
//! where the math and the definitions live; `slipmap replay` calls [`score_bags`] too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nalgebra::Isometry3;
use slipmap_bag::BagReader;
use slipmap_geometry::camera::PinholeCamera;
use slipmap_learn::Scenario;
use slipmap_msgs::grid_map_msgs::GridMap;
use slipmap_msgs::nav_msgs::{OccupancyGrid, Odometry};
use slipmap_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use slipmap_msgs::slipmap_msgs::{SlipSample, TerrainCurves};
use slipmap_msgs::tf2_msgs::TFMessage;
use slipmap_pipeline::input::{compressed_topic, isometry, unit_quaternion, TfEdge};
use slipmap_pipeline::{em_params, Params};
use slipmap_sim::topics::{LEFT_OPTICAL_FRAME, TRUTH_CURVES, TRUTH_GRID, TRUTH_POSE};

use crate::cmd::replay::load_params;
use crate::score::cells::CellRow;
use crate::score::grid::GridFrame;
use crate::score::{
    CameraView, CostmapFrame, CostmapScore, Curve, PoseTrack, Scorer, Truth, TruthCurves,
    TruthGrid, Wedge, MAX_POSE_GAP_NS, VIEW_MAX_RANGE_M,
};

/// Command-line arguments of `slipmap score` (its long help is `crate::score::DEFINITIONS`).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// outputs.mcap of `slipmap replay` (or the replay's output folder).
    pub outputs: PathBuf,
    /// Simulator bag with the /sim/truth/* topics (rosbag2 folder or .mcap).
    #[arg(long)]
    pub truth: PathBuf,
    /// Write the score as JSON here (the same object as report.json's `costmap`).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// ROS 2 params file giving topic and frame names and cell_m (as for replay).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Parameter overrides `name:=value`.
    #[arg(short = 'p', long = "param")]
    pub overrides: Vec<String>,
    /// Write every known cell of every costmap here (CSV: stamp, cell registered to the truth,
    /// whether it is ahead, range, bearing, true and learnt class, true and predicted slope,
    /// predicted, true, terrain-blind and human-supervised slip).
    #[arg(long)]
    pub cells: Option<PathBuf>,
}

/// Runs `slipmap score`.
pub fn run(args: Args) -> Result<()> {
    let params = load_params(args.params.as_deref(), &args.overrides)?;
    let outputs = outputs_file(&args.outputs);
    let score = score_bags(&outputs, &args.truth, &params, args.cells.as_deref())?;
    print!("{}", score.table());
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&score.to_json())? + "\n";
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// DIR/outputs.mcap for a replay folder, else the path itself.
pub fn outputs_file(p: &Path) -> PathBuf {
    let f = p.join("outputs.mcap");
    if p.is_dir() && f.is_file() {
        f
    } else {
        p.to_path_buf()
    }
}

/// Scores the costmaps on `params.costmap_topic` of `outputs` against the truth in `truth_bag`.
/// With `cells_csv`, every known cell ahead is also written there (see `CellRow`).
pub fn score_bags(
    outputs: &Path,
    truth_bag: &Path,
    params: &Params,
    cells_csv: Option<&Path>,
) -> Result<CostmapScore> {
    let out = BagReader::open(outputs).with_context(|| format!("opening {}", outputs.display()))?;
    let topic = params.costmap_topic.as_str();
    let grid_topic = params.grid_map_topic.as_str();
    let samples_topic = params.samples_topic.as_str();
    // One pass for the last costmap stamp (how much truth to read), the grid maps' slopes and
    // the samples (cell centre, slope, slip) for the human-supervised baseline.
    let mut last_ns = None;
    let mut layers = BTreeMap::new();
    let mut samples = Vec::new();
    for m in out.messages(Some(&[topic, grid_topic, samples_topic]))? {
        let Ok(m) = m else { break };
        if &*m.topic == samples_topic {
            if let Ok(s) = m.decode::<SlipSample>() {
                let t = s.header.stamp.to_nanos();
                samples.push((t, s.cell_x_m, s.cell_y_m, s.slope_deg, s.slip_pct));
            }
        } else if &*m.topic == grid_topic {
            if let Ok(g) = m.decode::<GridMap>() {
                let l = [
                    grid_layer(&g, "slope_deg"),
                    grid_layer(&g, "terrain_class"),
                    grid_layer(&g, "slip_mean_pct"),
                    grid_layer(&g, "slip_lo_pct"),
                    grid_layer(&g, "slip_hi_pct"),
                ];
                layers.insert(g.header.stamp.to_nanos(), l);
            }
        } else if let Ok(g) = m.decode::<OccupancyGrid>() {
            let t = g.header.stamp.to_nanos();
            last_ns = Some(last_ns.map_or(t, |l: i64| l.max(t)));
        }
    }
    let Some(last_ns) = last_ns else {
        bail!(
            "{}: no {topic} (nav_msgs/OccupancyGrid) messages",
            outputs.display()
        );
    };
    let inputs = read_truth(truth_bag, params, last_ns.saturating_add(MAX_POSE_GAP_NS))?;
    let mut scorer = Scorer::new(
        inputs.truth,
        inputs.view,
        inputs.image_stamps_ns,
        params.cell_m,
        Wedge::default(),
    );
    scorer.fit_supervised(
        &samples,
        &em_params(params, Scenario::Supervised),
        (
            params.min_train_samples.max(1) as usize,
            params.retrain_every_samples.max(1) as usize,
        ),
    );
    if cells_csv.is_some() {
        scorer.record_cells();
    }
    let mut undecodable = 0u64;
    for m in out.messages(Some(&[topic]))? {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("{} ends with an error: {e}", outputs.display());
                break;
            }
        };
        match m.decode::<OccupancyGrid>() {
            Ok(g) => {
                let mut f = costmap_frame(&g, params.cell_m);
                if let Some([slope, class, slip, lo, hi]) = layers.get(&f.stamp_ns) {
                    let n = f.slip_pct.len();
                    let finite = |l: &[f32]| -> Vec<Option<f64>> {
                        l.iter()
                            .map(|v| v.is_finite().then_some(f64::from(*v)))
                            .collect()
                    };
                    if let Some(l) = slope.as_deref().filter(|l| l.len() == n) {
                        f.slope_deg = finite(l);
                    }
                    if let Some(l) = slip.as_deref().filter(|l| l.len() == n) {
                        f.grid_slip_pct = finite(l);
                    }
                    let (lo, hi) = (lo.as_deref(), hi.as_deref());
                    if let (Some(lo), Some(hi)) =
                        (lo.filter(|l| l.len() == n), hi.filter(|l| l.len() == n))
                    {
                        f.interval_pct = finite(lo)
                            .into_iter()
                            .zip(finite(hi))
                            .map(|(a, b)| Some([a?, b?]))
                            .collect();
                    }
                    if let Some(l) = class.as_deref().filter(|l| l.len() == n) {
                        // A class id is a small whole number; anything else is no class.
                        f.learnt_class = finite(l)
                            .into_iter()
                            .map(|v| v.filter(|c| *c >= 0.0 && *c < 256.0 && c.fract() == 0.0))
                            .map(|v| v.map(|c| c as u8))
                            .collect();
                    }
                }
                scorer.add_costmap(&f);
            }
            Err(_) => undecodable += 1,
        }
    }
    if undecodable > 0 {
        tracing::warn!("{undecodable} {topic} messages could not be decoded (not scored)");
    }
    if let Some(p) = cells_csv {
        let mut text = String::from(CellRow::CSV_HEADER);
        text.push('\n');
        for r in scorer.cell_rows() {
            text.push_str(&r.csv());
            text.push('\n');
        }
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(scorer.finish())
}

/// A grid map's layer `name` (`slope_deg`, `terrain_class`, `slip_mean_pct`) in the costmap's row-major layout
/// (NaN = no value); `None` when it is not square or lacks the layer.
fn grid_layer(g: &GridMap, name: &str) -> Option<Vec<f32>> {
    let k = g.layers.iter().position(|l| l == name)?;
    let a = g.data.get(k)?;
    let n = a.layout.dim.first().map_or(0, |d| d.size as usize);
    if n == 0 || a.data.len() != n * n {
        return None;
    }
    // grid_map layout (score::grid): data[col * n + row], row = n-1-dx, col = n-1-dy.
    let mut v = vec![f32::NAN; n * n];
    for dy in 0..n {
        for dx in 0..n {
            v[dy * n + dx] = a.data[(n - 1 - dy) * n + (n - 1 - dx)];
        }
    }
    Some(v)
}

/// An OccupancyGrid as a [`CostmapFrame`]; a resolution within 1e-5 m of `cell_m` (the f32 of
/// the message) is taken as `cell_m`.
pub fn costmap_frame(g: &OccupancyGrid, cell_m: f64) -> CostmapFrame {
    let res = f64::from(g.info.resolution);
    let yaw = unit_quaternion(&g.info.origin.orientation)
        .map(|q| q.euler_angles().2)
        .unwrap_or(0.0);
    CostmapFrame {
        stamp_ns: g.header.stamp.to_nanos(),
        origin_x_m: g.info.origin.position.x,
        origin_y_m: g.info.origin.position.y,
        yaw_rad: yaw,
        cell_m: if (res - cell_m).abs() < 1e-5 {
            cell_m
        } else {
            res
        },
        width: g.info.width as usize,
        height: g.info.height as usize,
        slip_pct: g
            .data
            .iter()
            .map(|v| CostmapFrame::occupancy_slip_pct(*v))
            .collect(),
        slope_deg: Vec::new(),
        learnt_class: Vec::new(),
        grid_slip_pct: Vec::new(),
        interval_pct: Vec::new(),
    }
}

/// What the truth bag gives the scorer.
struct TruthInputs {
    truth: Truth,
    view: CameraView,
    image_stamps_ns: Vec<i64>,
}

fn missing(bag: &Path, topic: &str, ty: &str, why: &str) -> anyhow::Error {
    anyhow::anyhow!("{}: no {topic} ({ty}) message: {why}", bag.display())
}

/// Reads the truth topics, the left camera and the left image stamps up to `until_ns`.
fn read_truth(bag: &Path, params: &Params, until_ns: i64) -> Result<TruthInputs> {
    let reader = BagReader::open(bag).with_context(|| format!("opening {}", bag.display()))?;
    let (image_t, info_t, tf_t, robot_t) = (
        params.left_image_topic.as_str(),
        params.left_info_topic.as_str(),
        params.tf_static_topic.as_str(),
        params.tf_topic.as_str(),
    );
    let compressed_t = compressed_topic(image_t);
    let topics = [
        TRUTH_POSE,
        TRUTH_CURVES,
        TRUTH_GRID,
        image_t,
        &compressed_t,
        info_t,
        tf_t,
        robot_t,
    ];
    let mut poses = Vec::new();
    let mut robot = Vec::new();
    let (mut curves, mut grid, mut info) = (None, None, None);
    let mut edges = Vec::new();
    let mut images = Vec::new();
    let mut bad = 0u64;
    for m in reader.messages(Some(&topics))? {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("{} ends with an error: {e}", bag.display());
                break;
            }
        };
        if m.log_time_ns > u64::try_from(until_ns).unwrap_or(0) {
            break;
        }
        let t = &*m.topic;
        if t == TRUTH_POSE {
            match m
                .decode::<Odometry>()
                .ok()
                .and_then(|o| isometry(&o.pose.pose).map(|p| (o.header.stamp.to_nanos(), p)))
            {
                Some(p) => poses.push(p),
                None => bad += 1,
            }
        } else if t == TRUTH_CURVES && curves.is_none() {
            curves = Some(
                m.decode::<TerrainCurves>()
                    .context("decoding the truth curves")?,
            );
        } else if t == TRUTH_GRID && grid.is_none() {
            grid = Some(m.decode::<GridMap>().context("decoding the truth grid")?);
        } else if t == info_t && info.is_none() {
            info = m.decode::<CameraInfo>().ok();
        } else if t == tf_t {
            if let Ok(tf) = m.decode::<TFMessage>() {
                edges.extend(
                    tf.transforms
                        .iter()
                        .filter_map(|e| TfEdge::try_from(e).ok()),
                );
            }
        } else if t == robot_t {
            // The robot's own odom -> base_link (costmaps are registered through it).
            if let Ok(tf) = m.decode::<TFMessage>() {
                for e in &tf.transforms {
                    let (p, c) = (
                        e.header.frame_id.trim_start_matches('/'),
                        e.child_frame_id.trim_start_matches('/'),
                    );
                    if p == params.odom_frame && c == params.base_frame {
                        if let Ok(edge) = TfEdge::try_from(e) {
                            robot.push((e.header.stamp.to_nanos(), edge.parent_from_child));
                        }
                    }
                }
            }
        } else if t == image_t {
            match m.decode::<Image>() {
                Ok(img) => images.push(img.header.stamp.to_nanos()),
                Err(_) => bad += 1,
            }
        } else if t == compressed_t {
            match m.decode::<CompressedImage>() {
                Ok(img) => images.push(img.header.stamp.to_nanos()),
                Err(_) => bad += 1,
            }
        }
    }
    // A camera publishing both transports has each stamp twice.
    images.sort_unstable();
    images.dedup();
    if bad > 0 {
        tracing::warn!("{bad} truth pose / image messages skipped (undecodable or not finite)");
    }
    let no_truth = "not a simulator bag with ground truth?";
    if poses.is_empty() {
        return Err(missing(bag, TRUTH_POSE, "nav_msgs/Odometry", no_truth));
    }
    let curves =
        curves.ok_or_else(|| missing(bag, TRUTH_CURVES, "slipmap_msgs/TerrainCurves", no_truth))?;
    let grid = grid.ok_or_else(|| missing(bag, TRUTH_GRID, "grid_map_msgs/GridMap", no_truth))?;
    let cov = "the left camera is needed for the coverage";
    let info = info.ok_or_else(|| missing(bag, info_t, "sensor_msgs/CameraInfo", cov))?;
    if images.is_empty() {
        return Err(missing(
            bag,
            image_t,
            "sensor_msgs/Image, or CompressedImage on its /compressed",
            cov,
        ));
    }
    if !grid.header.frame_id.is_empty() && grid.header.frame_id != params.odom_frame {
        tracing::warn!(
            "truth grid frame `{}` is not `{}`: treated as the same frame",
            grid.header.frame_id,
            params.odom_frame
        );
    }
    let optical = match info.header.frame_id.trim_start_matches('/') {
        "" => LEFT_OPTICAL_FRAME,
        f => f,
    };
    let base_from_optical = chain(&edges, &params.base_frame, optical).with_context(|| {
        format!(
            "{}: no {tf_t} path from {} to {optical}",
            bag.display(),
            params.base_frame
        )
    })?;
    let robot_poses = if robot.is_empty() {
        tracing::warn!(
            "{}: no {robot_t} {} -> {}: costmaps are scored in the robot's odom frame as if it \
             were the true one (odometry drift then shifts them against the truth)",
            bag.display(),
            params.odom_frame,
            params.base_frame
        );
        None
    } else {
        Some(PoseTrack::new(robot, MAX_POSE_GAP_NS)?)
    };
    let camera = PinholeCamera::from_k(&info.k, info.width, info.height)
        .map_err(|e| anyhow::anyhow!("left camera_info K / size: {e}"))?;
    Ok(TruthInputs {
        truth: Truth {
            grid: truth_grid(&grid)?,
            curves: truth_curves(&curves)?,
            poses: PoseTrack::new(poses, MAX_POSE_GAP_NS)?,
            robot_poses,
        },
        view: CameraView {
            camera,
            base_from_optical,
            max_range_m: VIEW_MAX_RANGE_M,
        },
        image_stamps_ns: images,
    })
}

/// parent_from_child through a chain of static transforms (child up to parent).
fn chain(edges: &[TfEdge], parent: &str, child: &str) -> Option<Isometry3<f64>> {
    let mut acc = Isometry3::identity();
    let mut frame = child.to_string();
    for _ in 0..16 {
        if frame == parent {
            return Some(acc);
        }
        let e = edges.iter().rev().find(|e| e.child == frame)?;
        acc = e.parent_from_child * acc;
        frame = e.parent.clone();
    }
    None
}

/// The truth curves message as domain curves.
fn truth_curves(m: &TerrainCurves) -> Result<TruthCurves> {
    let curves = m
        .curves
        .iter()
        .map(|c| {
            Curve::new(
                &c.terrain,
                c.class_id,
                c.slope_deg.clone(),
                c.slip_pct.clone(),
            )
        })
        .collect::<Result<Vec<_>>>()
        .context("truth curves")?;
    TruthCurves::new(curves).context("truth curves")
}

/// The truth grid message (grid_map layout, see `score::grid`) as a [`TruthGrid`].
pub fn truth_grid(m: &GridMap) -> Result<TruthGrid> {
    let info = &m.info;
    if m.outer_start_index != 0 || m.inner_start_index != 0 {
        bail!("truth grid: circular-buffer start indices are not supported");
    }
    let q = unit_quaternion(&info.pose.orientation)
        .context("truth grid: pose orientation is not a valid quaternion")?;
    let (roll, pitch, yaw) = q.euler_angles();
    if roll.abs() > 1e-3 || pitch.abs() > 1e-3 {
        bail!("truth grid: pose is tilted (roll {roll}, pitch {pitch} rad); only yaw is supported");
    }
    let res = info.resolution;
    let rows = (info.length_x / res).round();
    let cols = (info.length_y / res).round();
    if !(rows.is_finite() && cols.is_finite() && rows >= 1.0 && cols >= 1.0) {
        bail!(
            "truth grid: length {} x {} m at {res} m",
            info.length_x,
            info.length_y
        );
    }
    let frame = GridFrame::new(
        info.pose.position.x,
        info.pose.position.y,
        yaw,
        res,
        rows as usize,
        cols as usize,
    )
    .context("truth grid")?;
    let layer = |name: &str| -> Result<Vec<f32>> {
        let i = m.layers.iter().position(|l| l == name).with_context(|| {
            format!("truth grid has no layer `{name}` (layers: {:?})", m.layers)
        })?;
        let a = m
            .data
            .get(i)
            .with_context(|| format!("truth grid: no data for layer `{name}`"))?;
        let dims: Vec<u32> = a.layout.dim.iter().map(|d| d.size).collect();
        if dims.len() == 2 && (dims[0] as usize, dims[1] as usize) != (frame.cols, frame.rows) {
            bail!(
                "truth grid layer `{name}`: dims {dims:?}, expected [{} columns, {} rows]",
                frame.cols,
                frame.rows
            );
        }
        let off = a.layout.data_offset as usize;
        Ok(a.data.get(off..).unwrap_or_default().to_vec())
    };
    TruthGrid::new(
        frame,
        info.pose.position.z,
        layer("terrain_class")?,
        layer("elevation_m")?,
        layer("dzdx")?,
        layer("dzdy")?,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use slipmap_msgs::geometry_msgs::{Point, Pose, Quaternion};
    use slipmap_msgs::grid_map_msgs::GridMapInfo;
    use slipmap_msgs::std_msgs::{Float32MultiArray, MultiArrayDimension, MultiArrayLayout};

    /// A 2-row (x) by 3-column (y) 1 m truth grid message centred at (10, 20, 2), turned `yaw`
    /// and pitched `pitch`; terrain_class = the column-major data index, dzdx = 1, dzdy = 0.
    fn msg(yaw: f64, pitch: f64) -> GridMap {
        let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, pitch, yaw);
        let dim = |label: &str, size: u32| MultiArrayDimension {
            label: label.into(),
            size,
            stride: 0,
        };
        let layer = |f: &dyn Fn(usize) -> f32| Float32MultiArray {
            layout: MultiArrayLayout {
                dim: vec![dim("column_index", 3), dim("row_index", 2)],
                data_offset: 0,
            },
            data: (0..6).map(f).collect(),
        };
        let names = ["terrain_class", "elevation_m", "dzdx", "dzdy"];
        GridMap {
            info: GridMapInfo {
                resolution: 1.0,
                length_x: 2.0,
                length_y: 3.0,
                pose: Pose {
                    position: Point {
                        x: 10.0,
                        y: 20.0,
                        z: 2.0,
                    },
                    orientation: Quaternion {
                        x: q.i,
                        y: q.j,
                        z: q.k,
                        w: q.w,
                    },
                },
            },
            layers: names.iter().map(|s| s.to_string()).collect(),
            data: vec![
                layer(&|i| i as f32),
                layer(&|_| 0.0),
                layer(&|_| 1.0),
                layer(&|_| 0.0),
            ],
            ..GridMap::default()
        }
    }

    #[test]
    fn rotated_truth_grid_message_is_read_in_grid_map_layout() {
        let g = truth_grid(&msg(std::f64::consts::FRAC_PI_2, 0.0)).unwrap();
        // Row 0 / column 0 is the grid's (+x, +y) corner: grid (0.5, 1.0) -> odom (9.0, 20.5).
        assert_eq!(g.cell(9.0, 20.5).unwrap().class_id, 0);
        // Row 1, column 2: grid (-0.5, -1.0) -> odom (11.0, 19.5), data index 2 * 2 + 1.
        assert_eq!(g.cell(11.0, 19.5).unwrap().class_id, 5);
        assert!(g.cell(12.0, 20.0).is_err());
        let c = g.cell(10.2, 20.2).unwrap();
        assert!((c.elevation_m - 2.0).abs() < 1e-12);
        // dzdx = 1 along the grid's x, which is odom +y: 45 deg uphill heading +y.
        let up = c.slope_along_deg(std::f64::consts::FRAC_PI_2);
        assert!((up - 45.0).abs() < 1e-9, "{up}");
        assert!(
            truth_grid(&msg(0.0, 0.1)).is_err(),
            "a tilted grid is refused"
        );
    }
}
