//! One row per known costmap cell for `slipmap score --cells` (analyses the report does not make).

/// One known cell of one costmap, as `slipmap score --cells` writes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellRow {
    /// Costmap stamp (ns).
    pub stamp_ns: i64,
    /// Cell centre x in the true odom frame (registered through the robot, m).
    pub x_m: f64,
    /// Cell centre y in the true odom frame (m).
    pub y_m: f64,
    /// The cell is ahead (1-6 m, +-45 deg of the true heading).
    pub ahead: bool,
    /// Horizontal range from the true base_link (m).
    pub range_m: f64,
    /// Bearing off the true heading (deg).
    pub bearing_deg: f64,
    /// Truth-grid terrain class id.
    pub class_id: u8,
    /// The grid map's learnt class, if any.
    pub learnt_class: Option<u8>,
    /// True slope along the true heading (deg).
    pub true_slope_deg: f64,
    /// slipmap's slope along the heading (deg), if any.
    pub slope_deg: Option<f64>,
    /// slipmap's slip (%).
    pub predicted_pct: f64,
    /// True slip (%).
    pub truth_pct: f64,
    /// Terrain-blind slip (%).
    pub blind_pct: f64,
    /// Human-supervised slip (%), if any.
    pub supervised_pct: Option<f64>,
}

impl CellRow {
    /// The CSV header of [`CellRow::csv`].
    pub const CSV_HEADER: &'static str =
        "stamp_ns,x_m,y_m,ahead,range_m,bearing_deg,class_id,learnt_class,\
        true_slope_deg,slope_deg,predicted_pct,truth_pct,terrain_blind_pct,supervised_pct";

    /// One CSV line (empty fields for missing values).
    pub fn csv(&self) -> String {
        let o = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_default();
        format!(
            "{},{:.3},{:.3},{},{:.3},{:.2},{},{},{:.3},{},{:.3},{:.3},{:.3},{}",
            self.stamp_ns,
            self.x_m,
            self.y_m,
            u8::from(self.ahead),
            self.range_m,
            self.bearing_deg,
            self.class_id,
            self.learnt_class.map(|c| c.to_string()).unwrap_or_default(),
            self.true_slope_deg,
            o(self.slope_deg),
            self.predicted_pct,
            self.truth_pct,
            self.blind_pct,
            o(self.supervised_pct)
        )
    }
}
