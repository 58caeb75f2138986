//! Error accumulators: MAE, bias (mean of predicted - true) and RMSE over cells.

/// Running sums of errors (predicted - true, percentage points).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorStats {
    n: u64,
    sum: f64,
    sum_abs: f64,
    sum_sq: f64,
}

impl ErrorStats {
    /// Adds one cell's error.
    pub fn add(&mut self, err_pct: f64) {
        self.n += 1;
        self.sum += err_pct;
        self.sum_abs += err_pct.abs();
        self.sum_sq += err_pct * err_pct;
    }

    /// Adds the error of `predicted` against `truth`.
    pub fn add_pair(&mut self, predicted_pct: f64, truth_pct: f64) {
        self.add(predicted_pct - truth_pct);
    }

    /// Number of cells.
    pub fn n(&self) -> u64 {
        self.n
    }

    fn mean(&self, s: f64) -> Option<f64> {
        (self.n > 0).then(|| s / self.n as f64)
    }

    /// Mean absolute error; `None` without cells.
    pub fn mae(&self) -> Option<f64> {
        self.mean(self.sum_abs)
    }

    /// Mean signed error (predicted - true); `None` without cells.
    pub fn bias(&self) -> Option<f64> {
        self.mean(self.sum)
    }

    /// Root mean square error; `None` without cells.
    pub fn rmse(&self) -> Option<f64> {
        self.mean(self.sum_sq).map(f64::sqrt)
    }
}

/// 100 * part / whole; `None` when `whole` is 0.
pub fn percent(part: u64, whole: u64) -> Option<f64> {
    (whole > 0).then(|| 100.0 * part as f64 / whole as f64)
}

/// a / b; `None` when either is missing or b is 0.
pub fn ratio(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) if b != 0.0 => Some(a / b),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mae_bias_rmse_by_hand() {
        let mut s = ErrorStats::default();
        assert_eq!((s.mae(), s.bias(), s.rmse()), (None, None, None));
        for e in [3.0, -1.0, 0.0, 2.0] {
            s.add(e);
        }
        s.add_pair(10.0, 14.0); // -4
        assert_eq!(s.n(), 5);
        assert!((s.mae().unwrap() - 2.0).abs() < 1e-12);
        assert!((s.bias().unwrap() - 0.0).abs() < 1e-12);
        assert!((s.rmse().unwrap() - 6.0f64.sqrt()).abs() < 1e-12);
        assert_eq!(percent(1, 4), Some(25.0));
        assert_eq!(percent(1, 0), None);
        assert_eq!(ratio(Some(1.0), Some(4.0)), Some(0.25));
        assert_eq!(ratio(Some(1.0), Some(0.0)), None);
    }
}
