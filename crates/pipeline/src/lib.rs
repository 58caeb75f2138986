//! The online slip-learning pipeline, independent of DDS: sync, cell map, samples, background trainer, predictor, costmap.
