//! Scorer tests on a synthetic world: truth grid, curves and pose track made by hand, costmaps
//! with known errors.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use slipmap_geometry::camera::PinholeCamera;

use super::grid::GridFrame;
use super::*;

const S: i64 = 1_000_000_000;

/// Gravel (class 0): slip = slope + 10 over -10..10 deg; sand (class 1): 2 slope + 30.
fn curves() -> TruthCurves {
    TruthCurves::new(vec![
        Curve::new("gravel", 0, vec![-10.0, 10.0], vec![0.0, 20.0]).unwrap(),
        Curve::new("sand", 1, vec![-10.0, 10.0], vec![10.0, 50.0]).unwrap(),
    ])
    .unwrap()
}

/// A truth grid over `frame` from a world: class = sand where x > 4, gradient (gx, gy) in odom.
fn grid(frame: GridFrame, gx: f64, gy: f64) -> TruthGrid {
    let n = frame.n_cells();
    let (mut class, mut dzdx, mut dzdy) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    // The gradient along the grid's own axes: rotate by -yaw.
    let (s, c) = frame.yaw_rad.sin_cos();
    for r in 0..frame.rows {
        for col in 0..frame.cols {
            let (x, _) = frame.centre_of(r, col);
            let i = frame.data_index(r, col);
            class[i] = if x > 4.0 { 1.0 } else { 0.0 };
            dzdx[i] = (c * gx + s * gy) as f32;
            dzdy[i] = (-s * gx + c * gy) as f32;
        }
    }
    TruthGrid::new(frame, 0.0, class, vec![0.0; n], dzdx, dzdy).unwrap()
}

fn pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// A level camera 0.1 m up looking along base x with a wide field of view (|dy| < 2 dx), so it
/// sees every cell of the ahead wedge.
fn view() -> CameraView {
    let rot = Rotation3::from_basis_unchecked(&[
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(1.0, 0.0, 0.0),
    ]);
    CameraView {
        camera: PinholeCamera::new(25.0, 25.0, 50.0, 50.0, 100, 100).unwrap(),
        base_from_optical: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.1),
            UnitQuaternion::from_rotation_matrix(&rot),
        ),
        max_range_m: VIEW_MAX_RANGE_M,
    }
}

/// A 40 x 40 costmap of 0.4 m cells over [-8, 8]^2 with the given known cells (ix, iy, slip).
fn costmap(stamp_ns: i64, known: &[(i32, i32, f64)]) -> CostmapFrame {
    let mut slip_pct = vec![None; 1600];
    for &(ix, iy, v) in known {
        slip_pct[((iy + 20) * 40 + ix + 20) as usize] = Some(v);
    }
    CostmapFrame {
        stamp_ns,
        origin_x_m: -8.0,
        origin_y_m: -8.0,
        yaw_rad: 0.0,
        cell_m: 0.4,
        width: 40,
        height: 40,
        slip_pct,
        slope_deg: Vec::new(),
        learnt_class: Vec::new(),
        grid_slip_pct: Vec::new(),
        interval_pct: Vec::new(),
    }
}

fn near(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-9)
}

/// `a` equals `b` at the report's 3 decimals.
fn near3(a: Option<f64>, b: f64) -> bool {
    near(a, (b * 1e3).round() / 1e3)
}

