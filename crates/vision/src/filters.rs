//! Rotation-invariant filter bank in the spirit of MR8 (Varma and Zisserman, the paper's
//! reference \[24\]), built from steerable isotropic Gaussian-derivative filters.
//!
//! At each scale sigma (px) the bank steers a first-derivative ("edge") and a second-derivative
//! ("bar") filter to `n_orientations` orientations in [0, pi) and keeps the maximum response over
//! orientations (MR8's rotation invariance), scale-normalised by sigma and sigma^2. It adds a
//! Gaussian (largest scale) and a Laplacian of Gaussian (middle scale), as MR8 does. Orientation
//! angles are the direction along which the derivative is taken, measured from the image x axis
//! (columns) towards y (rows). All filters are separable, so a descriptor of a 120x80 patch costs
//! well under a millisecond. Borders replicate the edge pixel.

use crate::error::{Result, VisionError};
use crate::patch::Plane;

/// Filter responses sampled on a regular grid of the patch (every `stride` px).
#[derive(Debug, Clone)]
pub struct Responses {
    /// Grid columns.
    pub nx: usize,
    /// Grid rows.
    pub ny: usize,
    /// Responses per grid point.
    pub n_features: usize,
    /// Row-major responses: `(iy * nx + ix) * n_features + f`.
    pub data: Vec<f32>,
}

impl Responses {
    /// Response vector at grid point (ix, iy).
    pub fn at(&self, ix: usize, iy: usize) -> &[f32] {
        let o = (iy * self.nx + ix) * self.n_features;
        &self.data[o..o + self.n_features]
    }
}

/// Steered first- and second-derivative responses at one scale, per orientation.
#[derive(Debug, Clone)]
pub struct OrientedResponses {
    /// Orientation angles (rad), in [0, pi).
    pub angles_rad: Vec<f64>,
    /// First-derivative (edge) response per orientation, scale-normalised, on the grid.
    pub edge: Vec<Plane>,
    /// Second-derivative (bar) response per orientation, scale-normalised, on the grid.
    pub bar: Vec<Plane>,
}

/// The filter bank: scales (px) and number of orientations.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilterBank {
    /// Gaussian scales sigma (px) of the edge and bar filters.
    pub scales_px: Vec<f64>,
    /// Orientations per scale (MR8: 6).
    pub n_orientations: usize,
}

impl Default for FilterBank {
    fn default() -> Self {
        FilterBank {
            scales_px: vec![1.0, 2.0, 4.0],
            n_orientations: 6,
        }
    }
}

struct Kernels {
    radius: usize,
    g0: Vec<f32>,
    g1: Vec<f32>,
    g2: Vec<f32>,
}

fn kernels(sigma: f64) -> Kernels {
    let radius = (3.0 * sigma).ceil().max(1.0) as usize;
    let ts: Vec<f64> = (0..=2 * radius).map(|i| i as f64 - radius as f64).collect();
    let g: Vec<f64> = ts
        .iter()
        .map(|t| (-t * t / (2.0 * sigma * sigma)).exp())
        .collect();
    let gs: f64 = g.iter().sum();
    let g0: Vec<f64> = g.iter().map(|v| v / gs).collect();
    // first derivative: sum t*k1 = 1, antisymmetric so sum k1 = 0
    let m1: f64 = ts.iter().zip(&g).map(|(t, v)| t * t * v).sum();
    let g1: Vec<f64> = ts.iter().zip(&g).map(|(t, v)| t * v / m1).collect();
    // second derivative: zero mean, sum t^2 k2 = 2
    let mut g2: Vec<f64> = ts
        .iter()
        .zip(&g)
        .map(|(t, v)| (t * t - sigma * sigma) * v)
        .collect();
    let mean2 = g2.iter().sum::<f64>() / g2.len() as f64;
    g2.iter_mut().for_each(|v| *v -= mean2);
    let m2: f64 = ts.iter().zip(&g2).map(|(t, v)| t * t * v).sum();
    g2.iter_mut().for_each(|v| *v *= 2.0 / m2);
    let f = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect();
    Kernels {
        radius,
        g0: f(g0),
        g1: f(g1),
        g2: f(g2),
    }
}

/// Output columns per register block of the separable passes.
const HL: usize = 8;

