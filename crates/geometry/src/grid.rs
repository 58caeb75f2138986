//! The 0.4 m cell grid of the `odom` plane (DESIGN.md §4) and a bounded rolling window of cells.
//!
//! A cell index is `(floor(x / cell_m), floor(y / cell_m))` of a position in `odom` (m). Integer
//! [`CellIdx`] and metric positions are never mixed: convert with [`CellGrid`]. [`CellMap`] keeps
//! per-cell data only inside a square window centred on the robot and evicts the rest, as
//! REP-105 advises for odom-frame data (odom drifts, so far-away cells become meaningless).

use std::collections::BTreeMap;

use nalgebra::{Point2, Point3};
use serde::{Deserialize, Serialize};

use crate::error::{check_param, Result};

/// Default cell side (m), as in the paper.
pub const DEFAULT_CELL_M: f64 = 0.4;

/// Integer index of one 0.4 m cell of the odom plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CellIdx {
    /// Column: floor(x_in_odom / cell_m).
    pub ix: i32,
    /// Row: floor(y_in_odom / cell_m).
    pub iy: i32,
}

impl CellIdx {
    /// Builds an index from its two components.
    pub const fn new(ix: i32, iy: i32) -> Self {
        Self { ix, iy }
    }

    /// The cell itself and its 8 neighbours, sorted (row-major by ix then iy).
    pub fn with_neighbours(self) -> [CellIdx; 9] {
        let mut out = [self; 9];
        let mut k = 0;
        for dx in -1..=1 {
            for dy in -1..=1 {
                out[k] = CellIdx::new(self.ix.saturating_add(dx), self.iy.saturating_add(dy));
                k += 1;
            }
        }
        out
    }

    /// Chebyshev distance in cells to another cell.
    pub fn chebyshev(self, other: CellIdx) -> i64 {
        let dx = (i64::from(self.ix) - i64::from(other.ix)).abs();
        let dy = (i64::from(self.iy) - i64::from(other.iy)).abs();
        dx.max(dy)
    }
}

/// The metric cell grid: converts odom positions (m) to cell indices and back.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CellGrid {
    cell_m: f64,
}

impl Default for CellGrid {
    fn default() -> Self {
        Self {
            cell_m: DEFAULT_CELL_M,
        }
    }
}

impl CellGrid {
    /// A grid with square cells of side `cell_m` (m, finite, > 0).
    pub fn new(cell_m: f64) -> Result<Self> {
        check_param(
            cell_m.is_finite() && cell_m > 0.0,
            "cell_m",
            cell_m,
            "finite and > 0",
        )?;
        Ok(Self { cell_m })
    }

    /// Cell side (m).
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Cell containing a position in odom (x, y in m); `None` for non-finite or out-of-range positions.
    pub fn cell_of(&self, position_in_odom: &Point2<f64>) -> Option<CellIdx> {
        let fx = (position_in_odom.x / self.cell_m).floor();
        let fy = (position_in_odom.y / self.cell_m).floor();
        let lim = f64::from(i32::MAX);
        if !(fx.is_finite() && fy.is_finite() && fx.abs() < lim && fy.abs() < lim) {
            return None;
        }
        Some(CellIdx::new(fx as i32, fy as i32))
    }

    /// Cell containing the ground projection (x, y) of a 3-D point in odom.
    pub fn cell_of_point(&self, point_in_odom: &Point3<f64>) -> Option<CellIdx> {
        self.cell_of(&point_in_odom.xy())
    }

    /// Centre of a cell in odom (m).
    pub fn centre(&self, idx: CellIdx) -> Point2<f64> {
        Point2::new(
            (f64::from(idx.ix) + 0.5) * self.cell_m,
            (f64::from(idx.iy) + 0.5) * self.cell_m,
        )
    }

    /// The four corners of a cell in odom (m), counter-clockwise from (min x, min y).
    pub fn corners(&self, idx: CellIdx) -> [Point2<f64>; 4] {
        let x0 = f64::from(idx.ix) * self.cell_m;
        let y0 = f64::from(idx.iy) * self.cell_m;
        let x1 = x0 + self.cell_m;
        let y1 = y0 + self.cell_m;
        [
            Point2::new(x0, y0),
            Point2::new(x1, y0),
            Point2::new(x1, y1),
            Point2::new(x0, y1),
        ]
    }
}

/// Sparse per-cell storage bounded to a square window of cells centred on the robot.
#[derive(Debug, Clone)]
pub struct CellMap<T> {
    grid: CellGrid,
    half_cells: i32,
    centre: Option<CellIdx>,
    cells: BTreeMap<CellIdx, T>,
}

impl<T> CellMap<T> {
    /// A map whose window spans `window_m` (m) on a side (at least one cell), centred on the robot.
    pub fn new(grid: CellGrid, window_m: f64) -> Result<Self> {
        check_param(
            window_m.is_finite() && window_m > 0.0,
            "window_m",
            window_m,
            "finite and > 0",
        )?;
        let cells_side = (window_m / grid.cell_m()).ceil();
        check_param(
            cells_side < 1.0e6,
            "window_m",
            window_m,
            "< 1e6 cells on a side",
        )?;
        let half_cells = ((cells_side as i32) / 2).max(0);
        Ok(Self {
            grid,
            half_cells,
            centre: None,
            cells: BTreeMap::new(),
        })
    }

    /// The grid this map is indexed on.
    pub fn grid(&self) -> &CellGrid {
        &self.grid
    }

