//! Slip learning with automatic mechanical supervision (Angelova, Matthies, Helmick, Perona,
//! ICRA 2007): samples, slip-curve basis, the joint vision + slip EM and its baselines
//! (paper Table I), prediction with uncertainty, versioned model JSON, and scores.
//!
//! Pure: no file system, no wall clock, no ROS. Main API:
//! [`SlipEm::params`] -> [`SlipEmParams::check`] -> [`SlipEmValidParams::fit`] -> [`SlipModel::predict`].

pub mod basis;
pub mod dataset;
pub mod em;
pub mod error;
mod linalg;
pub mod metrics;
pub mod model;
pub mod nnls;
pub mod params;
pub mod predictive;

pub use basis::{Basis, BasisFn, SlopeScaling};
pub use dataset::{SlipDataset, SlipSample};
pub use error::{LearnError, ParamError, Result};
pub use metrics::{
    class_error_pct, hungarian, matched_class_error_pct, slip_mae_pct, slip_rmse_pct,
};
pub use model::{
    FeatureSpec, OutlierModel, SlipModel, SlipPrediction, SlipTrend, TerrainClass, TrainingSummary,
    MODEL_FORMAT_VERSION,
};
pub use params::{
    ClassCount, ClassSelection, Scenario, SlipEm, SlipEmParams, SlipEmValidParams, MAX_CLASSES,
    MAX_FEATURES,
};
pub use predictive::SlipDistribution;

#[cfg(test)]
mod send_sync {
    fn assert_send_sync<T: Send + Sync + Clone>() {}
    #[test]
    fn model_and_params_are_send_sync() {
        assert_send_sync::<super::SlipModel>();
        assert_send_sync::<super::SlipEmParams>();
    }
}
