//! DDS setup as ROS 2 does it: the domain id from `ROS_DOMAIN_ID`, loopback-only discovery from
//! `ROS_LOCALHOST_ONLY=1` (or `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`), a `Context` bound to
//! the chosen networks, a spinner thread, QoS profiles of REP-2003, and a publisher that keeps
//! memory bounded when nobody subscribes.

use std::future::Future;
use std::net::{IpAddr, Ipv4Addr};
use std::pin::pin;
use std::sync::Arc;
use std::task::{Context as TaskContext, Poll, Wake, Waker};
use std::thread::{self, Thread};
use std::time::Duration;

use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use serde::Serialize;

use crate::error::{NodeError, Result};

/// Where and how this process joins DDS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DdsConfig {
    /// ROS domain id (0..=232; `ROS_DOMAIN_ID`, default 0).
    pub domain_id: u16,
    /// Bind discovery and traffic to the loopback interface only (`ROS_LOCALHOST_ONLY=1`).
    pub localhost_only: bool,
}

impl DdsConfig {
    /// Reads `ROS_DOMAIN_ID`, `ROS_LOCALHOST_ONLY` and `ROS_AUTOMATIC_DISCOVERY_RANGE` from the
    /// process environment.
    pub fn from_env() -> Result<DdsConfig> {
        Self::from_vars(|name| std::env::var(name).ok())
    }

    /// Like [`DdsConfig::from_env`] with a lookup function (for tests).
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Result<DdsConfig> {
        let domain_id = match get("ROS_DOMAIN_ID").map(|v| v.trim().to_string()) {
            None => 0,
            Some(v) if v.is_empty() => 0,
            Some(v) => {
                let id: u32 = v.parse().map_err(|_| NodeError::Env {
                    name: "ROS_DOMAIN_ID".into(),
                    value: v.clone(),
                    why: "expected an integer".into(),
                })?;
                if id > 232 {
                    return Err(NodeError::Env {
                        name: "ROS_DOMAIN_ID".into(),
                        value: v,
                        why: "must be in 0..=232 (DDS port mapping)".into(),
                    });
                }
                id as u16
            }
        };
        let localhost_only = get("ROS_LOCALHOST_ONLY").is_some_and(|v| v.trim() == "1")
            || get("ROS_AUTOMATIC_DISCOVERY_RANGE")
                .is_some_and(|v| v.trim().eq_ignore_ascii_case("LOCALHOST"));
        Ok(DdsConfig {
            domain_id,
            localhost_only,
        })
    }

    /// Creates the ros2-client context: a participant on this domain, bound to 127.0.0.1 only
    /// when `localhost_only`.
    pub fn context(&self) -> Result<Context> {
        let mut builder = rustdds::DomainParticipantBuilder::new(self.domain_id);
        if self.localhost_only {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let dp = builder.build().map_err(|e| NodeError::DdsCall {
            what: format!("participant on domain {}", self.domain_id),
            source: e.into(),
        })?;
        Context::from_domain_participant(dp).map_err(|e| NodeError::DdsCall {
            what: "context".into(),
            source: e.into(),
        })
    }
}

/// Runs a future to completion on the current thread (a minimal executor for the spinner).
pub fn block_on<F: Future>(fut: F) -> F::Output {
    struct ThreadWaker(Thread);
    impl Wake for ThreadWaker {
        fn wake(self: Arc<Self>) {
            self.0.unpark();
        }
        fn wake_by_ref(self: &Arc<Self>) {
            self.0.unpark();
        }
    }
    let waker = Waker::from(Arc::new(ThreadWaker(thread::current())));
    let mut cx = TaskContext::from_waker(&waker);
    let mut fut = pin!(fut);
    loop {
        match fut.as_mut().poll(&mut cx) {
            Poll::Ready(v) => return v,
            Poll::Pending => thread::park_timeout(Duration::from_millis(100)),
        }
    }
}

/// Creates a node and starts its spinner (discovery, graph events, parameter services) on a
/// background thread; the spinner stops when the node is dropped.
pub fn start_node(
    context: &Context,
    namespace: &str,
    name: &str,
    options: NodeOptions,
) -> Result<Node> {
    let node_name = NodeName::new(namespace, name)
        .map_err(|e| NodeError::Dds(format!("node name {namespace}/{name}: {e:?}")))?;
    let mut node = context
        .new_node(node_name, options)
        .map_err(|e| NodeError::DdsCall {
            what: format!("node {name}"),
            source: e.into(),
        })?;
    let spinner = node.spinner().map_err(|e| NodeError::DdsCall {
        what: "spinner".into(),
        source: e.into(),
    })?;
    thread::Builder::new()
        .name("ros2-spinner".into())
        .spawn(move || {
            if let Err(e) = block_on(spinner.spin()) {
                tracing::error!("ROS 2 spinner stopped: {e}");
            }
        })
        .map_err(|e| NodeError::DdsCall {
            what: "spinner thread".into(),
            source: e.into(),
        })?;
    Ok(node)
}

/// REP-2003 sensor-data QoS: best effort, volatile, keep last 5.
pub fn qos_sensor_data() -> QosProfile {
    QosProfile::subscription_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 })
}

