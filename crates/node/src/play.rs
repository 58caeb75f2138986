//! The live mock publisher: publishes a stamp-ordered stream of (topic, stamp, message) over DDS
//! at real time times a rate factor, with `/clock` (used by `slipmap sim --publish` and
//! `slipmap play`).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use ros2_client::{Context, Node, NodeOptions, QosProfile};
use slipmap_msgs::builtin_interfaces::Time;
use slipmap_msgs::rosgraph_msgs::Clock;
use slipmap_msgs::RosMessage;

use crate::anymsg::AnyMsg;
use crate::dds::{
    qos_latched, qos_reliable, qos_sensor_data, start_node, BoundedPublisher, DdsConfig,
    PublishCounts,
};
use crate::error::{NodeError, Result};

/// How to publish a stream.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayOptions {
    /// Playback speed as a multiple of real time (1.0 = real time; > 0).
    pub rate: f64,
    /// Publish `rosgraph_msgs/Clock` on `/clock` from the message stamps (unless the stream has
    /// its own `/clock`).
    pub publish_clock: bool,
    /// `/clock` publication rate in stream time (Hz).
    pub clock_hz: f64,
    /// Before the first message, wait up to this long (s, wall time) for every topic of the
    /// stream's first second to have a subscriber (0: start at once).
    pub wait_for_subscribers_s: f64,
    /// Name of the publishing node.
    pub node_name: String,
}

impl Default for PlayOptions {
    fn default() -> Self {
        PlayOptions {
            rate: 1.0,
            publish_clock: true,
            clock_hz: 50.0,
            wait_for_subscribers_s: 0.0,
            node_name: "slipmap_player".into(),
        }
    }
}

impl PlayOptions {
    /// Rejects a non-positive or non-finite rate and clock rate.
    pub fn check(&self) -> Result<()> {
        if !(self.rate.is_finite() && self.rate > 0.0) {
            return Err(NodeError::Param {
                name: "rate".into(),
                why: format!("{} must be a finite number > 0", self.rate),
            });
        }
        if !(self.clock_hz.is_finite() && self.clock_hz > 0.0) {
            return Err(NodeError::Param {
                name: "clock_hz".into(),
                why: format!("{} must be a finite number > 0", self.clock_hz),
            });
        }
        if !(self.wait_for_subscribers_s.is_finite() && self.wait_for_subscribers_s >= 0.0) {
            return Err(NodeError::Param {
                name: "wait_for_subscribers_s".into(),
                why: "must be >= 0".into(),
            });
        }
        Ok(())
    }
}

/// What a playback did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlayReport {
    /// Messages taken from the stream.
    pub messages: u64,
    /// Messages sent, held or failed, over all topics (clock included).
    pub counts: PublishCounts,
    /// Messages skipped because their stamp went backwards (counted, not published).
    pub out_of_order: u64,
    /// Wall time of the playback (s).
    pub wall_s: f64,
    /// Stream time covered (s).
    pub stream_s: f64,
    /// Largest lateness of a publish behind its schedule (ms).
    pub max_late_ms: f64,
    /// Messages per topic, by topic name.
    pub per_topic: BTreeMap<String, u64>,
}

/// A publisher for one topic of one of the [`AnyMsg`] types.
// One outlet per topic, created once: the size difference between variants costs nothing.
#[allow(clippy::large_enum_variant)]
enum Outlet {
    Image(BoundedPublisher<slipmap_msgs::sensor_msgs::Image>),
    CameraInfo(BoundedPublisher<slipmap_msgs::sensor_msgs::CameraInfo>),
    Imu(BoundedPublisher<slipmap_msgs::sensor_msgs::Imu>),
    Odometry(BoundedPublisher<slipmap_msgs::nav_msgs::Odometry>),
    PoseStamped(BoundedPublisher<slipmap_msgs::geometry_msgs::PoseStamped>),
    Tf(BoundedPublisher<slipmap_msgs::tf2_msgs::TFMessage>),
    Disparity(BoundedPublisher<slipmap_msgs::stereo_msgs::DisparityImage>),
    Clock(BoundedPublisher<Clock>),
}