#[test]
fn hand_made_costmaps_give_the_expected_errors_and_coverage() {
    // Flat truth grid over x in [-6, 10], y in [-6, 6]: gravel true slip 10, sand 30,
    // terrain-blind 20 everywhere.
    let frame = GridFrame::new(2.0, 0.0, 0.0, 0.4, 40, 30).unwrap();
    let poses = PoseTrack::new(
        vec![
            (S, pose(0.0, 0.0, 0.0)),
            (2 * S, pose(0.0, 0.0, PI)),
            (3 * S, pose(0.0, 0.0, PI)),
        ],
        MAX_POSE_GAP_NS,
    )
    .unwrap();
    let truth = Truth {
        grid: grid(frame, 0.0, 0.0),
        curves: curves(),
        poses,
        robot_poses: None,
    };
    // Images at 1 s (facing +x) and 3 s (facing -x).
    let mut s = Scorer::new(truth, view(), vec![3 * S, S], 0.4, Wedge::default());
    // 1 s: A (2.2, 0.2) gravel ahead +4; B (5.0, 0.2) sand ahead -2; C (-1.8, 0.2) gravel
    // behind +10; D NaN; E (-7.0, 0.2) outside the truth grid.
    // The grid map's learnt classes: A 2, B 7 (at 1 s), C 2 (at 3 s; none at 2 s).
    let with_classes = |mut f: CostmapFrame, classes: &[(i32, i32, u8)]| {
        f.learnt_class = vec![None; 1600];
        for &(ix, iy, k) in classes {
            f.learnt_class[((iy + 20) * 40 + ix + 20) as usize] = Some(k);
        }
        f
    };
    let first = costmap(
        S,
        &[
            (5, 0, 14.0),
            (12, 0, 28.0),
            (-5, 0, 20.0),
            (0, 5, f64::NAN),
            (-18, 0, 50.0),
        ],
    );
    s.add_costmap(&with_classes(first, &[(5, 0, 2), (12, 0, 7)]));
    // 2 s, turned around, no image since 1 s: C is ahead but has never been seen; -6.
    s.add_costmap(&costmap(2 * S, &[(-5, 0, 4.0)]));
    // 3 s: the image of the same stamp sees behind; C exact.
    s.add_costmap(&with_classes(
        costmap(3 * S, &[(-5, 0, 10.0)]),
        &[(-5, 0, 2)],
    ));
    // Skipped: outside the pose range, then out of order, then another cell size.
    s.add_costmap(&costmap(10 * S, &[(5, 0, 14.0)]));
    s.add_costmap(&costmap(3 * S, &[(5, 0, 14.0)]));
    let mut coarse = costmap(11 * S, &[]);
    coarse.cell_m = 0.5;
    s.add_costmap(&coarse);
    let r = s.finish();

    // All known cells: +4, -2, +10, -6, 0.
    assert_eq!(r.all.cells, 5);
    assert!(near(r.all.mae_pct, 4.4) && near(r.all.bias_pct, 1.2));
    assert!(near3(r.all.rmse_pct, 31.2f64.sqrt()));
    // Ahead: A +4, B -2 (1 s), C -6 (2 s), C 0 (3 s).
    let a = &r.ahead;
    assert_eq!(a.stats.cells, 4);
    assert!(near(a.stats.mae_pct, 3.0) && near(a.stats.bias_pct, -1.0));
    assert!(near3(a.stats.rmse_pct, 14f64.sqrt()));
    assert_eq!(a.known_cells_never_seen, 1);
    // Every seen cell ahead is known or unknown for a reason (no grid maps here); by range too.
    assert_eq!(a.unknown_seen.no_grid_map + 3, a.seen_cells);
    let banded: u64 = a.unknown_seen_by_range.iter().map(|b| b.seen_cells).sum();
    assert_eq!(banded, a.seen_cells);
    assert_eq!(a.unknown_seen_by_range[0].min_m, 1.0);
    // Seen ahead: the whole wedge at 1 s and at 3 s, nothing at 2 s.
    let wedge = Wedge::default();
    let front = wedge.cells((0.0, 0.0), 0.0, 0.4);
    let back = wedge.cells((0.0, 0.0), PI, 0.4);
    assert_eq!(front.len(), back.len());
    let n = front.len() as u64;
    assert_eq!(a.seen_cells, 2 * n);
    assert!(near3(a.coverage_pct, 400.0 / (2 * n) as f64));
    assert!(near(a.known_cells_per_costmap, 1.333));
    assert!(near3(a.seen_cells_per_costmap, 2.0 * n as f64 / 3.0));
    // Baselines ahead: terrain-blind +10, -10, +10, +10; constant 0: -10, -30, -10, -10.
    let b = &r.baselines;
    assert!(near(b.terrain_blind.ahead.mae_pct, 10.0) && near(b.terrain_blind.ahead.bias_pct, 5.0));
    assert!(near(b.constant_0.ahead.mae_pct, 15.0) && near(b.constant_0.ahead.bias_pct, -15.0));
    assert!(near(b.terrain_blind.all.mae_pct, 10.0) && near(b.terrain_blind.all.bias_pct, 6.0));
    assert!(near(b.constant_0.all.mae_pct, 14.0));
    assert!(near(r.mae_ratio_to_terrain_blind_ahead, 0.3));
    // Per class: gravel A +4, C -6, C 0; sand B -2.
    let g = &r.per_class["gravel"];
    assert_eq!((g.class_id, g.ahead.stats.cells), (0, 3));
    assert!(near(g.ahead.stats.mae_pct, 3.333) && near(g.ahead.stats.bias_pct, -0.667));
    assert!(near(g.ahead.terrain_blind_mae_pct, 10.0));
    let sd = &r.per_class["sand"];
    assert_eq!((sd.class_id, sd.ahead.stats.cells), (1, 1));
    assert!(near(sd.ahead.stats.mae_pct, 2.0) && near(sd.ahead.stats.bias_pct, -2.0));
    let sand_front = front.iter().filter(|(_, c)| c.0 > 4.0).count() as u64;
    assert!(sand_front > 0);
    assert_eq!(sd.ahead.seen_cells, sand_front);
    assert_eq!(g.ahead.seen_cells, 2 * n - sand_front);
    assert!(near3(sd.ahead.coverage_pct, 100.0 / sand_front as f64));
    // By learnt class: gravel's A +4 and C 0 were class 2 (C -6 at 2 s had no class); sand's
    // B -2 was class 7.
    let g2 = &g.ahead.by_learnt_class;
    assert_eq!(g2.len(), 1);
    assert_eq!(g2["2"].cells, 2);
    assert!(near(g2["2"].mae_pct, 2.0) && near(g2["2"].bias_pct, 2.0));
    assert_eq!(sd.ahead.by_learnt_class["7"].cells, 1);
    assert!(near(sd.ahead.by_learnt_class["7"].bias_pct, -2.0));
    // Counts.
    assert_eq!(r.costmaps.read, 6);
    assert_eq!(r.costmaps.scored, 3);
    assert_eq!(r.costmaps.skipped_outside_pose_range, 1);
    assert_eq!(r.costmaps.skipped_out_of_order, 1);
    assert_eq!(r.costmaps.skipped_bad_geometry, 1);
    assert_eq!(r.cells_skipped.nan_prediction, 1);
    assert_eq!(r.cells_skipped.outside_truth_grid, 1);
    assert_eq!((r.images.read, r.images.used), (2, 2));
    // The JSON keys the report promises.
    let j = r.to_json();
    for k in ["mae_pct", "bias_pct", "rmse_pct", "cells"] {
        assert!(j[k].is_number(), "{k}");
        assert!(j["ahead"][k].is_number(), "ahead.{k}");
    }
    assert!(j["ahead"]["coverage_pct"].is_number());
    for b in ["terrain_blind", "constant_0"] {
        assert!(j["baselines"][b]["mae_pct"].is_number());
        assert!(j["baselines"][b]["ahead"]["mae_pct"].is_number());
    }
    assert!(j["per_class"]["sand"]["ahead"]["mae_pct"].is_number());
    assert!(r.table().contains("terrain-blind"));
}

