//! What the pipeline publishes (DESIGN.md section 3): (topic, message) pairs ready for a
//! publisher or a bag writer, built from the cell window and the model.

use slipmap_geometry::grid::{CellIdx, CellMap};
use slipmap_learn::SlipModel;
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::geometry_msgs::{Point, Pose, Quaternion};
use slipmap_msgs::grid_map_msgs::{GridMap, GridMapInfo};
use slipmap_msgs::nav2_msgs::CostmapFilterInfo;
use slipmap_msgs::nav_msgs::{MapMetaData, OccupancyGrid};
use slipmap_msgs::slipmap_msgs::{SlipSample, TerrainCurve, TerrainModel, TrainingStatus};
use slipmap_msgs::std_msgs::{Float32MultiArray, Header, MultiArrayDimension, MultiArrayLayout};
use slipmap_msgs::RosMessage;

use crate::params::Params;
use crate::raster::{slip_to_cost, slip_to_speed_pct, WindowGeometry};
use crate::sample::Sample;
use crate::state::{CellInfo, Status};

/// Nav2 CostmapFilterInfo type of a speed filter in percent (nav2_costmap_2d SPEED_FILTER_PERCENT).
pub const SPEED_FILTER_PERCENT: u8 = 1;

/// Grid-map layers, in publication order.
pub const GRID_MAP_LAYERS: [&str; 8] = [
    "slip_mean_pct",
    "slip_std_pct",
    "terrain_class",
    "class_prob",
    "slope_deg",
    "samples",
    "slip_lo_pct",
    "slip_hi_pct",
];

/// One message to publish.
#[derive(Debug, Clone, PartialEq)]
pub enum OutputMsg {
    /// Predicted-slip costmap (0..100 %, -1 unknown).
    Costmap(OccupancyGrid),
    /// Grid map with the slip, class and slope layers.
    GridMap(GridMap),
    /// Nav2 speed mask (percent of maximum speed, -1 unknown).
    SpeedMask(OccupancyGrid),
    /// Nav2 costmap filter info for the speed mask.
    FilterInfo(CostmapFilterInfo),
    /// A new training sample.
    Sample(SlipSample),
    /// The model now used.
    Model(Box<TerrainModel>),
    /// Training status.
    Status(TrainingStatus),
}

impl OutputMsg {
    /// ROS 2 type name.
    pub fn type_name(&self) -> &'static str {
        match self {
            OutputMsg::Costmap(_) | OutputMsg::SpeedMask(_) => OccupancyGrid::TYPE_NAME,
            OutputMsg::GridMap(_) => GridMap::TYPE_NAME,
            OutputMsg::FilterInfo(_) => CostmapFilterInfo::TYPE_NAME,
            OutputMsg::Sample(_) => SlipSample::TYPE_NAME,
            OutputMsg::Model(_) => TerrainModel::TYPE_NAME,
            OutputMsg::Status(_) => TrainingStatus::TYPE_NAME,
        }
    }

    /// ros2msg schema text of the type.
    pub fn schema_text(&self) -> &'static str {
        match self {
            OutputMsg::Costmap(_) | OutputMsg::SpeedMask(_) => OccupancyGrid::SCHEMA_TEXT,
            OutputMsg::GridMap(_) => GridMap::SCHEMA_TEXT,
            OutputMsg::FilterInfo(_) => CostmapFilterInfo::SCHEMA_TEXT,
            OutputMsg::Sample(_) => SlipSample::SCHEMA_TEXT,
            OutputMsg::Model(_) => TerrainModel::SCHEMA_TEXT,
            OutputMsg::Status(_) => TrainingStatus::SCHEMA_TEXT,
        }
    }

    /// CDR encoding of the message.
    pub fn encode_cdr(&self) -> std::result::Result<Vec<u8>, slipmap_msgs::MsgError> {
        match self {
            OutputMsg::Costmap(m) | OutputMsg::SpeedMask(m) => slipmap_msgs::encode_cdr(m),
            OutputMsg::GridMap(m) => slipmap_msgs::encode_cdr(m),
            OutputMsg::FilterInfo(m) => slipmap_msgs::encode_cdr(m),
            OutputMsg::Sample(m) => slipmap_msgs::encode_cdr(m),
            OutputMsg::Model(m) => slipmap_msgs::encode_cdr(m.as_ref()),
            OutputMsg::Status(m) => slipmap_msgs::encode_cdr(m),
        }
    }

    /// True for latched topics (transient local: costmap, model, filter info).
    pub fn latched(&self) -> bool {
        matches!(
            self,
            OutputMsg::Costmap(_)
                | OutputMsg::Model(_)
                | OutputMsg::FilterInfo(_)
                | OutputMsg::SpeedMask(_)
        )
    }
}

