# The slipmap node next to a ROS 2 Jazzy container that echoes the costmap, plus a player that
# publishes the demo bag (the robot's sensors in a real deployment).
# Run from the repository root:  docker compose -f docker/compose.yaml up --build
# All containers share the host network so that DDS discovery works as on one machine.
services:
  slipmap:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: slipmap:latest
    network_mode: host
    ipc: host
    environment:
      ROS_DOMAIN_ID: "42"
    volumes:
      - slipmap-data:/home/slipmap/data
    restart: unless-stopped

  player:
    image: slipmap:latest
    depends_on: [slipmap]
    network_mode: host
    ipc: host
    environment:
      ROS_DOMAIN_ID: "42"
    entrypoint: ["slipmap", "play", "/opt/slipmap/bags/demo", "--rate", "1.0", "--wait-s", "20"]
    restart: "no"

  listener:
    image: ros:jazzy-ros-core
    network_mode: host
    ipc: host
    environment:
      ROS_DOMAIN_ID: "42"
      RMW_IMPLEMENTATION: rmw_fastrtps_cpp
    command: >
      bash -c "source /opt/ros/jazzy/setup.bash &&
               ros2 topic echo --qos-durability transient_local --qos-reliability reliable
               --field info /slipmap/costmap nav_msgs/msg/OccupancyGrid"

volumes:
  slipmap-data:
