//! Stereo renderer: ray casting of the textured, shaded heightmap.
//!
//! Two passes. **March**: each image column is marched bottom-up: for a heightfield, the hit
//! distance grows with the ray's elevation, so every ray starts just short of the hit of the
//! pixel below it and probes the hit predicted from the spacing of the column's last two hits;
//! when the start is above the ground and the prediction below it (the common case) the hit is
//! the linear interpolation of that bracket. Otherwise the ray marches on with conservative steps
//! (the gap above the ground divided by the fastest rate the ray can close it, from the
//! heightmap's gradient bound, with a floor proportional to range), restarting from the camera
//! when the start lies under the ground, and refines the crossing by one secant step. Groups of
//! 16 columns advance row by row in phases (all lanes' directions and probes, then all
//! brackets), so the CPU overlaps the lanes' lookups instead of waiting on one column's
//! dependency chain. **Shade**: row by row (again in phases: ground point, class and shading,
//! texture, noise), the interpolated hit gets its secant step off the march's critical path,
//! then texture (mip-mapped photo), Lambert shading and triangular hash noise (one 64-bit hash
//! per pixel). Column groups and row bands run in parallel with rayon; every pixel is a pure
//! function of (pose, seed, frame, pixel), so the output does not depend on the thread schedule.

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use crate::config::{CameraConfig, Encoding};
use crate::terrain::{mix64, Heightmap};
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
    /// Noise std (grey levels) per unit of the centred sum of two 10-bit uniforms.
    noise_scale: f32,
    max_range_m: f32,
    sky_rgb: [f32; 3],
}

#[derive(Clone, Copy, Default)]
struct Ray {
    o: [f32; 3],
    d: [f32; 3],
}