#[test]
fn rotated_offset_truth_grid_gives_the_slope_along_the_true_heading() {
    // Truth on a 0.2 m grid turned 30 deg and offset; the world has gradient (0.1, 0.05).
    let frame = GridFrame::new(1.3, -0.7, 30f64.to_radians(), 0.2, 120, 120).unwrap();
    let (gx, gy) = (0.1, 0.05);
    let heading = 0.5f64;
    let poses = PoseTrack::new(vec![(S, pose(0.0, 0.0, heading))], MAX_POSE_GAP_NS).unwrap();
    let truth = Truth {
        grid: grid(frame, gx, gy),
        curves: curves(),
        poses,
        robot_poses: None,
    };
    let slope = (gx * heading.cos() + gy * heading.sin())
        .atan()
        .to_degrees();
    let (t_gravel, t_sand) = (slope + 10.0, 2.0 * slope + 30.0);
    let mut s = Scorer::new(truth, view(), vec![S], 0.4, Wedge::default());
    // Gravel at (2.2, 1.4) predicted +3 too high; sand at (5.8, 3.0) 1 too low; far from the
    // class edge x = 4 and inside the rotated grid.
    s.add_costmap(&costmap(
        S,
        &[(5, 3, t_gravel + 3.0), (14, 7, t_sand - 1.0)],
    ));
    let r = s.finish();
    assert_eq!(r.all.cells, 2, "{:?}", r.cells_skipped);
    assert!(near(r.all.bias_pct, 1.0), "{:?}", r.all);
    assert!(near(r.all.mae_pct, 2.0));
    assert!(near(r.per_class["gravel"].all.bias_pct, 3.0));
    assert!(near(r.per_class["sand"].all.bias_pct, -1.0));
    // The terrain-blind baseline at that slope: (t_gravel + t_sand) / 2.
    let blind = 0.5 * (t_gravel + t_sand);
    let want = 0.5 * ((blind - t_gravel).abs() + (blind - t_sand).abs());
    assert!(near3(r.baselines.terrain_blind.all.mae_pct, want));
    // Ahead of heading 0.5 rad (28.6 deg): the gravel cell (2.6 m, bearing 32.5 deg); the sand
    // cell is 6.5 m away.
    assert_eq!(r.ahead.stats.cells, 1);
}

