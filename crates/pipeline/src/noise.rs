//! The stereo noise expected in a cell's points, which bounds how planar a cell can look.
//!
//! A disparity error of `s` px (full resolution) moves a point at depth Z by Z² s / (f B) along
//! its ray; the ray meets the ground at an angle of about h / r (camera height over horizontal
//! range), so the point moves off the ground plane by about `r h s / (f B)`: linear in range.
//! A plane fit whose inlier RMS is of that size is a flat cell seen through noise, not a rough
//! one; its slope is still well determined because a neighbourhood holds hundreds of points.

/// Standard deviation (px, at the scale the disparity was matched) of a sub-pixel disparity on
/// textured ground (semi-global matching's usual quarter pixel).
pub(crate) const DISPARITY_SIGMA_PX: f64 = 0.25;
/// A plane is accepted up to this many times the expected noise (inliers of pure noise have an
/// RMS of about one sigma; a step or a rock in the cell raises it well beyond two).
pub(crate) const NOISE_RMS_FACTOR: f64 = 2.0;
/// Lowest camera height (m) used in the noise model (a camera frame below base_link).
const MIN_CAMERA_HEIGHT_M: f64 = 0.2;

/// Expected off-plane noise of stereo points per metre of horizontal range.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct PointNoise {
    /// Off-plane standard deviation (m) per metre of range (m/m); 0 = unknown.
    pub perp_m_per_m: f64,
}

impl PointNoise {
    /// The noise of a rig with focal `fx_px` (full-resolution px) and baseline `baseline_m`,
    /// matched on images shrunk `factor` times, with the camera `camera_height_m` up.
    pub fn new(fx_px: f64, baseline_m: f64, factor: usize, camera_height_m: f64) -> Self {
        let fb = fx_px * baseline_m;
        if !(fb.is_finite() && fb > 0.0) {
            return Self::default();
        }
        let h = camera_height_m.abs().max(MIN_CAMERA_HEIGHT_M);
        Self {
            perp_m_per_m: h * DISPARITY_SIGMA_PX * factor.max(1) as f64 / fb,
        }
    }

    /// The largest inlier RMS (m) a plane fit at `range_m` may have: `floor_m` or
    /// [`NOISE_RMS_FACTOR`] times the expected noise there, whichever is larger.
    pub fn rms_limit_m(&self, floor_m: f64, range_m: f64) -> f64 {
        floor_m.max(NOISE_RMS_FACTOR * self.perp_m_per_m * range_m.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limit_grows_with_range_and_coarser_matching() {
        // 240 px focal, 0.19 m baseline, matched at half resolution, 1.3 m up: 6.4 mm per m
        let n = PointNoise::new(240.0, 0.19, 2, 1.3);
        assert!((n.perp_m_per_m - 1.3 * 0.25 * 2.0 / 45.6).abs() < 1e-12);
        assert_eq!(n.rms_limit_m(0.05, 1.0), 0.05);
        let far = n.rms_limit_m(0.05, 6.0);
        assert!(
            (far - 2.0 * 6.0 * n.perp_m_per_m).abs() < 1e-12 && far > 0.08,
            "{far}"
        );
        // a long-focal, wide rig keeps the floor everywhere within 6 m
        let fine = PointNoise::new(600.0, 0.2, 1, 0.6);
        assert_eq!(fine.rms_limit_m(0.05, 6.0), 0.05);
        // an unknown rig keeps the floor
        assert_eq!(
            PointNoise::new(0.0, 0.2, 1, 1.0).rms_limit_m(0.05, 6.0),
            0.05
        );
    }
}
