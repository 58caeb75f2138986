//! Goals of a drive: drawn from the seed among passable cells away from the map's edge, each
//! far enough from the one before (and the first from the start) that the way there crosses
//! several terrain patches, each reachable under the slope limit.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{DriveError, Result};
use crate::grid::{distance_m, PlanGrid, SlipLayer};
use crate::planner::{plan, PlannerParams};

/// Goals are at least this many cells (4 m) inside the map's edge.
const GOAL_EDGE_CELLS: usize = 10;
/// Draws per goal before the separation is relaxed.
const TRIES: usize = 400;

/// Draws `count` goals (world frame, m) from `seed`: each at least `min_separation_m` from the
/// previous one (relaxed by 20 % steps, at most 5 times, when the world has no such cell) and
/// reachable from it by the planner.
pub fn draw_goals(
    grid: &PlanGrid,
    params: &PlannerParams,
    start_m: [f64; 2],
    count: usize,
    min_separation_m: f64,
    seed: u64,
) -> Result<Vec<[f64; 2]>> {
    let candidates: Vec<usize> = (0..grid.len())
        .filter(|&k| params.passable(grid, k) && !grid.near_edge(k, GOAL_EDGE_CELLS))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x60A1_5EED_D71E_0000);
    let blind = SlipLayer::unknown(grid);
    let mut goals = Vec::with_capacity(count);
    let mut from = start_m;
    'goal: while goals.len() < count {
        if candidates.is_empty() {
            break;
        }
        let mut sep = min_separation_m;
        for _ in 0..6 {
            for _ in 0..TRIES {
                let g = grid.centre_m(candidates[rng.gen_range(0..candidates.len())]);
                if distance_m(from, g) >= sep && plan(grid, &blind, params, from, g).is_ok() {
                    goals.push(g);
                    from = g;
                    continue 'goal;
                }
            }
            sep *= 0.8;
        }
        break;
    }
    if goals.len() < count {
        return Err(DriveError::TooFewGoals {
            drawn: goals.len(),
            wanted: count,
        });
    }
    Ok(goals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::test_grid;

    fn grid(n: usize) -> PlanGrid {
        test_grid((0, 0), (n, n), |_, _| 0.0)
    }

    #[test]
    fn goals_are_far_apart_inside_and_deterministic() {
        let g = grid(100);
        let p = PlannerParams::default();
        let a = draw_goals(&g, &p, [20.0, 20.0], 5, 15.0, 7).expect("goals");
        assert_eq!(
            a,
            draw_goals(&g, &p, [20.0, 20.0], 5, 15.0, 7).expect("goals")
        );
        assert_ne!(
            a,
            draw_goals(&g, &p, [20.0, 20.0], 5, 15.0, 8).expect("goals")
        );
        let mut prev = [20.0, 20.0];
        for q in &a {
            let d = distance_m(prev, *q);
            assert!(d >= 15.0, "{d}");
            assert!(
                q[0] > 4.0 && q[0] < 36.0 && q[1] > 4.0 && q[1] < 36.0,
                "{q:?}"
            );
            prev = *q;
        }
    }

    #[test]
    fn a_world_too_small_for_the_goals_is_an_error() {
        let g = grid(24);
        let e = draw_goals(&g, &PlannerParams::default(), [4.8, 4.8], 3, 50.0, 1).unwrap_err();
        assert!(
            matches!(
                e,
                DriveError::TooFewGoals {
                    drawn: 0,
                    wanted: 3
                }
            ),
            "{e}"
        );
    }
}
