//! Pinhole camera and rectified stereo rig (CameraInfo-style intrinsics).
//!
//! Frames follow REP-103: the optical frame has z forward, x right, y down. A pixel (u, v) with
//! disparity d (px) reprojects to `z = fx * B / (d + doffs)`, `x = (u - cx) z / fx`,
//! `y = (v - cy) z / fy`, in metres, in the left optical frame.

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{check_param, GeometryError, Result};
use crate::stereo::DisparityMap;

/// Pinhole intrinsics of one (rectified) camera, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Focal length along u (px).
    pub fx_px: f64,
    /// Focal length along v (px).
    pub fy_px: f64,
    /// Principal point u (px).
    pub cx_px: f64,
    /// Principal point v (px).
    pub cy_px: f64,
    /// Image width (px).
    pub width_px: u32,
    /// Image height (px).
    pub height_px: u32,
}

impl PinholeCamera {
    /// Builds a camera, checking that focal lengths are positive and all values finite.
    pub fn new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        width_px: u32,
        height_px: u32,
    ) -> Result<Self> {
        check_param(
            fx_px.is_finite() && fx_px > 0.0,
            "fx_px",
            fx_px,
            "finite and > 0",
        )?;
        check_param(
            fy_px.is_finite() && fy_px > 0.0,
            "fy_px",
            fy_px,
            "finite and > 0",
        )?;
        check_param(cx_px.is_finite(), "cx_px", cx_px, "finite")?;
        check_param(cy_px.is_finite(), "cy_px", cy_px, "finite")?;
        check_param(width_px > 0, "width_px", f64::from(width_px), "> 0")?;
        check_param(height_px > 0, "height_px", f64::from(height_px), "> 0")?;
        Ok(Self {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            width_px,
            height_px,
        })
    }

    /// Builds a camera from a sensor_msgs/CameraInfo row-major K matrix (3x3).
    pub fn from_k(k: &[f64; 9], width_px: u32, height_px: u32) -> Result<Self> {
        Self::new(k[0], k[4], k[2], k[5], width_px, height_px)
    }

    /// Projects a point in the optical frame (m) to a pixel; `None` when not in front (z <= 1 mm).
    pub fn project(&self, point_in_optical: &Point3<f64>) -> Option<Point2<f64>> {
        if point_in_optical.z.is_nan() || point_in_optical.z <= 1e-3 {
            return None;
        }
        let u = self.fx_px * point_in_optical.x / point_in_optical.z + self.cx_px;
        let v = self.fy_px * point_in_optical.y / point_in_optical.z + self.cy_px;
        (u.is_finite() && v.is_finite()).then(|| Point2::new(u, v))
    }

    /// Viewing ray direction (not normalised, z = 1) through a pixel, in the optical frame.
    pub fn ray_in_optical(&self, pixel: &Point2<f64>) -> Vector3<f64> {
        Vector3::new(
            (pixel.x - self.cx_px) / self.fx_px,
            (pixel.y - self.cy_px) / self.fy_px,
            1.0,
        )
    }

    /// True when a pixel lies inside the image bounds.
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= 0.0
            && pixel.y >= 0.0
            && pixel.x < f64::from(self.width_px)
            && pixel.y < f64::from(self.height_px)
    }
}

/// A rectified stereo rig: left camera intrinsics, baseline and disparity offset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StereoRig {
    /// Left (reference) camera.
    pub left: PinholeCamera,
    /// Baseline between the optical centres (m).
    pub baseline_m: f64,
    /// Disparity offset (px): difference of principal points `cx_right - cx_left` (Middlebury `doffs`); 0 for ROS rigs.
    pub doffs_px: f64,
}

impl StereoRig {
    /// Builds a rig, checking the baseline is positive and doffs finite.
    pub fn new(left: PinholeCamera, baseline_m: f64, doffs_px: f64) -> Result<Self> {
        check_param(
            baseline_m.is_finite() && baseline_m > 0.0,
            "baseline_m",
            baseline_m,
            "finite and > 0",
        )?;
        check_param(doffs_px.is_finite(), "doffs_px", doffs_px, "finite")?;
        Ok(Self {
            left,
            baseline_m,
            doffs_px,
        })
    }