#[test]
fn no_costmaps_and_no_cells_give_nulls() {
    let frame = GridFrame::new(0.0, 0.0, 0.0, 0.4, 10, 10).unwrap();
    let poses = PoseTrack::new(vec![(S, pose(0.0, 0.0, 0.0))], MAX_POSE_GAP_NS).unwrap();
    let truth = Truth {
        grid: grid(frame, 0.0, 0.0),
        curves: curves(),
        poses,
        robot_poses: None,
    };
    let mut s = Scorer::new(truth, view(), vec![], 0.4, Wedge::default());
    s.add_costmap(&costmap(S, &[]));
    let j = s.finish().to_json();
    assert!(j["mae_pct"].is_null() && j["ahead"]["mae_pct"].is_null());
    assert!(j["ahead"]["coverage_pct"].is_null());
    assert!(j["baselines"]["terrain_blind"]["ahead"]["mae_pct"].is_null());
    assert_eq!(j["costmaps"]["scored"], 1);
}

#[test]
fn unknown_seen_cells_are_counted_by_what_the_grid_map_says() {
    use super::report::UnknownSeen;
    use super::scorer::count_unknown;
    // A 40 x 40 costmap over [-8, 8]^2 turned by 90 deg about its origin: (x, y) odom lies in
    // grid column floor((y + 8) / 0.4), row floor(-(x + 8) / 0.4) when x < -8.
    let mut f = costmap(S, &[(0, 0, 5.0)]);
    assert_eq!(f.index_of(0.1, 0.1), Some(20 * 40 + 20));
    assert_eq!(f.index_of(-8.1, 0.0), None);
    f.yaw_rad = PI / 2.0;
    assert_eq!(f.index_of(-8.1, -7.9), Some(0));
    assert_eq!(f.index_of(-8.1, 8.1), None);
    assert_eq!(f.index_of(-7.9, -7.9), None);
    f.yaw_rad = 0.0;
    let mut u = UnknownSeen::default();
    // known, outside, and unknown without a grid map
    count_unknown(&f, 0.1, 0.1, &mut u);
    count_unknown(&f, 9.0, 0.1, &mut u);
    count_unknown(&f, 1.1, 0.1, &mut u);
    assert_eq!(
        u,
        UnknownSeen {
            outside_costmap: 1,
            no_grid_map: 1,
            ..Default::default()
        }
    );
    // cell (1, 0) no slope; (2, 0) slope, no slip; (3, 0) both (masked)
    f.slope_deg = vec![None; 1600];
    f.grid_slip_pct = vec![None; 1600];
    for (ix, slope, slip) in [(2, Some(3.0), None), (3, Some(9.0), Some(40.0))] {
        f.slope_deg[20 * 40 + 20 + ix] = slope;
        f.grid_slip_pct[20 * 40 + 20 + ix] = slip;
    }
    for x in [0.5, 0.9, 1.3] {
        count_unknown(&f, x, 0.1, &mut u);
    }
    assert_eq!((u.no_slope, u.no_prediction, u.masked), (1, 1, 1));
}

