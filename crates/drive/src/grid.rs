//! The planner's map: the world's 0.4 m cells (the simulator's truth-grid indexing, world
//! frame), each with its steepest slope and the slip (%) the planner currently believes.

use slipmap_sim::{TruthGrid, World, CELL_M};

/// Cell geometry and terrain shape of the planner's map (world frame of the world yaml): the
/// simulator's truth grid, whose indexing the planner uses.
#[derive(Debug, Clone)]
pub struct PlanGrid {
    /// Simulator truth per cell (class, plane gradient, steepest slope in deg).
    pub truth: TruthGrid,
}

impl PlanGrid {
    /// The grid of a world (its truth grid, which covers the heightmap).
    pub fn of_world(world: &World) -> Self {
        Self {
            truth: world.truth_grid(),
        }
    }

    /// Cell index x (floor(x / 0.4)) of column 0.
    pub fn ix0(&self) -> i32 {
        self.truth.ix0
    }

    /// Cell index y of row 0.
    pub fn iy0(&self) -> i32 {
        self.truth.iy0
    }

    /// Columns.
    pub fn nx(&self) -> usize {
        self.truth.nx
    }

    /// Rows.
    pub fn ny(&self) -> usize {
        self.truth.ny
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx() * self.ny()
    }

    /// True when the grid has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row-major index of the cell holding world point (x, y) (m), None outside the grid.
    pub fn index_of(&self, x_m: f64, y_m: f64) -> Option<usize> {
        if !(x_m.is_finite() && y_m.is_finite()) {
            return None;
        }
        let col = (x_m / CELL_M).floor() as i64 - i64::from(self.ix0());
        let row = (y_m / CELL_M).floor() as i64 - i64::from(self.iy0());
        if col < 0 || row < 0 || col >= self.nx() as i64 || row >= self.ny() as i64 {
            return None;
        }
        Some(row as usize * self.nx() + col as usize)
    }

    /// (column, row) of a row-major index.
    pub fn col_row(&self, index: usize) -> (usize, usize) {
        (index % self.nx(), index / self.nx())
    }

    /// World centre (m) of a cell by row-major index.
    pub fn centre_m(&self, index: usize) -> [f64; 2] {
        let (col, row) = self.col_row(index);
        [
            (f64::from(self.ix0()) + col as f64 + 0.5) * CELL_M,
            (f64::from(self.iy0()) + row as f64 + 0.5) * CELL_M,
        ]
    }

    /// Steepest slope (deg) of a cell's plane.
    pub fn slope_deg(&self, index: usize) -> f64 {
        f64::from(self.truth.slope_deg[index])
    }

    /// Longitudinal slope (deg, uphill positive) of a cell driven along `heading_rad`.
    pub fn slope_along_deg(&self, index: usize, heading_rad: f64) -> f64 {
        let g = f64::from(self.truth.dzdx[index]) * heading_rad.cos()
            + f64::from(self.truth.dzdy[index]) * heading_rad.sin();
        g.atan().to_degrees()
    }

    /// Whether a cell is within `margin_cells` of the grid's edge.
    pub fn near_edge(&self, index: usize, margin_cells: usize) -> bool {
        let (col, row) = self.col_row(index);
        col < margin_cells
            || row < margin_cells
            || col + margin_cells >= self.nx()
            || row + margin_cells >= self.ny()
    }
}

