//! Stereo renderer: ray casting of the textured, shaded heightmap.
//!
//! Each image column is marched bottom-up: for a heightfield, the hit distance grows with the
//! ray's elevation, so every ray starts just short of the hit of the pixel below it (restarting
//! from the camera when that guess lies under the ground). Steps are conservative (the gap above
//! the ground divided by the fastest rate the ray can close it, from the heightmap's gradient
//! bound), with a floor proportional to range, and the crossing is refined by one secant step
//! plus a linear interpolation. Before stepping, the hit predicted from the spacing of the
//! column's last two hits is probed (independently of the start point, so both lookups overlap):
//! when it is under the ground it closes the bracket at once, which is the common case.
//! Groups of four columns are interleaved pixel by pixel (independent dependency chains) and the
//! groups run in parallel with rayon; every pixel is a pure function of (pose, seed, frame,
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
    shade_inv_res: f32,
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
/// Image columns rendered together (interleaved) by one task.
const COLUMN_GROUP: usize = 4;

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
            shade_inv_res: (1.0 / hm.resolution_m) as f32,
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
        // Groups of columns in parallel; each yields (bytes, depth) per column, bottom-up.
        let cols: Vec<(Vec<u8>, Vec<f32>)> = (0..w.div_ceil(COLUMN_GROUP))
            .into_par_iter()
            .flat_map_iter(|g| {
                let u0 = g * COLUMN_GROUP;
                let n = COLUMN_GROUP.min(w - u0);
                self.render_columns(world, intr, &r, o, u0, n, encoding, noise_key, with_depth)
            })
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

    /// Renders the columns `u0..u0 + n` (bottom-up), interleaving them pixel by pixel: each
    /// column's march depends on its previous row's hit, so running several independent columns
    /// side by side lets the CPU overlap their dependency chains.
    #[allow(clippy::too_many_arguments)]
    fn render_columns(
        &self,
        world: &World,
        intr: &Intrinsics,
        r: &[[f32; 3]; 3],
        o: [f32; 3],
        u0: usize,
        n: usize,
        encoding: Encoding,
        noise_key: u64,
        with_depth: bool,
    ) -> Vec<(Vec<u8>, Vec<f32>)> {
        let h = intr.height as usize;
        let ch = encoding.channels();
        let mut out: Vec<(Vec<u8>, Vec<f32>)> = (0..n)
            .map(|_| {
                let depth = if with_depth {
                    vec![f32::INFINITY; h]
                } else {
                    Vec::new()
                };
                (vec![0u8; h * ch], depth)
            })
            .collect();
        let hm = &world.heightmap;
        let b = hm.bounds_m();
        let bounds = [b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32];
        let fx = intr.fx_px as f32;
        let inv_fx = 1.0 / fx;
        let inv_fy = 1.0 / intr.fy_px as f32;
        // Per column: its part of the odom direction r * (xc, yc, 1) (everything but yc), the
        // last hit distance and the one before it (0 after sky).
        let mut lanes: Vec<([f32; 3], f32, f32)> = (u0..u0 + n)
            .map(|u| {
                let xc = (u as f32 - intr.cx_px as f32) * inv_fx;
                let col = [
                    r[0][0] * xc + r[0][2],
                    r[1][0] * xc + r[1][2],
                    r[2][0] * xc + r[2][2],
                ];
                (col, 0.0, 0.0)
            })
            .collect();
        let cm = &world.class_map;
        let cm_inv = (1.0 / cm.resolution_m) as f32;
        let cm_o = [cm.origin_m[0] as f32, cm.origin_m[1] as f32];
        let last_terrain = world.terrains.len() - 1;
        let mono = encoding == Encoding::Mono8;
        for v in (0..h).rev() {
            let yc = (v as f32 - intr.cy_px as f32) * inv_fy;
            for (j, ((col, t_prev, t_prev2), (bytes, depth))) in
                lanes.iter_mut().zip(out.iter_mut()).enumerate()
            {
                let u = u0 + j;
                // Direction in odom (unnormalised optical (xc, yc, 1)); z_cam per unit t = 1/|dir|.
                let mut d = [
                    col[0] + r[0][1] * yc,
                    col[1] + r[1][1] * yc,
                    col[2] + r[2][1] * yc,
                ];
                let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                let inv_norm = 1.0 / norm;
                for dk in d.iter_mut() {
                    *dk *= inv_norm;
                }
                let ray = Ray { o, d };
                // Predicted hit: extrapolate the spacing of the last two hits of this column.
                let t_pred = if *t_prev2 > 0.0 {
                    *t_prev + 1.5 * (*t_prev - *t_prev2).max(0.0) + 0.002 * *t_prev
                } else {
                    0.0
                };
                let hit = self.march(world, &ray, bounds, *t_prev * 0.998, t_pred);
                *t_prev2 = if hit.is_some() { *t_prev } else { 0.0 };
                let pix = v * ch;
                let (rgb, z_opt) = match hit {
                    Some(t) => {
                        *t_prev = t;
                        let px = o[0] + d[0] * t;
                        let py = o[1] + d[1] * t;
                        let cx = (((px - cm_o[0]) * cm_inv).max(0.0) as usize).min(cm.nx - 1);
                        let cy = (((py - cm_o[1]) * cm_inv).max(0.0) as usize).min(cm.ny - 1);
                        let class = cm.classes[cy * cm.nx + cx] as usize;
                        let terrain = &world.terrains[class.min(last_terrain)];
                        let grazing = (-d[2]).clamp(0.05, 1.0).sqrt();
                        let footprint = t * inv_fx / grazing;
                        let s = self.shade_at(hm, px, py);
                        let c = if mono {
                            let g = terrain.texture.sample_grey(px, py, footprint);
                            [g, g, g]
                        } else {
                            terrain.texture.sample(px, py, footprint)
                        };
                        ([c[0] * s, c[1] * s, c[2] * s], t * inv_norm)
                    }
                    None => {
                        let e = d[2].clamp(0.0, 1.0);
                        let k = 1.0 - 0.25 * e;
                        (
                            [
                                self.sky_rgb[0] * k,
                                self.sky_rgb[1] * k,
                                self.sky_rgb[2] * k,
                            ],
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
        }
        out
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
        let inv = self.shade_inv_res;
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
    fn march(
        &self,
        world: &World,
        ray: &Ray,
        bounds: [f32; 4],
        t_guess: f32,
        t_pred: f32,
    ) -> Option<f32> {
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
                let inv = 1.0 / d[k];
                let t0 = (bounds[k] - o[k]) * inv;
                let t1 = (bounds[k + 2] - o[k]) * inv;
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
        // Bracket refinement: secant steps, then linear interpolation of the last bracket.
        let refine = |mut ta: f32, mut ga: f32, mut tb: f32, mut gb: f32| -> f32 {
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
            if denom > 1e-9 {
                ta + (tb - ta) * ga / denom
            } else {
                tb
            }
        };
        let mut t = t_guess.max(t_min);
        let mut g = gap(t);
        // The predicted hit is probed independently of the guess (the two lookups overlap): if
        // it lies under the ground it closes the bracket at once; otherwise the march goes on
        // from it (a gap of a pixel's spacing is not searched, like the step floor below).
        let probe = if t_pred > t && t_pred < t_far {
            Some((t_pred, gap(t_pred)))
        } else {
            None
        };
        if g >= 0.0 {
            if let Some((tp, gp)) = probe {
                if gp <= 0.0 {
                    return Some(refine(t, g, tp, gp));
                }
                t = tp;
                g = gp;
            }
        } else {
            // The guess is under the ground (columns are not exactly vertical planes): back
            // off a little, then restart from the camera.
            t = (0.9 * t).max(t_min);
            g = gap(t);
            if g < 0.0 {
                t = t_min;
                g = gap(t);
                if g < 0.0 {
                    return Some(t.max(1e-3));
                }
            }
        }
        let inv_rate = if rate > 1e-6 {
            1.0 / rate
        } else {
            f32::INFINITY
        };
        for _ in 0..MAX_STEPS {
            if t >= t_far {
                return None;
            }
            let step = g * inv_rate;
            let step = step.max(0.004 * t + 0.002);
            let t1 = (t + step).min(t_far);
            let g1 = gap(t1);
            if g1 <= 0.0 {
                return Some(refine(t, g, t1, g1));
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