#[test]
fn a_drifted_costmap_is_registered_through_the_robots_own_pose() {
    // The robot is truly at the origin facing +x; its odometry has drifted: it believes it is
    // at (1, 2) facing +y. Its costmap is in that believed frame.
    let frame = GridFrame::new(2.0, 0.0, 0.0, 0.4, 40, 30).unwrap();
    let truth_track = || PoseTrack::new(vec![(S, pose(0.0, 0.0, 0.0))], MAX_POSE_GAP_NS).unwrap();
    let robot = PoseTrack::new(vec![(S, pose(1.0, 2.0, PI / 2.0))], MAX_POSE_GAP_NS).unwrap();
    let truth = |robot_poses| Truth {
        grid: grid(frame, 0.0, 0.0),
        curves: curves(),
        poses: truth_track(),
        robot_poses,
    };
    // 2.2 m and 5.0 m ahead of the believed pose: (1.0, 4.2) and (1.0, 7.0), i.e. truly
    // (2.2, 0) gravel (slip 10) and (5.0, 0) sand (30) on flat ground; predicted exactly.
    let mut map = costmap(S, &[(2, 10, 10.0), (2, 17, 30.0)]);
    map.slope_deg = vec![Some(0.0); 1600];
    // Samples where the robot believed it drove: gravel slip = slope + 10, sand 2 slope + 30.
    let samples: Vec<(i64, f64, f64, f64, f64)> = (0..20)
        .flat_map(|i| {
            let s = -5.0 + 0.5 * f64::from(i);
            [(S, 1.0, 4.2, s, s + 10.0), (S, 1.0, 7.0, s, 2.0 * s + 30.0)]
        })
        .collect();
    let mut em = slipmap_learn::SlipEm::params(2);
    em.n_restarts = 1;
    let mut s = Scorer::new(truth(Some(robot)), view(), vec![S], 0.4, Wedge::default());
    s.fit_supervised(&samples, &em, (20, 20));
    s.add_costmap(&map);
    let r = s.finish();
    assert_eq!(r.ahead.stats.cells, 2, "{:?}", r.cells_skipped);
    assert!(near(r.ahead.stats.mae_pct, 0.0), "{:?}", r.ahead.stats);
    assert_eq!(r.pose_drift.registration, "robot");
    assert!(near3(r.pose_drift.max_m, 5f64.sqrt()));
    assert!(near3(r.pose_drift.max_yaw_deg, -90.0));
    assert_eq!(r.costmaps.unregistered, 0);
    // The samples were registered too: all 40 labelled, each terrain's curve recovered.
    assert_eq!(
        (r.supervised_samples, r.supervised_samples_unlabelled),
        (40, 0)
    );
    let sup = &r.ahead_breakdown.supervised_at_predicted_slope;
    assert_eq!(sup.cells, 2);
    assert!(sup.mae_pct.is_some_and(|m| m < 0.5), "{sup:?}");
    // Online: the samples' stamps (1 s) do not follow the costmap's (1 s), so fits on the
    // first 20 and all 40 are there; the newest, on all 40, is read.
    let on = &r.ahead_breakdown.supervised_online_at_predicted_slope;
    assert_eq!(on.cells, 2);
    assert!(on.mae_pct.is_some_and(|m| m < 0.5), "{on:?}");

    // Without the robot's poses the same map lands 76 deg off the heading: nothing ahead.
    let mut s = Scorer::new(truth(None), view(), vec![S], 0.4, Wedge::default());
    s.fit_supervised(&samples, &em, (20, 20));
    s.add_costmap(&map);
    let r = s.finish();
    assert_eq!(r.pose_drift.registration, "odom");
    assert_eq!(r.ahead.stats.cells, 0);
    // (1.0, 7.0) is outside the truth grid (y <= 6): half the samples unlabelled.
    assert_eq!(
        (r.supervised_samples, r.supervised_samples_unlabelled),
        (20, 20)
    );
}

#[test]
fn the_online_supervised_baseline_knows_only_the_samples_before_each_costmap() {
    let frame = GridFrame::new(2.0, 0.0, 0.0, 0.4, 40, 30).unwrap();
    let poses = PoseTrack::new(
        vec![
            (S, pose(0.0, 0.0, 0.0)),
            (2 * S, pose(0.0, 0.0, 0.0)),
            (5 * S, pose(0.0, 0.0, 0.0)),
        ],
        MAX_POSE_GAP_NS,
    )
    .unwrap();
    let truth = Truth {
        grid: grid(frame, 0.0, 0.0),
        curves: curves(),
        poses,
        robot_poses: None,
    };
    // Gravel driven at 1 s (20 samples at (2.2, 0.2)), sand at 5 s (20 at (5.0, 0.2)).
    let samples: Vec<(i64, f64, f64, f64, f64)> = (0..20)
        .flat_map(|i| {
            let s = -5.0 + 0.5 * f64::from(i);
            [
                (S, 2.2, 0.2, s, s + 10.0),
                (5 * S, 5.0, 0.2, s, 2.0 * s + 30.0),
            ]
        })
        .collect();
    let mut em = slipmap_learn::SlipEm::params(2);
    em.n_restarts = 1;
    let mut s = Scorer::new(truth, view(), vec![S], 0.4, Wedge::default());
    s.fit_supervised(&samples, &em, (20, 20));
    // At 2 s: a gravel cell and a sand cell ahead, both predicted exactly.
    let mut map = costmap(2 * S, &[(5, 0, 10.0), (12, 0, 30.0)]);
    map.slope_deg = vec![Some(0.0); 1600];
    s.add_costmap(&map);
    let b = s.finish().ahead_breakdown;
    // In hindsight both terrains have curves; at 2 s only gravel had been driven.
    assert_eq!(b.supervised_at_predicted_slope.cells, 2);
    assert_eq!(b.supervised_online_at_predicted_slope.cells, 1);
    assert!(b
        .supervised_online_at_predicted_slope
        .mae_pct
        .is_some_and(|m| m < 0.5));
}