/// Reliable, volatile, keep last `depth` (odometry, status, diagnostics).
pub fn qos_reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(5)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// REP-2003 map QoS: reliable, transient local, keep last 1 (costmap, model, /tf_static).
pub fn qos_latched() -> QosProfile {
    qos_reliable(1).durability(Durability::TransientLocal)
}

/// Splits a ROS 2 type name `pkg/msg/Type` (or `pkg/Type`) into a ros2-client type name.
pub fn message_type_name(type_name: &str) -> Result<MessageTypeName> {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] | [pkg, ty] if !pkg.is_empty() && !ty.is_empty() => {
            Ok(MessageTypeName::new(pkg, ty))
        }
        _ => Err(NodeError::Dds(format!(
            "type name `{type_name}`: expected pkg/msg/Type"
        ))),
    }
}

/// Parses an absolute resolved ROS name (`/a/b`) into a ros2-client name.
pub fn ros_name(resolved: &str) -> Result<Name> {
    Name::parse(resolved).map_err(|e| NodeError::Dds(format!("name `{resolved}`: {e:?}")))
}

/// Counters of one [`BoundedPublisher`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PublishCounts {
    /// Messages written to DDS.
    pub sent: u64,
    /// Messages not written because no subscriber was matched (kept only as the latch).
    pub held_no_subscriber: u64,
    /// Write errors (send window full past its wait, serialisation errors).
    pub errors: u64,
}

/// A publisher whose memory stays bounded with no subscriber.
///
/// RustDDS 0.15 keeps every sample of a reliable writer while no reader is matched (up to 8192,
/// whatever the history depth: INTEROP.md), so a 200x200 costmap at 10 Hz grows memory without
/// bound. This writer sends only while at least one subscription is matched; for
/// transient-local (latched) topics it holds the last message and sends it as soon as a
/// subscriber appears, so late joiners still receive the latest costmap and model at once
/// (with a matched reader, KeepLast 1 is enforced by the writer).
pub struct BoundedPublisher<M: Serialize> {
    publisher: ros2_client::Publisher<M>,
    topic: String,
    latched: bool,
    latch: Option<M>,
    had_subscriber: bool,
    counts: PublishCounts,
}

impl<M: Serialize + Clone> BoundedPublisher<M> {
    /// Creates the topic and its writer. `latched` (transient-local QoS) holds the last message
    /// for late joiners. The DDS topic carries `RESOURCE_LIMITS max_samples` = `max_samples`,
    /// which RustDDS enforces as the hard cap on retained samples (its cache cleaning) and as the
    /// reliable send window.
    pub fn new(
        context: &Context,
        node: &mut Node,
        topic: &str,
        type_name: &str,
        qos: QosProfile,
        max_samples: usize,
    ) -> Result<BoundedPublisher<M>> {
        let latched = qos.durability == Durability::TransientLocal;
        let max_samples = max_samples.max(1) as i32;
        let limits = rustdds::QosPolicyBuilder::new()
            .resource_limits(rustdds::policy::ResourceLimits {
                max_samples,
                max_instances: 1,
                max_samples_per_instance: max_samples,
            })
            .build();
        let dds_qos = rustdds::QosPolicies::from(&qos).modify_by(&limits);
        ros_name(topic)?;
        if !topic.starts_with('/') {
            return Err(NodeError::Dds(format!(
                "topic `{topic}` must be resolved (absolute)"
            )));
        }
        let dds_name = format!("rt{topic}");
        let t = context
            .domain_participant()
            .create_topic(
                dds_name,
                message_type_name(type_name)?.dds_msg_type(),
                &dds_qos,
                rustdds::TopicKind::NoKey,
            )
            .map_err(|e| NodeError::DdsCall {
                what: format!("topic {topic}"),
                source: e.into(),
            })?;
        let publisher =
            node.create_publisher::<M>(&t, Some(qos))
                .map_err(|e| NodeError::DdsCall {
                    what: format!("publisher {topic}"),
                    source: e.into(),
                })?;
        Ok(BoundedPublisher {
            publisher,
            topic: topic.to_string(),
            latched,
            latch: None,
            had_subscriber: false,
            counts: PublishCounts::default(),
        })
    }

