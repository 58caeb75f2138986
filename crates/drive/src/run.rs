//! One closed-loop drive: the simulator's rover driven to each goal in turn by the grid planner,
//! which replans at `replan_hz` (sim time) over its slip layer, with a Nav2-SpeedFilter-like
//! speed limit from the same layer at the rover's cell. Where the slip layer comes from is the
//! only difference between the planners compared ([`SlipSource`]).
//!
//! The rover is localised perfectly in the world (as with a map -> odom transform from a good
//! localiser); slipmap's costmaps, made in its own visual-odometry `odom`, are registered into
//! the world through that localisation at their stamp: world_from_odom = world_from_base(true)
//! x odom_from_base(VO)^-1, with the true pose and VO pose nearest before the costmap's stamp.

use std::collections::VecDeque;
use std::sync::Arc;

use nalgebra::Isometry3;
use slipmap_bag::BagWriter;
use slipmap_msgs::nav_msgs::OccupancyGrid;
use slipmap_msgs::std_msgs::Float32MultiArray;
use slipmap_pipeline::input::isometry;
use slipmap_pipeline::raster::slip_to_speed_pct;
use slipmap_pipeline::{DropReason, Input, OutputMsg, Pipeline};
use slipmap_sim::bag::qos_of;
use slipmap_sim::{topics, Payload, SimMessage, SimParams, Simulator, World};

use crate::costs::{apply_costmap, take_costmap, truth_layer};
use crate::error::{check, DriveError, Result};
use crate::grid::{distance_m, PlanGrid, SlipLayer};
use crate::metrics::{DriveMetrics, MetricsTracker, TruthTick};
use crate::planner::{plan, PlannerParams};

/// Where a planner's slip layer comes from.
pub enum SlipSource {
    /// Nothing: slope and length only (the terrain-blind planner).
    None,
    /// The true slip of every cell at the rover's heading, refreshed at each replan (oracle).
    Truth,
    /// slipmap's pipeline, learning from scratch on this drive; its costmaps, registered into
    /// the world, update the layer as they are published.
    Pipeline(Box<Pipeline>),
    /// A costmap in the world frame made at each replan from (stamp ns, heading rad), read
    /// through the same code as the pipeline's (to test the loop with known costmaps).
    Fed(Box<dyn FnMut(i64, f64) -> OccupancyGrid>),
}

impl SlipSource {
    fn name(&self) -> &'static str {
        match self {
            SlipSource::None => "none",
            SlipSource::Truth => "truth",
            SlipSource::Pipeline(_) => "pipeline",
            SlipSource::Fed(_) => "fed",
        }
    }
}

/// Settings of a drive (checked by [`DriveParams::check`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveParams {
    /// The planner's cost and limits.
    pub planner: PlannerParams,
    /// Replans per second of sim time (>= 1).
    pub replan_hz: f64,
    /// A goal counts as reached within this distance (m).
    pub goal_tolerance_m: f64,
    /// Slip (%) at which the speed limit reaches `min_speed_pct` (slipmap's `stop_slip_pct`).
    pub stop_slip_pct: f64,
    /// Lowest speed limit (% of the rover's speed; slipmap's `min_speed_pct`).
    pub min_speed_pct: f64,
    /// Keep the slip of cells that left slipmap's rolling costmap window (read at the heading
    /// of their last costmap); false: the planner's layer is the latest costmap alone, as a
    /// Nav2 layer that takes each costmap message as the whole map.
    pub remember_cells: bool,
}

impl Default for DriveParams {
    fn default() -> Self {
        Self {
            planner: PlannerParams::default(),
            replan_hz: 1.0,
            goal_tolerance_m: 1.0,
            stop_slip_pct: 60.0,
            min_speed_pct: 10.0,
            remember_cells: false,
        }
    }
}

impl DriveParams {
    /// Errors on a setting outside its range.
    pub fn check(&self) -> Result<()> {
        self.planner.check()?;
        check(
            "replan_hz",
            self.replan_hz,
            (1.0..=50.0).contains(&self.replan_hz),
            "in [1, 50] Hz",
        )?;
        check(
            "goal_tolerance_m",
            self.goal_tolerance_m,
            self.goal_tolerance_m > 0.0 && self.goal_tolerance_m <= 5.0,
            "in (0, 5] m",
        )?;
        check(
            "stop_slip_pct",
            self.stop_slip_pct,
            self.stop_slip_pct > 0.0 && self.stop_slip_pct <= 100.0,
            "in (0, 100]",
        )?;
        check(
            "min_speed_pct",
            self.min_speed_pct,
            (1.0..=100.0).contains(&self.min_speed_pct),
            "in [1, 100]",
        )
    }
}

