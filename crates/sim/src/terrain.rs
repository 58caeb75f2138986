//! Terrain geometry: the heightmap (bilinear surface over a regular grid) and the rasterised
//! terrain-class map, both in the `odom` frame (m).

use crate::config::{ClassMapConfig, HeightmapConfig, Shape};
use crate::error::{invalid, Result, SimError};

/// A 64-bit mix (splitmix64 finaliser), the base of all hash noise here.
#[inline]
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a lattice point to [-1, 1).
fn lattice(seed: u64, ix: i64, iy: i64) -> f64 {
    let h = mix64(seed ^ mix64((ix as u64).wrapping_mul(0x1F1F_1F1F) ^ mix64(iy as u64)));
    (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Smooth 2-D value noise in [-1, 1] with unit lattice spacing (smoothstep interpolation).
pub(crate) fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let x0 = x.floor();
    let y0 = y.floor();
    let (ix, iy) = (x0 as i64, y0 as i64);
    let tx = x - x0;
    let ty = y - y0;
    let sx = tx * tx * (3.0 - 2.0 * tx);
    let sy = ty * ty * (3.0 - 2.0 * ty);
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let ab = a + (b - a) * sx;
    let cd = c + (d - c) * sx;
    ab + (cd - ab) * sy
}

/// Two-octave fractal value noise in about [-1, 1].
pub(crate) fn fbm(seed: u64, x: f64, y: f64) -> f64 {
    (value_noise(seed, x, y) + 0.5 * value_noise(seed ^ 0xABCD, 2.03 * x, 2.03 * y)) / 1.5
}

/// Elevation (m) on a regular grid over the world rectangle; bilinear between samples.
#[derive(Debug, Clone)]
pub struct Heightmap {
    /// Lower-left corner in `odom` (m).
    pub origin_m: [f64; 2],
    /// Grid spacing (m).
    pub resolution_m: f64,
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
    /// Heights (m), row-major `iy * nx + ix`.
    pub heights_m: Vec<f32>,
    /// Lowest height (m).
    pub min_height_m: f32,
    /// Highest height (m).
    pub max_height_m: f32,
    /// Upper bound of the surface gradient |grad h| (m/m), for conservative ray marching.
    pub max_gradient: f32,
    /// Cached 1 / resolution and index limits for the f32 lookups.
    inv_res: f32,
    fx_max: f32,
    fy_max: f32,
}

impl Heightmap {
    /// Builds the heightmap from its config; `dem` is the decoded DEM grid (w, h, values) if any.
    pub fn build(
        cfg: &HeightmapConfig,
        origin_m: [f64; 2],
        size_m: [f64; 2],
        dem: Option<(usize, usize, Vec<f64>)>,
        seed: u64,
    ) -> Result<Self> {
        let res = cfg.resolution_m;
        let nx = (size_m[0] / res).round() as usize + 1;
        let ny = (size_m[1] / res).round() as usize + 1;
        if nx < 2 || ny < 2 {
            return Err(invalid(
                "heightmap.resolution_m",
                res,
                "smaller than the world size",
            ));
        }
        let relief = cfg.dem.as_ref().map(|d| d.relief_m).unwrap_or(0.0);
        let dem_norm = match dem {
            Some((w, h, v)) => {
                if w < 2 || h < 2 || v.len() != w * h {
                    return Err(SimError::LoadData {
                        what: "DEM".into(),
                        path: cfg.dem.as_ref().map(|d| d.path.clone()).unwrap_or_default(),
                        message: format!("grid {w}x{h} is too small"),
                    });
                }
                let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let span = if hi > lo { hi - lo } else { 1.0 };
                Some((
                    w,
                    h,
                    v.into_iter().map(|z| (z - lo) / span).collect::<Vec<_>>(),
                ))
            }
            None => None,
        };
        let mut heights = vec![0f32; nx * ny];
        for iy in 0..ny {
            for ix in 0..nx {
                let x = origin_m[0] + ix as f64 * res;
                let y = origin_m[1] + iy as f64 * res;
                let mut z = cfg.base_height_m;
                if let Some((w, h, v)) = &dem_norm {
                    // DEM row 0 is north (top): map world +y to decreasing rows.
                    let u = (ix as f64 / (nx - 1) as f64) * (*w - 1) as f64;
                    let r = (1.0 - iy as f64 / (ny - 1) as f64) * (*h - 1) as f64;
                    z += relief * bilinear_f64(v, *w, *h, u, r);
                }
                for hill in &cfg.hills {
                    let (s, c) = hill.rotation_deg.to_radians().sin_cos();
                    let dx = x - hill.center_m[0];
                    let dy = y - hill.center_m[1];
                    let a = c * dx + s * dy;
                    let b = -s * dx + c * dy;
                    let sa = if a > 0.0 {
                        hill.sigma_back_m.unwrap_or(hill.sigma_m[0])
                    } else {
                        hill.sigma_m[0]
                    };
                    let q = (a / sa).powi(2) + (b / hill.sigma_m[1]).powi(2);
                    z += hill.height_m * (-0.5 * q).exp();
                }
                if cfg.roughness_m > 0.0 {
                    let l = cfg.roughness_wavelength_m;
                    z += cfg.roughness_m * fbm(seed ^ 0x0E1E_7A7E, x / l, y / l);
                }
                heights[iy * nx + ix] = z as f32;
            }
        }
        Ok(Self::from_heights(origin_m, res, nx, ny, heights))
    }

    /// Wraps a height grid (m) and computes its bounds.
    pub fn from_heights(
        origin_m: [f64; 2],
        resolution_m: f64,
        nx: usize,
        ny: usize,
        heights_m: Vec<f32>,
    ) -> Self {
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for &h in &heights_m {
            lo = lo.min(h);
            hi = hi.max(h);
        }
        let mut gx_max = 0f32;
        let mut gy_max = 0f32;
        for iy in 0..ny {
            for ix in 0..nx {
                let h = heights_m[iy * nx + ix];
                if ix + 1 < nx {
                    gx_max = gx_max.max((heights_m[iy * nx + ix + 1] - h).abs());
                }
                if iy + 1 < ny {
                    gy_max = gy_max.max((heights_m[(iy + 1) * nx + ix] - h).abs());
                }
            }
        }
        let inv = 1.0 / resolution_m as f32;
        let max_gradient = ((gx_max * inv).powi(2) + (gy_max * inv).powi(2)).sqrt() * 1.02 + 1e-4;
        Self {
            origin_m,
            resolution_m,
            nx,
            ny,
            heights_m,
            min_height_m: lo,
            max_height_m: hi,
            max_gradient,
            inv_res: inv,
            fx_max: (nx - 1) as f32 - 1e-3,
            fy_max: (ny - 1) as f32 - 1e-3,
        }
    }

    /// World rectangle [x_min, y_min, x_max, y_max] (m).
    pub fn bounds_m(&self) -> [f64; 4] {
        [
            self.origin_m[0],
            self.origin_m[1],
            self.origin_m[0] + (self.nx - 1) as f64 * self.resolution_m,
            self.origin_m[1] + (self.ny - 1) as f64 * self.resolution_m,
        ]
    }

    /// Height (m) at a point (bilinear; clamped to the edge outside the grid).
    pub fn height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.height_f32(
            x_m as f32,
            y_m as f32,
            self.origin_m[0] as f32,
            self.origin_m[1] as f32,
        ) as f64
    }

    /// Fast f32 height lookup used by the renderer.
    #[inline(always)]
    pub(crate) fn height_f32(&self, x: f32, y: f32, ox: f32, oy: f32) -> f32 {
        let inv = self.inv_res;
        let fx = ((x - ox) * inv).clamp(0.0, self.fx_max);
        let fy = ((y - oy) * inv).clamp(0.0, self.fy_max);
        let ix = fx as usize;
        let iy = fy as usize;
        let tx = fx - ix as f32;
        let ty = fy - iy as f32;
        let i = iy * self.nx + ix;
        let d = &self.heights_m;
        let h00 = d[i];
        let h10 = d[i + 1];
        let h01 = d[i + self.nx];
        let h11 = d[i + self.nx + 1];
        let a = h00 + (h10 - h00) * tx;
        let b = h01 + (h11 - h01) * tx;
        a + (b - a) * ty
    }

    /// Gradient (dz/dx, dz/dy) by central differences over +-`half_span_m`.
    pub fn gradient(&self, x_m: f64, y_m: f64, half_span_m: f64) -> [f64; 2] {
        let d = half_span_m.max(1e-3);
        [
            (self.height_m(x_m + d, y_m) - self.height_m(x_m - d, y_m)) / (2.0 * d),
            (self.height_m(x_m, y_m + d) - self.height_m(x_m, y_m - d)) / (2.0 * d),
        ]
    }

    /// Slope (deg, uphill positive) along a heading (rad from odom x), over `length_m`.
    pub fn slope_along_deg(&self, x_m: f64, y_m: f64, heading_rad: f64, length_m: f64) -> f64 {
        let (s, c) = heading_rad.sin_cos();
        let h = 0.5 * length_m;
        let dz = self.height_m(x_m + c * h, y_m + s * h) - self.height_m(x_m - c * h, y_m - s * h);
        dz.atan2(length_m).to_degrees()
    }

    /// Least-squares plane through the surface sampled over a square of side `side_m`
    /// centred at (x, y): returns (mean height m, dz/dx, dz/dy).
    pub fn plane_fit(&self, x_m: f64, y_m: f64, side_m: f64) -> (f64, f64, f64) {
        let n = ((side_m / self.resolution_m).round() as i64).max(2);
        let step = side_m / n as f64;
        let mut sz = 0.0;
        let mut sxz = 0.0;
        let mut syz = 0.0;
        let mut sxx = 0.0;
        let mut cnt = 0.0;
        for j in 0..n {
            for i in 0..n {
                let dx = (i as f64 + 0.5) * step - 0.5 * side_m;
                let dy = (j as f64 + 0.5) * step - 0.5 * side_m;
                let z = self.height_m(x_m + dx, y_m + dy);
                sz += z;
                sxz += dx * z;
                syz += dy * z;
                sxx += dx * dx;
                cnt += 1.0;
            }
        }
        // Symmetric grid: sum dx^2 == sum dy^2, sum dx dy == 0.
        (sz / cnt, sxz / sxx, syz / sxx)
    }
}