/// Correlate each row with each of the `K` kernels (all of length `2 * radius + 1`) at the grid
/// columns `xs` (arithmetic: `xs[i] = xs[0] + i * step`); outputs are `h x xs.len()` row-major,
/// followed by [`HL`] zeros of slack (so [`vpass`] may read whole blocks).
///
/// Borders replicate the edge pixel. Each output is the sum over taps in ascending order,
/// starting from -0.0 (as `Iterator::sum` does), so the result is bit-identical to a per-pixel
/// dot product; blocks of [`HL`] output columns are accumulated in registers, so it vectorises.
fn hpass<const K: usize>(
    src: &Plane,
    ks: [&[f32]; K],
    radius: usize,
    xs: &[usize],
) -> [Vec<f32>; K] {
    let (w, h, nx) = (src.width_px, src.height_px, xs.len());
    let taps = 2 * radius + 1;
    let mut out: [Vec<f32>; K] = std::array::from_fn(|_| vec![0.0f32; h * nx + HL]);
    if nx == 0 || w == 0 {
        return out;
    }
    let off = xs[0];
    let step = if nx > 1 { xs[1] - xs[0] } else { 1 }.max(1);
    debug_assert!(xs.iter().enumerate().all(|(i, &x)| x == off + i * step));
    debug_assert!(ks.iter().all(|k| k.len() == taps));
    // padded row: pad[c] = row[clamp(c - radius, 0, w - 1)]; the output at xs[i] and tap t
    // reads pad[off + t + step * i], i.e. entry (off + t) / step + i of phase (off + t) % step
    // of the padded row: contiguous in i
    let plen = w + 2 * radius;
    let phase_len = plen.div_ceil(step) + HL;
    let mut pad = vec![0.0f32; plen];
    let mut phases = vec![0.0f32; step * phase_len];
    let starts: Vec<usize> = (0..taps)
        .map(|t| {
            let q = off + t;
            (q % step) * phase_len + q / step
        })
        .collect();
    for (ri, row) in src.data.chunks_exact(w).enumerate() {
        pad[..radius].fill(row[0]);
        pad[radius..radius + w].copy_from_slice(row);
        pad[radius + w..].fill(row[w - 1]);
        for (ph, dst) in phases.chunks_exact_mut(phase_len).enumerate() {
            let from = pad.get(ph..).unwrap_or(&[]);
            for (d, &v) in dst.iter_mut().zip(from.iter().step_by(step)) {
                *d = v;
            }
        }
        let base = ri * nx;
        for c0 in (0..nx).step_by(HL) {
            let mut acc = [[-0.0f32; HL]; K];
            for (t, &st) in starts.iter().enumerate() {
                mac_block(&mut acc, &ks, t, &phases[st + c0..st + c0 + HL]);
            }
            store_blocks(&mut out, &acc, base + c0, HL.min(nx - c0));
        }
    }
    out
}

/// One tap of the separable passes: `acc[k][i] += a[i] * ks[k][t]` for every kernel `k` and the
/// [`HL`] inputs `a` of a block (products commute exactly, so the order of factors is free).
#[inline(always)]
fn mac_block<const K: usize>(acc: &mut [[f32; HL]; K], ks: &[&[f32]; K], t: usize, a: &[f32]) {
    for (acck, k) in acc.iter_mut().zip(ks) {
        let kv = k[t];
        for (o, &v) in acck.iter_mut().zip(a) {
            *o += v * kv;
        }
    }
}

/// Writes each kernel's block (first `len` values) at `at` of its output.
#[inline(always)]
fn store_blocks<const K: usize>(
    out: &mut [Vec<f32>; K],
    acc: &[[f32; HL]; K],
    at: usize,
    len: usize,
) {
    for (o, acck) in out.iter_mut().zip(acc) {
        store(&mut o[at..], acck, len);
    }
}

/// Writes the first `len` values of a block to the start of `dst` (a fixed-size copy for whole
/// blocks, which compiles to vector moves instead of a `memcpy` call).
fn store(dst: &mut [f32], block: &[f32; HL], len: usize) {
    if len == HL {
        dst[..HL].copy_from_slice(block);
    } else {
        dst[..len].copy_from_slice(&block[..len]);
    }
}