/// A message and the topic to publish it on.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// Topic name (from the params).
    pub topic: String,
    /// Stamp of the message (ns).
    pub stamp_ns: i64,
    /// The message.
    pub message: OutputMsg,
}

/// A header with a stamp (ns) and frame.
pub fn header(stamp_ns: i64, frame_id: &str) -> Header {
    Header {
        stamp: Time::from_nanos(stamp_ns),
        frame_id: frame_id.to_string(),
    }
}

/// The `slipmap_msgs/SlipSample` of a sample (samples topic and sample log), in `frame_id` (the
/// grid frame, `odom_frame`).
pub fn sample_msg(s: &Sample, frame_id: &str) -> SlipSample {
    SlipSample {
        header: header(s.stamp_ns, frame_id),
        sample_id: s.id,
        cell_ix: s.cell.ix,
        cell_iy: s.cell.iy,
        cell_x_m: s.cell_centre_m.x,
        cell_y_m: s.cell_centre_m.y,
        cell_m: s.cell_m,
        feature_kind: s.feature_kind.clone(),
        features: s.features.clone(),
        slope_deg: s.slope_deg,
        lateral_slope_deg: s.lateral_slope_deg,
        slip_pct: s.slip_pct,
        slip_std_pct: s.slip_std_pct,
        n_slip_measurements: s.n_slip_measurements,
        observed_stamp: Time::from_nanos(s.observed_stamp_ns),
        patch_range_m: s.patch_range_m,
        traverse_start_stamp: Time::from_nanos(s.traverse_start_ns),
        traverse_end_stamp: Time::from_nanos(s.traverse_end_ns),
    }
}

fn identity_quat() -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    }
}

impl Output {
    /// The sample output.
    pub fn sample(params: &Params, s: SlipSample) -> Self {
        Output {
            topic: params.samples_topic.clone(),
            stamp_ns: s.header.stamp.to_nanos(),
            message: OutputMsg::Sample(s),
        }
    }

    /// The filter info for Nav2's SpeedFilter (percent; speed = base + multiplier * mask).
    pub fn filter_info(params: &Params, stamp_ns: i64) -> Self {
        let m = CostmapFilterInfo {
            header: header(stamp_ns, &params.odom_frame),
            r#type: SPEED_FILTER_PERCENT,
            filter_mask_topic: params.speed_mask_topic.clone(),
            base: 0.0,
            multiplier: 1.0,
        };
        Output {
            topic: params.filter_info_topic.clone(),
            stamp_ns,
            message: OutputMsg::FilterInfo(m),
        }
    }

    /// The status output.
    pub fn status(params: &Params, st: &Status, stamp_ns: i64) -> Self {
        let m = TrainingStatus {
            header: header(stamp_ns, &params.odom_frame),
            training_active: st.training_active && !params.deterministic_training,
            paused: st.paused,
            model_version: st.model_version,
            n_samples: st.n_samples,
            n_cells: st.n_cells,
            n_frames: st.n_frames,
            drop_reasons: st.drops.keys().map(|k| k.to_string()).collect(),
            drop_counts: st.drops.values().copied().collect(),
            n_trainings: st.n_trainings,
            last_training_s: st.last_training_s,
            last_iterations: st.n_iters,
            last_log_likelihood: st.log_likelihood,
            last_training_stamp: Time::from_nanos(st.last_training_stamp_ns),
            feature_kind: st.feature_kind.clone(),
            interval_pairs: st.interval_pairs,
            interval_coverage_pct: st.interval_coverage_pct.unwrap_or(f64::NAN),
            interval_width_pct: st.interval_width_pct.unwrap_or(f64::NAN),
        };
        Output {
            topic: params.status_topic.clone(),
            stamp_ns,
            message: OutputMsg::Status(m),
        }
    }

