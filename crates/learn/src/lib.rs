//! Slip learning with automatic mechanical supervision: samples, basis, EM, baselines, prediction, model.