/// Correlate columns of an `h x nx` buffer (with [`HL`] values of slack after it) with each of
/// the `K` kernels at rows `ys`; outputs `ys.len() x nx`. Each output sums the taps in ascending
/// order from 0.0.
fn vpass<const K: usize>(
    buf: &[f32],
    nx: usize,
    h: usize,
    ks: [&[f32]; K],
    radius: usize,
    ys: &[usize],
) -> [Vec<f32>; K] {
    let mut out: [Vec<f32>; K] = std::array::from_fn(|_| vec![0.0f32; ys.len() * nx]);
    if nx == 0 || h == 0 {
        return out;
    }
    let taps = ks.first().map_or(0, |k| k.len());
    debug_assert!(buf.len() >= h * nx + HL);
    let mut rows = Vec::with_capacity(taps);
    for (oy, &y) in ys.iter().enumerate() {
        rows.clear();
        rows.extend((0..taps).map(|t| (y + t).saturating_sub(radius).min(h - 1) * nx));
        for c0 in (0..nx).step_by(HL) {
            let mut acc = [[0.0f32; HL]; K];
            for (t, &r0) in rows.iter().enumerate() {
                mac_block(&mut acc, &ks, t, &buf[r0 + c0..r0 + c0 + HL]);
            }
            store_blocks(&mut out, &acc, oy * nx + c0, HL.min(nx - c0));
        }
    }
    out
}

/// Grid coordinates (px) sampled every `stride` px, centred in the patch.
pub(crate) fn grid(len: usize, stride: usize) -> Vec<usize> {
    let n = len.div_ceil(stride);
    let used = (n - 1) * stride;
    let off = (len - 1 - used) / 2;
    (0..n).map(|i| off + i * stride).collect()
}

/// Gaussian-smoothed plane sampled on the grid.
pub(crate) fn smooth_on_grid(p: &Plane, sigma: f64, stride: usize) -> Vec<f32> {
    let k = kernels(sigma);
    let xs = grid(p.width_px, stride);
    let ys = grid(p.height_px, stride);
    let [h] = hpass(p, [&k.g0], k.radius, &xs);
    let [v] = vpass(&h, xs.len(), p.height_px, [&k.g0], k.radius, &ys);
    v
}

struct Derivs {
    gx: Vec<f32>,
    gy: Vec<f32>,
    gxx: Vec<f32>,
    gyy: Vec<f32>,
    gxy: Vec<f32>,
    g: Option<Vec<f32>>,
}

fn derivs(p: &Plane, sigma: f64, xs: &[usize], ys: &[usize], want_g: bool) -> Derivs {
    let k = kernels(sigma);
    let (nx, h, r) = (xs.len(), p.height_px, k.radius);
    let [h0, h1, h2] = hpass(p, [&k.g0, &k.g1, &k.g2], r, xs);
    let (gy, gyy, g) = if want_g {
        let [gy, gyy, g] = vpass(&h0, nx, h, [&k.g1, &k.g2, &k.g0], r, ys);
        (gy, gyy, Some(g))
    } else {
        let [gy, gyy] = vpass(&h0, nx, h, [&k.g1, &k.g2], r, ys);
        (gy, gyy, None)
    };
    let [gx, gxy] = vpass(&h1, nx, h, [&k.g0, &k.g1], r, ys);
    let [gxx] = vpass(&h2, nx, h, [&k.g0], r, ys);
    Derivs {
        gx,
        gy,
        gxx,
        gyy,
        gxy,
        g,
    }
}

impl FilterBank {
    /// Checks the bank: at least one scale, every scale in (0, 32] px, 1..=32 orientations.
    pub fn check(&self) -> Result<()> {
        if self.scales_px.is_empty()
            || self
                .scales_px
                .iter()
                .any(|s| !(s.is_finite() && *s > 0.0 && *s <= 32.0))
        {
            return Err(VisionError::InvalidParam {
                field: "scales_px",
                value: format!("{:?}", self.scales_px),
                rule: "non-empty, each in (0, 32] px",
            });
        }
        if self.n_orientations == 0 || self.n_orientations > 32 {
            return Err(VisionError::InvalidParam {
                field: "n_orientations",
                value: self.n_orientations.to_string(),
                rule: "in 1..=32",
            });
        }
        Ok(())
    }

