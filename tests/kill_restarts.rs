//! `slipmap node` killed with SIGKILL at random points of live runs and restarted on the same data
//! directory, again and again (ROS domain 75; issue: reliability). Each cycle starts the node and
//! the simulator publishing the tiny world (its seed changes per cycle), kills the node after a
//! random 1.5-14 s (seeded: the points fall during training, sample appends, model snapshot
//! writes or frame processing), restarts it at once while the data flows, waits for its first
//! costmap, and kills it again 0-4 s later. After every kill: no sample logged before it is lost,
//! none is duplicated, and the same for the slip-interval calibration pairs (each traversal's
//! test of its cell's prediction, `calibration.jsonl`). The restart-to-first-costmap delays are printed and their median must be
//! within 2 s.
//! `SLIPMAP_KILLS` sets the number of cycles (default 3, as CI runs it; docs/reliability.md
//! reports a 20-cycle run).

#![allow(clippy::unwrap_used)] // test helpers

mod common;

#[path = "../crates/fuzzing/src/mutate.rs"]
#[allow(dead_code)]
mod mutate;

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use slipmap_msgs::nav_msgs::OccupancyGrid;
use slipmap_node::dds::qos_latched;
use slipmap_node::ros2_client;
use slipmap_pipeline::calibration::Calibration;

const DOMAIN: u16 = 75;
const DEFAULT_KILLS: usize = 3;

fn slipmap(args: &[&str]) -> common::Proc {
    common::spawn_slipmap(DOMAIN, "error,rustdds=off,ros2_client=off", args)
}

/// Time until the next costmap arrives (from the call), if within `limit`.
fn first_costmap_within(
    costmaps: &ros2_client::Subscription<OccupancyGrid>,
    limit: Duration,
) -> Option<Duration> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Ok(Some(_)) = costmaps.take() {
            return Some(t0.elapsed());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn sigkill_at_random_points_loses_no_logged_sample() {
    if common::shared_data().is_none() {
        eprintln!("skipping: ../shared/data not found (the tiny world's textures)");
        return;
    }
    let kills = std::env::var("SLIPMAP_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_KILLS);
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let data_dir = format!("data_dir:={}", data.display());
    let node_args = [
        "node",
        "--ros-args",
        "-p",
        &data_dir,
        "-p",
        "min_train_samples:=6",
        "-p",
        "retrain_every_samples:=3",
    ];
    let mut me = common::test_node(DOMAIN, "kill_restarts_test");
    let costmaps = me.subscribe::<OccupancyGrid>("/slipmap/costmap", qos_latched());
    let mut rng = mutate::Rng::new(0x6b11);
    let mut logged: BTreeSet<u64> = BTreeSet::new();
    let mut pairs: BTreeSet<(u64, u8)> = BTreeSet::new();
    let mut delays_s = Vec::new();
    // Checks the log after a kill: nothing logged before is lost, nothing is duplicated.
    let check = |(logged, pairs): (&mut BTreeSet<u64>, &mut BTreeSet<(u64, u8)>),
                 kill: usize,
                 when: Duration| {
        let (cal, torn) = Calibration::load(&data, 0.9, 0.0).unwrap();
        // one pair per sample and range band
        let cal_ids: Vec<(u64, u8)> = cal.pairs().map(|p| (p.sample_id, p.band)).collect();
        let cal_set: BTreeSet<(u64, u8)> = cal_ids.iter().copied().collect();
        assert_eq!(cal_set.len(), cal_ids.len(), "kill {kill}: duplicate pairs");
        let lost: Vec<_> = pairs.difference(&cal_set).collect();
        assert!(
            lost.is_empty(),
            "kill {kill}: calibration pairs {lost:?} lost"
        );
        assert!(
            torn <= 1,
            "kill {kill}: {torn} unreadable calibration lines"
        );
        *pairs = cal_set;
        let ids = common::logged_ids(&data);
        let set: BTreeSet<u64> = ids.iter().copied().collect();
        assert_eq!(set.len(), ids.len(), "kill {kill}: duplicate sample ids");
        let lost: Vec<_> = logged.difference(&set).collect();
        assert!(lost.is_empty(), "kill {kill}: samples {lost:?} lost");
        eprintln!(
            "kill {kill} after {:.1} s: {} samples logged (+{}), model {:?}, {} calibration pairs",
            when.as_secs_f64(),
            ids.len(),
            ids.len() - logged.len(),
            common::latest_model_version(&data),
            pairs.len()
        );
        *logged = set;
    };
    let cycles = kills.div_ceil(2);
    for cycle in 0..cycles {
        // the simulator publishes for the whole cycle; the node is killed at a random point,
        // restarted at once on the same data while the data flows, and killed again
        let seed = (cycle + 1).to_string();
        let mut sim_args = common::tiny_sim_publish_args("40").to_vec();
        sim_args[6] = &seed;
        while let Ok(Some(_)) = costmaps.take() {}
        let started = Instant::now();
        let mut node = slipmap(&node_args);
        let sim = slipmap(&sim_args);
        let flowing = first_costmap_within(&costmaps, Duration::from_secs(20));
        assert!(
            flowing.is_some(),
            "cycle {cycle}: no costmap from the first node"
        );
        let first_kill = started.elapsed() + Duration::from_millis(500 + rng.below(12_000) as u64);
        std::thread::sleep(first_kill.saturating_sub(started.elapsed()));
        node.0.kill().unwrap(); // SIGKILL
        let _ = node.0.wait();
        check((&mut logged, &mut pairs), 2 * cycle, first_kill);
        if 2 * cycle + 1 >= kills {
            break;
        }
        while let Ok(Some(_)) = costmaps.take() {}
        let mut node = slipmap(&node_args);
        let d = first_costmap_within(&costmaps, Duration::from_secs(10))
            .expect("a costmap after the restart");
        eprintln!(
            "restart {cycle}: first costmap after {:.2} s",
            d.as_secs_f64()
        );
        delays_s.push(d.as_secs_f64());
        let second_kill = Duration::from_millis(rng.below(4_000) as u64);
        std::thread::sleep(second_kill);
        node.0.kill().unwrap(); // SIGKILL
        let _ = node.0.wait();
        check((&mut logged, &mut pairs), 2 * cycle + 1, d + second_kill);
        drop(sim);
    }
    assert!(!logged.is_empty(), "no sample was ever logged");
    assert!(!pairs.is_empty(), "no traversal ever tested a prediction");
    delays_s.sort_by(f64::total_cmp);
    let median = delays_s.get(delays_s.len() / 2).copied();
    eprintln!(
        "{kills} kills: {} samples logged, 0 lost; restart -> first costmap over {} restarts: median {median:?} s, max {:?} s",
        logged.len(),
        delays_s.len(),
        delays_s.last()
    );
    if let Some(median) = median {
        // data reload, DDS discovery of the running publisher, the first frame
        assert!(
            median <= 2.0,
            "first costmap median {median:.2} s after a restart"
        );
    }
}