    /// Builds a rig from CameraInfo K of the left camera and P of the right camera (P\[3\] = -fx * B).
    pub fn from_camera_info(
        k_left: &[f64; 9],
        p_right: &[f64; 12],
        width_px: u32,
        height_px: u32,
    ) -> Result<Self> {
        let left = PinholeCamera::from_k(k_left, width_px, height_px)?;
        check_param(
            p_right[0].is_finite() && p_right[0] > 0.0,
            "p_right[0]",
            p_right[0],
            "finite and > 0",
        )?;
        let baseline_m = -p_right[3] / p_right[0];
        // Rectified ROS rigs share the principal point, except for P's own cx, which gives doffs.
        let doffs_px = p_right[2] - k_left[2];
        Self::new(left, baseline_m, doffs_px)
    }

    /// Depth (m) along the optical axis of a disparity (px); `None` when non-finite or not in front.
    pub fn depth_m(&self, disparity_px: f64) -> Option<f64> {
        let d = disparity_px + self.doffs_px;
        (disparity_px.is_finite() && d > 1e-6).then(|| self.left.fx_px * self.baseline_m / d)
    }

    /// Disparity (px) of a point at a given depth (m); `None` when depth is not positive.
    pub fn disparity_px(&self, depth_m: f64) -> Option<f64> {
        (depth_m.is_finite() && depth_m > 0.0)
            .then(|| self.left.fx_px * self.baseline_m / depth_m - self.doffs_px)
    }

    /// Reprojects pixel (u, v) with disparity (px) to a point in the left optical frame (m).
    pub fn reproject(&self, u_px: f64, v_px: f64, disparity_px: f64) -> Option<Point3<f64>> {
        let z = self.depth_m(disparity_px)?;
        let x = (u_px - self.left.cx_px) * z / self.left.fx_px;
        let y = (v_px - self.left.cy_px) * z / self.left.fy_px;
        Some(Point3::new(x, y, z))
    }

    /// Reprojects every `stride`-th valid pixel of a disparity map with depth <= `max_depth_m`
    /// to points in the left optical frame (m), in row-major order.
    pub fn reproject_map(
        &self,
        disparity: &DisparityMap,
        stride: usize,
        max_depth_m: f64,
    ) -> Vec<Point3<f64>> {
        let mut out = self.reproject_downsampled_map(disparity, 1, stride, f64::NEG_INFINITY);
        out.retain(|p| p.z <= max_depth_m);
        out
    }

    /// Reprojects a disparity map matched on images shrunk `scale` times (1 = full resolution),
    /// with this rig's full-resolution intrinsics: every `stride`-th pixel of the map in both
    /// directions whose disparity, scaled back to full-resolution pixels (`scale` times the
    /// map's), is above `min_disparity_px`, taken at the centre of its `scale` x `scale` block
    /// of full-resolution pixels. Points in the left optical frame (m), in row-major order.
    pub fn reproject_downsampled_map(
        &self,
        disparity: &DisparityMap,
        scale: usize,
        stride: usize,
        min_disparity_px: f64,
    ) -> Vec<Point3<f64>> {
        let (scale, stride) = (scale.max(1), stride.max(1));
        let half_px = (scale as f64 - 1.0) / 2.0;
        let (w, h) = (disparity.width(), disparity.height());
        let mut out = Vec::with_capacity((w / stride + 1) * (h / stride + 1));
        for v in (0..h).step_by(stride) {
            for u in (0..w).step_by(stride) {
                let Some(d) = disparity.get(u, v) else {
                    continue;
                };
                let d_px = f64::from(d) * scale as f64;
                if d_px <= min_disparity_px {
                    continue;
                }
                let (u_px, v_px) = ((u * scale) as f64 + half_px, (v * scale) as f64 + half_px);
                if let Some(p) = self.reproject(u_px, v_px, d_px) {
                    out.push(p);
                }
            }
        }
        out
    }

    /// Disparity (px) that the plane z = 0 of a frame P has at pixel (u, v), where
    /// `plane_from_optical` places the left optical frame in P (e.g. base_link, whose z = 0 is the
    /// ground under the robot). `None` when the camera is not above the plane. A value <= 0
    /// means the pixel's ray does not meet the plane in front of the camera (above its horizon).
    ///
    /// On a plane `1 / depth` is affine in the pixel, so this disparity is too.
    pub fn plane_disparity_px(
        &self,
        plane_from_optical: &Isometry3<f64>,
        u_px: f64,
        v_px: f64,
    ) -> Option<f64> {
        // A point z r (r the pixel's ray, z its depth) lies on the plane when
        // z (n . r) + h = 0, with n the plane's normal in the optical frame and h the camera's
        // height above the plane: disparity = fx B / z = -fx B (n . r) / h.
        let h = plane_from_optical.translation.vector.z;
        if !(h.is_finite() && h > 1e-6) {
            return None;
        }
        let n = plane_from_optical.rotation.inverse() * Vector3::z();
        let r = self.left.ray_in_optical(&Point2::new(u_px, v_px));
        let d = -self.left.fx_px * self.baseline_m * n.dot(&r) / h - self.doffs_px;
        d.is_finite().then_some(d)
    }