/// What one drive did.
#[derive(Debug, Clone, Default)]
pub struct DriveRun {
    /// The figures.
    pub metrics: DriveMetrics,
    /// True path (world frame, m), a point every 0.2 m.
    pub path_m: Vec<[f64; 2]>,
    /// Costmaps the slip source delivered.
    pub costmaps: u64,
    /// Costmaps that could not be read or registered (counted, skipped).
    pub costmaps_skipped: u64,
    /// Samples slipmap made (pipeline source).
    pub samples: u64,
    /// Models slipmap published (pipeline source).
    pub models: u64,
    /// Replans that found no path (the rover kept its previous path).
    pub plan_failures: u64,
    /// Cells with a known slip in the planner's layer at the end.
    pub known_cells: usize,
}

/// Stamped poses kept for registering costmaps (a few seconds' worth).
#[derive(Debug, Default)]
struct PoseTrail {
    poses: VecDeque<(u64, Isometry3<f64>)>,
}

impl PoseTrail {
    const KEEP: usize = 200;
    fn push(&mut self, stamp_ns: u64, pose: Isometry3<f64>) {
        if self.poses.len() == Self::KEEP {
            self.poses.pop_front();
        }
        self.poses.push_back((stamp_ns, pose));
    }
    /// The newest pose at or before `stamp_ns`.
    fn at(&self, stamp_ns: u64) -> Option<&Isometry3<f64>> {
        self.poses
            .iter()
            .rev()
            .find(|(t, _)| *t <= stamp_ns)
            .map(|(_, p)| p)
    }
}

/// Drives the rover of `world` to `goals` (world frame, m) in turn, for at most
/// `sim_params.duration_s`, planning with the slip layer of `source`; writes the simulator's
/// messages to `bag` when given (a bag `slipmap replay` reads like any other). Without the
/// pipeline and a bag the camera is not rendered (it does not change the rover's motion).
pub fn drive(
    world: Arc<World>,
    mut sim_params: SimParams,
    seed: u64,
    goals: &[[f64; 2]],
    mut source: SlipSource,
    params: &DriveParams,
    mut bag: Option<&mut BagWriter>,
) -> Result<DriveRun> {
    params.check()?;
    if !matches!(source, SlipSource::Pipeline(_)) && bag.is_none() {
        sim_params.sensors.camera.enabled = false;
    }
    let grid = PlanGrid::of_world(&world);
    let mut sim = Simulator::new(world.clone(), sim_params, seed)?;
    if let Some(w) = bag.as_deref_mut() {
        for c in sim.channels() {
            w.add_topic_raw(c.topic, c.type_name, c.schema_text, qos_of(&c))?;
        }
    }
    let speed_mps = world.config.rover.speed_mps;
    let period_ns = (1e9 / params.replan_hz).round() as u64;
    let start_ns = sim.rover_state().stamp_ns;
    let mut layer = SlipLayer::unknown(&grid);
    let mut run = DriveRun::default();
    let mut trace = Trace {
        world_from_odom: sim.odom_from_world().inverse(),
        truth: PoseTrail::default(),
        vo: PoseTrail::default(),
        rover_cell: None,
        tracker: MetricsTracker::new(goals.len(), params.stop_slip_pct),
        path_m: Vec::new(),
    };
    let mut goal_k = 0usize;
    let mut next_replan_ns = start_ns;
    let mut end_ns = goals.is_empty().then_some(start_ns);
    tracing::info!(
        "drive: {} goals, slip source {}, up to {:.0} s",
        goals.len(),
        source.name(),
        sim.params().duration_s
    );
    while end_ns.is_none() {
        let Some(msg) = sim.next_message() else {
            break;
        };
        trace.observe(&msg, &grid);
        // One encoding serves the bag and the pipeline (which reads what the node would).
        let to_pipeline =
            matches!(source, SlipSource::Pipeline(_)) && !msg.topic.starts_with("/sim/");
        if bag.is_some() || to_pipeline {
            let bytes = msg
                .payload
                .encode_cdr()
                .map_err(|source| DriveError::Encode {
                    topic: msg.topic.to_string(),
                    source,
                })?;
            if let Some(w) = bag.as_deref_mut() {
                w.write_raw(msg.topic, msg.stamp_ns, &bytes)?;
            }
            if let (true, SlipSource::Pipeline(pipeline)) = (to_pipeline, &mut source) {
                let remember = params.remember_cells;
                feed_pipeline(
                    pipeline,
                    (&msg, &bytes),
                    &grid,
                    &trace,
                    remember,
                    &mut layer,
                    &mut run,
                );
            }
        }
        let st = sim.rover_state();
        let here = [
            st.odom_from_base.translation.vector.x,
            st.odom_from_base.translation.vector.y,
        ];
        let (yaw, now_ns) = (st.yaw_rad, st.stamp_ns);
        if distance_m(here, goals[goal_k]) <= params.goal_tolerance_m {
            trace.tracker.goal_reached();
            goal_k += 1;
            if goal_k == goals.len() {
                end_ns = Some(now_ns);
                break;
            }
            next_replan_ns = now_ns;
        }
        if now_ns >= next_replan_ns {
            while next_replan_ns <= now_ns {
                next_replan_ns += period_ns;
            }
            match &mut source {
                SlipSource::Truth => layer = truth_layer(&world, &grid, yaw),
                SlipSource::Fed(make) => {
                    let costmap = make(now_ns as i64, yaw);
                    run.costmaps += 1;
                    if apply_costmap(&mut layer, &grid, &costmap, &Isometry3::identity()).is_err() {
                        run.costmaps_skipped += 1;
                    }
                }
                SlipSource::None | SlipSource::Pipeline(_) => {}
            }
            match plan(&grid, &layer, &params.planner, here, goals[goal_k]) {
                Ok(p) => {
                    sim.set_path(p.points);
                    trace.tracker.replanned();
                }
                Err(e) => {
                    run.plan_failures += 1;
                    tracing::debug!("replan failed, keeping the previous path: {e}");
                }
            }
        }
        // Speed filter: the layer's slip at the rover's cell, as slipmap's speed mask.
        let pct = grid
            .index_of(here[0], here[1])
            .and_then(|k| layer.get(k))
            .map_or(100, |s| {
                slip_to_speed_pct(s, params.stop_slip_pct, params.min_speed_pct)
            });
        sim.set_speed_limit_mps(Some(speed_mps * f64::from(pct) / 100.0));
    }
    let end_ns = end_ns.unwrap_or(sim.rover_state().stamp_ns);
    run.metrics = trace
        .tracker
        .finish(end_ns.saturating_sub(start_ns) as f64 * 1e-9);
    run.path_m = trace.path_m;
    run.known_cells = layer.known();
    Ok(run)
}

