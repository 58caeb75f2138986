//! QoS profiles as rosbag2 records them (`offered_qos_profiles`).

/// Reliability QoS policy (rmw numbering as rosbag2 writes it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Every sample is delivered (rmw value 1).
    Reliable,
    /// Samples may be dropped (rmw value 2), e.g. for sensor data.
    BestEffort,
}

/// Durability QoS policy (rmw numbering as rosbag2 writes it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Late joiners receive the last samples (rmw value 1), e.g. /tf_static, maps, models.
    TransientLocal,
    /// Only samples published after joining (rmw value 2).
    Volatile,
}

/// The QoS a topic was offered with: history keep-last `depth`, reliability and durability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QosProfile {
    /// Keep-last history depth (samples).
    pub depth: u32,
    /// Reliability policy.
    pub reliability: Reliability,
    /// Durability policy.
    pub durability: Durability,
}

impl Default for QosProfile {
    /// The ROS 2 default: reliable, volatile, keep last 10.
    fn default() -> Self {
        Self {
            depth: 10,
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
        }
    }
}

impl QosProfile {
    /// The ROS 2 sensor data profile: best effort, volatile, keep last 5.
    pub fn sensor_data() -> Self {
        Self {
            depth: 5,
            reliability: Reliability::BestEffort,
            durability: Durability::Volatile,
        }
    }

    /// Reliable, transient local, keep last 1 (latched: /tf_static, costmaps, models).
    pub fn latched() -> Self {
        Self {
            depth: 1,
            reliability: Reliability::Reliable,
            durability: Durability::TransientLocal,
        }
    }

    /// The `offered_qos_profiles` YAML rosbag2 stores in channel metadata and metadata.yaml
    /// (a one-element list, numeric rmw enums, zero deadline/lifespan/lease = rmw defaults).
    pub fn to_rosbag2_yaml(&self) -> String {
        let reliability = match self.reliability {
            Reliability::Reliable => 1,
            Reliability::BestEffort => 2,
        };
        let durability = match self.durability {
            Durability::TransientLocal => 1,
            Durability::Volatile => 2,
        };
        format!(
            "- history: 1\n  depth: {}\n  reliability: {reliability}\n  durability: {durability}\n  \
             deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  \
             liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  \
             avoid_ros_namespace_conventions: false",
            self.depth
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_matches_rosbag2_layout() {
        let y = QosProfile::sensor_data().to_rosbag2_yaml();
        assert!(y.starts_with("- history: 1\n  depth: 5\n  reliability: 2\n  durability: 2\n"));
        assert!(y.ends_with("  avoid_ros_namespace_conventions: false"));
        let v: serde_yaml::Value =
            serde_yaml::from_str(&QosProfile::latched().to_rosbag2_yaml()).unwrap();
        assert_eq!(v[0]["durability"].as_u64(), Some(1));
        assert_eq!(v[0]["deadline"]["nsec"].as_u64(), Some(0));
    }
}