/// The QoS a mock publisher uses for a topic of a message kind (REP-2003, DESIGN.md section 3).
pub fn input_qos(topic: &str, msg: &AnyMsg) -> QosProfile {
    match msg {
        AnyMsg::Odometry(_) => qos_reliable(10),
        AnyMsg::Tf(_) if topic.ends_with("tf_static") => qos_latched(),
        AnyMsg::Tf(_) => qos_reliable(100),
        AnyMsg::Clock(_) => qos_reliable(1),
        _ => qos_sensor_data(),
    }
}

fn depth_of(qos: &QosProfile) -> usize {
    match qos.history {
        ros2_client::qos::History::KeepLast { depth } => depth,
        ros2_client::qos::History::KeepAll => 100,
    }
}

impl Outlet {
    fn create(ctx: &Context, node: &mut Node, topic: &str, msg: &AnyMsg) -> Result<Outlet> {
        let qos = input_qos(topic, msg);
        let depth = depth_of(&qos);
        let ty = msg.type_name();
        Ok(match msg {
            AnyMsg::Image(_) => {
                Outlet::Image(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?)
            }
            AnyMsg::CameraInfo(_) => {
                Outlet::CameraInfo(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?)
            }
            AnyMsg::Imu(_) => Outlet::Imu(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?),
            AnyMsg::Odometry(_) => {
                Outlet::Odometry(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?)
            }
            AnyMsg::PoseStamped(_) => {
                Outlet::PoseStamped(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?)
            }
            AnyMsg::Tf(_) => Outlet::Tf(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?),
            AnyMsg::Disparity(_) => {
                Outlet::Disparity(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?)
            }
            AnyMsg::Clock(_) => {
                Outlet::Clock(BoundedPublisher::new(ctx, node, topic, ty, qos, depth)?)
            }
        })
    }

    fn publish(&mut self, node: &Node, msg: AnyMsg) -> std::result::Result<bool, &'static str> {
        Ok(match (self, msg) {
            (Outlet::Image(p), AnyMsg::Image(m)) => p.publish(node, m),
            (Outlet::CameraInfo(p), AnyMsg::CameraInfo(m)) => p.publish(node, m),
            (Outlet::Imu(p), AnyMsg::Imu(m)) => p.publish(node, m),
            (Outlet::Odometry(p), AnyMsg::Odometry(m)) => p.publish(node, m),
            (Outlet::PoseStamped(p), AnyMsg::PoseStamped(m)) => p.publish(node, m),
            (Outlet::Tf(p), AnyMsg::Tf(m)) => p.publish(node, m),
            (Outlet::Disparity(p), AnyMsg::Disparity(m)) => p.publish(node, m),
            (Outlet::Clock(p), AnyMsg::Clock(m)) => p.publish(node, m),
            _ => return Err("message type differs from the topic's first message"),
        })
    }

    fn poll_latch(&mut self, node: &Node) {
        match self {
            Outlet::Tf(p) => {
                p.poll_latch(node);
            }
            Outlet::Clock(p) => {
                p.poll_latch(node);
            }
            _ => {}
        }
    }

    fn subscriber_count(&self, node: &Node) -> usize {
        match self {
            Outlet::Image(p) => p.subscriber_count(node),
            Outlet::CameraInfo(p) => p.subscriber_count(node),
            Outlet::Imu(p) => p.subscriber_count(node),
            Outlet::Odometry(p) => p.subscriber_count(node),
            Outlet::PoseStamped(p) => p.subscriber_count(node),
            Outlet::Tf(p) => p.subscriber_count(node),
            Outlet::Disparity(p) => p.subscriber_count(node),
            Outlet::Clock(p) => p.subscriber_count(node),
        }
    }

    fn counts(&self) -> PublishCounts {
        match self {
            Outlet::Image(p) => p.counts(),
            Outlet::CameraInfo(p) => p.counts(),
            Outlet::Imu(p) => p.counts(),
            Outlet::Odometry(p) => p.counts(),
            Outlet::PoseStamped(p) => p.counts(),
            Outlet::Tf(p) => p.counts(),
            Outlet::Disparity(p) => p.counts(),
            Outlet::Clock(p) => p.counts(),
        }
    }
}