    /// Half width of the window in cells (the window is `2 * half + 1` cells on a side).
    pub fn half_window_cells(&self) -> i32 {
        self.half_cells
    }

    /// Cell the window is centred on (the robot's cell), once known.
    pub fn centre(&self) -> Option<CellIdx> {
        self.centre
    }

    /// True when a cell lies inside the current window (always true before the first recentre).
    pub fn in_window(&self, idx: CellIdx) -> bool {
        match self.centre {
            None => true,
            Some(c) => c.chebyshev(idx) <= i64::from(self.half_cells),
        }
    }

    /// Moves the window to the robot position in odom (m) and returns the evicted cells, sorted by index.
    pub fn recentre(&mut self, robot_in_odom: &Point2<f64>) -> Vec<(CellIdx, T)> {
        let Some(c) = self.grid.cell_of(robot_in_odom) else {
            return Vec::new();
        };
        self.recentre_on(c)
    }

    /// Moves the window to a given centre cell and returns the evicted cells, sorted by index.
    pub fn recentre_on(&mut self, centre: CellIdx) -> Vec<(CellIdx, T)> {
        if self.centre == Some(centre) {
            return Vec::new();
        }
        self.centre = Some(centre);
        let half = i64::from(self.half_cells);
        let old = std::mem::take(&mut self.cells);
        let mut evicted = Vec::new();
        for (k, v) in old {
            if centre.chebyshev(k) <= half {
                self.cells.insert(k, v);
            } else {
                evicted.push((k, v));
            }
        }
        evicted
    }

    /// Data of a cell, if stored.
    pub fn get(&self, idx: CellIdx) -> Option<&T> {
        self.cells.get(&idx)
    }

    /// Mutable data of a cell, if stored.
    pub fn get_mut(&mut self, idx: CellIdx) -> Option<&mut T> {
        self.cells.get_mut(&idx)
    }

    /// Data of a cell, created with `make` if missing; `None` when the cell is outside the window.
    pub fn get_or_insert_with(&mut self, idx: CellIdx, make: impl FnOnce() -> T) -> Option<&mut T> {
        if !self.in_window(idx) {
            return None;
        }
        Some(self.cells.entry(idx).or_insert_with(make))
    }

    /// Removes and returns a cell's data.
    pub fn remove(&mut self, idx: CellIdx) -> Option<T> {
        self.cells.remove(&idx)
    }

    /// Number of stored cells.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True when no cell is stored.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Stored cells in index order.
    pub fn iter(&self) -> impl Iterator<Item = (&CellIdx, &T)> {
        self.cells.iter()
    }

    /// Removes every cell.
    pub fn clear(&mut self) {
        self.cells.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn floor_for_negative_coordinates() {
        let g = CellGrid::default();
        assert_eq!(
            g.cell_of(&Point2::new(-0.01, 0.39)),
            Some(CellIdx::new(-1, 0))
        );
        assert_eq!(
            g.cell_of(&Point2::new(0.4, -0.4)),
            Some(CellIdx::new(1, -1))
        );
        assert_eq!(g.cell_of(&Point2::new(f64::NAN, 0.0)), None);
        assert!(CellGrid::new(0.0).is_err());
        assert!(CellGrid::new(f64::INFINITY).is_err());
    }

    #[test]
    fn window_evicts_far_cells_sorted() {
        let g = CellGrid::default();
        let mut m: CellMap<u32> = CellMap::new(g, 2.0).unwrap(); // 5 cells: half = 2
        assert_eq!(m.half_window_cells(), 2);
        m.recentre_on(CellIdx::new(0, 0));
        for ix in -2..=2 {
            *m.get_or_insert_with(CellIdx::new(ix, 0), || 0).unwrap() += 1;
        }
        assert!(m.get_or_insert_with(CellIdx::new(3, 0), || 0).is_none());
        let ev = m.recentre(&Point2::new(0.4 * 2.5, 0.1)); // centre cell (2, 0)
        let keys: Vec<_> = ev.iter().map(|(k, _)| *k).collect();
        assert_eq!(keys, vec![CellIdx::new(-2, 0), CellIdx::new(-1, 0)]);
        assert_eq!(m.len(), 3);
        assert!(CellMap::<u8>::new(g, -1.0).is_err());
    }

    #[test]
    fn neighbours_are_nine_distinct() {
        let n = CellIdx::new(5, -3).with_neighbours();
        let mut v = n.to_vec();
        v.sort();
        v.dedup();
        assert_eq!(v.len(), 9);
        assert!(n.iter().all(|c| c.chebyshev(CellIdx::new(5, -3)) <= 1));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        #[test]
        fn index_centre_round_trip(ix in -100_000i32..100_000, iy in -100_000i32..100_000, cell in 0.05f64..2.0) {
            let g = CellGrid::new(cell).unwrap();
            let idx = CellIdx::new(ix, iy);
            prop_assert_eq!(g.cell_of(&g.centre(idx)), Some(idx));
        }

        #[test]
        fn position_lies_in_its_cell(x in -1.0e4f64..1.0e4, y in -1.0e4f64..1.0e4) {
            let g = CellGrid::default();
            let idx = g.cell_of(&Point2::new(x, y)).unwrap();
            let c = g.centre(idx);
            prop_assert!((x - c.x).abs() <= 0.2 + 1e-9 && (y - c.y).abs() <= 0.2 + 1e-9);
        }
    }
}
