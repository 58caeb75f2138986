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
    # `docker compose stop` sends SIGTERM: the node saves its model, closes the sample log and
    # exits 0 (well within the grace period; SIGKILL after it would lose at most one sample).
    stop_signal: SIGTERM
    stop_grace_period: 30s

  player:
    image: slipmap:latest
    depends_on: [slipmap]
    network_mode: host
    ipc: host
    environment:
      ROS_DOMAIN_ID: "42"
    # --loop: the demo bag again and again, stamps shifted so that time keeps increasing.
    entrypoint: ["slipmap", "play", "/opt/slipmap/bags/demo", "--loop", "--rate", "1.0", "--wait-s", "20"]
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
