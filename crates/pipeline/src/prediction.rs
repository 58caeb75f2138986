//! Prediction (DESIGN.md section 3): every observed cell's slip at its slope along the robot's
//! current heading, from its appearance (the training patch's, else the best look-ahead view's),
//! with the model in use.

use std::sync::Arc;

use slipmap_geometry::grid::{CellIdx, CellMap};
use slipmap_learn::SlipModel;

use crate::state::{CellInfo, Drops};

/// Sets every cell's `slope_deg` (along `heading_rad`, when it has a plane) and `prediction`
/// (when it also has features and there is a model); failed predictions are counted as
/// `prediction_failed`.
pub(crate) fn predict_cells(
    cells: &mut CellMap<CellInfo>,
    model: Option<&Arc<SlipModel>>,
    heading_rad: f64,
    drops: &mut Drops,
) {
    let mut failed = 0u64;
    let keys: Vec<CellIdx> = cells.iter().map(|(k, _)| *k).collect();
    for c in keys {
        let Some(info) = cells.get_mut(c) else {
            continue;
        };
        info.slope_deg = info.plane.map(|p| p.slopes_deg(heading_rad).0);
        info.prediction = match (model, info.slope_deg, info.features()) {
            (Some(m), Some(s), Some(f)) => match m.predict(f, s) {
                Ok(p) => Some(p),
                Err(_) => {
                    failed += 1;
                    None
                }
            },
            _ => None,
        };
    }
    if failed > 0 {
        drops.add_named("prediction_failed", failed);
    }
}