/// What the loop keeps from the simulator's messages: true and VO poses for registering
/// costmaps, the rover's true cell and path, the metrics.
struct Trace {
    /// `world_from_odom` of the simulator's truth poses.
    world_from_odom: Isometry3<f64>,
    truth: PoseTrail,
    vo: PoseTrail,
    rover_cell: Option<usize>,
    tracker: MetricsTracker,
    path_m: Vec<[f64; 2]>,
}

impl Trace {
    fn observe(&mut self, msg: &SimMessage, grid: &PlanGrid) {
        match (&msg.payload, msg.topic) {
            (Payload::Odometry(o), topics::TRUTH_POSE) => {
                let Some(odom_from_base) = isometry(&o.pose.pose) else {
                    return;
                };
                let world_from_base = self.world_from_odom * odom_from_base;
                self.truth.push(msg.stamp_ns, world_from_base);
                let p = world_from_base.translation.vector;
                self.rover_cell = grid.index_of(p.x, p.y);
                if self
                    .path_m
                    .last()
                    .is_none_or(|q| distance_m(*q, [p.x, p.y]) >= 0.2)
                {
                    self.path_m.push([p.x, p.y]);
                }
            }
            (Payload::Odometry(o), topics::VO_ODOM) => {
                if let Some(p) = isometry(&o.pose.pose) {
                    self.vo.push(msg.stamp_ns, p);
                }
            }
            (Payload::Float32MultiArray(Float32MultiArray { data, .. }), topics::TRUTH_SLIP) => {
                if let Some(t) = TruthTick::from_values(msg.stamp_ns, data) {
                    self.tracker.on_tick(&t, self.rover_cell);
                }
            }
            _ => {}
        }
    }

    /// `world_from_odom` of slipmap's (VO) odom at `stamp_ns`: the true pose times the inverse
    /// of the VO pose, both the newest at or before the stamp.
    fn world_from_vo_odom(&self, stamp_ns: u64) -> Option<Isometry3<f64>> {
        Some(self.truth.at(stamp_ns)? * self.vo.at(stamp_ns)?.inverse())
    }
}

/// Hands a sensor message (its CDR bytes) to the pipeline, as a replay does, and registers
/// its costmaps.
fn feed_pipeline(
    pipeline: &mut Pipeline,
    (msg, bytes): (&SimMessage, &[u8]),
    grid: &PlanGrid,
    trace: &Trace,
    remember_cells: bool,
    layer: &mut SlipLayer,
    run: &mut DriveRun,
) {
    let input = match Input::decode(pipeline.params(), msg.topic, bytes) {
        Ok(i) => i,
        Err(DropReason::UnknownTopic) => return,
        Err(r) => {
            pipeline.count_drop(r);
            return;
        }
    };
    for out in pipeline.handle(input, msg.stamp_ns as i64) {
        match &out.message {
            OutputMsg::Costmap(c) => {
                run.costmaps += 1;
                let t = c.header.stamp.to_nanos().max(0) as u64;
                let registered = trace.world_from_vo_odom(t).is_some_and(|world_from_odom| {
                    take_costmap(layer, grid, c, &world_from_odom, remember_cells).is_ok()
                });
                if !registered {
                    run.costmaps_skipped += 1;
                }
            }
            OutputMsg::Sample(_) => run.samples += 1,
            OutputMsg::Model(_) => run.models += 1,
            _ => {}
        }
    }
}