    /// Number of responses per pixel: edge and bar per scale, plus Gaussian and LoG.
    pub fn n_responses(&self) -> usize {
        2 * self.scales_px.len() + 2
    }

    fn angles(&self) -> Vec<(f32, f32)> {
        (0..self.n_orientations)
            .map(|o| {
                let a = o as f64 * std::f64::consts::PI / self.n_orientations as f64;
                (a.cos() as f32, a.sin() as f32)
            })
            .collect()
    }

    /// Steered edge and bar responses of `plane` at scale index `scale`, on the stride grid.
    pub fn oriented(
        &self,
        plane: &Plane,
        scale: usize,
        stride: usize,
    ) -> Result<OrientedResponses> {
        self.check()?;
        let sigma = *self.scales_px.get(scale).ok_or(VisionError::InvalidParam {
            field: "scale",
            value: scale.to_string(),
            rule: "an index into scales_px",
        })?;
        let xs = grid(plane.width_px, stride.max(1));
        let ys = grid(plane.height_px, stride.max(1));
        let d = derivs(plane, sigma, &xs, &ys, false);
        let (s1, s2) = (sigma as f32, (sigma * sigma) as f32);
        let mut edge = Vec::new();
        let mut bar = Vec::new();
        for (c, s) in self.angles() {
            let e = (0..d.gx.len())
                .map(|i| s1 * (c * d.gx[i] + s * d.gy[i]))
                .collect();
            let b = (0..d.gx.len())
                .map(|i| s2 * (c * c * d.gxx[i] + 2.0 * c * s * d.gxy[i] + s * s * d.gyy[i]))
                .collect();
            edge.push(Plane {
                width_px: xs.len(),
                height_px: ys.len(),
                data: e,
            });
            bar.push(Plane {
                width_px: xs.len(),
                height_px: ys.len(),
                data: b,
            });
        }
        Ok(OrientedResponses {
            angles_rad: (0..self.n_orientations)
                .map(|o| o as f64 * std::f64::consts::PI / self.n_orientations as f64)
                .collect(),
            edge,
            bar,
        })
    }

    /// Rotation-invariant responses of an intensity plane on the stride grid, raw (no
    /// normalisation): per scale max |edge| and the bar response of largest magnitude over
    /// orientations, then the Gaussian (largest scale) and the LoG (middle scale).
    pub fn responses(&self, plane: &Plane, stride: usize) -> Result<Responses> {
        self.check()?;
        let stride = stride.max(1);
        let xs = grid(plane.width_px, stride);
        let ys = grid(plane.height_px, stride);
        let n = xs.len() * ys.len();
        let nf = self.n_responses();
        let ns = self.scales_px.len();
        let mut data = vec![0.0f32; n * nf];
        let angles = self.angles();
        let mid = ns / 2;
        let last = ns - 1;
        for (si, &sigma) in self.scales_px.iter().enumerate() {
            let d = derivs(plane, sigma, &xs, &ys, si == last);
            let (s1, s2) = (sigma as f32, (sigma * sigma) as f32);
            // max |edge| and the bar response of largest magnitude over orientations (first
            // orientation wins ties), orientation-major so the pixel loops vectorise
            let (gx, gy) = (&d.gx[..n], &d.gy[..n]);
            let (gxx, gyy, gxy) = (&d.gxx[..n], &d.gyy[..n], &d.gxy[..n]);
            let mut emax = vec![0.0f32; n];
            let mut bbest = vec![0.0f32; n];
            for &(c, s) in &angles {
                let (cc, cs2, ss) = (c * c, 2.0 * c * s, s * s);
                for (i, (em, bb)) in emax.iter_mut().zip(bbest.iter_mut()).enumerate() {
                    let e = (c * gx[i] + s * gy[i]).abs();
                    *em = em.max(e);
                    let b = cc * gxx[i] + cs2 * gxy[i] + ss * gyy[i];
                    *bb = if b.abs() > bb.abs() { b } else { *bb };
                }
            }
            for (i, row) in data.chunks_exact_mut(nf).enumerate() {
                row[si] = s1 * emax[i];
                row[ns + si] = s2 * bbest[i];
                if si == mid {
                    row[2 * ns + 1] = s2 * (gxx[i] + gyy[i]);
                }
            }
            if let Some(g) = d.g {
                for (i, v) in g.iter().enumerate() {
                    data[i * nf + 2 * ns] = *v;
                }
            }
        }
        Ok(Responses {
            nx: xs.len(),
            ny: ys.len(),
            n_features: nf,
            data,
        })
    }
}