    /// The model output (curves sampled every degree from -20 to 20 deg for display).
    pub fn model(
        params: &Params,
        model: &SlipModel,
        version: u32,
        n_samples: usize,
        stamp_ns: i64,
    ) -> Self {
        let slopes: Vec<f64> = (-20..=20).map(f64::from).collect();
        let curves = (0..model.n_classes())
            .map(|j| TerrainCurve {
                terrain: format!("class_{j}"),
                class_id: j.min(255) as u8,
                slope_deg: slopes.clone(),
                slip_pct: slopes.iter().map(|s| model.slip_curve_pct(j, *s)).collect(),
            })
            .collect();
        let m = TerrainModel {
            header: header(stamp_ns, &params.odom_frame),
            model_version: version,
            scenario: model.summary().scenario.to_string(),
            n_classes: model.n_classes() as u32,
            n_samples: n_samples as u32,
            log_likelihood: model.summary().log_likelihood,
            class_names: (0..model.n_classes())
                .map(|j| format!("class_{j}"))
                .collect(),
            class_prior: model.classes().iter().map(|c| c.prior).collect(),
            curves,
            model_json: model.to_json().unwrap_or_default(),
        };
        Output {
            topic: params.model_topic.clone(),
            stamp_ns,
            message: OutputMsg::Model(Box::new(m)),
        }
    }
}

fn map_meta(win: &WindowGeometry, stamp_ns: i64) -> MapMetaData {
    let (x0, y0) = win.origin_in_odom_m();
    MapMetaData {
        map_load_time: Time::from_nanos(stamp_ns),
        resolution: win.cell_m as f32,
        width: win.side_cells(),
        height: win.side_cells(),
        origin: Pose {
            position: Point {
                x: x0,
                y: y0,
                z: 0.0,
            },
            orientation: identity_quat(),
        },
    }
}