    /// Largest disparity (px) of the plane z = 0 of `plane_from_optical`'s frame over the image
    /// (see [`Self::plane_disparity_px`]; being affine in the pixel it peaks at a corner):
    /// the disparity of the nearest visible point of a flat ground. `None` when the camera is not
    /// above the plane or sees none of it.
    pub fn max_plane_disparity_px(&self, plane_from_optical: &Isometry3<f64>) -> Option<f64> {
        let (u1, v1) = (
            f64::from(self.left.width_px) - 1.0,
            f64::from(self.left.height_px) - 1.0,
        );
        let corners = [(0.0, 0.0), (u1, 0.0), (0.0, v1), (u1, v1)];
        let mut best: Option<f64> = None;
        for (u, v) in corners {
            let d = self.plane_disparity_px(plane_from_optical, u, v)?;
            best = Some(best.map_or(d, |b| b.max(d)));
        }
        best.filter(|d| *d > 0.0)
    }
}

/// Transforms points from frame b to frame a with `a_from_b`.
pub fn transform_points(
    a_from_b: &Isometry3<f64>,
    points_in_b: &[Point3<f64>],
) -> Vec<Point3<f64>> {
    points_in_b
        .iter()
        .map(|p| a_from_b.transform_point(p))
        .collect()
}

/// Middlebury-style calibration of a rectified pair (parsed from `calib.txt`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StereoCalib {
    /// The stereo rig (left camera, baseline in m, doffs in px).
    pub rig: StereoRig,
    /// Number of disparities the dataset says is needed (`ndisp`), if given.
    pub ndisp: Option<usize>,
}

impl StereoCalib {
    /// Parses key=value calibration text: Middlebury 2014 (`cam0=[f 0 cx; 0 f cy; 0 0 1]`, `cam1`,
    /// `doffs`, `baseline` in mm, `width`, `height`, `ndisp`) or the simplified keys
    /// `focal_length_px`, `cx_px`, `cy_px`, `doffs_px`, `baseline_mm`. Lines starting with `#` are
    /// comments. `width_px`/`height_px` give the image size when the text has none.
    pub fn parse(text: &str, width_px: u32, height_px: u32) -> Result<Self> {
        let mut fx = None;
        let mut fy = None;
        let mut cx = None;
        let mut cy = None;
        let mut cx1 = None;
        let mut doffs = None;
        let mut baseline_mm = None;
        let mut ndisp = None;
        let num = |key: &str, v: &str| -> Result<f64> {
            v.trim()
                .parse::<f64>()
                .map_err(|_| GeometryError::Calib(format!("`{key}` value `{v}` is not a number")))
        };
        for (lineno, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((key, value)) = line.split_once('=') else {
                return Err(GeometryError::Calib(format!(
                    "line {} `{line}` has no `=`",
                    lineno + 1
                )));
            };
            let key = key.trim();
            let value = value.trim();
            match key {
                "cam0" | "cam1" => {
                    let m = parse_matrix3(value).ok_or_else(|| {
                        GeometryError::Calib(format!("`{key}` is not a 3x3 matrix: `{value}`"))
                    })?;
                    if key == "cam0" {
                        fx = Some(m[0]);
                        fy = Some(m[4]);
                        cx = Some(m[2]);
                        cy = Some(m[5]);
                    } else {
                        cx1 = Some(m[2]);
                    }
                }
                "focal_length_px" => {
                    let f = num(key, value)?;
                    fx = Some(f);
                    fy = Some(f);
                }
                "cx_px" => cx = Some(num(key, value)?),
                "cy_px" => cy = Some(num(key, value)?),
                "doffs" | "doffs_px" => doffs = Some(num(key, value)?),
                "baseline" | "baseline_mm" => baseline_mm = Some(num(key, value)?),
                "ndisp" => ndisp = Some(num(key, value)? as usize),
                _ => {}
            }
        }
        let missing = |k: &str| GeometryError::Calib(format!("missing `{k}`"));
        let fx = fx.ok_or_else(|| missing("cam0 or focal_length_px"))?;
        let fy = fy.unwrap_or(fx);
        let cx = cx.ok_or_else(|| missing("cam0 or cx_px"))?;
        let cy = cy.ok_or_else(|| missing("cam0 or cy_px"))?;
        let doffs = match (doffs, cx1) {
            (Some(d), _) => d,
            (None, Some(c1)) => c1 - cx,
            (None, None) => 0.0,
        };
        let baseline_mm = baseline_mm.ok_or_else(|| missing("baseline or baseline_mm"))?;
        let left = PinholeCamera::new(fx, fy, cx, cy, width_px, height_px)?;
        let rig = StereoRig::new(left, baseline_mm / 1000.0, doffs)?;
        Ok(Self { rig, ndisp })
    }
}