fn bilinear_f64(v: &[f64], w: usize, h: usize, u: f64, r: f64) -> f64 {
    let u = u.clamp(0.0, (w - 1) as f64 - 1e-9);
    let r = r.clamp(0.0, (h - 1) as f64 - 1e-9);
    let (iu, ir) = (u as usize, r as usize);
    let (tu, tr) = (u - iu as f64, r - ir as f64);
    let a = v[ir * w + iu] * (1.0 - tu) + v[ir * w + iu + 1] * tu;
    let b = v[(ir + 1) * w + iu] * (1.0 - tu) + v[(ir + 1) * w + iu + 1] * tu;
    a * (1.0 - tr) + b * tr
}

/// Terrain class id (index into the world's terrain list) per raster cell.
#[derive(Debug, Clone)]
pub struct ClassMap {
    /// Lower-left corner in `odom` (m).
    pub origin_m: [f64; 2],
    /// Raster spacing (m).
    pub resolution_m: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Class ids, row-major `iy * nx + ix`.
    pub classes: Vec<u8>,
}

/// [x_min, y_min, x_max, y_max] of a shape, padded by 1 um so that rounding at the edge can
/// never exclude a point the exact test includes.
fn bounding_box(shape: &Shape) -> [f64; 4] {
    const PAD: f64 = 1e-6;
    let b = match shape {
        Shape::Circle { center_m, radius_m } => [
            center_m[0] - radius_m,
            center_m[1] - radius_m,
            center_m[0] + radius_m,
            center_m[1] + radius_m,
        ],
        Shape::Rect { min_m, max_m } => [min_m[0], min_m[1], max_m[0], max_m[1]],
        Shape::Polygon { points_m } => points_m.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, p| {
                [
                    b[0].min(p[0]),
                    b[1].min(p[1]),
                    b[2].max(p[0]),
                    b[3].max(p[1]),
                ]
            },
        ),
    };
    [b[0] - PAD, b[1] - PAD, b[2] + PAD, b[3] + PAD]
}

