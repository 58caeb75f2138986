//! Memory benchmark: resident memory over time while a costmap is published at a fixed rate with
//! no subscriber, for the node's bounded writer and for the named anchor, a plain ros2-client
//! transient-local writer (the trap INTEROP.md describes).

use std::time::{Duration, Instant};

use ros2_client::NodeOptions;
use slipmap_msgs::nav_msgs::OccupancyGrid;
use slipmap_msgs::RosMessage;

use crate::dds::{
    message_type_name, qos_latched, ros_name, start_node, BoundedPublisher, DdsConfig,
};
use crate::error::{NodeError, Result};
use crate::rss::rss_kb;

/// Which writer the benchmark drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchWriter {
    /// The node's [`BoundedPublisher`] (sends only to matched readers, resource-limited topic).
    Bounded,
    /// The same resource-limited topic, written whether or not a reader is matched.
    LimitsOnly,
    /// Anchor: a plain ros2-client transient-local keep-last-1 publisher.
    PlainTransientLocal,
}

/// One RSS reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RssSample {
    /// Wall time since the start of the run (s).
    pub t_s: f64,
    /// Resident set size (kB).
    pub rss_kb: u64,
    /// Costmaps handed to the writer so far.
    pub published: u64,
}

/// A 200x200-style costmap of `side` cells with varying content.
pub fn test_costmap(side: u32, seq: u64) -> OccupancyGrid {
    let mut g = OccupancyGrid::default();
    g.header.frame_id = "odom".into();
    g.info.width = side;
    g.info.height = side;
    g.info.resolution = 0.4;
    let n = (side * side) as usize;
    g.data = (0..n).map(|i| ((i as u64 + seq) % 101) as i8).collect();
    g
}

/// Publishes `side`x`side` costmaps at `rate_hz` for `seconds` on `/slipmap/bench_costmap` with
/// the chosen writer and no subscriber, calling `on_sample` every `sample_every_s`.
pub fn costmap_memory_run(
    dds: &DdsConfig,
    writer: BenchWriter,
    seconds: f64,
    rate_hz: f64,
    side: u32,
    sample_every_s: f64,
    mut on_sample: impl FnMut(&RssSample),
) -> Result<Vec<RssSample>> {
    if !(seconds > 0.0 && rate_hz > 0.0 && sample_every_s > 0.0 && side > 0) {
        return Err(NodeError::Param {
            name: "bench".into(),
            why: "seconds, rate and sample period must be > 0, side >= 1".into(),
        });
    }
    let ctx = dds.context()?;
    let mut node = start_node(
        &ctx,
        "/",
        "slipmap_bench",
        NodeOptions::new().enable_rosout(false),
    )?;
    let topic = "/slipmap/bench_costmap";
    let mut bounded = None;
    let mut plain = None;
    match writer {
        BenchWriter::Bounded | BenchWriter::LimitsOnly => {
            bounded = Some(BoundedPublisher::<OccupancyGrid>::new(
                &ctx,
                &mut node,
                topic,
                OccupancyGrid::TYPE_NAME,
                qos_latched(),
                4,
            )?);
        }
        BenchWriter::PlainTransientLocal => {
            let t = node
                .create_topic(
                    &ros_name(topic)?,
                    message_type_name(OccupancyGrid::TYPE_NAME)?,
                    &qos_latched(),
                )
                .map_err(|e| NodeError::DdsCall {
                    what: format!("topic {topic}"),
                    source: e.into(),
                })?;
            plain = Some(
                node.create_publisher::<OccupancyGrid>(&t, Some(qos_latched()))
                    .map_err(|e| NodeError::DdsCall {
                        what: format!("publisher {topic}"),
                        source: e.into(),
                    })?,
            );
        }
    }
    let start = Instant::now();
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut samples = Vec::new();
    let mut next_sample_s = 0.0;
    let mut published = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        let t_s = start.elapsed().as_secs_f64();
        if t_s >= next_sample_s {
            let s = RssSample {
                t_s,
                rss_kb: rss_kb().unwrap_or(0),
                published,
            };
            on_sample(&s);
            samples.push(s);
            next_sample_s += sample_every_s;
        }
        let msg = test_costmap(side, published);
        match writer {
            BenchWriter::Bounded => {
                if let Some(p) = bounded.as_mut() {
                    p.publish(&node, msg);
                }
            }
            BenchWriter::LimitsOnly => {
                if let Some(p) = bounded.as_mut() {
                    p.publish_even_without_subscriber(msg);
                }
            }
            BenchWriter::PlainTransientLocal => {
                if let Some(p) = plain.as_ref() {
                    let _ = p.publish(msg);
                }
            }
        }
        published += 1;
        let target = start + period.mul_f64(published as f64);
        let now = Instant::now();
        if target > now {
            std::thread::sleep(target - now);
        }
    }
    let s = RssSample {
        t_s: start.elapsed().as_secs_f64(),
        rss_kb: rss_kb().unwrap_or(0),
        published,
    };
    on_sample(&s);
    samples.push(s);
    Ok(samples)
}

