//! Ground truth in `odom`: per-cell traversal summaries (/sim/truth/samples) and the truth
//! grid (/sim/truth/grid).

use nalgebra::{Point3, UnitQuaternion};
use slipmap_msgs::geometry_msgs::{Point, Pose, Quaternion};
use slipmap_msgs::grid_map_msgs::{GridMap, GridMapInfo};
use slipmap_msgs::slipmap_msgs::SlipSample;
use slipmap_msgs::std_msgs::{Float32MultiArray, MultiArrayDimension, MultiArrayLayout};

use super::ros::{header, ros_quat, time};
use super::{Payload, SimMessage, Simulator};
use crate::rover::RoverState;
use crate::topics;
use crate::world::CELL_M;

/// Per-cell accumulator of the true traversal (for /sim/truth/samples).
#[derive(Debug, Clone)]
pub(super) struct CellTrace {
    ix: i32,
    iy: i32,
    start_ns: u64,
    n: u32,
    slip_sum: f64,
    slip_sq: f64,
    curve_sum: f64,
    slope_sum: f64,
    lateral_sum: f64,
    votes: Vec<u32>,
}

impl CellTrace {
    pub(super) fn new(ix: i32, iy: i32, start_ns: u64, n_classes: usize) -> Self {
        Self {
            ix,
            iy,
            start_ns,
            n: 0,
            slip_sum: 0.0,
            slip_sq: 0.0,
            curve_sum: 0.0,
            slope_sum: 0.0,
            lateral_sum: 0.0,
            votes: vec![0; n_classes],
        }
    }
    pub(super) fn add(&mut self, s: &RoverState) {
        self.n += 1;
        self.slip_sum += s.slip_pct;
        self.slip_sq += s.slip_pct * s.slip_pct;
        self.curve_sum += s.slip_curve_pct;
        self.slope_sum += s.slope_deg;
        self.lateral_sum += s.lateral_slope_deg;
        if let Some(v) = self.votes.get_mut(s.class_id) {
            *v += 1;
        }
    }
}

impl Simulator {
    pub(super) fn truth_grid_msg(&self, stamp: u64) -> GridMap {
        let g = self.world.truth_grid();
        let (nx, ny) = (g.nx, g.ny);
        // grid_map convention: index (r, c) = (0, 0) at the +x,+y corner; r runs along -x,
        // c along -y; data column-major: data[c * rows + r].
        let rows = nx;
        let cols = ny;
        let layer = |f: &dyn Fn(usize) -> f32| -> Float32MultiArray {
            let mut data = Vec::with_capacity(rows * cols);
            for c in 0..cols {
                for r in 0..rows {
                    let i = nx - 1 - r;
                    let j = ny - 1 - c;
                    data.push(f(j * nx + i));
                }
            }
            Float32MultiArray {
                layout: MultiArrayLayout {
                    dim: vec![
                        MultiArrayDimension {
                            label: "column_index".into(),
                            size: cols as u32,
                            stride: (rows * cols) as u32,
                        },
                        MultiArrayDimension {
                            label: "row_index".into(),
                            size: rows as u32,
                            stride: rows as u32,
                        },
                    ],
                    data_offset: 0,
                },
                data,
            }
        };
        let layers = vec![
            "terrain_class".to_string(),
            "elevation_m".to_string(),
            "slope_deg".to_string(),
            "dzdx".to_string(),
            "dzdy".to_string(),
        ];
        let data = vec![
            layer(&|n| g.class_id[n] as f32),
            layer(&|n| g.elevation_m[n]),
            layer(&|n| g.slope_deg[n]),
            layer(&|n| g.dzdx[n]),
            layer(&|n| g.dzdy[n]),
        ];
        let x0 = g.ix0 as f64 * CELL_M;
        let y0 = g.iy0 as f64 * CELL_M;
        let length_x = nx as f64 * CELL_M;
        let length_y = ny as f64 * CELL_M;
        let centre = Point {
            x: x0 + 0.5 * length_x,
            y: y0 + 0.5 * length_y,
            z: 0.0,
        };
        // The grid's cells are aligned with the world frame; its pose is odom_from_grid.
        let pose = match &self.odom_from_world {
            None => Pose {
                position: centre,
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
            Some(t) => {
                let p = t * Point3::new(centre.x, centre.y, 0.0);
                let q: UnitQuaternion<f64> = t.rotation;
                Pose {
                    position: Point {
                        x: p.x,
                        y: p.y,
                        z: p.z,
                    },
                    orientation: ros_quat(&q),
                }
            }
        };
        GridMap {
            header: header(stamp, topics::ODOM_FRAME),
            info: GridMapInfo {
                resolution: CELL_M,
                length_x,
                length_y,
                pose,
            },
            layers,
            basic_layers: vec!["terrain_class".to_string()],
            data,
            outer_start_index: 0,
            inner_start_index: 0,
        }
    }

    pub(super) fn trace_cell(&mut self, st: &RoverState) {
        let p = self.to_odom(&st.odom_from_base).translation.vector;
        let ix = (p.x / CELL_M).floor() as i32;
        let iy = (p.y / CELL_M).floor() as i32;
        let n_classes = self.world.terrains.len();
        let same = matches!(&self.cell, Some(c) if c.ix == ix && c.iy == iy);
        if !same {
            // A cell only turned in (no tick counted) gives no sample.
            if let Some(done) = self.cell.take().filter(|c| c.n > 0) {
                let msg = self.cell_sample(&done, st.stamp_ns);
                self.push(topics::TRUTH_SAMPLES, st.stamp_ns, false, msg);
            }
            self.cell = Some(CellTrace::new(ix, iy, st.stamp_ns, n_classes));
        }
        // On-the-spot turns do not count: no forward motion, so no slip measurement.
        if let Some(c) = self.cell.as_mut().filter(|_| !st.turning_in_place) {
            c.add(st);
        }
    }

    pub(super) fn flush_cell(&mut self) -> Option<SimMessage> {
        let done = self.cell.take().filter(|c| c.n > 0)?;
        let stamp = self.rover.state().stamp_ns;
        let payload = self.cell_sample(&done, stamp);
        Some(SimMessage {
            topic: topics::TRUTH_SAMPLES,
            stamp_ns: stamp,
            latched: false,
            payload,
        })
    }

    fn cell_sample(&mut self, c: &CellTrace, end_ns: u64) -> Payload {
        let n = c.n.max(1) as f64;
        let mean = c.slip_sum / n;
        let var = (c.slip_sq / n - mean * mean).max(0.0);
        let mut best = 0;
        for (k, v) in c.votes.iter().enumerate() {
            if *v > c.votes[best] {
                best = k;
            }
        }
        let id = self.sample_id;
        self.sample_id += 1;
        Payload::SlipSample(SlipSample {
            header: header(end_ns, topics::ODOM_FRAME),
            sample_id: id,
            cell_ix: c.ix,
            cell_iy: c.iy,
            cell_x_m: (c.ix as f64 + 0.5) * CELL_M,
            cell_y_m: (c.iy as f64 + 0.5) * CELL_M,
            cell_m: CELL_M,
            feature_kind: "truth:class_id,slip_curve_pct".into(),
            features: vec![best as f64, c.curve_sum / n],
            slope_deg: c.slope_sum / n,
            lateral_slope_deg: c.lateral_sum / n,
            slip_pct: mean,
            slip_std_pct: var.sqrt(),
            n_slip_measurements: c.n,
            observed_stamp: time(c.start_ns),
            patch_range_m: 0.0,
            traverse_start_stamp: time(c.start_ns),
            traverse_end_stamp: time(end_ns),
        })
    }
}
