//! Prediction (DESIGN.md section 3): every observed cell's slip at its slope along the robot's
//! current heading, from its appearance (the training patch's, else the best look-ahead view's),
//! with the model in use.

use std::sync::Arc;

use nalgebra::Point2;
use slipmap_geometry::grid::{CellIdx, CellMap};
use slipmap_learn::SlipModel;

use crate::calibration::{band_of, Scales, BAND_M, N_BANDS};
use crate::state::{CellInfo, Drops};
use crate::view_noise::{BlurredModels, ViewNoise};

/// Sets every cell's `slope_deg` (along `heading_rad`, when it has a plane) and `prediction`
/// (when it also has features and there is a model); a cell known only from a look-ahead view is
/// classified with the model convolved with its range band's view noise (crate::view_noise).
/// Each prediction also gets the calibrated interval of its range band from `robot_xy` and,
/// with `cost_from_quantile`, the slip the costmap publishes at the calibrated `cost_quantile`
/// (else the mean); the first prediction in each band from its middle on is kept for the
/// calibration (crate::calibration).
/// Failed predictions are counted as `prediction_failed`.
pub(crate) fn predict_cells(
    cells: &mut CellMap<CellInfo>,
    model: Option<&Arc<SlipModel>>,
    (noise, blurred): (&ViewNoise, &mut BlurredModels),
    (scales, cost_from_quantile): (Scales, bool),
    (robot_xy, heading_rad): (Point2<f64>, f64),
    drops: &mut Drops,
) {
    if let Some(m) = model {
        blurred.refresh(m, noise);
    }
    let mut failed = 0u64;
    let grid = *cells.grid();
    let keys: Vec<CellIdx> = cells.iter().map(|(k, _)| *k).collect();
    for c in keys {
        let Some(info) = cells.get_mut(c) else {
            continue;
        };
        info.slope_deg = info.plane.map(|p| p.slopes_deg(heading_rad).0);
        info.prediction = match (model, info.slope_deg, info.appearance()) {
            (Some(m), Some(s), Some((f, view_range_m))) => {
                let m = view_range_m
                    .and_then(|r| blurred.for_range(r))
                    .unwrap_or(m.as_ref());
                let p = m.predict(f, s).ok();
                failed += u64::from(p.is_none());
                p
            }
            _ => None,
        };
        let range_m = (grid.centre(c) - robot_xy).norm();
        let band = band_of(range_m);
        let Some(p) = info.prediction else {
            info.interval_pct = None;
            info.cost_slip_pct = None;
            continue;
        };
        let d = &p.distribution;
        info.interval_pct = Some(scales.interval_pct(d, band));
        info.cost_slip_pct = Some(if cost_from_quantile {
            // an upper quantile for a cautious planner: never below the expected slip, even
            // where the calibration narrows an upper tail the model drew too wide
            scales.cost_pct(d, band).max(p.slip_mean_pct)
        } else {
            p.slip_mean_pct
        });
        // the band's test: its prediction from mid-band on the way in (the costmap shows a cell
        // all the way through a band, refined as it comes closer)
        let mid_band = range_m < (band as f64 + 0.5) * BAND_M || band == N_BANDS - 1;
        if mid_band && !info.band_tests.iter().any(|q| usize::from(q.band) == band) {
            info.band_tests.push(scales.nominal_quantiles(d, band));
        }
    }
    if failed > 0 {
        drops.add_named("prediction_failed", failed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use slipmap_geometry::grid::CellGrid;
    use slipmap_geometry::patch::{PatchObservation, PixelBox};
    use slipmap_geometry::slope::PlaneFit;
    use slipmap_learn::{Basis, TerrainClass, TrainingSummary};

    use crate::lookahead::CellView;
    use crate::state::PatchInfo;
    use crate::view_noise::{ViewNoise, MIN_PAIRS};

    /// A narrow terrain (slip 5 %) beside a wide one (slip 40 %), 1-D features.
    fn model() -> Arc<SlipModel> {
        let class = |mean: f64, var: f64, slip: f64| TerrainClass {
            prior: 0.5,
            mean: vec![mean],
            cov: vec![var],
            theta: vec![0.0, 0.0, 0.0, 0.0, 0.0, slip],
            slip_var_pct2: 1.0,
            slope_range_deg: None,
            curve_cov_pct2: None,
        };
        let classes = vec![class(0.0, 0.04, 5.0), class(3.0, 4.0, 40.0)];
        let m = SlipModel::build(
            1,
            Basis::paper(),
            classes,
            None,
            None,
            TrainingSummary::default(),
        );
        Arc::new(m.unwrap())
    }

    fn flat() -> PlaneFit {
        PlaneFit {
            normal: Vector3::z(),
            centroid: Point3::origin(),
            n_points: 50,
            n_inliers: 50,
            rms_residual_m: 0.01,
        }
    }

    fn view(x: f64, range_m: f64) -> CellView {
        CellView {
            features: vec![x],
            range_m,
            ahead_m: range_m,
            observed_stamp_ns: 0,
        }
    }

    #[test]
    fn far_views_are_classified_through_their_bands_noise_and_patches_are_not() {
        let grid = CellGrid::new(0.4).unwrap();
        let mut cells = CellMap::new(grid, 20.0).unwrap();
        let (far, near) = (CellIdx::new(12, 0), CellIdx::new(3, 0));
        for c in [far, near] {
            let info = cells.get_or_insert_with(c, || CellInfo::new(1.5)).unwrap();
            info.plane = Some(flat());
        }
        // 3.5 sd from the narrow terrain: the wide one's for the model as trained
        cells.get_mut(far).unwrap().view = Some(view(0.7, 5.2));
        let near_info = cells.get_mut(near).unwrap();
        near_info.view = Some(view(0.7, 5.2));
        let obs = PatchObservation {
            cell: near,
            pixel_box: PixelBox {
                u_min: 0,
                v_min: 0,
                u_max: 8,
                v_max: 8,
            },
            ahead_m: 1.4,
        };
        let patch = PatchInfo {
            features: Some(vec![0.7]),
            crop: None,
            observed_stamp_ns: 0,
            ahead_m: 1.4,
            banked: false,
        };
        near_info.patch.offer(obs, patch);
        let m = model();
        let mut drops = Drops::default();
        let slip =
            |cells: &CellMap<CellInfo>, c| cells.get(c).unwrap().prediction.unwrap().slip_mean_pct;

        let predict =
            |cells: &mut CellMap<CellInfo>, noise: &ViewNoise, blurred: &mut _, drops: &mut _| {
                let levels = (
                    crate::calibration::Calibration::new(0.9, 0.0).scales(),
                    false,
                );
                predict_cells(
                    cells,
                    Some(&m),
                    (noise, blurred),
                    levels,
                    (Point2::origin(), 0.0),
                    drops,
                )
            };
        // no pairs yet: the model as trained
        let mut noise = ViewNoise::default();
        let mut blurred = BlurredModels::default();
        predict(&mut cells, &noise, &mut blurred, &mut drops);
        assert!(slip(&cells, far) > 35.0, "{}", slip(&cells, far));
        // band 5 learns a noise of sd 0.5 (differences +-0.5)
        for i in 0..MIN_PAIRS {
            let d = if i % 2 == 0 { 0.5 } else { -0.5 };
            noise.record(5.5, &[1.0 + d], &[1.0]);
        }
        predict(&mut cells, &noise, &mut blurred, &mut drops);
        // the narrow terrain's now (posterior 0.75: mean 5 x 0.75 + 40 x 0.25 = 13.6 %)
        assert!(slip(&cells, far) < 16.0, "{}", slip(&cells, far));
        assert_eq!(cells.get(far).unwrap().prediction.unwrap().class, 0);
        // the cell with a training patch is read as trained, whatever its view
        assert!(slip(&cells, near) > 35.0, "{}", slip(&cells, near));
        // a view in a band without pairs keeps the model as trained
        cells.get_mut(far).unwrap().view = Some(view(0.7, 3.2));
        predict(&mut cells, &noise, &mut blurred, &mut drops);
        assert!(slip(&cells, far) > 35.0, "{}", slip(&cells, far));
        assert!(drops.counts().is_empty());
    }

    #[test]
    fn a_cost_quantile_publishes_costs_at_or_above_the_mean_cell_by_cell() {
        use crate::calibration::Calibration;
        use crate::output::{maps, OutputMsg};
        use crate::params::Params;
        use crate::raster::WindowGeometry;
        let grid = CellGrid::new(0.4).unwrap();
        let mut cells = CellMap::new(grid, 20.0).unwrap();
        let centre = CellIdx::new(0, 0);
        cells.recentre_on(centre);
        // cells from clearly the narrow terrain through ambiguous to clearly the wide one
        for i in 0..12 {
            let c = CellIdx::new(i - 6, 1);
            let info = cells.get_or_insert_with(c, || CellInfo::new(1.5)).unwrap();
            info.plane = Some(flat());
            info.view = Some(view(-0.5 + 0.4 * f64::from(i), 1.5));
        }
        let m = model();
        let noise = ViewNoise::default();
        let mut blurred = BlurredModels::default();
        let mut drops = Drops::default();
        let win = WindowGeometry {
            centre,
            half_cells: 8,
            cell_m: 0.4,
        };
        let costmap = |cells: &CellMap<CellInfo>, params: &Params| -> Vec<i8> {
            maps(params, &win, cells, true, 0)
                .into_iter()
                .find_map(|o| match o.message {
                    OutputMsg::Costmap(g) => Some(g.data),
                    _ => None,
                })
                .unwrap()
        };
        let mut params = Params::default();
        let mean = Calibration::new(0.9, 0.0).scales();
        predict_cells(
            &mut cells,
            Some(&m),
            (&noise, &mut blurred),
            (mean, false),
            (Point2::origin(), 0.0),
            &mut drops,
        );
        let at_mean = costmap(&cells, &params);
        let cautious = Calibration::new(0.9, 0.9).scales();
        predict_cells(
            &mut cells,
            Some(&m),
            (&noise, &mut blurred),
            (cautious, true),
            (Point2::origin(), 0.0),
            &mut drops,
        );
        params.cost_quantile = 0.9;
        let at_q90 = costmap(&cells, &params);
        let known: Vec<(i8, i8)> = at_mean
            .iter()
            .zip(&at_q90)
            .filter(|(a, _)| **a >= 0)
            .map(|(a, b)| (*a, *b))
            .collect();
        assert_eq!(known.len(), 12, "{known:?}");
        assert!(known.iter().all(|(a, b)| b >= a), "{known:?}");
        // the ambiguous cells' 90 % quantile is the wide terrain's, far above their mean
        assert!(known.iter().any(|(a, b)| b - a > 10), "{known:?}");
        for (_, info) in cells.iter() {
            let p = info.prediction.unwrap();
            let [lo, hi] = info.interval_pct.unwrap();
            assert!(lo < p.slip_mean_pct && p.slip_mean_pct < hi);
            assert!(info.cost_slip_pct.unwrap() >= p.slip_mean_pct - 1e-9);
        }
        // a calibration that narrows the upper tail a lot still publishes the mean at least
        let mut narrowed = cautious;
        narrowed.cost = [-50.0; crate::calibration::N_BANDS];
        predict_cells(
            &mut cells,
            Some(&m),
            (&noise, &mut blurred),
            (narrowed, true),
            (Point2::origin(), 0.0),
            &mut drops,
        );
        let at_narrowed = costmap(&cells, &params);
        assert_eq!(at_narrowed, at_mean);
    }
}
