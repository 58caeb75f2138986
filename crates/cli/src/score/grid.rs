//! Geometry of a grid_map-style grid: a centre with a yaw in the odom plane, a resolution and a
//! size in rows (along the grid's x) and columns (along its y).
//!
//! grid_map convention (ANYbotics grid_map, and what `/sim/truth/grid` and `/slipmap/grid_map`
//! publish): index (row 0, col 0) is the cell at the (+x, +y) corner of the grid frame, rows run
//! along -x, columns along -y, and each layer is stored column-major: `data[col * rows + row]`.

use anyhow::ensure;

/// Placement of a rotated grid in the odom plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridFrame {
    /// Grid centre, odom x (m).
    pub centre_x_m: f64,
    /// Grid centre, odom y (m).
    pub centre_y_m: f64,
    /// Yaw of the grid frame in odom (rad): its x axis is at this angle from odom x.
    pub yaw_rad: f64,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Cells along the grid's x (the `row_index` dimension).
    pub rows: usize,
    /// Cells along the grid's y (the `column_index` dimension).
    pub cols: usize,
}

impl GridFrame {
    /// Checks that the values are finite and the grid is not empty.
    pub fn new(
        centre_x_m: f64,
        centre_y_m: f64,
        yaw_rad: f64,
        resolution_m: f64,
        rows: usize,
        cols: usize,
    ) -> anyhow::Result<Self> {
        ensure!(
            centre_x_m.is_finite() && centre_y_m.is_finite() && yaw_rad.is_finite(),
            "grid pose is not finite ({centre_x_m}, {centre_y_m}, yaw {yaw_rad})"
        );
        ensure!(
            resolution_m.is_finite() && resolution_m > 0.0,
            "grid resolution {resolution_m} m is not > 0"
        );
        ensure!(rows > 0 && cols > 0, "grid has no cells ({rows} x {cols})");
        Ok(Self {
            centre_x_m,
            centre_y_m,
            yaw_rad,
            resolution_m,
            rows,
            cols,
        })
    }

    /// Side along the grid's x (m).
    pub fn length_x_m(&self) -> f64 {
        self.rows as f64 * self.resolution_m
    }

    /// Side along the grid's y (m).
    pub fn length_y_m(&self) -> f64 {
        self.cols as f64 * self.resolution_m
    }

    /// (row, col) of the cell containing an odom point, `None` outside the grid.
    pub fn index_of(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let (dx, dy) = (x_m - self.centre_x_m, y_m - self.centre_y_m);
        let (s, c) = self.yaw_rad.sin_cos();
        // Into the grid frame: rotate by -yaw.
        let gx = c * dx + s * dy;
        let gy = -s * dx + c * dy;
        let r = ((0.5 * self.length_x_m() - gx) / self.resolution_m).floor();
        let col = ((0.5 * self.length_y_m() - gy) / self.resolution_m).floor();
        let inside = r >= 0.0 && col >= 0.0 && r < self.rows as f64 && col < self.cols as f64;
        inside.then_some((r as usize, col as usize))
    }

    /// Odom position (m) of the centre of cell (row, col) (tests build truth layers with it).
    #[cfg(test)]
    pub fn centre_of(&self, row: usize, col: usize) -> (f64, f64) {
        let gx = 0.5 * self.length_x_m() - (row as f64 + 0.5) * self.resolution_m;
        let gy = 0.5 * self.length_y_m() - (col as f64 + 0.5) * self.resolution_m;
        let (x, y) = self.vector_to_odom(gx, gy);
        (self.centre_x_m + x, self.centre_y_m + y)
    }

    /// Index of cell (row, col) in a column-major layer.
    pub fn data_index(&self, row: usize, col: usize) -> usize {
        col * self.rows + row
    }

    /// Number of cells (the length of every layer).
    pub fn n_cells(&self) -> usize {
        self.rows * self.cols
    }

    /// A vector (or gradient) given along the grid's axes, expressed along odom's axes.
    pub fn vector_to_odom(&self, gx: f64, gy: f64) -> (f64, f64) {
        let (s, c) = self.yaw_rad.sin_cos();
        (c * gx - s * gy, s * gx + c * gy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn near(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn axis_aligned_layout_follows_grid_map() {
        // 4 rows (x) by 3 columns (y) of 0.5 m centred at (1, 2): x in [0, 2], y in [1.25, 2.75].
        let g = GridFrame::new(1.0, 2.0, 0.0, 0.5, 4, 3).unwrap();
        // Row 0 is the +x edge, column 0 the +y edge.
        assert_eq!(g.index_of(1.9, 2.7), Some((0, 0)));
        assert_eq!(g.index_of(0.1, 1.3), Some((3, 2)));
        assert_eq!(g.index_of(1.1, 2.1), Some((1, 1)));
        assert_eq!(g.index_of(2.1, 2.0), None);
        assert_eq!(g.index_of(1.0, 1.2), None);
        let (x, y) = g.centre_of(0, 0);
        assert!(near(x, 1.75) && near(y, 2.5), "{x} {y}");
        assert_eq!(g.data_index(1, 2), 2 * 4 + 1);
    }

    #[test]
    fn rotated_and_offset_grid_is_looked_up_in_its_own_frame() {
        // Grid turned 90 deg: its x axis is odom +y, its y axis odom -x.
        let g = GridFrame::new(10.0, -5.0, std::f64::consts::FRAC_PI_2, 1.0, 4, 2).unwrap();
        // Row 0 (the grid's +x edge) is now at odom y = -5 + 2 - 0.5; column 0 (the grid's +y
        // edge) at odom x = 10 - 1 + 0.5.
        let (x, y) = g.centre_of(0, 0);
        assert!(near(x, 9.5) && near(y, -3.5), "{x} {y}");
        assert_eq!(g.index_of(9.5, -3.5), Some((0, 0)));
        assert_eq!(g.index_of(10.5, -6.5), Some((3, 1)));
        // Every centre maps back to its own index.
        for r in 0..4 {
            for c in 0..2 {
                let (x, y) = g.centre_of(r, c);
                assert_eq!(g.index_of(x, y), Some((r, c)));
            }
        }
        // Outside along odom x (the grid's y spans only 2 m).
        assert_eq!(g.index_of(11.1, -5.0), None);
        // A gradient along the grid's x is along odom +y.
        let (vx, vy) = g.vector_to_odom(0.2, 0.0);
        assert!(near(vx, 0.0) && near(vy, 0.2));
    }

    #[test]
    fn rejects_bad_geometry() {
        assert!(GridFrame::new(0.0, 0.0, 0.0, 0.0, 1, 1).is_err());
        assert!(GridFrame::new(f64::NAN, 0.0, 0.0, 0.4, 1, 1).is_err());
        assert!(GridFrame::new(0.0, 0.0, 0.0, 0.4, 0, 1).is_err());
    }
}
