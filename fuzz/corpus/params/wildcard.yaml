/**:
  ros__parameters:
    max_range_m: 7.0
    features: ground
    n_classes: 3
