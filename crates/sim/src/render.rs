//! Stereo renderer: ray casting of the textured, shaded heightmap.
//!
//! Each image column is marched bottom-up: for a heightfield, the hit distance grows with the
//! ray's elevation, so every ray starts just short of the hit of the pixel below it (restarting
//! from the camera when that guess lies under the ground). Steps are conservative (the gap above
//! the ground divided by the fastest rate the ray can close it, from the heightmap's gradient
//! bound), with a floor proportional to range, and the crossing is refined by two secant steps.
//! Columns run in parallel with rayon; every pixel is a pure function of (pose, seed, frame,
//! pixel), so the output does not depend on the thread schedule.

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use crate::config::{CameraConfig, Encoding};
use crate::terrain::mix64;
use crate::world::World;

/// Pinhole intrinsics of a rectified camera (px).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along x (px).
    pub fx_px: f64,
    /// Focal length along y (px).
    pub fy_px: f64,
    /// Principal point x (px).
    pub cx_px: f64,
    /// Principal point y (px).
    pub cy_px: f64,
}

impl Intrinsics {
    /// Intrinsics of a camera config (square pixels, centred principal point).
    pub fn from_config(c: &CameraConfig) -> Self {
        let f = c.fx_px();
        let (cx, cy) = c.principal_px();
        Self {
            width: c.width,
            height: c.height,
            fx_px: f,
            fy_px: f,
            cx_px: cx,
            cy_px: cy,
        }
    }
}

/// One rendered image (row-major, `width * channels` bytes per row) with optional depth.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Encoding of `data`.
    pub encoding: Encoding,
    /// Pixel bytes, row-major.
    pub data: Vec<u8>,
    /// Depth along the optical axis (m) per pixel, row-major; `f32::INFINITY` for sky.
    /// Filled only when asked for.
    pub depth_m: Option<Vec<f32>>,
}

/// Pre-computed lighting and bounds shared by all frames of a world.
#[derive(Debug, Clone)]
pub struct Renderer {
    shade: Vec<f32>,
    noise_std_dn: f32,
    max_range_m: f32,
    sky_rgb: [f32; 3],
}

#[derive(Clone, Copy)]
struct Ray {
    o: [f32; 3],
    d: [f32; 3],
}

const SECANT_ITERS: usize = 1;
const MAX_STEPS: usize = 400;

impl Renderer {
    /// Prepares lighting (Lambert shading per heightmap sample) for a world and camera config.
    pub fn new(world: &World, cam: &CameraConfig) -> Self {
        let hm = &world.heightmap;
        let (se, ce) = cam.sun_elevation_deg.to_radians().sin_cos();
        let (sa, ca) = cam.sun_azimuth_deg.to_radians().sin_cos();
        let sun = Vector3::new(ce * ca, ce * sa, se);
        let amb = cam.ambient;
        let inv2r = 0.5 / hm.resolution_m;
        let mut shade = vec![1f32; hm.nx * hm.ny];
        for iy in 0..hm.ny {
            for ix in 0..hm.nx {
                let h = |i: usize, j: usize| hm.heights_m[j * hm.nx + i] as f64;
                let gx = (h((ix + 1).min(hm.nx - 1), iy) - h(ix.saturating_sub(1), iy)) * inv2r;
                let gy = (h(ix, (iy + 1).min(hm.ny - 1)) - h(ix, iy.saturating_sub(1))) * inv2r;
                let n = Vector3::new(-gx, -gy, 1.0).normalize();
                let lambert = n.dot(&sun).max(0.0) / se.max(0.1);
                shade[iy * hm.nx + ix] = (amb + (1.0 - amb) * lambert) as f32;
            }
        }
        Self {
            shade,
            noise_std_dn: cam.noise_std_dn as f32,
            max_range_m: cam.max_range_m as f32,
            sky_rgb: [178.0, 196.0, 222.0],
        }
    }

