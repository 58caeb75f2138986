# slipmap parameters (ROS 2 params file). Every parameter with its default; the table in
# crates/pipeline/README.md says what each means. Override one with `-p name:=value`.
slipmap:
  ros__parameters:
    # subscribed topics
    left_image_topic: "/stereo/left/image_rect"
    right_image_topic: "/stereo/right/image_rect"
    left_info_topic: "/stereo/left/camera_info"
    right_info_topic: "/stereo/right/camera_info"
    disparity_topic: "/stereo/disparity"
    imu_topic: "/imu/data"
    global_pose_topic: "/global_pose"
    wheel_odom_topic: "/odom/wheel"
    vo_odom_topic: "/vo/odom"
    tf_topic: "/tf"
    tf_static_topic: "/tf_static"
    # published topics
    costmap_topic: "/slipmap/costmap"
    grid_map_topic: "/slipmap/grid_map"
    speed_mask_topic: "/slipmap/speed_mask"
    filter_info_topic: "/slipmap/filter_info"
    samples_topic: "/slipmap/samples"
    model_topic: "/slipmap/model"
    status_topic: "/slipmap/status"
    # frames
    odom_frame: "odom"
    base_frame: "base_link"
    # synchronisation
    stereo_sync_tolerance_s: 0.005
    sync_tolerance_s: 0.1
    buffer_len: 200
    clock_jump_reset_s: 1.0
    # stereo and cells
    max_disparity_px: 0
    frame_decimation: 1
    stereo_downsample: 0
    cell_m: 0.4
    window_m: 20.0
    max_range_m: 6.0
    height_from_tilt: true
    min_cell_points: 30
    patch_min_range_m: 1.0
    patch_max_range_m: 2.0
    patch_best_range_m: 1.5
    # slip measurement
    min_speed_mps: 0.05
    min_slip_measurements: 2
    slip_clip_pct: 150.0
    # features and learning
    features: "auto"
    featurizer_fit_patches: 150
    n_classes: 0
    max_classes: 6
    class_selection: "bic"
    em_max_iters: 200
    em_restarts: 5
    em_sub_components: 8
    nonneg_theta: false
    curve_slope_offset_deg: 25.0
    curve_slope_scale_deg: 45.0
    curve_ridge: 0.000001
    curve_pool_samples: 0.0
    final_curve_pool_samples: 0.0
    curve_trend: true
    max_extrapolation_deg: 4.0
    interval_coverage: 0.9
    cost_quantile: 0.0
    seed: 7
    min_train_samples: 20
    retrain_every_samples: 20
    retrain_period_s: 30.0
    max_train_samples: 2000
    deterministic_training: false
    train_latency_s: 1.0
    trainer_threads: 1
    trainer_nice: 10
    # outputs
    stop_slip_pct: 60.0
    min_speed_pct: 10.0
    status_every_frames: 10
    data_dir: "slipmap_data"
    load_on_start: true
