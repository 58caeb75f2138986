//! Where the planner's slip layer comes from: the true slip of each cell (the oracle), or
//! costmap messages (nav_msgs/OccupancyGrid, slip % per cell, -1 unknown, in an odom frame)
//! registered into the world through the rover's localisation.
//!
//! "True slip" is what slipmap's costmap predicts, made exact: the terrain curve of the cell's
//! class at the cell's longitudinal slope along the rover's current heading, clamped to the
//! world's slip range and rounded to the costmap's whole percent.

use nalgebra::{Isometry3, Point3};
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::geometry_msgs::{Point, Pose, Quaternion};
use slipmap_msgs::nav_msgs::{MapMetaData, OccupancyGrid};
use slipmap_pipeline::input::isometry;
use slipmap_pipeline::output::header;
use slipmap_pipeline::raster::slip_to_cost;
use slipmap_sim::{World, CELL_M};

use crate::error::{DriveError, Result};
use crate::grid::{PlanGrid, SlipLayer};

/// True slip (%) of a cell driven along `heading_rad`: its class's curve at the longitudinal
/// slope, clamped to the world's slip range, rounded to a whole percent within 0..100 (the
/// costmap's values).
pub fn true_slip_pct(world: &World, grid: &PlanGrid, index: usize, heading_rad: f64) -> f64 {
    let class = usize::from(grid.truth.class_id[index]).min(world.terrains.len() - 1);
    let noise = &world.config.slip_noise;
    let slip = world.terrains[class]
        .slip
        .slip_pct_at(grid.slope_along_deg(index, heading_rad))
        .clamp(noise.min_slip_pct, noise.max_slip_pct);
    f64::from(slip_to_cost(slip))
}

/// The true slip of every cell at `heading_rad` (the oracle's layer).
pub fn truth_layer(world: &World, grid: &PlanGrid, heading_rad: f64) -> SlipLayer {
    SlipLayer {
        slip_pct: (0..grid.len())
            .map(|k| true_slip_pct(world, grid, k, heading_rad) as f32)
            .collect(),
    }
}

