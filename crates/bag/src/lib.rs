//! rosbag2-layout MCAP reader and writer (metadata.yaml included).
