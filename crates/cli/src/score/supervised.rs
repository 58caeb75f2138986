//! The paper's human-supervised baseline on the costmap: one slip curve per TRUE terrain, fit by
//! the same regression slipmap uses (basis, slope scaling, ridge, outlier component, trend) on the
//! samples the run itself collected, each labelled with the truth grid's terrain at its cell.
//! Read at the costmap's own slope of a cell and the cell's true terrain, it is what slipmap
//! would predict if it classified every cell correctly: the gap between it and the costmap is the
//! classification's share of the error, the gap between it and the truth is the curves'.

use std::collections::BTreeMap;

use slipmap_learn::{ClassCount, Scenario, SlipDataset, SlipEmParams, SlipModel};

/// Fewest samples a terrain needs for its supervised curve (below it the terrain has none).
pub const MIN_SAMPLES_PER_TERRAIN: usize = 3;

/// One labelled sample: the truth terrain of its cell, its slope (deg) and measured slip (%).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledSample {
    /// Truth-grid terrain class id of the sample's cell.
    pub class_id: u8,
    /// The sample's longitudinal slope (deg, uphill positive).
    pub slope_deg: f64,
    /// The sample's measured slip (%).
    pub slip_pct: f64,
}

/// Per-terrain slip curves fit with the true labels.
#[derive(Debug, Clone)]
pub struct SupervisedCurves {
    model: SlipModel,
    index_of: BTreeMap<u8, usize>,
}

impl SupervisedCurves {
    /// Fits one curve per terrain with at least [`MIN_SAMPLES_PER_TERRAIN`] samples; `params` are
    /// slipmap's EM parameters (the scenario and class count are set here). `None` when no
    /// terrain has enough samples or the fit fails (logged).
    pub fn fit(samples: &[LabelledSample], params: &SlipEmParams) -> Option<Self> {
        let mut samples_per_terrain = BTreeMap::new();
        for s in samples
            .iter()
            .filter(|s| s.slope_deg.is_finite() && s.slip_pct.is_finite())
        {
            *samples_per_terrain.entry(s.class_id).or_insert(0usize) += 1;
        }
        let index_of: BTreeMap<u8, usize> = samples_per_terrain
            .iter()
            .filter(|(_, n)| **n >= MIN_SAMPLES_PER_TERRAIN)
            .enumerate()
            .map(|(i, (c, _))| (*c, i))
            .collect();
        if index_of.is_empty() {
            tracing::info!(
                "supervised baseline: no terrain has {MIN_SAMPLES_PER_TERRAIN} samples, none fit"
            );
            return None;
        }
        let (mut slope, mut slip, mut labels) = (Vec::new(), Vec::new(), Vec::new());
        for s in samples {
            if let Some(&k) = index_of.get(&s.class_id) {
                if s.slope_deg.is_finite() && s.slip_pct.is_finite() {
                    slope.push(s.slope_deg);
                    slip.push(s.slip_pct);
                    labels.push(k);
                }
            }
        }
        // The appearance is not used: one constant feature (the labels give the classes).
        let n = slope.len();
        let ds = match SlipDataset::new(1, vec![0.0; n], slope, slip)
            .and_then(|d| d.with_labels(labels))
        {
            Ok(d) => d,
            Err(e) => {
                tracing::warn!("supervised baseline: {e}");
                return None;
            }
        };
        let mut p = params.clone();
        p.scenario = Scenario::Supervised;
        p.classes = ClassCount::Fixed(index_of.len());
        p.sub_components = 1;
        match p.fit(&ds) {
            Ok(model) => {
                tracing::debug!(
                    "supervised baseline: samples per true terrain {samples_per_terrain:?}"
                );
                Some(Self { model, index_of })
            }
            Err(e) => {
                tracing::warn!("supervised baseline: fitting the terrain curves failed: {e}");
                None
            }
        }
    }

    /// Supervised slip (%) of a terrain at a slope (deg); `None` for a terrain without a curve.
    pub fn slip_pct(&self, class_id: u8, slope_deg: f64) -> Option<f64> {
        let k = *self.index_of.get(&class_id)?;
        Some(self.model.slip_curve_pct(k, slope_deg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slipmap_learn::SlipEm;

    fn params() -> SlipEmParams {
        let mut p = SlipEm::params(3);
        p.n_restarts = 1;
        p
    }

    #[test]
    fn learns_each_terrains_curve_from_its_labels() {
        // Terrain 2: slip = 2 * slope; terrain 5: slip = 10 + 0.5 * slope; terrain 9: 2 samples.
        let mut s = Vec::new();
        for i in 0..40 {
            let slope = -10.0 + 0.5 * i as f64;
            let wobble = if i % 2 == 0 { 0.3 } else { -0.3 };
            s.push(LabelledSample {
                class_id: 2,
                slope_deg: slope,
                slip_pct: 2.0 * slope + wobble,
            });
            s.push(LabelledSample {
                class_id: 5,
                slope_deg: slope,
                slip_pct: 10.0 + 0.5 * slope - wobble,
            });
        }
        for slope in [0.0, 1.0] {
            s.push(LabelledSample {
                class_id: 9,
                slope_deg: slope,
                slip_pct: 50.0,
            });
        }
        let c = SupervisedCurves::fit(&s, &params()).expect("fit");
        for slope in [-8.0, 0.0, 6.0] {
            let a = c.slip_pct(2, slope).expect("terrain 2");
            let b = c.slip_pct(5, slope).expect("terrain 5");
            assert!((a - 2.0 * slope).abs() < 1.0, "terrain 2 at {slope}: {a}");
            assert!(
                (b - (10.0 + 0.5 * slope)).abs() < 1.0,
                "terrain 5 at {slope}: {b}"
            );
        }
        assert_eq!(c.slip_pct(9, 0.0), None, "too few samples: no curve");
        assert_eq!(c.slip_pct(3, 0.0), None, "never driven: no curve");
    }

    #[test]
    fn no_terrain_with_enough_samples_is_no_baseline() {
        let s = [LabelledSample {
            class_id: 1,
            slope_deg: 0.0,
            slip_pct: 5.0,
        }];
        assert!(SupervisedCurves::fit(&s, &params()).is_none());
        assert!(SupervisedCurves::fit(&[], &params()).is_none());
    }
}