/// A costmap message covering the whole map in the world frame, every cell `value(index)`
/// (None: -1 unknown); for feeding a planner the truth or a constant through the same path
/// as slipmap's costmaps.
pub fn costmap_of(
    grid: &PlanGrid,
    stamp_ns: i64,
    value: impl Fn(usize) -> Option<f64>,
) -> OccupancyGrid {
    let data = (0..grid.len())
        .map(|k| value(k).map_or(-1, slip_to_cost))
        .collect();
    OccupancyGrid {
        header: header(stamp_ns, "world"),
        info: MapMetaData {
            map_load_time: Time::from_nanos(stamp_ns),
            resolution: CELL_M as f32,
            width: grid.nx() as u32,
            height: grid.ny() as u32,
            origin: Pose {
                position: Point {
                    x: f64::from(grid.ix0()) * CELL_M,
                    y: f64::from(grid.iy0()) * CELL_M,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        },
        data,
    }
}

/// Writes the known cells of `costmap` (whose frame lies at `world_from_frame`) into `layer`:
/// every map cell whose centre falls on a known costmap cell takes its value; unknown costmap
/// cells leave the layer as it was (the planner remembers what slipped out of the rolling
/// window). Returns how many cells were written.
pub fn apply_costmap(
    layer: &mut SlipLayer,
    grid: &PlanGrid,
    costmap: &OccupancyGrid,
    world_from_frame: &Isometry3<f64>,
) -> Result<usize> {
    let info = &costmap.info;
    let res = f64::from(info.resolution);
    if !(res.is_finite() && res > 0.0) {
        return Err(DriveError::BadCostmap {
            reason: "resolution is not a positive number",
        });
    }
    let (w, h) = (info.width as usize, info.height as usize);
    if w.checked_mul(h) != Some(costmap.data.len()) {
        return Err(DriveError::BadCostmap {
            reason: "data length is not width x height",
        });
    }
    if w == 0 || h == 0 {
        return Ok(0);
    }
    let frame_from_grid = isometry(&info.origin).ok_or(DriveError::BadCostmap {
        reason: "origin pose is not finite or its quaternion is zero",
    })?;
    let world_from_grid = world_from_frame * frame_from_grid;
    let grid_from_world = world_from_grid.inverse();
    // The costmap's footprint in the world, as a box of map cells.
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for (cx, cy) in [
        (0.0, 0.0),
        (w as f64, 0.0),
        (0.0, h as f64),
        (w as f64, h as f64),
    ] {
        let p = world_from_grid * Point3::new(cx * res, cy * res, 0.0);
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    let col0 = ((lo[0] / CELL_M).floor() as i64 - i64::from(grid.ix0())).max(0);
    let row0 = ((lo[1] / CELL_M).floor() as i64 - i64::from(grid.iy0())).max(0);
    let col1 = ((hi[0] / CELL_M).ceil() as i64 - i64::from(grid.ix0())).min(grid.nx() as i64);
    let row1 = ((hi[1] / CELL_M).ceil() as i64 - i64::from(grid.iy0())).min(grid.ny() as i64);
    let mut written = 0;
    for row in row0..row1 {
        for col in col0..col1 {
            let k = row as usize * grid.nx() + col as usize;
            let c = grid.centre_m(k);
            let q = grid_from_world * Point3::new(c[0], c[1], 0.0);
            let (i, j) = ((q.x / res).floor(), (q.y / res).floor());
            if i < 0.0 || j < 0.0 || i >= w as f64 || j >= h as f64 {
                continue;
            }
            let v = costmap.data[j as usize * w + i as usize];
            if v >= 0 {
                layer.slip_pct[k] = f32::from(v);
                written += 1;
            }
        }
    }
    Ok(written)
}

/// A new costmap into the planner's layer: with `remember`, over what the layer holds (cells
/// outside the costmap keep their value); without, the layer becomes the costmap alone. A
/// costmap that cannot be read leaves the layer as it was.
pub fn take_costmap(
    layer: &mut SlipLayer,
    grid: &PlanGrid,
    costmap: &OccupancyGrid,
    world_from_frame: &Isometry3<f64>,
    remember: bool,
) -> Result<usize> {
    if remember {
        return apply_costmap(layer, grid, costmap, world_from_frame);
    }
    let mut fresh = SlipLayer::unknown(grid);
    let n = apply_costmap(&mut fresh, grid, costmap, world_from_frame)?;
    *layer = fresh;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::test_grid;
    use nalgebra::{Translation3, UnitQuaternion};

    fn grid() -> PlanGrid {
        test_grid((-10, -5), (20, 10), |_, _| 0.0)
    }

    #[test]
    fn a_world_costmap_round_trips_exactly() {
        let g = grid();
        let value = |k: usize| {
            if k.is_multiple_of(7) {
                None
            } else {
                Some((k % 101) as f64)
            }
        };
        let msg = costmap_of(&g, 5, value);
        let mut layer = SlipLayer::unknown(&g);
        let n = apply_costmap(&mut layer, &g, &msg, &Isometry3::identity()).expect("valid");
        for k in 0..g.len() {
            assert_eq!(layer.get(k), value(k), "cell {k}");
        }
        assert_eq!(n, (0..g.len()).filter(|k| !k.is_multiple_of(7)).count());
    }

    #[test]
    fn a_costmap_in_a_moved_frame_lands_on_the_right_cells() {
        let g = grid();
        // A 3 x 2 costmap in a frame turned by 90 deg and moved: its cell (i, j) centre at
        // frame (0.2 + 0.4 i, 0.2 + 0.4 j) is world (1.0 - 0.4 j, -0.6 + 0.4 i), a map cell centre.
        let world_from_frame = Isometry3::from_parts(
            Translation3::new(1.2, -0.8, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let mut msg = costmap_of(&g, 0, |_| None);
        msg.info.width = 3;
        msg.info.height = 2;
        msg.info.origin.position = Point {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        };
        msg.data = vec![10, 11, 12, 20, -1, 22];
        let mut layer = SlipLayer::unknown(&g);
        layer.slip_pct[0] = 55.0;
        let n = apply_costmap(&mut layer, &g, &msg, &world_from_frame).expect("valid");
        assert_eq!(n, 5);
        let at = |x: f64, y: f64| layer.get(g.index_of(x, y).expect("on map"));
        assert_eq!(at(1.0, -0.6), Some(10.0));
        assert_eq!(at(1.0, -0.2), Some(11.0));
        assert_eq!(at(1.0, 0.2), Some(12.0));
        assert_eq!(at(0.6, -0.6), Some(20.0));
        assert_eq!(at(0.6, -0.2), None, "unknown costmap cell stays unknown");
        assert_eq!(at(0.6, 0.2), Some(22.0));
        assert_eq!(
            layer.get(0),
            Some(55.0),
            "cells outside the costmap keep their value"
        );
        assert_eq!(layer.known(), 6);
    }

    #[test]
    fn without_memory_the_layer_is_the_latest_costmap() {
        let g = grid();
        let mut small = costmap_of(&g, 0, |_| None);
        small.info.width = 2;
        small.info.height = 1;
        small.data = vec![30, -1];
        for remember in [true, false] {
            let mut layer = SlipLayer::unknown(&g);
            layer.slip_pct[100] = 44.0;
            layer.slip_pct[0] = 7.0;
            let n = take_costmap(&mut layer, &g, &small, &Isometry3::identity(), remember)
                .expect("valid");
            assert_eq!(n, 1);
            // Cell (0, 0) of the costmap is map cell (0, 0) (same origin and resolution).
            assert_eq!(layer.get(0), Some(30.0));
            assert_eq!(
                layer.get(100),
                remember.then_some(44.0),
                "remember {remember}"
            );
            assert_eq!(layer.known(), if remember { 2 } else { 1 });
            let mut bad = small.clone();
            bad.data.pop();
            let before = layer.clone();
            assert!(take_costmap(&mut layer, &g, &bad, &Isometry3::identity(), remember).is_err());
            let same = layer
                .slip_pct
                .iter()
                .zip(&before.slip_pct)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "a bad costmap changes nothing");
        }
    }

    #[test]
    fn malformed_costmaps_are_errors() {
        let g = grid();
        let mut layer = SlipLayer::unknown(&g);
        let mut msg = costmap_of(&g, 0, |_| Some(1.0));
        msg.data.pop();
        assert!(apply_costmap(&mut layer, &g, &msg, &Isometry3::identity()).is_err());
        let mut msg = costmap_of(&g, 0, |_| Some(1.0));
        msg.info.resolution = 0.0;
        assert!(apply_costmap(&mut layer, &g, &msg, &Isometry3::identity()).is_err());
        let mut msg = costmap_of(&g, 0, |_| Some(1.0));
        msg.info.origin.orientation.w = f64::NAN;
        assert!(apply_costmap(&mut layer, &g, &msg, &Isometry3::identity()).is_err());
        assert_eq!(layer.known(), 0, "nothing written from a bad costmap");
    }
}