    /// The topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Send and hold counts so far.
    pub fn counts(&self) -> PublishCounts {
        self.counts
    }

    /// Number of matched subscriptions (needs the node's spinner).
    pub fn subscriber_count(&self, node: &Node) -> usize {
        // Discovered readers on this topic (ros2-client's per-writer count logs an error for
        // every call made before the first match).
        node.subscription_count(&self.topic)
    }

    /// Publishes `msg` if a subscriber is matched; otherwise holds it (latched topics) or drops
    /// it. Returns true when it was sent.
    pub fn publish(&mut self, node: &Node, msg: M) -> bool {
        let matched = self.subscriber_count(node) > 0;
        self.had_subscriber = matched;
        if !matched {
            self.counts.held_no_subscriber += 1;
            if self.latched {
                self.latch = Some(msg);
            }
            return false;
        }
        if self.latched {
            self.latch = Some(msg.clone());
        }
        self.write(msg)
    }

    /// Writes `msg` whether or not a subscriber is matched (the topic's resource limits still
    /// bound what the writer retains). Returns true when it was written.
    pub fn publish_even_without_subscriber(&mut self, msg: M) -> bool {
        if self.latched {
            self.latch = Some(msg.clone());
        }
        self.write(msg)
    }

    /// Call periodically: when the first subscriber appears, sends the held latched message.
    /// Returns true when it sent one.
    pub fn poll_latch(&mut self, node: &Node) -> bool {
        let matched = self.subscriber_count(node) > 0;
        let newly = matched && !self.had_subscriber;
        self.had_subscriber = matched;
        if newly && self.latched {
            if let Some(m) = self.latch.clone() {
                return self.write(m);
            }
        }
        false
    }

    fn write(&mut self, msg: M) -> bool {
        match self.publisher.publish(msg) {
            Ok(()) => {
                self.counts.sent += 1;
                true
            }
            Err(e) => {
                self.counts.errors += 1;
                tracing::warn!(topic = %self.topic, "publish failed: {e}");
                false
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn cfg(vars: &[(&str, &str)]) -> Result<DdsConfig> {
        let m: BTreeMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        DdsConfig::from_vars(|k| m.get(k).cloned())
    }

    #[test]
    fn environment_follows_ros2() {
        assert_eq!(
            cfg(&[]).unwrap(),
            DdsConfig {
                domain_id: 0,
                localhost_only: false
            }
        );
        let c = cfg(&[("ROS_DOMAIN_ID", "42"), ("ROS_LOCALHOST_ONLY", "1")]).unwrap();
        assert_eq!((c.domain_id, c.localhost_only), (42, true));
        assert!(!cfg(&[("ROS_LOCALHOST_ONLY", "0")]).unwrap().localhost_only);
        assert!(
            cfg(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")])
                .unwrap()
                .localhost_only
        );
        assert_eq!(cfg(&[("ROS_DOMAIN_ID", " ")]).unwrap().domain_id, 0);
        assert_eq!(cfg(&[("ROS_DOMAIN_ID", "232")]).unwrap().domain_id, 232);
        assert!(cfg(&[("ROS_DOMAIN_ID", "233")]).is_err());
        assert!(cfg(&[("ROS_DOMAIN_ID", "-1")]).is_err());
        assert!(cfg(&[("ROS_DOMAIN_ID", "one")]).is_err());
    }

    #[test]
    fn type_names() {
        let t = message_type_name("nav_msgs/msg/OccupancyGrid").unwrap();
        assert_eq!(t.dds_msg_type(), "nav_msgs::msg::dds_::OccupancyGrid_");
        assert!(message_type_name("OccupancyGrid").is_err());
        assert!(message_type_name("a/b/c/d").is_err());
    }

    #[test]
    fn qos_profiles_match_rep2003() {
        let s = qos_sensor_data();
        assert_eq!(s.reliability, Reliability::BestEffort);
        assert_eq!(s.history, History::KeepLast { depth: 5 });
        let l = qos_latched();
        assert_eq!(l.durability, Durability::TransientLocal);
        assert_eq!(l.history, History::KeepLast { depth: 1 });
        assert!(matches!(l.reliability, Reliability::Reliable { .. }));
    }

    #[test]
    fn block_on_runs_futures() {
        assert_eq!(block_on(async { 40 + 2 }), 42);
    }
}
