slipmap:
  ros__parameters:
    stereo:
      x: 1
    seed: 3
    data_dir: "/tmp/x"
    use_sim_time: true
    localhost_only: true