fn inside(shape: &Shape, x: f64, y: f64) -> bool {
    match shape {
        Shape::Circle { center_m, radius_m } => {
            (x - center_m[0]).powi(2) + (y - center_m[1]).powi(2) <= radius_m * radius_m
        }
        Shape::Rect { min_m, max_m } => {
            x >= min_m[0] && x <= max_m[0] && y >= min_m[1] && y <= max_m[1]
        }
        Shape::Polygon { points_m } => {
            let mut c = false;
            let n = points_m.len();
            let mut j = n - 1;
            for i in 0..n {
                let (xi, yi) = (points_m[i][0], points_m[i][1]);
                let (xj, yj) = (points_m[j][0], points_m[j][1]);
                if ((yi > y) != (yj > y)) && (x < (xj - xi) * (y - yi) / (yj - yi) + xi) {
                    c = !c;
                }
                j = i;
            }
            c
        }
    }
}

impl ClassMap {
    /// Rasterises the patches; `names` are the terrain names in id order.
    pub fn build(
        cfg: &ClassMapConfig,
        names: &[String],
        origin_m: [f64; 2],
        size_m: [f64; 2],
        seed: u64,
    ) -> Result<Self> {
        let id_of = |name: &str, field: &str| -> Result<u8> {
            names
                .iter()
                .position(|n| n == name)
                .map(|p| p as u8)
                .ok_or_else(|| invalid(field, name, &format!("one of the terrains {names:?}")))
        };
        let base = match &cfg.base {
            Some(b) => id_of(b, "class_map.base")?,
            None => 0,
        };
        let mut patches = Vec::with_capacity(cfg.patches.len());
        for (k, p) in cfg.patches.iter().enumerate() {
            let field = format!("class_map.patches[{k}]");
            let shape = p.shape(&field)?;
            let bbox = bounding_box(&shape);
            patches.push((id_of(&p.terrain, &field)?, shape, bbox));
        }
        let res = cfg.resolution_m;
        let nx = (size_m[0] / res).ceil() as usize + 1;
        let ny = (size_m[1] / res).ceil() as usize + 1;
        let mut classes = vec![base; nx * ny];
        let amp = cfg.edge_noise_m;
        for iy in 0..ny {
            for ix in 0..nx {
                let x = origin_m[0] + (ix as f64 + 0.5) * res;
                let y = origin_m[1] + (iy as f64 + 0.5) * res;
                let (qx, qy) = if amp > 0.0 {
                    (
                        x + amp * fbm(seed ^ 0x51, x / 1.5, y / 1.5),
                        y + amp * fbm(seed ^ 0x52, x / 1.5, y / 1.5),
                    )
                } else {
                    (x, y)
                };
                for (id, shape, b) in &patches {
                    // The box test only skips points outside the shape (many-patch worlds).
                    let in_box = qx >= b[0] && qx <= b[2] && qy >= b[1] && qy <= b[3];
                    if in_box && inside(shape, qx, qy) {
                        classes[iy * nx + ix] = *id;
                    }
                }
            }
        }
        Ok(Self {
            origin_m,
            resolution_m: res,
            nx,
            ny,
            classes,
        })
    }

