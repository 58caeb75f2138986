//! ROS 2 node wiring on ros2-client: parameters, topics, QoS, services, diagnostics.
