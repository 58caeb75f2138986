//! A* over the 0.4 m cells, 8-connected: cost = path length (m) x (1 + `slip_weight` x slip /
//! 100) of each cell entered, with cells steeper than `max_slope_deg` (and the map's rim)
//! impassable. A cell of unknown slip costs as the mean of the known cells (an unexplored cell
//! is neither better nor worse than the terrain seen so far), so a planner that knows nothing
//! plans as the terrain-blind one.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use slipmap_sim::CELL_M;

use crate::error::{check, DriveError, Result};
use crate::grid::{distance_m, PlanGrid, SlipLayer};

/// Planner settings (checked by [`PlannerParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerParams {
    /// Weight of slip in the path cost: a cell at 100 % slip costs 1 + this times its length.
    pub slip_weight: f64,
    /// Cells whose steepest slope exceeds this (deg) are not driven.
    pub max_slope_deg: f64,
    /// Cells this close (cells) to the map's edge are not driven.
    pub edge_margin_cells: usize,
}

impl Default for PlannerParams {
    fn default() -> Self {
        Self {
            slip_weight: 2.0,
            max_slope_deg: 20.0,
            edge_margin_cells: 3,
        }
    }
}

impl PlannerParams {
    /// Errors on a weight outside [0, 100] or a slope limit outside (0, 60] deg.
    pub fn check(&self) -> Result<()> {
        check(
            "slip_weight",
            self.slip_weight,
            (0.0..=100.0).contains(&self.slip_weight),
            "in [0, 100]",
        )?;
        check(
            "max_slope_deg",
            self.max_slope_deg,
            self.max_slope_deg > 0.0 && self.max_slope_deg <= 60.0,
            "in (0, 60] deg",
        )
    }

    /// Whether the planner may drive a cell.
    pub fn passable(&self, grid: &PlanGrid, index: usize) -> bool {
        !grid.near_edge(index, self.edge_margin_cells)
            && grid.slope_deg(index) <= self.max_slope_deg
    }
}

/// A planned path.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Waypoints (world frame, m): the start point, the centres of the cells where the path
    /// turns, the goal point.
    pub points: Vec<[f64; 2]>,
    /// Path cost (m-equivalents).
    pub cost: f64,
    /// Length (m) of the cell path.
    pub length_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    index: usize,
}
impl Eq for Open {}
impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on f, ties by index (deterministic).
        other
            .f
            .total_cmp(&self.f)
            .then_with(|| other.index.cmp(&self.index))
    }
}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Cost multiplier of entering a cell: 1 + weight x max(slip, 0) / 100, with `unknown_pct`
/// for a cell of unknown slip.
pub fn cell_factor(
    params: &PlannerParams,
    layer: &SlipLayer,
    index: usize,
    unknown_pct: f64,
) -> f64 {
    let slip = layer.get(index).unwrap_or(unknown_pct).clamp(0.0, 100.0);
    1.0 + params.slip_weight * slip / 100.0
}

/// Plans from `start_m` to `goal_m` (world frame, m). The start cell may be impassable (the
/// rover drives out of it); an impassable or off-map goal, or no path, is an error.
pub fn plan(
    grid: &PlanGrid,
    layer: &SlipLayer,
    params: &PlannerParams,
    start_m: [f64; 2],
    goal_m: [f64; 2],
) -> Result<Plan> {
    let start = grid
        .index_of(start_m[0], start_m[1])
        .ok_or(DriveError::OffMap { point_m: start_m })?;
    let goal = grid
        .index_of(goal_m[0], goal_m[1])
        .ok_or(DriveError::OffMap { point_m: goal_m })?;
    if !params.passable(grid, goal) {
        return Err(DriveError::NoPath {
            from_m: start_m,
            to_m: goal_m,
        });
    }
    let n = grid.len();
    let unknown_pct = layer.mean_known_pct();
    let mut g = vec![f64::INFINITY; n];
    let mut came = vec![usize::MAX; n];
    let mut closed = vec![false; n];
    let goal_c = grid.centre_m(goal);
    let h = |i: usize| distance_m(grid.centre_m(i), goal_c);
    let mut open = BinaryHeap::new();
    g[start] = 0.0;
    open.push(Open {
        f: h(start),
        index: start,
    });
    let (nx, ny) = (grid.nx() as i64, grid.ny() as i64);
    while let Some(Open { index, .. }) = open.pop() {
        if closed[index] {
            continue;
        }
        if index == goal {
            break;
        }
        closed[index] = true;
        let (col, row) = grid.col_row(index);
        let (col, row) = (col as i64, row as i64);
        for (dc, dr) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let (c2, r2) = (col + dc, row + dr);
            if c2 < 0 || r2 < 0 || c2 >= nx || r2 >= ny {
                continue;
            }
            let j = (r2 * nx + c2) as usize;
            if closed[j] || !params.passable(grid, j) {
                continue;
            }
            let diagonal = dc != 0 && dr != 0;
            if diagonal {
                // No corner cutting past an impassable cell.
                let a = (row * nx + c2) as usize;
                let b = (r2 * nx + col) as usize;
                if !params.passable(grid, a) || !params.passable(grid, b) {
                    continue;
                }
            }
            let step = if diagonal {
                CELL_M * std::f64::consts::SQRT_2
            } else {
                CELL_M
            };
            let cand = g[index] + step * cell_factor(params, layer, j, unknown_pct);
            if cand < g[j] {
                g[j] = cand;
                came[j] = index;
                open.push(Open {
                    f: cand + h(j),
                    index: j,
                });
            }
        }
    }
    if !g[goal].is_finite() {
        return Err(DriveError::NoPath {
            from_m: start_m,
            to_m: goal_m,
        });
    }
    let mut cells = vec![goal];
    while let Some(&last) = cells.last() {
        if last == start {
            break;
        }
        cells.push(came[last]);
    }
    cells.reverse();
    let length_m = cells
        .windows(2)
        .map(|w| distance_m(grid.centre_m(w[0]), grid.centre_m(w[1])))
        .sum();
    Ok(Plan {
        points: simplify(grid, &cells, start_m, goal_m),
        cost: g[goal],
        length_m,
    })
}