    /// Class id at a point (nearest raster cell; clamped to the edge).
    #[inline]
    pub fn class_at(&self, x_m: f64, y_m: f64) -> u8 {
        self.class_f32(x_m as f32, y_m as f32)
    }

    #[inline]
    pub(crate) fn class_f32(&self, x: f32, y: f32) -> u8 {
        let inv = 1.0 / self.resolution_m as f32;
        let fx = ((x - self.origin_m[0] as f32) * inv).max(0.0) as usize;
        let fy = ((y - self.origin_m[1] as f32) * inv).max(0.0) as usize;
        let ix = fx.min(self.nx - 1);
        let iy = fy.min(self.ny - 1);
        self.classes[iy * self.nx + ix]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilted_plane_has_its_slope_and_plane_fit() {
        let nx = 101;
        let ny = 101;
        let res = 0.1;
        let g = 0.25f32; // dz/dx
        let mut h = vec![0f32; nx * ny];
        for iy in 0..ny {
            for ix in 0..nx {
                h[iy * nx + ix] = g * ix as f32 * res as f32;
            }
        }
        let hm = Heightmap::from_heights([0.0, 0.0], res, nx, ny, h);
        let s = hm.slope_along_deg(5.0, 5.0, 0.0, 1.0);
        assert!((s - 0.25f64.atan().to_degrees()).abs() < 1e-3, "{s}");
        let s = hm.slope_along_deg(5.0, 5.0, std::f64::consts::PI, 1.0);
        assert!((s + 0.25f64.atan().to_degrees()).abs() < 1e-3, "{s}");
        let s = hm.slope_along_deg(5.0, 5.0, std::f64::consts::FRAC_PI_2, 1.0);
        assert!(s.abs() < 1e-3);
        let (z, gx, gy) = hm.plane_fit(5.0, 5.0, 1.2);
        assert!((z - 1.25).abs() < 1e-3 && (gx - 0.25).abs() < 1e-4 && gy.abs() < 1e-4);
        assert!(hm.max_gradient >= 0.25 && hm.max_gradient < 0.27);
    }

    #[test]
    fn value_noise_is_bounded_and_continuous() {
        let mut prev = value_noise(3, 0.0, 0.3);
        for k in 1..1000 {
            let v = value_noise(3, k as f64 * 0.01, 0.3);
            assert!((-1.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.05);
            prev = v;
        }
    }
}
