//! Rasterisation of the rolling cell window into row-major grids (the costmap, speed mask and
//! grid-map layers), as nav_msgs/OccupancyGrid lays them out: origin at the (min x, min y)
//! corner of the window in `odom`, x along rows, cell (0, 0) first.

use slipmap_geometry::grid::CellIdx;

/// Placement of a square rolling window of cells in the odom plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowGeometry {
    /// Cell at the window's centre (the robot's cell).
    pub centre: CellIdx,
    /// Half width in cells (the window is `2 * half + 1` cells on a side).
    pub half_cells: i32,
    /// Cell side (m).
    pub cell_m: f64,
}

impl WindowGeometry {
    /// Cells on a side.
    pub fn side_cells(&self) -> u32 {
        (2 * self.half_cells + 1).max(1) as u32
    }

    /// Lowest cell index (min x, min y corner).
    pub fn first_cell(&self) -> CellIdx {
        CellIdx::new(
            self.centre.ix - self.half_cells,
            self.centre.iy - self.half_cells,
        )
    }

    /// Position (m, odom) of the window's (min x, min y) corner.
    pub fn origin_in_odom_m(&self) -> (f64, f64) {
        let c = self.first_cell();
        (f64::from(c.ix) * self.cell_m, f64::from(c.iy) * self.cell_m)
    }

    /// Position (m, odom) of the window's centre.
    pub fn centre_in_odom_m(&self) -> (f64, f64) {
        let (x0, y0) = self.origin_in_odom_m();
        let side = f64::from(self.side_cells()) * self.cell_m;
        (x0 + side / 2.0, y0 + side / 2.0)
    }

    /// Row-major index of a cell in the window, `None` outside.
    pub fn index_of(&self, idx: CellIdx) -> Option<usize> {
        let c = self.first_cell();
        let (dx, dy) = (
            i64::from(idx.ix) - i64::from(c.ix),
            i64::from(idx.iy) - i64::from(c.iy),
        );
        let n = i64::from(self.side_cells());
        ((0..n).contains(&dx) && (0..n).contains(&dy)).then(|| (dy * n + dx) as usize)
    }

    /// Fills a row-major grid by calling `value` for every cell of the window.
    pub fn raster<T>(&self, mut value: impl FnMut(CellIdx) -> T) -> Vec<T> {
        let n = self.side_cells() as i32;
        let c = self.first_cell();
        let mut out = Vec::with_capacity((n * n) as usize);
        for dy in 0..n {
            for dx in 0..n {
                out.push(value(CellIdx::new(c.ix + dx, c.iy + dy)));
            }
        }
        out
    }
}

/// Occupancy value (0..100) of a predicted slip (%): negative slip is 0, above 100 is 100.
pub fn slip_to_cost(slip_pct: f64) -> i8 {
    if !slip_pct.is_finite() {
        return -1;
    }
    slip_pct.round().clamp(0.0, 100.0) as i8
}

/// Nav2 speed-mask value (percent of maximum speed, 1..100) for a predicted slip (%):
/// 100 at no slip, falling linearly to `min_speed_pct` at `stop_slip_pct`.
pub fn slip_to_speed_pct(slip_pct: f64, stop_slip_pct: f64, min_speed_pct: f64) -> i8 {
    if !slip_pct.is_finite() {
        return -1;
    }
    let frac = (slip_pct.max(0.0) / stop_slip_pct).min(1.0);
    let speed = 100.0 - frac * (100.0 - min_speed_pct);
    speed.round().clamp(min_speed_pct.max(1.0), 100.0) as i8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_layout_row_major_from_min_corner() {
        let w = WindowGeometry {
            centre: CellIdx::new(10, -3),
            half_cells: 2,
            cell_m: 0.4,
        };
        assert_eq!(w.side_cells(), 5);
        let (x0, y0) = w.origin_in_odom_m();
        assert!((x0 - 3.2).abs() < 1e-12 && (y0 + 2.0).abs() < 1e-12);
        let g = w.raster(|c| (c.ix, c.iy));
        assert_eq!(g[0], (8, -5));
        assert_eq!(g[1], (9, -5));
        assert_eq!(g[5], (8, -4));
        assert_eq!(w.index_of(CellIdx::new(9, -4)), Some(6));
        assert_eq!(g[6], (9, -4));
        assert_eq!(w.index_of(CellIdx::new(13, 0)), None);
        let (cx, cy) = w.centre_in_odom_m();
        assert!((cx - 4.2).abs() < 1e-12 && (cy + 1.0).abs() < 1e-12);
    }

    #[test]
    fn cost_and_speed_mapping() {
        assert_eq!(slip_to_cost(-5.0), 0);
        assert_eq!(slip_to_cost(42.4), 42);
        assert_eq!(slip_to_cost(250.0), 100);
        assert_eq!(slip_to_cost(f64::NAN), -1);
        assert_eq!(slip_to_speed_pct(0.0, 60.0, 10.0), 100);
        assert_eq!(slip_to_speed_pct(30.0, 60.0, 10.0), 55);
        assert_eq!(slip_to_speed_pct(90.0, 60.0, 10.0), 10);
        assert_eq!(slip_to_speed_pct(f64::NAN, 60.0, 10.0), -1);
    }
}