/// Varma-Zisserman contrast normalisation of one response vector:
/// F <- F * ln(1 + L / 0.03) / L with L = |F|.
pub fn contrast_normalise(f: &mut [f32]) {
    let l = f.iter().map(|v| v * v).sum::<f32>().sqrt();
    if l > 1e-12 {
        let s = (1.0 + l / 0.03).ln() / l;
        f.iter_mut().for_each(|v| *v *= s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stripes(w: usize, h: usize, angle_rad: f64, period_px: f64) -> Plane {
        let (c, s) = (angle_rad.cos(), angle_rad.sin());
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let u = x as f64 * c + y as f64 * s;
                data.push((0.5 + 0.4 * (2.0 * std::f64::consts::PI * u / period_px).sin()) as f32);
            }
        }
        Plane {
            width_px: w,
            height_px: h,
            data,
        }
    }

    /// Per-pixel horizontal correlation (the reference for the vectorised [`hpass`]).
    fn hpass_ref(src: &Plane, k: &[f32], radius: usize, xs: &[usize]) -> Vec<f32> {
        let w = src.width_px;
        let mut out = Vec::with_capacity(src.height_px * xs.len());
        for row in src.data.chunks_exact(w) {
            for &x in xs {
                let v = k
                    .iter()
                    .enumerate()
                    .map(|(t, kv)| {
                        let xi = (x + t).saturating_sub(radius).min(w - 1);
                        row[xi] * kv
                    })
                    .sum();
                out.push(v);
            }
        }
        out
    }

    /// Per-row vertical correlation (the reference for the register-blocked [`vpass`]).
    fn vpass_ref(
        buf: &[f32],
        nx: usize,
        h: usize,
        k: &[f32],
        radius: usize,
        ys: &[usize],
    ) -> Vec<f32> {
        let mut out = vec![0.0f32; ys.len() * nx];
        for (oy, &y) in ys.iter().enumerate() {
            let orow = &mut out[oy * nx..(oy + 1) * nx];
            for (t, kv) in k.iter().enumerate() {
                let yi = (y + t).saturating_sub(radius).min(h - 1);
                let irow = &buf[yi * nx..(yi + 1) * nx];
                orow.iter_mut().zip(irow).for_each(|(o, i)| *o += kv * i);
            }
        }
        out
    }

    #[test]
    fn blocked_vpass_is_bit_identical_to_row_sweeps() {
        let mut state = 999u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for (nx, h) in [(1usize, 1usize), (3, 2), (17, 5), (60, 80), (9, 40)] {
            let mut buf: Vec<f32> = (0..nx * h).map(|_| next()).collect();
            buf.extend([0.0; HL]);
            for sigma in [0.5, 1.0, 4.0] {
                let k = kernels(sigma);
                for stride in [1usize, 2, 3] {
                    let ys = grid(h, stride);
                    let [a, b] = vpass(&buf, nx, h, [&k.g1, &k.g2], k.radius, &ys);
                    for (got, kern) in [(a, &k.g1), (b, &k.g2)] {
                        let want = vpass_ref(&buf, nx, h, kern, k.radius, &ys);
                        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(
                            bits(&got),
                            bits(&want),
                            "{nx}x{h} sigma {sigma} stride {stride}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn vectorised_hpass_is_bit_identical_to_per_pixel_sums() {
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for (w, h) in [(1usize, 1usize), (3, 2), (17, 5), (120, 8), (40, 9)] {
            let data = (0..w * h).map(|_| next()).collect();
            let p = Plane {
                width_px: w,
                height_px: h,
                data,
            };
            for sigma in [0.5, 1.0, 2.0, 4.0] {
                let k = kernels(sigma);
                for stride in [1usize, 2, 3, 5] {
                    let xs = grid(w, stride);
                    let [a, b, c] = hpass(&p, [&k.g0, &k.g1, &k.g2], k.radius, &xs);
                    for (got, kern) in [(a, &k.g0), (b, &k.g1), (c, &k.g2)] {
                        let want = hpass_ref(&p, kern, k.radius, &xs);
                        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(got.len(), want.len() + HL);
                        assert_eq!(
                            bits(&got[..want.len()]),
                            bits(&want),
                            "{w}x{h} sigma {sigma} stride {stride}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn constant_image_gives_zero_edge_and_bar_responses() {
        let p = Plane::filled(40, 30, 0.7);
        let bank = FilterBank::default();
        let r = bank.responses(&p, 1).unwrap();
        let ns = bank.scales_px.len();
        for iy in 0..r.ny {
            for ix in 0..r.nx {
                let v = r.at(ix, iy);
                for (f, x) in v.iter().take(2 * ns).enumerate() {
                    assert!(x.abs() < 1e-5, "response {f} = {x}");
                }
                assert!(v[2 * ns + 1].abs() < 1e-5, "LoG = {}", v[2 * ns + 1]);
                assert!((v[2 * ns] - 0.7).abs() < 1e-5, "Gaussian = {}", v[2 * ns]);
            }
        }
    }

    #[test]
    fn ramp_derivative_is_its_slope() {
        let (w, h) = (40, 40);
        let data = (0..h)
            .flat_map(|_| (0..w).map(|x| 0.01 * x as f32))
            .collect();
        let p = Plane {
            width_px: w,
            height_px: h,
            data,
        };
        let bank = FilterBank {
            scales_px: vec![2.0],
            n_orientations: 6,
        };
        let o = bank.oriented(&p, 0, 1).unwrap();
        // centre pixel, orientation 0 (x): sigma * slope
        let v = o.edge[0].at(20, 20);
        assert!((v - 2.0 * 0.01).abs() < 1e-5, "edge {v}");
        let v90 = o.edge[3].at(20, 20);
        assert!(v90.abs() < 1e-5, "edge at 90 deg {v90}");
    }

    #[test]
    fn stripes_peak_at_matching_orientation() {
        let bank = FilterBank::default();
        for (o, &angle) in [0.0f64, 30.0, 60.0, 90.0, 120.0, 150.0].iter().enumerate() {
            let p = stripes(64, 64, angle.to_radians(), 8.0);
            let r = bank.oriented(&p, 1, 1).unwrap();
            // mean |response| in the interior per orientation
            let score = |planes: &Vec<Plane>| -> Vec<f32> {
                planes
                    .iter()
                    .map(|pl| {
                        let mut s = 0.0;
                        for y in 16..48 {
                            for x in 16..48 {
                                s += pl.at(x, y).abs();
                            }
                        }
                        s
                    })
                    .collect()
            };
            for planes in [&r.edge, &r.bar] {
                let sc = score(planes);
                let best = sc
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .unwrap()
                    .0;
                assert_eq!(best, o, "stripes at {angle} deg: scores {sc:?}");
                // clear peak: the orthogonal orientation responds much less
                let orth = sc[(o + 3) % 6];
                assert!(orth < 0.1 * sc[o], "orthogonal {orth} vs peak {}", sc[o]);
            }
        }
    }

    #[test]
    fn invalid_banks_are_rejected() {
        let b = FilterBank {
            scales_px: vec![],
            n_orientations: 6,
        };
        assert!(matches!(
            b.check(),
            Err(VisionError::InvalidParam {
                field: "scales_px",
                ..
            })
        ));
        let b = FilterBank {
            scales_px: vec![1.0, f64::NAN],
            n_orientations: 6,
        };
        assert!(b.check().is_err());
        let b = FilterBank {
            scales_px: vec![1.0],
            n_orientations: 0,
        };
        assert!(matches!(
            b.check(),
            Err(VisionError::InvalidParam {
                field: "n_orientations",
                ..
            })
        ));
    }

    #[test]
    fn contrast_normalisation_compresses() {
        let mut a = [3.0f32, 4.0];
        contrast_normalise(&mut a);
        let l = (a[0] * a[0] + a[1] * a[1]).sqrt();
        assert!((l - (1.0f32 + 5.0 / 0.03).ln()).abs() < 1e-4);
        assert!((a[0] / a[1] - 0.75).abs() < 1e-6);
    }
}