    /// Renders one view of the world from `odom_from_optical` (optical frame: x right, y down,
    /// z forward). `noise_key` selects the pixel noise (same key, same noise).
    pub fn render(
        &self,
        world: &World,
        intr: &Intrinsics,
        odom_from_optical: &Isometry3<f64>,
        encoding: Encoding,
        noise_key: u64,
        with_depth: bool,
    ) -> RenderedImage {
        let w = intr.width as usize;
        let h = intr.height as usize;
        let ch = encoding.channels();
        let rot = odom_from_optical.rotation.to_rotation_matrix();
        let m = rot.matrix();
        let r: [[f32; 3]; 3] = [
            [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
            [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
            [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
        ];
        let t = odom_from_optical.translation.vector;
        let o = [t.x as f32, t.y as f32, t.z as f32];
        // Columns in parallel; each yields (bytes, depth) for its pixels bottom-up.
        let cols: Vec<(Vec<u8>, Vec<f32>)> = (0..w)
            .into_par_iter()
            .map(|u| self.render_column(world, intr, &r, o, u, encoding, noise_key, with_depth))
            .collect();
        let mut data = vec![0u8; w * h * ch];
        let mut depth = if with_depth {
            Some(vec![f32::INFINITY; w * h])
        } else {
            None
        };
        for (u, (bytes, dep)) in cols.iter().enumerate() {
            for v in 0..h {
                let src = &bytes[v * ch..v * ch + ch];
                data[(v * w + u) * ch..(v * w + u) * ch + ch].copy_from_slice(src);
                if let Some(d) = depth.as_mut() {
                    d[v * w + u] = dep[v];
                }
            }
        }
        RenderedImage {
            width: intr.width,
            height: intr.height,
            encoding,
            data,
            depth_m: depth,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn render_column(
        &self,
        world: &World,
        intr: &Intrinsics,
        r: &[[f32; 3]; 3],
        o: [f32; 3],
        u: usize,
        encoding: Encoding,
        noise_key: u64,
        with_depth: bool,
    ) -> (Vec<u8>, Vec<f32>) {
        let h = intr.height as usize;
        let ch = encoding.channels();
        let mut bytes = vec![0u8; h * ch];
        let mut depth = if with_depth { vec![f32::INFINITY; h] } else { Vec::new() };
        let hm = &world.heightmap;
        let b = hm.bounds_m();
        let bounds = [b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32];
        let fx = intr.fx_px as f32;
        let fy = intr.fy_px as f32;
        let xc = (u as f32 - intr.cx_px as f32) / fx;
        let mut t_prev = 0f32;
        for v in (0..h).rev() {
            let yc = (v as f32 - intr.cy_px as f32) / fy;
            // Direction in odom (unnormalised optical (xc, yc, 1)); z_cam per unit t = 1/|dir|.
            let dn = [xc, yc, 1.0f32];
            let mut d = [0f32; 3];
            for (k, dk) in d.iter_mut().enumerate() {
                *dk = r[k][0] * dn[0] + r[k][1] * dn[1] + r[k][2] * dn[2];
            }
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            for dk in d.iter_mut() {
                *dk /= norm;
            }
            let ray = Ray { o, d };
            let hit = self.march(world, &ray, bounds, t_prev * 0.99);
            let pix = v * ch;
            let mono = encoding == Encoding::Mono8;
            let (rgb, z_opt) = match hit {
                Some(t) => {
                    t_prev = t;
                    let px = o[0] + d[0] * t;
                    let py = o[1] + d[1] * t;
                    let class = world.class_map.class_f32(px, py) as usize;
                    let terrain = &world.terrains[class.min(world.terrains.len() - 1)];
                    let grazing = (-d[2]).clamp(0.05, 1.0).sqrt();
                    let footprint = t / fx / grazing;
                    let s = self.shade_at(hm, px, py);
                    let c = if mono {
                        let g = terrain.texture.sample_grey(px, py, footprint);
                        [g, g, g]
                    } else {
                        terrain.texture.sample(px, py, footprint)
                    };
                    ([c[0] * s, c[1] * s, c[2] * s], t / norm)
                }
                None => {
                    let e = d[2].clamp(0.0, 1.0);
                    let k = 1.0 - 0.25 * e;
                    (
                        [self.sky_rgb[0] * k, self.sky_rgb[1] * k, self.sky_rgb[2] * k],
                        f32::INFINITY,
                    )
                }
            };
            if with_depth {
                depth[v] = z_opt;
            }
            let key = mix64(noise_key ^ mix64(((v as u64) << 20) ^ u as u64));
            if mono {
                let g = if hit.is_some() {
                    rgb[0]
                } else {
                    0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
                };
                bytes[pix] = quantise(g + self.noise(key, 0));
            } else {
                for c in 0..3 {
                    bytes[pix + c] = quantise(rgb[c] + self.noise(key, c as u32));
                }
            }
        }
        (bytes, depth)
    }

    /// Triangular pixel noise with the configured standard deviation (grey levels).
    #[inline]
    fn noise(&self, key: u64, channel: u32) -> f32 {
        if self.noise_std_dn <= 0.0 {
            return 0.0;
        }
        let h = mix64(key ^ (channel as u64).wrapping_mul(0x9E37_79B9));
        let a = (h & 0xFFFF_FFFF) as f32 / 4_294_967_296.0;
        let b = (h >> 32) as f32 / 4_294_967_296.0;
        (a + b - 1.0) * self.noise_std_dn * 2.449_489_8
    }

    #[inline]
    fn shade_at(&self, hm: &crate::terrain::Heightmap, x: f32, y: f32) -> f32 {
        let inv = 1.0 / hm.resolution_m as f32;
        let fx = ((x - hm.origin_m[0] as f32) * inv).clamp(0.0, (hm.nx - 1) as f32 - 1e-3);
        let fy = ((y - hm.origin_m[1] as f32) * inv).clamp(0.0, (hm.ny - 1) as f32 - 1e-3);
        let ix = fx as usize;
        let iy = fy as usize;
        let tx = fx - ix as f32;
        let ty = fy - iy as f32;
        let i = iy * hm.nx + ix;
        let s = &self.shade;
        let a = s[i] + (s[i + 1] - s[i]) * tx;
        let b = s[i + hm.nx] + (s[i + hm.nx + 1] - s[i + hm.nx]) * tx;
        a + (b - a) * ty
    }

    /// Distance along the (unit) ray to the ground, or None for sky.
    #[inline]
    fn march(&self, world: &World, ray: &Ray, bounds: [f32; 4], t_guess: f32) -> Option<f32> {
        let hm = &world.heightmap;
        let (ox, oy) = (hm.origin_m[0] as f32, hm.origin_m[1] as f32);
        let o = ray.o;
        let d = ray.d;
        let gap = |t: f32| -> f32 {
            let x = o[0] + d[0] * t;
            let y = o[1] + d[1] * t;
            o[2] + d[2] * t - hm.height_f32(x, y, ox, oy)
        };
        // Far limit: leaving the world rectangle, or the max range.
        let mut t_far = self.max_range_m;
        for k in 0..2 {
            if d[k].abs() > 1e-9 {
                let t0 = (bounds[k] - o[k]) / d[k];
                let t1 = (bounds[k + 2] - o[k]) / d[k];
                t_far = t_far.min(t0.max(t1));
            }
        }
        let dxy = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let rate = -d[2] + hm.max_gradient * dxy;
        if rate <= 1e-6 && o[2] > hm.max_height_m {
            return None;
        }
        // Earliest possible hit: where the ray drops to the highest terrain.
        let t_min = if o[2] > hm.max_height_m {
            if d[2] >= 0.0 {
                return None;
            }
            (o[2] - hm.max_height_m) / -d[2]
        } else {
            0.0
        };
        let mut t = t_guess.max(t_min);
        let mut g = gap(t);
        if g < 0.0 {
            t = t_min;
            g = gap(t);
            if g < 0.0 {
                return Some(t.max(1e-3));
            }
        }
        for _ in 0..MAX_STEPS {
            if t >= t_far {
                return None;
            }
            let step = if rate > 1e-6 { g / rate } else { f32::INFINITY };
            let step = step.max(0.004 * t + 0.002);
            let t1 = (t + step).min(t_far);
            let g1 = gap(t1);
            if g1 <= 0.0 {
                let (mut ta, mut ga, mut tb, mut gb) = (t, g, t1, g1);
                for _ in 0..SECANT_ITERS {
                    let tm = ta + (tb - ta) * ga / (ga - gb);
                    let gm = gap(tm);
                    if gm > 0.0 {
                        ta = tm;
                        ga = gm;
                    } else {
                        tb = tm;
                        gb = gm;
                    }
                }
                let denom = ga - gb;
                return Some(if denom > 1e-9 {
                    ta + (tb - ta) * ga / denom
                } else {
                    tb
                });
            }
            if t1 >= t_far {
                return None;
            }
            t = t1;
            g = g1;
        }
        None
    }
}

#[inline]
fn quantise(v: f32) -> u8 {
    (v.clamp(0.0, 255.0) + 0.5) as u8
}