/// Costmap, speed mask and grid map of the current window.
pub fn maps(
    params: &Params,
    win: &WindowGeometry,
    cells: &CellMap<CellInfo>,
    have_model: bool,
    stamp_ns: i64,
) -> Vec<Output> {
    // The costmap and the speed mask, what a planner acts on, leave cells whose slope is
    // further above the trained slopes than `max_extrapolation_deg` unknown; the grid map
    // keeps their extrapolated slip and its spread. They publish `cost_slip_pct`: the mean
    // slip, or its calibrated `cost_quantile`.
    let confident = |c: CellIdx| {
        let info = cells.get(c)?;
        let p = info.prediction?;
        (p.beyond_range_deg <= params.max_extrapolation_deg)
            .then_some(info.cost_slip_pct)
            .flatten()
    };
    let cost: Vec<i8> = win.raster(|c| confident(c).map(slip_to_cost).unwrap_or(-1));
    let speed: Vec<i8> = win.raster(|c| {
        confident(c)
            .map(|s| slip_to_speed_pct(s, params.stop_slip_pct, params.min_speed_pct))
            .unwrap_or(-1)
    });
    let _ = have_model;
    let costmap = OccupancyGrid {
        header: header(stamp_ns, &params.odom_frame),
        info: map_meta(win, stamp_ns),
        data: cost,
    };
    let mask = OccupancyGrid {
        header: header(stamp_ns, &params.odom_frame),
        info: map_meta(win, stamp_ns),
        data: speed,
    };
    // grid_map layout: index (0, 0) at the (max x, max y) corner, column-major, rows along -x.
    let n = win.side_cells() as usize;
    let first = win.first_cell();
    let layer = |f: &dyn Fn(&CellInfo) -> Option<f64>| -> Float32MultiArray {
        let mut data = vec![f32::NAN; n * n];
        for (idx, info) in cells.iter() {
            let (dx, dy) = (
                i64::from(idx.ix) - i64::from(first.ix),
                i64::from(idx.iy) - i64::from(first.iy),
            );
            if !(0..n as i64).contains(&dx) || !(0..n as i64).contains(&dy) {
                continue;
            }
            let row = n - 1 - dx as usize;
            let col = n - 1 - dy as usize;
            if let Some(v) = f(info) {
                data[col * n + row] = v as f32;
            }
        }
        Float32MultiArray {
            layout: MultiArrayLayout {
                dim: vec![
                    MultiArrayDimension {
                        label: "column_index".into(),
                        size: n as u32,
                        stride: (n * n) as u32,
                    },
                    MultiArrayDimension {
                        label: "row_index".into(),
                        size: n as u32,
                        stride: n as u32,
                    },
                ],
                data_offset: 0,
            },
            data,
        }
    };
    let data = vec![
        layer(&|i| i.prediction.map(|p| p.slip_mean_pct)),
        layer(&|i| i.prediction.map(|p| p.slip_std_pct)),
        layer(&|i| i.prediction.map(|p| p.class as f64)),
        layer(&|i| i.prediction.map(|p| p.class_prob)),
        layer(&|i| i.slope_deg),
        layer(&|i| Some(f64::from(i.n_samples))),
        layer(&|i| i.interval_pct.map(|v| v[0])),
        layer(&|i| i.interval_pct.map(|v| v[1])),
    ];
    let (cx, cy) = win.centre_in_odom_m();
    let side = n as f64 * win.cell_m;
    let gm = GridMap {
        header: header(stamp_ns, &params.odom_frame),
        info: GridMapInfo {
            resolution: win.cell_m,
            length_x: side,
            length_y: side,
            pose: Pose {
                position: Point {
                    x: cx,
                    y: cy,
                    z: 0.0,
                },
                orientation: identity_quat(),
            },
        },
        layers: GRID_MAP_LAYERS.iter().map(|s| s.to_string()).collect(),
        basic_layers: vec!["slip_mean_pct".into()],
        data,
        outer_start_index: 0,
        inner_start_index: 0,
    };
    vec![
        Output {
            topic: params.costmap_topic.clone(),
            stamp_ns,
            message: OutputMsg::Costmap(costmap),
        },
        Output {
            topic: params.grid_map_topic.clone(),
            stamp_ns,
            message: OutputMsg::GridMap(gm),
        },
        Output {
            topic: params.speed_mask_topic.clone(),
            stamp_ns,
            message: OutputMsg::SpeedMask(mask),
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use slipmap_geometry::grid::CellGrid;
    use slipmap_learn::SlipPrediction;

    #[test]
    fn the_costmap_leaves_extrapolations_unknown_and_the_grid_map_keeps_them() {
        let mut params = Params {
            max_extrapolation_deg: 3.0,
            ..Params::default()
        };
        let mut cells = CellMap::new(CellGrid::new(params.cell_m).unwrap(), 4.0).unwrap();
        let centre = CellIdx::new(0, 0);
        cells.recentre_on(centre);
        let predict = |beyond: f64| SlipPrediction {
            class: 0,
            class_prob: 1.0,
            slip_pct: 40.0,
            slip_mean_pct: 40.0,
            slip_std_pct: 5.0,
            beyond_range_deg: beyond,
            distribution: slipmap_learn::SlipDistribution::new([(1.0, 40.0, 5.0)], 0.0, [0.0; 2]),
        };
        let (near, far) = (CellIdx::new(1, 0), CellIdx::new(2, 0));
        for (c, beyond) in [(near, 3.0), (far, 3.5)] {
            let info = cells.get_or_insert_with(c, || CellInfo::new(1.5)).unwrap();
            info.prediction = Some(predict(beyond));
            info.cost_slip_pct = Some(40.0);
        }
        let win = WindowGeometry {
            centre,
            half_cells: 4,
            cell_m: params.cell_m,
        };
        let at = |out: &[Output], c: CellIdx| -> (i8, i8, f32) {
            let i = win.index_of(c).unwrap();
            let grid = |m: &OutputMsg| match m {
                OutputMsg::Costmap(g) | OutputMsg::SpeedMask(g) => Some(g.data[i]),
                _ => None,
            };
            let cost = out
                .iter()
                .find(|o| matches!(o.message, OutputMsg::Costmap(_)));
            let mask = out
                .iter()
                .find(|o| matches!(o.message, OutputMsg::SpeedMask(_)));
            let slip = out.iter().find_map(|o| match &o.message {
                OutputMsg::GridMap(g) => {
                    let n = win.side_cells() as usize;
                    let (dx, dy) = (
                        (c.ix - win.first_cell().ix) as usize,
                        (c.iy - win.first_cell().iy) as usize,
                    );
                    Some(g.data[0].data[(n - 1 - dy) * n + (n - 1 - dx)])
                }
                _ => None,
            });
            (
                grid(&cost.unwrap().message).unwrap(),
                grid(&mask.unwrap().message).unwrap(),
                slip.unwrap(),
            )
        };
        let out = maps(&params, &win, &cells, true, 0);
        assert_eq!(at(&out, near).0, 40, "3 deg beyond: published");
        assert_eq!(
            at(&out, far).0,
            -1,
            "3.5 deg beyond: unknown in the costmap"
        );
        assert_eq!(at(&out, far).1, -1, "and in the speed mask");
        assert_eq!(
            at(&out, far).2,
            40.0,
            "the grid map keeps the extrapolation"
        );
        params.max_extrapolation_deg = 90.0;
        let out = maps(&params, &win, &cells, true, 0);
        assert_eq!(at(&out, far).0, 40);
    }
}