fn parse_matrix3(value: &str) -> Option<[f64; 9]> {
    let inner = value.trim().strip_prefix('[')?.strip_suffix(']')?;
    let nums: Vec<f64> = inner
        .split(|c: char| c == ';' || c.is_whitespace() || c == ',')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().ok())
        .collect::<Option<Vec<_>>>()?;
    nums.try_into().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> StereoRig {
        StereoRig::new(
            PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap(),
            0.12,
            0.0,
        )
        .unwrap()
    }

    #[test]
    fn reproject_then_project_round_trips() {
        let r = rig();
        let p = r.reproject(400.0, 300.0, 20.0).unwrap();
        assert!((p.z - 3.0).abs() < 1e-12);
        let px = r.left.project(&p).unwrap();
        assert!((px.x - 400.0).abs() < 1e-9 && (px.y - 300.0).abs() < 1e-9);
        assert!((r.disparity_px(3.0).unwrap() - 20.0).abs() < 1e-12);
    }

    #[test]
    fn optical_to_base_to_odom_chain() {
        use crate::patch::base_from_optical_looking_forward;
        use nalgebra::{Translation3, UnitQuaternion, Vector3};
        // Camera 1 m up, level, looking along base x; robot at (2, 3) in odom, yawed 90 deg.
        let base_from_optical = base_from_optical_looking_forward(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let odom_from_base = Isometry3::from_parts(
            Translation3::new(2.0, 3.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        let r = rig();
        // Pixel right of centre and below it, 3 m ahead: x right 0.48 m, y down 0.36 m.
        let p_opt = r.reproject(400.0, 300.0, 20.0).unwrap();
        let odom_from_optical = odom_from_base * base_from_optical;
        let p_odom = transform_points(&odom_from_optical, &[p_opt])[0];
        // Ahead in base = +y in odom; right in base (-y_base) = +x in odom.
        assert!(
            (p_odom - Point3::new(2.0 + 0.48, 3.0 + 3.0, 1.0 - 0.36)).norm() < 1e-9,
            "{p_odom}"
        );
    }

    #[test]
    fn downsampled_map_reprojects_block_centres_at_full_resolution() {
        let r = rig();
        // A 320x240 map of a 640x480 image: disparities at half scale.
        let mut d = vec![f32::NAN; 320 * 240];
        d[150 * 320 + 200] = 10.0; // full resolution: disparity 20 px at pixel (400.5, 300.5)
        d[10 * 320 + 10] = 0.2; // 0.4 px at full resolution: below the threshold
        d[12 * 320 + 12] = -3.0; // invalid
        let map = DisparityMap::from_vec(320, 240, d).unwrap();
        let pts = r.reproject_downsampled_map(&map, 2, 1, 0.5);
        assert_eq!(pts.len(), 1);
        let want = r.reproject(400.5, 300.5, 20.0).unwrap();
        assert_eq!(pts[0], want);
        // Stride 4: row 150 is off the sampled grid, so the one valid pixel is skipped.
        assert!(r.reproject_downsampled_map(&map, 2, 4, 0.5).is_empty());
        // Scale 1 and no threshold: reproject_map's points.
        let full = r.reproject_downsampled_map(&map, 1, 1, f64::NEG_INFINITY);
        assert_eq!(full, r.reproject_map(&map, 1, f64::INFINITY));
        assert_eq!(full.len(), 2);
    }

    #[test]
    fn plane_disparity_matches_ray_casting_and_peaks_at_the_bottom_row() {
        // 640x480, fx 500, B 0.12 m, 0.8 m above the ground, pitched down 20 deg.
        let r = rig();
        let bfo = crate::patch::base_from_optical_looking_forward(
            Vector3::new(0.2, 0.0, 0.8),
            20f64.to_radians(),
        );
        let mut worst = 0.0f64;
        for v in (0..480).step_by(7) {
            for u in (0..640).step_by(13) {
                let (u, v) = (f64::from(u), f64::from(v));
                let d = r.plane_disparity_px(&bfo, u, v).unwrap();
                // Ray casting in base_link: where the ray meets z = 0, its depth, its disparity.
                let ray = bfo.rotation * r.left.ray_in_optical(&Point2::new(u, v));
                let o = bfo.translation.vector;
                if ray.z >= 0.0 {
                    assert!(d <= 1e-9, "({u}, {v}) looks above the horizon: {d}");
                    continue;
                }
                let z_opt = -o.z / ray.z; // the ray has optical z = 1: its parameter is the depth
                let want = r.disparity_px(z_opt).unwrap();
                assert!((d - want).abs() < 1e-9, "({u}, {v}): {d} vs {want}");
                worst = worst.max(want);
            }
        }
        let max = r.max_plane_disparity_px(&bfo).unwrap();
        assert!(max >= worst - 1e-9, "{max} vs sampled {worst}");
        let bottom = r.plane_disparity_px(&bfo, 0.0, 479.0).unwrap();
        assert!((max - bottom).abs() < 1e-9);
        // The nearest ground is 0.8 / sin(20 deg + the half vertical field) away.
        let half = (479.0f64 - 240.0) / 500.0;
        let ang = 20f64.to_radians() + half.atan();
        let depth = 0.8 / ang.sin() * half.atan().cos();
        assert!((max - 500.0 * 0.12 / depth).abs() < 0.02, "{max}");
        // Looking up (pitched 60 deg up): no ground; under the ground: none either.
        let up = crate::patch::base_from_optical_looking_forward(
            Vector3::new(0.0, 0.0, 0.8),
            -60f64.to_radians(),
        );
        assert_eq!(r.max_plane_disparity_px(&up), None);
        let below =
            crate::patch::base_from_optical_looking_forward(Vector3::new(0.0, 0.0, -0.1), 0.3);
        assert_eq!(r.max_plane_disparity_px(&below), None);
    }

    #[test]
    fn behind_camera_and_bad_disparity_give_none() {
        let r = rig();
        assert!(r.left.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(r.reproject(1.0, 1.0, f64::NAN).is_none());
        assert!(r.reproject(1.0, 1.0, -1.0).is_none());
    }

    #[test]
    fn camera_info_baseline_from_p() {
        let k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0];
        let p = [
            500.0, 0.0, 320.0, -60.0, 0.0, 500.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let r = StereoRig::from_camera_info(&k, &p, 640, 480).unwrap();
        assert!((r.baseline_m - 0.12).abs() < 1e-12);
        assert_eq!(r.doffs_px, 0.0);
    }

    #[test]
    fn rejects_bad_intrinsics() {
        assert!(PinholeCamera::new(0.0, 1.0, 0.0, 0.0, 1, 1).is_err());
        assert!(PinholeCamera::new(1.0, f64::NAN, 0.0, 0.0, 1, 1).is_err());
        let cam = PinholeCamera::new(1.0, 1.0, 0.0, 0.0, 1, 1).unwrap();
        assert!(StereoRig::new(cam, -0.1, 0.0).is_err());
    }

    #[test]
    fn parses_both_calib_formats() {
        let simple = "# c\nfocal_length_px=994.978\ncx_px=311.193\ncy_px=254.877\ndoffs_px=31.086\nbaseline_mm=193.001\n";
        let c = StereoCalib::parse(simple, 741, 500).unwrap();
        assert!((c.rig.baseline_m - 0.193001).abs() < 1e-12);
        assert!((c.rig.doffs_px - 31.086).abs() < 1e-12);
        let mb = "cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\ncam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]\ndoffs=124.343\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=270\n";
        let c = StereoCalib::parse(mb, 2964, 1988).unwrap();
        assert_eq!(c.ndisp, Some(270));
        assert!((c.rig.left.fx_px - 3979.911).abs() < 1e-9);
        assert!(StereoCalib::parse("cam0=[1 2 3]\n", 10, 10).is_err());
        assert!(StereoCalib::parse("garbage\n", 10, 10).is_err());
        assert!(StereoCalib::parse("focal_length_px=abc\n", 10, 10).is_err());
    }
}