/// The start point, the cell centres where the cell path changes direction, the goal point.
fn simplify(
    grid: &PlanGrid,
    cells: &[usize],
    start_m: [f64; 2],
    goal_m: [f64; 2],
) -> Vec<[f64; 2]> {
    let mut out = vec![start_m];
    let dir = |a: usize, b: usize| {
        let (ca, ra) = grid.col_row(a);
        let (cb, rb) = grid.col_row(b);
        (cb as i64 - ca as i64, rb as i64 - ra as i64)
    };
    for k in 1..cells.len().saturating_sub(1) {
        if dir(cells[k - 1], cells[k]) != dir(cells[k], cells[k + 1]) {
            out.push(grid.centre_m(cells[k]));
        }
    }
    out.push(goal_m);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::test_grid;

    /// A flat 30 x 20 cell grid with slopes given per cell.
    fn grid(slope: impl Fn(usize, usize) -> f32) -> PlanGrid {
        test_grid((0, 0), (30, 20), slope)
    }

    fn params() -> PlannerParams {
        PlannerParams {
            edge_margin_cells: 1,
            ..PlannerParams::default()
        }
    }

    #[test]
    fn straight_line_on_free_ground() {
        let g = grid(|_, _| 0.0);
        let l = SlipLayer::unknown(&g);
        let p = plan(&g, &l, &params(), [2.2, 4.2], [9.8, 4.2]).expect("path");
        assert_eq!(p.points.len(), 2, "{:?}", p.points);
        assert!((p.length_m - 7.6).abs() < 1e-9, "{}", p.length_m);
        assert!((p.cost - 7.6).abs() < 1e-9);
    }

    #[test]
    fn detours_around_slip_only_when_it_pays() {
        let g = grid(|_, _| 0.0);
        // A slippery band across the straight line: columns 10-14, rows 6-14 at 80 % slip,
        // everything else known not to slip.
        let mut l = SlipLayer {
            slip_pct: vec![0.0; g.len()],
        };
        for r in 6..15 {
            for c in 10..15 {
                l.slip_pct[r * 30 + c] = 80.0;
            }
        }
        let (a, b) = ([2.2, 4.2], [9.8, 4.2]);
        let through = plan(
            &g,
            &l,
            &PlannerParams {
                slip_weight: 0.0,
                ..params()
            },
            a,
            b,
        )
        .expect("path");
        let around = plan(&g, &l, &params(), a, b).expect("path");
        // Weight 0 crosses the band straight; weight 2 goes round it (y < 2.4 m or > 6.0 m).
        assert_eq!(through.points.len(), 2);
        assert!(
            around.points.iter().any(|p| p[1] < 2.4 || p[1] > 6.0),
            "{:?}",
            around.points
        );
        assert!(around.length_m > through.length_m + 1.0);
        // Crossing the 2 m band costs 2 x (1 + 2 x 0.8) = 5.2 instead of 2.0: the detour is cheaper.
        assert!(
            around.cost < through.length_m + 2.0 * 1.6,
            "{}",
            around.cost
        );
    }

    #[test]
    fn unknown_cells_cost_as_the_known_ones_on_average() {
        let g = grid(|_, _| 0.0);
        // Known cells at 30 % on the straight line's row and the rows next to it; the rest
        // unknown. Unknown cells cost as 30 % too, so the straight line stays the cheapest.
        let mut l = SlipLayer::unknown(&g);
        for r in 9..12 {
            for c in 0..30 {
                l.slip_pct[r * 30 + c] = 30.0;
            }
        }
        let p = plan(&g, &l, &params(), [2.2, 4.2], [9.8, 4.2]).expect("path");
        assert_eq!(p.points.len(), 2, "{:?}", p.points);
        assert!((p.cost - 7.6 * 1.6).abs() < 1e-9, "{}", p.cost);
    }

    #[test]
    fn steep_cells_block_and_no_path_is_an_error() {
        // A wall of 30 deg cells at column 15, open only at row 16.
        let g = grid(|c, r| if c == 15 && r != 16 { 30.0 } else { 0.0 });
        let l = SlipLayer::unknown(&g);
        let p = plan(&g, &l, &params(), [2.2, 4.2], [9.8, 4.2]).expect("path");
        assert!(p.points.iter().any(|q| q[1] > 6.0), "{:?}", p.points);
        let closed = grid(|c, _| if c == 15 { 30.0 } else { 0.0 });
        let e = plan(&closed, &l, &params(), [2.2, 4.2], [9.8, 4.2]).unwrap_err();
        assert!(matches!(e, DriveError::NoPath { .. }), "{e}");
        let off = plan(&g, &l, &params(), [2.2, 4.2], [99.0, 4.2]).unwrap_err();
        assert!(matches!(off, DriveError::OffMap { .. }), "{off}");
    }

    #[test]
    fn checks_its_params() {
        assert!(PlannerParams::default().check().is_ok());
        let bad = PlannerParams {
            slip_weight: -1.0,
            ..PlannerParams::default()
        };
        assert!(bad.check().is_err());
        let bad = PlannerParams {
            max_slope_deg: f64::NAN,
            ..PlannerParams::default()
        };
        assert!(bad.check().is_err());
    }
}