const MAX_STEPS: usize = 400;
/// Image columns marched together (interleaved, phase by phase) by one task.
const LANES: usize = 16;
/// Image rows shaded by one task.
const SHADE_ROWS: usize = 8;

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
            // The sum of two uniforms on 0..1024 has std sqrt((1024^2 - 1) / 6).
            noise_scale: (cam.noise_std_dn.max(0.0) / ((1024f64.powi(2) - 1.0) / 6.0).sqrt())
                as f32,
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
        let view = View::new(world, intr, odom_from_optical);
        // Pass 1: hit distances, groups of columns in parallel, laid out [group][row][lane].
        let n_groups = w.div_ceil(LANES);
        let mut hits = vec![Hit::SKY; n_groups * h * LANES];
        if w > 0 && h > 0 {
            hits.par_chunks_mut(h * LANES)
                .enumerate()
                .for_each(|(g, out)| {
                    let u0 = g * LANES;
                    self.march_columns(world, &view, u0, LANES.min(w - u0), out)
                });
        }
        // Pass 2: colour (and depth) row by row, in parallel over bands of rows.
        let mut data = vec![0u8; w * h * ch];
        let band = SHADE_ROWS * w.max(1);
        let shade_band = |k: usize, bytes: &mut [u8], depth: Option<&mut [f32]>| {
            self.shade_rows(
                world,
                &view,
                &hits,
                k * SHADE_ROWS,
                bytes,
                depth,
                encoding,
                noise_key,
            )
        };
        let depth = if with_depth {
            let mut depth = vec![f32::INFINITY; w * h];
            data.par_chunks_mut(band * ch)
                .zip(depth.par_chunks_mut(band))
                .enumerate()
                .for_each(|(k, (bytes, dep))| shade_band(k, bytes, Some(dep)));
            Some(depth)
        } else {
            data.par_chunks_mut(band * ch)
                .enumerate()
                .for_each(|(k, bytes)| shade_band(k, bytes, None));
            None
        };
        RenderedImage {
            width: intr.width,
            height: intr.height,
            encoding,
            data,
            depth_m: depth,
        }
    }

    /// Hits of the columns `u0..u0 + n`, bottom-up, into `out[v * LANES + lane]` (infinite
    /// distance for sky). Each column's march depends on its previous row's hit, so the lanes
    /// advance row by row in phases (direction and first two probes of every lane, then the
    /// brackets or the slow march): every phase is a loop of independent lookups the CPU can
    /// overlap, instead of one long dependency chain per pixel.
    fn march_columns(&self, world: &World, view: &View, u0: usize, n: usize, out: &mut [Hit]) {
        let hm = &world.heightmap;
        let h = out.len() / LANES;
        let mut col = [[0f32; 3]; LANES];
        for (j, c) in col.iter_mut().enumerate().take(n) {
            *c = view.column((u0 + j) as f32);
        }
        // Last hit distance and the one before it (0 after sky) per lane.
        let mut t_prev = [0f32; LANES];
        let mut t_prev2 = [0f32; LANES];
        let mut lane = [Lane::default(); LANES];
        for v in (0..h).rev() {
            let yc = view.row(v as f32);
            for j in 0..n {
                let d = view.direction(&col[j], yc).0;
                let ray = Ray { o: view.o, d };
                // Predicted hit: extrapolate the spacing of the last two hits of this column.
                let t_pred = if t_prev2[j] > 0.0 {
                    t_prev[j] + 1.5 * (t_prev[j] - t_prev2[j]).max(0.0) + 0.002 * t_prev[j]
                } else {
                    0.0
                };
                let t_guess = t_prev[j] * 0.998;
                lane[j] = match self.probe_fast(hm, view, &ray, t_guess, t_pred) {
                    Some(l) => l,
                    None => self.probe(hm, &ray, view.bounds, t_guess, t_pred),
                };
            }
            let row = &mut out[v * LANES..v * LANES + n];
            for j in 0..n {
                let l = &lane[j];
                let hit = match l.state {
                    LaneState::Sky => Hit::SKY,
                    LaneState::Bracketed => Hit::bracketed(l.t, l.g, l.tp, l.gp),
                    LaneState::Open => match self.march_on(hm, l) {
                        Some(t) => Hit {
                            t,
                            ..Hit::default()
                        },
                        None => Hit::SKY,
                    },
                };
                let is_hit = hit.t < f32::INFINITY;
                t_prev2[j] = if is_hit { t_prev[j] } else { 0.0 };
                if is_hit {
                    t_prev[j] = hit.t;
                }
                row[j] = hit;
            }
        }
    }

    /// Colours (and depths) of the rows `v0..` that `bytes` covers, from the hit distances.
    #[allow(clippy::too_many_arguments)]
    fn shade_rows(
        &self,
        world: &World,
        view: &View,
        hits: &[Hit],
        v0: usize,
        bytes: &mut [u8],
        mut depth: Option<&mut [f32]>,
        encoding: Encoding,
        noise_key: u64,
    ) {
        let w = view.width;
        let h = view.height;
        let ch = encoding.channels();
        let mono = encoding == Encoding::Mono8;
        let hm = &world.heightmap;
        let cm = &world.class_map;
        let cm_inv = (1.0 / cm.resolution_m) as f32;
        let cm_o = [cm.origin_m[0] as f32, cm.origin_m[1] as f32];
        let o = view.o;
        let n_terrains = world.terrains.len() as u8;
        // Per row, in phases of independent per-pixel work (each pixel's chain of dependent
        // lookups is long, so the CPU overlaps pixels only across short loops): ground point
        // and footprint, then class and shading, then texture, then noise.
        let mut pts = vec![[0f32; 3]; w];
        let mut class = vec![0u8; w];
        let mut shade = vec![0f32; w];
        let mut rgb = vec![[0f32; 3]; w];
        for (dv, row) in bytes.chunks_exact_mut(w * ch).enumerate() {
            let v = v0 + dv;
            let yc = view.row(v as f32);
            for u in 0..w {
                let hit = hits[((u / LANES) * h + v) * LANES + u % LANES];
                let (d, inv_norm) = view.direction(&view.column(u as f32), yc);
                let z_opt = if hit.t < f32::INFINITY {
                    let t = hit.refined(hm, &Ray { o, d });
                    let grazing = (-d[2]).clamp(0.05, 1.0).sqrt();
                    pts[u] = [o[0] + d[0] * t, o[1] + d[1] * t, t * view.inv_fx / grazing];
                    class[u] = 0;
                    t * inv_norm
                } else {
                    let k = 1.0 - 0.25 * d[2].clamp(0.0, 1.0);
                    let sky = self.sky_rgb;
                    rgb[u] = if mono {
                        [0.299 * sky[0] * k + 0.587 * sky[1] * k + 0.114 * sky[2] * k; 3]
                    } else {
                        [sky[0] * k, sky[1] * k, sky[2] * k]
                    };
                    class[u] = u8::MAX;
                    f32::INFINITY
                };
                if let Some(dep) = depth.as_deref_mut() {
                    dep[dv * w + u] = z_opt;
                }
            }
            for u in 0..w {
                if class[u] != u8::MAX {
                    let [px, py, _] = pts[u];
                    let cx = (((px - cm_o[0]) * cm_inv).max(0.0) as usize).min(cm.nx - 1);
                    let cy = (((py - cm_o[1]) * cm_inv).max(0.0) as usize).min(cm.ny - 1);
                    class[u] = cm.classes[cy * cm.nx + cx].min(n_terrains - 1);
                    shade[u] = self.shade_at(hm, px, py);
                }
            }
            for u in 0..w {
                if let Some(terrain) = world.terrains.get(class[u] as usize) {
                    let [px, py, footprint] = pts[u];
                    let s = shade[u];
                    rgb[u] = if mono {
                        let g = terrain.texture.sample_grey(px, py, footprint) * s;
                        [g, g, g]
                    } else {
                        let c = terrain.texture.sample(px, py, footprint);
                        [c[0] * s, c[1] * s, c[2] * s]
                    };
                }
            }
            let key = noise_key ^ ((v as u64) << 20);
            if mono {
                for (u, p) in row.iter_mut().enumerate() {
                    let noise = self.noise(mix64(key | u as u64));
                    *p = quantise(rgb[u][0] + noise[0]);
                }
            } else if encoding == Encoding::Bgr8 {
                // The rgb8 pixel (same colour, same noise per channel) with R and B swapped.
                for (u, p) in row.chunks_exact_mut(3).enumerate() {
                    let noise = self.noise(mix64(key | u as u64));
                    for c in 0..3 {
                        p[2 - c] = quantise(rgb[u][c] + noise[c]);
                    }
                }
            } else {
                for (u, p) in row.chunks_exact_mut(3).enumerate() {
                    let noise = self.noise(mix64(key | u as u64));
                    for c in 0..3 {
                        p[c] = quantise(rgb[u][c] + noise[c]);
                    }
                }
            }
        }
    }

    /// Triangular pixel noise with the configured standard deviation (grey levels) for three
    /// channels, from one 64-bit hash: each channel sums two 10-bit uniforms.
    #[inline(always)]
    fn noise(&self, hash: u64) -> [f32; 3] {
        let tri = |k: u32| {
            let a = (hash >> (20 * k)) & 1023;
            let b = (hash >> (20 * k + 10)) & 1023;
            (a + b) as i32 - 1023
        };
        let s = self.noise_scale;
        [tri(0) as f32 * s, tri(1) as f32 * s, tri(2) as f32 * s]
    }

    #[inline]
    fn shade_at(&self, hm: &Heightmap, x: f32, y: f32) -> f32 {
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

    /// The common case of [`Self::probe`] without its divisions: from a camera inside the
    /// world, a start point under the highest terrain above the ground and a predicted hit
    /// inside the world and range below it bracket the hit. None when that does not hold.
    #[inline(always)]
    fn probe_fast(
        &self,
        hm: &Heightmap,
        view: &View,
        ray: &Ray,
        t: f32,
        t_pred: f32,
    ) -> Option<Lane> {
        let (o, d, b) = (ray.o, ray.d, view.bounds);
        if !(view.inside
            && t_pred > t
            && t_pred < self.max_range_m
            && o[2] + d[2] * t <= hm.max_height_m)
        {
            return None;
        }
        let xp = o[0] + d[0] * t_pred;
        let yp = o[1] + d[1] * t_pred;
        if !(xp > b[0] && xp < b[2] && yp > b[1] && yp < b[3]) {
            return None;
        }
        let g = gap(hm, ray, t);
        let gp = gap(hm, ray, t_pred);
        (g >= 0.0 && gp <= 0.0).then_some(Lane {
            ray: *ray,
            state: LaneState::Bracketed,
            t,
            g,
            has_probe: true,
            tp: t_pred,
            gp,
            ..Lane::default()
        })
    }

    /// Bounds of a (unit) ray's search and its first two probes: at the start point (just
    /// short of the previous row's hit) and at the predicted hit.
    #[inline(always)]
    fn probe(
        &self,
        hm: &Heightmap,
        ray: &Ray,
        bounds: [f32; 4],
        t_guess: f32,
        t_pred: f32,
    ) -> Lane {
        let o = ray.o;
        let d = ray.d;
        let mut lane = Lane {
            ray: *ray,
            ..Lane::default()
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
            return lane;
        }
        // Earliest possible hit: where the ray drops to the highest terrain.
        let t_min = if o[2] > hm.max_height_m {
            if d[2] >= 0.0 {
                return lane;
            }
            (o[2] - hm.max_height_m) / -d[2]
        } else {
            0.0
        };
        lane.t_far = t_far;
        lane.t_min = t_min;
        lane.inv_rate = if rate > 1e-6 {
            1.0 / rate
        } else {
            f32::INFINITY
        };
        lane.t = t_guess.max(t_min);
        lane.g = gap(hm, ray, lane.t);
        // The predicted hit is probed independently of the guess (the two lookups overlap).
        lane.has_probe = t_pred > lane.t && t_pred < t_far;
        if lane.has_probe {
            lane.tp = t_pred;
            lane.gp = gap(hm, ray, t_pred);
        }
        lane.state = if lane.g >= 0.0 && lane.has_probe && lane.gp <= 0.0 {
            LaneState::Bracketed
        } else {
            LaneState::Open
        };
        lane
    }

    /// Distance along the ray to the ground, or None for sky, for a lane whose first probes
    /// did not bracket the hit: marches on with conservative steps.
    fn march_on(&self, hm: &Heightmap, lane: &Lane) -> Option<f32> {
        let ray = &lane.ray;
        let (t_min, t_far) = (lane.t_min, lane.t_far);
        let mut t = lane.t;
        let mut g = lane.g;
        if g >= 0.0 {
            // Otherwise the march goes on from the probe (a gap of a pixel's spacing is not
            // searched, like the step floor below).
            if lane.has_probe {
                t = lane.tp;
                g = lane.gp;
            }
        } else {
            // The guess is under the ground (columns are not exactly vertical planes): back
            // off a little, then restart from the camera.
            t = (0.9 * t).max(t_min);
            g = gap(hm, ray, t);
            if g < 0.0 {
                t = t_min;
                g = gap(hm, ray, t);
                if g < 0.0 {
                    return Some(t.max(1e-3));
                }
            }
        }
        for _ in 0..MAX_STEPS {
            if t >= t_far {
                return None;
            }
            let step = g * lane.inv_rate;
            let step = step.max(0.004 * t + 0.002);
            let t1 = (t + step).min(t_far);
            let g1 = gap(hm, ray, t1);
            if g1 <= 0.0 {
                return Some(refine(hm, ray, t, g, t1, g1));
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

/// Per-view constants: camera centre and rotation in odom, intrinsics, world bounds.
struct View {
    r: [[f32; 3]; 3],
    o: [f32; 3],
    bounds: [f32; 4],
    inv_fx: f32,
    inv_fy: f32,
    cx: f32,
    cy: f32,
    width: usize,
    height: usize,
    /// Whether the camera is inside the world rectangle (in x, y).
    inside: bool,
}

impl View {
    fn new(world: &World, intr: &Intrinsics, odom_from_optical: &Isometry3<f64>) -> Self {
        let rot = odom_from_optical.rotation.to_rotation_matrix();
        let m = rot.matrix();
        let r: [[f32; 3]; 3] = [
            [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
            [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
            [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
        ];
        let t = odom_from_optical.translation.vector;
        let b = world.heightmap.bounds_m();
        let inside = t.x > b[0] && t.x < b[2] && t.y > b[1] && t.y < b[3];
        Self {
            inside,
            r,
            o: [t.x as f32, t.y as f32, t.z as f32],
            bounds: [b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32],
            inv_fx: 1.0 / intr.fx_px as f32,
            inv_fy: 1.0 / intr.fy_px as f32,
            cx: intr.cx_px as f32,
            cy: intr.cy_px as f32,
            width: intr.width as usize,
            height: intr.height as usize,
        }
    }

    /// A column's part of the odom direction r * (xc, yc, 1) (everything but yc).
    #[inline(always)]
    fn column(&self, u: f32) -> [f32; 3] {
        let r = &self.r;
        let xc = (u - self.cx) * self.inv_fx;
        [
            r[0][0] * xc + r[0][2],
            r[1][0] * xc + r[1][2],
            r[2][0] * xc + r[2][2],
        ]
    }

    /// Optical y of a row at unit depth.
    #[inline(always)]
    fn row(&self, v: f32) -> f32 {
        (v - self.cy) * self.inv_fy
    }

    /// Unit direction in odom of a pixel, and z_cam per unit distance (1 / |(xc, yc, 1)|).
    #[inline(always)]
    fn direction(&self, col: &[f32; 3], yc: f32) -> ([f32; 3], f32) {
        let r = &self.r;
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
        (d, inv_norm)
    }
}

/// Where one lane's march stands after its first probes.
#[derive(Clone, Copy, Default, PartialEq)]
enum LaneState {
    /// No hit possible (the ray leaves upwards above the highest terrain).
    #[default]
    Sky,
    /// The start point is above the ground and the predicted hit below it.
    Bracketed,
    /// Neither: march on.
    Open,
}

/// One column's ray of the current row and its probes (distances m, gaps m).
#[derive(Clone, Copy, Default)]
struct Lane {
    ray: Ray,
    state: LaneState,
    t_min: f32,
    t_far: f32,
    inv_rate: f32,
    /// Start point and its gap.
    t: f32,
    g: f32,
    /// Whether the predicted hit was probed; the prediction and its gap.
    has_probe: bool,
    tp: f32,
    gp: f32,
}

/// A pixel's hit distance from the march (m; infinite for sky) and, for a hit interpolated in
/// a bracket, what the shading pass needs for one Newton step off the march's critical path.
#[derive(Clone, Copy, Default)]
struct Hit {
    t: f32,
    /// Distance per metre of gap along the bracket's chord (0: already refined).
    dt_per_gap: f32,
    /// Largest correction (m): the bracket's width.
    max_step: f32,
}

impl Hit {
    const SKY: Hit = Hit {
        t: f32::INFINITY,
        dt_per_gap: 0.0,
        max_step: 0.0,
    };

    /// Linear interpolation of the zero of the gap in a bracket (a above, b below the ground).
    #[inline(always)]
    fn bracketed(ta: f32, ga: f32, tb: f32, gb: f32) -> Self {
        let denom = ga - gb;
        if denom > 1e-9 {
            let dt_per_gap = (tb - ta) / denom;
            Hit {
                t: ta + ga * dt_per_gap,
                dt_per_gap,
                max_step: tb - ta,
            }
        } else {
            Hit {
                t: tb,
                ..Hit::default()
            }
        }
    }

    /// The hit after one secant step along the bracket's chord from the interpolated point.
    #[inline(always)]
    fn refined(&self, hm: &Heightmap, ray: &Ray) -> f32 {
        if self.dt_per_gap == 0.0 {
            return self.t;
        }
        let g = gap(hm, ray, self.t);
        self.t + (g * self.dt_per_gap).clamp(-self.max_step, self.max_step)
    }
}

/// Height of a ray above the ground (m) at distance `t` (m).
#[inline(always)]
fn gap(hm: &Heightmap, ray: &Ray, t: f32) -> f32 {
    let (o, d) = (ray.o, ray.d);
    let x = o[0] + d[0] * t;
    let y = o[1] + d[1] * t;
    o[2] + d[2] * t - hm.height_f32(x, y, hm.origin_m[0] as f32, hm.origin_m[1] as f32)
}

/// Linear interpolation of the zero of the gap in a bracket (a above, b below the ground).
#[inline(always)]
fn interpolate(ta: f32, ga: f32, tb: f32, gb: f32) -> f32 {
    let denom = ga - gb;
    if denom > 1e-9 {
        ta + (tb - ta) * ga / denom
    } else {
        tb
    }
}

/// Bracket refinement: one secant step, then linear interpolation of the last bracket.
fn refine(hm: &Heightmap, ray: &Ray, ta: f32, ga: f32, tb: f32, gb: f32) -> f32 {
    let tm = ta + (tb - ta) * ga / (ga - gb);
    let gm = gap(hm, ray, tm);
    if gm > 0.0 {
        interpolate(tm, gm, tb, gb)
    } else {
        interpolate(ta, ga, tm, gm)
    }
}

#[inline]
fn quantise(v: f32) -> u8 {
    (v.clamp(0.0, 255.0) + 0.5) as u8
}

#[cfg(test)]
mod tests;