/// Publishes `stream` (stamp-ordered `(topic, stamp_ns, message)`) over DDS at real time times
/// `opts.rate`, with `/clock`. Messages whose stamp goes backwards are counted and skipped.
pub fn publish_stream<I>(stream: I, dds: &DdsConfig, opts: &PlayOptions) -> Result<PlayReport>
where
    I: IntoIterator<Item = (String, i64, AnyMsg)>,
{
    opts.check()?;
    let ctx = dds.context()?;
    let mut node = start_node(
        &ctx,
        "/",
        &opts.node_name,
        NodeOptions::new().enable_rosout(false),
    )?;
    let mut outlets: BTreeMap<String, Outlet> = BTreeMap::new();
    let mut report = PlayReport::default();
    let mut stream = stream.into_iter().peekable();

    // Look ahead over the first second of stream time so every early topic exists (and may be
    // waited for) before the clock starts.
    let mut head: Vec<(String, i64, AnyMsg)> = Vec::new();
    if let Some((_, first_ns, _)) = stream.peek() {
        let horizon_ns = first_ns.saturating_add(1_000_000_000);
        while let Some((_, s, _)) = stream.peek() {
            if *s > horizon_ns {
                break;
            }
            if let Some(item) = stream.next() {
                head.push(item);
            }
        }
    }
    let has_clock = head.iter().any(|(t, _, _)| t == "/clock");
    let publish_clock = opts.publish_clock && !has_clock;
    for (topic, _, msg) in &head {
        if !outlets.contains_key(topic) {
            outlets.insert(topic.clone(), Outlet::create(&ctx, &mut node, topic, msg)?);
        }
    }
    let clock_topic = "/clock".to_string();
    if publish_clock {
        let tick = AnyMsg::Clock(Clock::default());
        outlets.insert(
            clock_topic.clone(),
            Outlet::create(&ctx, &mut node, &clock_topic, &tick)?,
        );
    }
    if opts.wait_for_subscribers_s > 0.0 {
        let deadline = Instant::now() + Duration::from_secs_f64(opts.wait_for_subscribers_s);
        loop {
            let waiting: Vec<&String> = outlets
                .iter()
                .filter(|(t, o)| **t != clock_topic && o.subscriber_count(&node) == 0)
                .map(|(t, _)| t)
                .collect();
            if waiting.is_empty() {
                break;
            }
            if Instant::now() >= deadline {
                tracing::warn!(
                    ?waiting,
                    "starting playback without subscribers on these topics"
                );
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    let wall_start = Instant::now();
    let mut t0_ns: Option<i64> = None;
    let mut last_ns = i64::MIN;
    let mut last_clock_ns = i64::MIN;
    let clock_period_ns = (1e9 / opts.clock_hz) as i64;
    let mut last_latch_poll = Instant::now();
    for (topic, stamp_ns, msg) in head.into_iter().chain(stream) {
        report.messages += 1;
        if stamp_ns < last_ns {
            report.out_of_order += 1;
            tracing::warn!(topic = %topic, stamp_ns, last_ns, "stamp went backwards: skipped");
            continue;
        }
        last_ns = stamp_ns;
        let t0 = *t0_ns.get_or_insert(stamp_ns);
        let offset_s = (stamp_ns - t0) as f64 * 1e-9 / opts.rate;
        let target = wall_start + Duration::from_secs_f64(offset_s.max(0.0));
        let now = Instant::now();
        if target > now {
            std::thread::sleep(target - now);
        } else {
            let late_ms = (now - target).as_secs_f64() * 1e3;
            report.max_late_ms = report.max_late_ms.max(late_ms);
        }
        if publish_clock && stamp_ns.saturating_sub(last_clock_ns) >= clock_period_ns {
            last_clock_ns = stamp_ns;
            if let Some(o) = outlets.get_mut(&clock_topic) {
                let tick = Clock {
                    clock: Time::from_nanos(stamp_ns),
                };
                let _ = o.publish(&node, AnyMsg::Clock(tick));
            }
        }
        if !outlets.contains_key(&topic) {
            let outlet = Outlet::create(&ctx, &mut node, &topic, &msg)?;
            outlets.insert(topic.clone(), outlet);
        }
        if let Some(o) = outlets.get_mut(&topic) {
            if let Err(why) = o.publish(&node, msg) {
                tracing::warn!(topic = %topic, "{why}: skipped");
                report.counts.errors += 1;
            }
        }
        *report.per_topic.entry(topic).or_insert(0) += 1;
        if last_latch_poll.elapsed() > Duration::from_millis(100) {
            last_latch_poll = Instant::now();
            for o in outlets.values_mut() {
                o.poll_latch(&node);
            }
        }
    }
    report.wall_s = wall_start.elapsed().as_secs_f64();
    report.stream_s = t0_ns.map_or(0.0, |t0| (last_ns - t0) as f64 * 1e-9);
    for o in outlets.values() {
        let c = o.counts();
        report.counts.sent += c.sent;
        report.counts.held_no_subscriber += c.held_no_subscriber;
        report.counts.errors += c.errors;
    }
    // Give reliable readers a moment to fetch the last samples before the writers go away.
    std::thread::sleep(Duration::from_millis(200));
    drop(outlets);
    drop(node);
    Ok(report)
}

/// Stream time (ns) between the last message of one pass of a looped playback and the first
/// message of the next pass.
pub const LOOP_GAP_NS: i64 = 100_000_000;

/// Stamp shift (ns) of pass `pass` (0 = the first, unshifted) of a looped playback whose first
/// pass spans the stamps `first_ns..=last_ns`: `pass * (last_ns - first_ns + LOOP_GAP_NS)`.
pub fn loop_shift_ns(first_ns: i64, last_ns: i64, pass: u64) -> i64 {
    let period = last_ns
        .saturating_sub(first_ns)
        .max(0)
        .saturating_add(LOOP_GAP_NS);
    period.saturating_mul(i64::try_from(pass).unwrap_or(i64::MAX))
}

/// A stream played several times in a row (`slipmap play --loop`): pass `k` is
/// `open(k)`, with every stamp (the item's and those inside the message, `/clock` included)
/// moved by [`loop_shift_ns`], so time keeps increasing across passes.
pub struct Looped<F, I> {
    open: F,
    current: Option<I>,
    pass: u64,
    passes: Option<u64>,
    first_ns: Option<i64>,
    last_ns: i64,
    shift_ns: i64,
}

impl<F, I> Looped<F, I>
where
    F: FnMut(u64) -> Option<I>,
    I: Iterator<Item = (String, i64, AnyMsg)>,
{
    /// Plays `open(0)`, `open(1)`, ... (each call must yield the same stream) `passes` times
    /// (`None`: until `open` returns `None`). Stops early when the first pass is empty.
    pub fn new(open: F, passes: Option<u64>) -> Self {
        Looped {
            open,
            current: None,
            pass: 0,
            passes,
            first_ns: None,
            last_ns: i64::MIN,
            shift_ns: 0,
        }
    }

    /// The pass being played (0-based).
    pub fn pass(&self) -> u64 {
        self.pass
    }
}

impl<F, I> Iterator for Looped<F, I>
where
    F: FnMut(u64) -> Option<I>,
    I: Iterator<Item = (String, i64, AnyMsg)>,
{
    type Item = (String, i64, AnyMsg);

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.current.is_none() {
                if self.passes.is_some_and(|n| self.pass >= n) {
                    return None;
                }
                self.current = Some((self.open)(self.pass)?);
            }
            let item = self.current.as_mut().and_then(Iterator::next);
            match item {
                Some((topic, stamp_ns, mut msg)) => {
                    if self.pass == 0 {
                        self.first_ns.get_or_insert(stamp_ns);
                        self.last_ns = self.last_ns.max(stamp_ns);
                        return Some((topic, stamp_ns, msg));
                    }
                    msg.shift_stamps(self.shift_ns);
                    return Some((topic, stamp_ns.saturating_add(self.shift_ns), msg));
                }
                None => {
                    let first_ns = self.first_ns?; // an empty first pass ends the loop
                    self.current = None;
                    self.pass += 1;
                    self.shift_ns = loop_shift_ns(first_ns, self.last_ns, self.pass);
                }
            }
        }
    }
}

/// `Clock` type name, for listing the topics a playback publishes.
pub fn clock_type_name() -> &'static str {
    Clock::TYPE_NAME
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_options() {
        let bad_rate = PlayOptions {
            rate: 0.0,
            ..Default::default()
        };
        assert!(bad_rate.check().is_err());
        let nan_rate = PlayOptions {
            rate: f64::NAN,
            ..Default::default()
        };
        assert!(nan_rate.check().is_err());
        let bad_clock = PlayOptions {
            clock_hz: -1.0,
            ..Default::default()
        };
        assert!(bad_clock.check().is_err());
        let bad_wait = PlayOptions {
            wait_for_subscribers_s: -1.0,
            ..Default::default()
        };
        assert!(bad_wait.check().is_err());
        PlayOptions::default().check().unwrap();
    }

    fn clock(ns: i64) -> (String, i64, AnyMsg) {
        let m = AnyMsg::Clock(Clock {
            clock: Time::from_nanos(ns),
        });
        ("/clock".to_string(), ns, m)
    }

    #[test]
    fn looped_stream_keeps_time_increasing() {
        let pass = |_k: u64| Some(vec![clock(1_000_000_000), clock(3_000_000_000)].into_iter());
        let out: Vec<_> = Looped::new(pass, Some(3)).collect();
        let stamps: Vec<i64> = out.iter().map(|(_, s, _)| *s).collect();
        let period = 2_000_000_000 + LOOP_GAP_NS;
        assert_eq!(
            stamps,
            vec![
                1_000_000_000,
                3_000_000_000,
                1_000_000_000 + period,
                3_000_000_000 + period,
                1_000_000_000 + 2 * period,
                3_000_000_000 + 2 * period
            ]
        );
        for (_, s, m) in &out {
            let AnyMsg::Clock(c) = m else { unreachable!() };
            assert_eq!(
                c.clock.to_nanos(),
                *s,
                "the message's own stamp is shifted too"
            );
        }
        assert_eq!(loop_shift_ns(1_000_000_000, 3_000_000_000, 2), 2 * period);
    }

    #[test]
    fn looped_stream_stops_on_empty_or_failed_pass() {
        let empty = |_k: u64| Some(Vec::<(String, i64, AnyMsg)>::new().into_iter());
        assert_eq!(Looped::new(empty, None).count(), 0);
        // Forever, until the source cannot be opened again.
        let twice = |k: u64| (k < 2).then(|| vec![clock(5)].into_iter());
        let mut l = Looped::new(twice, None);
        assert_eq!(l.by_ref().count(), 2);
        assert_eq!(l.pass(), 2);
    }

    #[test]
    fn qos_per_message_kind() {
        use ros2_client::qos::{Durability, Reliability};
        let odom = AnyMsg::Odometry(Default::default());
        assert!(matches!(
            input_qos("/vo/odom", &odom).reliability,
            Reliability::Reliable { .. }
        ));
        let img = AnyMsg::Image(Default::default());
        assert_eq!(
            input_qos("/stereo/left/image_rect", &img).reliability,
            Reliability::BestEffort
        );
        let tf = AnyMsg::Tf(Default::default());
        assert_eq!(
            input_qos("/tf_static", &tf).durability,
            Durability::TransientLocal
        );
        assert_eq!(input_qos("/tf", &tf).durability, Durability::Volatile);
    }
}