/// Distance (m) between two points of the world's plane.
pub fn distance_m(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// What the planner believes of each cell's slip (%): NaN where nothing is known (the planner
/// then assumes the mean of the known cells, and no slip when it knows none, as the
/// terrain-blind planner assumes of every cell).
#[derive(Debug, Clone, PartialEq)]
pub struct SlipLayer {
    /// Slip (%) per cell, row-major like [`PlanGrid`]; NaN unknown.
    pub slip_pct: Vec<f32>,
}

impl SlipLayer {
    /// A layer with every cell unknown.
    pub fn unknown(grid: &PlanGrid) -> Self {
        Self {
            slip_pct: vec![f32::NAN; grid.len()],
        }
    }

    /// Slip (%) of a cell, None when unknown.
    pub fn get(&self, index: usize) -> Option<f64> {
        self.slip_pct
            .get(index)
            .copied()
            .filter(|v| v.is_finite())
            .map(f64::from)
    }

    /// Cells with a known slip.
    pub fn known(&self) -> usize {
        self.slip_pct.iter().filter(|v| v.is_finite()).count()
    }

    /// Mean slip (%) of the known cells, 0 when none is known: what the planner assumes of a
    /// cell it knows nothing about.
    pub fn mean_known_pct(&self) -> f64 {
        let (sum, n) = self
            .slip_pct
            .iter()
            .filter(|v| v.is_finite())
            .fold((0.0, 0usize), |(s, n), v| (s + f64::from(*v), n + 1));
        if n == 0 {
            0.0
        } else {
            sum / n as f64
        }
    }
}

/// A flat test grid: `nx` x `ny` cells from cell (ix0, iy0), class 0, no gradient, the
/// steepest slope of cell (col, row) given by `slope_deg`.
#[cfg(test)]
pub(crate) fn test_grid(
    (ix0, iy0): (i32, i32),
    (nx, ny): (usize, usize),
    slope_deg: impl Fn(usize, usize) -> f32,
) -> PlanGrid {
    let n = nx * ny;
    let truth = TruthGrid {
        ix0,
        iy0,
        nx,
        ny,
        class_id: vec![0; n],
        elevation_m: vec![0.0; n],
        dzdx: vec![0.0; n],
        dzdy: vec![0.0; n],
        slope_deg: (0..n).map(|k| slope_deg(k % nx, k / nx)).collect(),
    };
    PlanGrid { truth }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> PlanGrid {
        let mut g = test_grid((-5, -3), (10, 6), |_, _| 5.7);
        g.truth.dzdx = vec![0.1; 60];
        g
    }

    #[test]
    fn index_and_centre_round_trip() {
        let g = grid();
        // Cell (-5, -3) spans x [-2.0, -1.6), y [-1.2, -0.8).
        assert_eq!(g.index_of(-1.9, -1.1), Some(0));
        assert_eq!(g.index_of(-2.01, -1.1), None);
        assert_eq!(g.index_of(1.99, 1.19), Some(59));
        assert_eq!(g.index_of(2.0, 0.0), None);
        assert_eq!(g.index_of(f64::NAN, 0.0), None);
        for k in [0, 7, 23, 59] {
            let c = g.centre_m(k);
            assert_eq!(g.index_of(c[0], c[1]), Some(k));
        }
        let c = g.centre_m(0);
        assert!((c[0] + 1.8).abs() < 1e-12 && (c[1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn slope_along_heading_is_signed() {
        let g = grid();
        let up = g.slope_along_deg(0, 0.0);
        assert!((up - 0.1f64.atan().to_degrees()).abs() < 1e-6);
        assert!((g.slope_along_deg(0, std::f64::consts::PI) + up).abs() < 1e-6);
        assert!(g.slope_along_deg(0, std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    }

    #[test]
    fn edges_and_unknown_layer() {
        let g = grid();
        assert!(g.near_edge(0, 1));
        assert!(!g.near_edge(2 * 10 + 4, 2));
        assert!(g.near_edge(2 * 10 + 8, 2));
        let mut l = SlipLayer::unknown(&g);
        assert_eq!(l.known(), 0);
        l.slip_pct[3] = 12.0;
        assert_eq!(l.get(3), Some(12.0));
        assert_eq!(l.get(4), None);
        assert_eq!(l.get(600), None);
        assert_eq!(l.known(), 1);
        l.slip_pct[5] = 20.0;
        assert!((l.mean_known_pct() - 16.0).abs() < 1e-12);
        assert_eq!(SlipLayer::unknown(&g).mean_known_pct(), 0.0);
    }
}
