//! The curve-coefficient covariance of every class (issue 15): how tightly the samples a class
//! explains pin its slip curve down, so the predictive interval widens at slopes the class was
//! rarely driven on. For class `j` with residual variance `sigma_j^2`, the Gram
//! `S_j = sum_{i in j} G(y_i) G(y_i)^T` of the samples whose joint posterior (or, supervised,
//! label) picks `j`, and the mean per-sample Gram `S` of all samples:
//! `C_j = sigma_j^2 (S_j + tau S)^-1`, with `tau = max(final_curve_pool_samples, n_coefs)`
//! samples' worth of the pooled slopes as the prior that also keeps a class of few samples
//! finite (the same partial pooling the curves are fit with).

use crate::basis::MAX_COEFS;
use crate::dataset::SlipDataset;
use crate::error::Result;
use crate::linalg::{cholesky_in_place, cholesky_solve};
use crate::model::SlipModel;
use crate::params::{Scenario, SlipEmParams};

use super::mstep::hard_class;

/// Every class's `C_j` (row-major n_coefs x n_coefs, %^2); `None` for a class whose system is
/// singular.
pub(super) fn curve_covs(
    p: &SlipEmParams,
    ds: &SlipDataset,
    model: &SlipModel,
) -> Result<Vec<Option<Vec<f64>>>> {
    let k = model.n_classes();
    let basis = model.basis();
    let q = basis.n_coefs();
    let slope = ds.slope_deg();
    let given = ds.labels().filter(|_| p.scenario == Scenario::Supervised);
    let mut grams = vec![[0.0; MAX_COEFS * MAX_COEFS]; k];
    let mut all = [0.0; MAX_COEFS * MAX_COEFS];
    let mut post = vec![0.0; k];
    let mut g = [0.0; MAX_COEFS];
    for i in 0..ds.len() {
        let j = hard_class(model, ds, i, given, &mut post)?;
        basis.row(slope[i], &mut g[..q]);
        for r in 0..q {
            for c in 0..q {
                let v = g[r] * g[c];
                all[r * q + c] += v;
                if let Some(gj) = grams.get_mut(j) {
                    gj[r * q + c] += v;
                }
            }
        }
    }
    let tau = p.final_curve_pool_samples.max(q as f64) / ds.len().max(1) as f64;
    let covs = grams
        .iter()
        .zip(model.classes())
        .map(|(gj, class)| {
            let mut a: Vec<f64> = (0..q * q).map(|i| gj[i] + tau * all[i]).collect();
            // A tiny ridge keeps a basis whose columns coincide on the driven slopes invertible.
            for r in 0..q {
                a[r * q + r] += 1e-9 * (1.0 + a[r * q + r]);
            }
            if !cholesky_in_place(&mut a, q) {
                return None;
            }
            let mut cov = vec![0.0; q * q];
            for c in 0..q {
                let mut e = [0.0; MAX_COEFS];
                e[c] = 1.0;
                cholesky_solve(&a, q, &mut e[..q]);
                for r in 0..q {
                    cov[r * q + c] = class.slip_var_pct2 * e[r];
                }
            }
            Some(cov)
        })
        .collect();
    Ok(covs)
}