/// Least-squares growth rate of RSS over the samples after `skip_s` (kB per second).
pub fn rss_slope_kb_per_s(samples: &[RssSample], skip_s: f64) -> f64 {
    let pts: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t_s >= skip_s)
        .map(|s| (s.t_s, s.rss_kb as f64))
        .collect();
    if pts.len() < 2 {
        return 0.0;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// Costmaps of a live run against the frames the player sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CostmapCount {
    /// Frames of the looped stream between the first and the last received costmap stamps.
    pub expected: u64,
    /// Distinct costmap stamps received.
    pub received: u64,
    /// Expected frames without a costmap.
    pub missing: u64,
}

/// Counts the costmaps expected and missing in a live run over a looped bag: one per stereo
/// frame (`frame_stamps_ns`: the left image stamps of one pass), pass `k` shifted by
/// `k * period_ns`, between the first and the last received stamp (`received_ns`).
pub fn count_costmaps(
    frame_stamps_ns: &[i64],
    period_ns: i64,
    received_ns: &[i64],
) -> CostmapCount {
    let got: std::collections::BTreeSet<i64> = received_ns.iter().copied().collect();
    let (Some(&lo), Some(&hi), Some(&first)) =
        (got.first(), got.last(), frame_stamps_ns.iter().min())
    else {
        return CostmapCount::default();
    };
    let mut c = CostmapCount {
        received: got.len() as u64,
        ..CostmapCount::default()
    };
    if period_ns <= 0 {
        return c;
    }
    let mut k = 0i64;
    while first.saturating_add(k.saturating_mul(period_ns)) <= hi {
        for s in frame_stamps_ns {
            let t = s + k * period_ns;
            if (lo..=hi).contains(&t) {
                c.expected += 1;
                if !got.contains(&t) {
                    c.missing += 1;
                }
            }
        }
        k += 1;
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_a_line() {
        let s: Vec<RssSample> = (0..10)
            .map(|i| RssSample {
                t_s: i as f64,
                rss_kb: 1000 + 50 * i,
                published: 0,
            })
            .collect();
        assert!((rss_slope_kb_per_s(&s, 0.0) - 50.0).abs() < 1e-9);
        assert!((rss_slope_kb_per_s(&s, 8.5) - 0.0).abs() < 1e-9);
    }

    #[test]
    fn counts_missing_costmaps_across_passes() {
        let frames = [100, 200, 300];
        let period = 1000;
        // Pass 0 from its second frame, pass 1 missing its 200, pass 2 up to its first frame.
        let got = [200, 300, 1100, 1300, 2100];
        let c = count_costmaps(&frames, period, &got);
        assert_eq!(
            c,
            CostmapCount {
                expected: 6,
                received: 5,
                missing: 1
            }
        );
        assert_eq!(
            count_costmaps(&frames, period, &[]),
            CostmapCount::default()
        );
        let dup = count_costmaps(&frames, period, &[100, 100, 200]);
        assert_eq!((dup.expected, dup.received, dup.missing), (2, 2, 0));
    }

    #[test]
    fn costmap_has_side_squared_cells() {
        let g = test_costmap(50, 3);
        assert_eq!(g.data.len(), 2500);
        assert!(g.data.iter().all(|v| (0..=100).contains(v)));
    }
}
