//! ROS 2 message types generated from msgs/, CDR encode/decode and ros2msg schema text for MCAP.
