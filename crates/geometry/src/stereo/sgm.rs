//! Semi-global matching (Hirschmüller 2008) with a census-transform cost.
//!
//! Steps: census transform of both images (window `census_width x census_height`, up to 64
//! bits) → Hamming cost volume `C[y][x][d]` (u8) → path aggregation
//! `L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d±1) + P1, min_k L_r(p-r, k) + P2) - min_k L_r(p-r, k)`
//! along 4 or 8 directions → winner takes all on the summed cost, with a uniqueness ratio,
//! parabola sub-pixel refinement, a left-right consistency check (the right disparity is read
//! from the same summed cost, as in OpenCV's SGBM) and a speckle filter.
//!
//! Layout of the work (all integer, so any thread count gives the same map):
//! - Path costs are `u8` (32 AVX2 lanes) whenever `census bits + P2 <= 255`, which bounds every
//!   `L_r` so the arithmetic stays exact; otherwise `u16`. Results equal the straightforward
//!   `i16` formulation bit for bit (tested against it in `sgm_reference.rs`).
//! - 4 paths: the vertical paths run over 128-column strips in parallel (top-down and bottom-up
//!   volumes); 8 paths: the top-down and bottom-up path triples (vertical + diagonals) run as
//!   two tasks, summed into `u16` volumes.
//! - A row-parallel final pass runs both horizontal paths of a row (interleaved, so their
//!   dependency chains overlap) and reduces each pixel at once: sum with the vertical volumes
//!   packed as `cost << bits | d` keys (one unsigned minimum gives the cost and the smallest
//!   winning disparity; also for the right image's winners), uniqueness, sub-pixel and the
//!   left-right check. The summed cost volume is never stored or re-read.
//! - The speckle filter flood-fills row bands in parallel and merges regions across band edges.
//!
//! Kernels are written as safe, block-structured Rust that LLVM vectorises; each is compiled
//! twice (baseline and AVX2 + POPCNT, chosen at run time) with identical integer results.

use image::GrayImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{check_param, GeometryError, Result};
use crate::stereo::DisparityMap;

/// Parameters of the semi-global matcher.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SgmParams {
    /// Number of disparities searched: the range is `[0, num_disparities)` px.
    pub num_disparities: usize,
    /// Census window width (px, odd): the matching block width.
    pub census_width: usize,
    /// Census window height (px, odd): the matching block height.
    pub census_height: usize,
    /// Aggregation paths: 4 (horizontal and vertical) or 8 (plus diagonals).
    pub paths: usize,
    /// Penalty for a 1-px disparity change between neighbours (census bits).
    pub p1: u16,
    /// Penalty for larger disparity jumps (census bits).
    pub p2: u16,
    /// Uniqueness margin (%): the best cost must beat every non-adjacent disparity by this much; 0 disables.
    pub uniqueness_pct: u32,
    /// Maximum left-right disparity difference (px); negative disables the check.
    pub lr_max_diff_px: i32,
    /// Regions of similar disparity up to this size (px) are removed as speckles; 0 disables.
    pub speckle_max_size_px: usize,
    /// Maximum disparity step (px) inside one speckle region.
    pub speckle_range_px: f32,
    /// Parabola sub-pixel refinement.
    pub subpixel: bool,
}

impl Default for SgmParams {
    fn default() -> Self {
        Self {
            num_disparities: 64,
            census_width: 9,
            census_height: 7,
            paths: 4,
            p1: 10,
            p2: 120,
            uniqueness_pct: 5,
            lr_max_diff_px: 1,
            speckle_max_size_px: 100,
            speckle_range_px: 2.0,
            subpixel: true,
        }
    }
}

impl SgmParams {
    /// Sets the number of disparities.
    pub fn num_disparities(mut self, n: usize) -> Self {
        self.num_disparities = n;
        self
    }

    /// Sets the census (block) window size (px, odd).
    pub fn block_size(mut self, width: usize, height: usize) -> Self {
        self.census_width = width;
        self.census_height = height;
        self
    }

    /// Sets the number of aggregation paths (4 or 8).
    pub fn paths(mut self, paths: usize) -> Self {
        self.paths = paths;
        self
    }

    /// Sets the uniqueness margin (%): a winner within this much of a non-adjacent disparity's
    /// cost is left invalid (0 disables).
    pub fn uniqueness_pct(mut self, pct: u32) -> Self {
        self.uniqueness_pct = pct;
        self
    }

    /// Checks every field, naming the offending one.
    pub fn check(&self) -> Result<()> {
        check_param(
            (2..=256).contains(&self.num_disparities),
            "num_disparities",
            self.num_disparities as f64,
            "in [2, 256]",
        )?;
        for (field, v) in [
            ("census_width", self.census_width),
            ("census_height", self.census_height),
        ] {
            check_param(v % 2 == 1 && v >= 3, field, v as f64, "odd and >= 3")?;
        }
        check_param(
            self.census_width * self.census_height <= 65,
            "census_width",
            self.census_width as f64,
            "such that census_width * census_height - 1 <= 64 bits",
        )?;
        check_param(
            self.paths == 4 || self.paths == 8,
            "paths",
            self.paths as f64,
            "4 or 8",
        )?;
        check_param(self.p1 >= 1, "p1", f64::from(self.p1), ">= 1")?;
        check_param(
            self.p2 > self.p1 && self.p2 <= 1000,
            "p2",
            f64::from(self.p2),
            "> p1 and <= 1000",
        )?;
        check_param(
            self.uniqueness_pct < 100,
            "uniqueness_pct",
            f64::from(self.uniqueness_pct),
            "< 100",
        )?;
        check_param(
            self.speckle_range_px.is_finite() && self.speckle_range_px >= 0.0,
            "speckle_range_px",
            f64::from(self.speckle_range_px),
            "finite and >= 0",
        )?;
        Ok(())
    }
}

/// Semi-global matcher holding reusable buffers (allocation happens only when the image size changes).
///
/// ```
/// use image::GrayImage;
/// use slipmap_geometry::stereo::{SgmMatcher, SgmParams};
/// // A random texture shifted by 5 px.
/// let mut s = 12345u32;
/// let tex: Vec<u8> = (0..(80 * 40)).map(|_| { s = s.wrapping_mul(1103515245).wrapping_add(12345); (s >> 24) as u8 }).collect();
/// let left = GrayImage::from_fn(64, 32, |x, y| image::Luma([tex[(y * 80 + x + 5) as usize]]));
/// let right = GrayImage::from_fn(64, 32, |x, y| image::Luma([tex[(y * 80 + x + 10) as usize]]));
/// let mut m = SgmMatcher::new(SgmParams::default().num_disparities(16)).unwrap();
/// let disp = m.compute(&left, &right).unwrap();
/// assert!((disp.get(40, 16).unwrap() - 5.0).abs() < 0.5);
/// ```
#[derive(Debug, Clone)]
pub struct SgmMatcher {
    params: SgmParams,
    census_l: Vec<u64>,
    census_r: Vec<u64>,
    cost: Vec<u8>,
    /// Top-down / bottom-up path volumes (strip-major), `u8` or `u16` by [`path_fits_u8`] and paths.
    td_u8: Vec<u8>,
    bu_u8: Vec<u8>,
    td_u16: Vec<u16>,
    bu_u16: Vec<u16>,
    labels: Vec<u32>,
    isa: Isa,
}

/// Instruction set the kernels run with, chosen once at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    /// Portable code (SSE2 on x86-64).
    Baseline,
    /// AVX2 + POPCNT kernels; only ever set after run-time detection of both features.
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Isa {
    fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("popcnt") {
            return Isa::Avx2;
        }
        Isa::Baseline
    }
}

/// Defines `$name(isa, args..)` running the `#[inline(always)]` body `$body` compiled either for
/// the baseline target or, when `isa` is [`Isa::Avx2`], with AVX2 + POPCNT enabled (same integer
/// arithmetic, so the results are identical).
macro_rules! multiversion {
    ($name:ident, $avx2:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code, clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,popcnt")]
        unsafe fn $avx2($($arg: $ty),*) {
            $body($($arg),*)
        }

        #[allow(clippy::too_many_arguments)]
        fn $name(isa: Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if isa == Isa::Avx2 {
                // SAFETY: `Isa::Avx2` is only produced by `Isa::detect`, after
                // `is_x86_feature_detected!` confirmed that this CPU supports both "avx2" and
                // "popcnt", the features enabled on the callee; the callee has no other
                // preconditions (it is the safe body below compiled with those features).
                #[allow(unsafe_code)]
                unsafe {
                    $avx2($($arg),*)
                };
                return;
            }
            let _ = isa;
            $body($($arg),*)
        }
    };
}

impl SgmMatcher {
    /// A matcher with checked parameters.
    pub fn new(params: SgmParams) -> Result<Self> {
        params.check()?;
        Ok(Self {
            params,
            census_l: Vec::new(),
            census_r: Vec::new(),
            cost: Vec::new(),
            td_u8: Vec::new(),
            bu_u8: Vec::new(),
            td_u16: Vec::new(),
            bu_u16: Vec::new(),
            labels: Vec::new(),
            isa: Isa::detect(),
        })
    }

    /// The matcher's parameters.
    pub fn params(&self) -> &SgmParams {
        &self.params
    }

    /// Computes the left disparity map (px, `NaN` invalid) of a rectified grey pair.
    pub fn compute(&mut self, left: &GrayImage, right: &GrayImage) -> Result<DisparityMap> {
        if left.dimensions() != right.dimensions() {
            return Err(GeometryError::SizeMismatch {
                left_w: left.width(),
                left_h: left.height(),
                right_w: right.width(),
                right_h: right.height(),
            });
        }
        let p = self.params;
        let (w, h) = (left.width() as usize, left.height() as usize);
        let nd = p.num_disparities;
        if w <= nd + p.census_width || h < p.census_height {
            return Err(GeometryError::ImageTooSmall {
                width: left.width(),
                height: left.height(),
                num_disparities: nd,
                window: p.census_width,
            });
        }
        resize(&mut self.census_l, w * h, 0);
        resize(&mut self.census_r, w * h, 0);
        let isa = self.isa;
        rayon::join(
            || {
                census(
                    isa,
                    left,
                    p.census_width,
                    p.census_height,
                    &mut self.census_l,
                )
            },
            || {
                census(
                    isa,
                    right,
                    p.census_width,
                    p.census_height,
                    &mut self.census_r,
                )
            },
        );
        resize(&mut self.cost, w * h * nd, 0);
        cost_volume(isa, &self.census_l, &self.census_r, w, nd, &mut self.cost);
        let mut disp = vec![f32::NAN; w * h];
        let cost = &self.cost;
        let (td8, bu8) = (&mut self.td_u8, &mut self.bu_u8);
        let (td16, bu16) = (&mut self.td_u16, &mut self.bu_u16);
        match (p.paths == 8, path_fits_u8(&p)) {
            (false, true) => match_4_paths::<u8>(isa, cost, w, h, &p, td8, bu8, &mut disp),
            (false, false) => match_4_paths::<u16>(isa, cost, w, h, &p, td16, bu16, &mut disp),
            (true, true) => match_8_paths::<u8>(isa, cost, w, h, &p, td16, bu16, &mut disp),
            (true, false) => match_8_paths::<u16>(isa, cost, w, h, &p, td16, bu16, &mut disp),
        }
        if p.speckle_max_size_px > 0 {
            filter_speckles(
                &mut disp,
                w,
                h,
                p.speckle_max_size_px,
                p.speckle_range_px,
                &mut self.labels,
                SPECKLE_BANDS,
            );
        }
        // Every value is NaN or a finite disparity >= 0 (sub-pixel offsets only apply for d >= 1).
        Ok(DisparityMap::from_checked_vec(w, h, disp))
    }
}

fn resize<T: Copy>(v: &mut Vec<T>, n: usize, fill: T) {
    if v.len() != n {
        v.clear();
        v.resize(n, fill);
    }
}

/// Census transform: bit set when the neighbour is darker than the centre; borders replicate.
fn census(isa: Isa, img: &GrayImage, cw: usize, ch: usize, out: &mut [u64]) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let rx = cw / 2;
    let ry = ch / 2;
    let raw = img.as_raw();
    // Rows padded left and right by rx replicated pixels.
    let pw = w + 2 * rx;
    let mut padded = vec![0u8; pw * h];
    for (y, prow) in padded.chunks_exact_mut(pw).enumerate() {
        let row = &raw[y * w..(y + 1) * w];
        prow[rx..rx + w].copy_from_slice(row);
        let (first, last) = (row[0], row[w - 1]);
        prow[..rx].fill(first);
        prow[rx + w..].fill(last);
    }
    let offsets: Vec<(usize, usize)> = (0..ch)
        .flat_map(|dy| (0..cw).map(move |dx| (dy, dx)))
        .filter(|&(dy, dx)| !(dy == ry && dx == rx))
        .collect();
    out.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0u8; w],
        |byte, (y, orow)| census_row(isa, &padded, pw, h, y, rx, ry, &offsets, byte, orow),
    );
}

multiversion!(
    census_row,
    census_row_avx2,
    census_row_impl,
    (
        padded: &[u8],
        pw: usize,
        h: usize,
        y: usize,
        rx: usize,
        ry: usize,
        offsets: &[(usize, usize)],
        byte: &mut [u8],
        orow: &mut [u64]
    )
);

/// One census row; `padded` rows are `pw` wide with `rx` replicated pixels each side.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn census_row_impl(
    padded: &[u8],
    pw: usize,
    h: usize,
    y: usize,
    rx: usize,
    ry: usize,
    offsets: &[(usize, usize)],
    byte: &mut [u8],
    orow: &mut [u64],
) {
    let w = orow.len();
    orow.fill(0);
    let centre = &padded[y * pw + rx..y * pw + rx + w];
    // Eight comparisons at a time into a byte (16/32 lanes per SSE2/AVX2 op), then into the u64.
    for group in offsets.chunks(8) {
        byte.fill(0);
        for &(dy, dx) in group {
            let ys = (y + dy).saturating_sub(ry).min(h - 1);
            let nb = &padded[ys * pw + dx..ys * pw + dx + w];
            for ((b, c), n) in byte.iter_mut().zip(centre).zip(nb) {
                *b = (*b << 1) | u8::from(n < c);
            }
        }
        let shift = group.len() as u32;
        for (o, b) in orow.iter_mut().zip(byte.iter()) {
            *o = (*o << shift) | u64::from(*b);
        }
    }
}

/// Hamming cost volume `[y][x][d]`; right pixels left of the image are clamped to column 0.
fn cost_volume(isa: Isa, cl: &[u64], cr: &[u64], w: usize, nd: usize, cost: &mut [u8]) {
    cost.par_chunks_mut(w * nd).enumerate().for_each_init(
        || vec![0u64; w + nd],
        |rrev, (y, crow)| {
            let l = &cl[y * w..(y + 1) * w];
            let r = &cr[y * w..(y + 1) * w];
            // Reversed right row: r[x - d] = rrev[w - 1 - x + d], contiguous in d; columns left of
            // the image replicate column 0.
            for (i, v) in rrev.iter_mut().enumerate() {
                *v = r[(w - 1).saturating_sub(i)];
            }
            cost_row(isa, l, rrev, w, nd, crow);
        },
    );
}

multiversion!(
    cost_row,
    cost_row_avx2,
    cost_row_impl,
    (l: &[u64], rrev: &[u64], w: usize, nd: usize, crow: &mut [u8])
);

#[inline(always)]
fn cost_row_impl(l: &[u64], rrev: &[u64], w: usize, nd: usize, crow: &mut [u8]) {
    for (x, out) in crow.chunks_exact_mut(nd).enumerate() {
        let c = l[x];
        let win = &rrev[w - 1 - x..w - 1 - x + nd];
        for (o, rv) in out.iter_mut().zip(win) {
            *o = (c ^ rv).count_ones() as u8;
        }
    }
}

/// Columns per vertical-path strip (4 paths): strips are independent tasks for rayon.
const STRIP_W: usize = 128;

/// Element type of one path's costs `L_r`: `u8` when `census bits + P2 <= 255` (then every
/// value fits, so the arithmetic is exact and 32 lanes fit an AVX2 register), else `u16`.
trait PathCost: Copy + Ord + Send + Sync + Into<u16> {
    /// Largest value (initial state of never-written buffers).
    const MAX: Self;
    /// A census cost (bits).
    fn from_cost(c: u8) -> Self;
    /// A penalty; callers ensure that it fits.
    fn from_penalty(p: u16) -> Self;
    /// Saturating addition.
    fn sat_add(self, o: Self) -> Self;
    /// Addition that callers ensure does not overflow.
    fn add(self, o: Self) -> Self;
    /// Subtraction that callers ensure does not underflow.
    fn sub(self, o: Self) -> Self;
}

/// `PathCost` for an unsigned type: `from_cost` and `from_penalty` as given, the rest the
/// type's own saturating / wrapping arithmetic.
macro_rules! path_cost {
    ($t:ty, |$c:ident| $from_cost:expr, |$p:ident| $from_penalty:expr) => {
        impl PathCost for $t {
            const MAX: Self = <$t>::MAX;
            #[inline(always)]
            fn from_cost($c: u8) -> Self {
                $from_cost
            }
            #[inline(always)]
            fn from_penalty($p: u16) -> Self {
                $from_penalty
            }
            #[inline(always)]
            fn sat_add(self, o: Self) -> Self {
                self.saturating_add(o)
            }
            #[inline(always)]
            fn add(self, o: Self) -> Self {
                self.wrapping_add(o)
            }
            #[inline(always)]
            fn sub(self, o: Self) -> Self {
                self.wrapping_sub(o)
            }
        }
    };
}

path_cost!(u8, |c| c, |p| p.min(255) as u8);
path_cost!(u16, |c| u16::from(c), |p| p);

/// Sub-pixel offset (px, within +-0.5) of the minimum of the parabola through the costs
/// `(a, b, c)` at disparities `d - 1, d, d + 1`; 0 when they do not curve upwards.
#[inline(always)]
pub(super) fn parabola_offset(a: f32, b: f32, c: f32) -> f32 {
    let denom = a + c - 2.0 * b;
    if denom > 0.0 {
        ((a - c) / (2.0 * denom)).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// Whether `u8` path costs are exact: every `L_r` lies in `[0, census bits + P2]`.
fn path_fits_u8(p: &SgmParams) -> bool {
    (p.census_width * p.census_height - 1) + usize::from(p.p2) <= usize::from(u8::MAX)
}

/// Starts a path: `L_r = C`. `out` receives the nd values; returns their minimum.
#[inline(always)]
fn init_path<T: PathCost>(c: &[u8], out: &mut [T]) -> T {
    let mut m = T::MAX;
    for (o, &ci) in out[..c.len()].iter_mut().zip(c) {
        *o = T::from_cost(ci);
        m = m.min(*o);
    }
    m
}

/// Padding (entries) each side of a pixel's path-state array; pads hold `T::MAX`, so the
/// `d ± 1` neighbours of the end disparities never win a minimum and every loop runs over all nd.
const PAD: usize = 8;

/// One SGM recurrence step over all `n = c.len()` disparities from the previous pixel's padded
/// costs `prev_padded` (`PAD` entries each side, minimum `prev_min`):
/// `out[d] = C[d] + min(prev[d], prev[d±1] + P1, prev_min + P2) - prev_min`. Returns `min(out)`.
/// Exact for [`PathCost`] types chosen by [`path_fits_u8`] (only pads saturate).
#[inline(always)]
fn step_path<T: PathCost>(
    c: &[u8],
    prev_padded: &[T],
    prev_min: T,
    p1: T,
    p2: T,
    out: &mut [T],
) -> T {
    step_core::<T, false>(c, prev_padded, prev_min, p1, p2, out, &mut [])
}

/// [`step_path`] that also stores the new costs into `mirror` (same length as `out`).
#[inline(always)]
fn step_path_mirror<T: PathCost>(
    c: &[u8],
    prev_padded: &[T],
    prev_min: T,
    p1: T,
    p2: T,
    out: &mut [T],
    mirror: &mut [T],
) -> T {
    step_core::<T, true>(c, prev_padded, prev_min, p1, p2, out, mirror)
}

#[inline(always)]
fn step_core<T: PathCost, const MIRROR: bool>(
    c: &[u8],
    prev_padded: &[T],
    prev_min: T,
    p1: T,
    p2: T,
    out: &mut [T],
    mirror: &mut [T],
) -> T {
    // Blocks of L lanes through local arrays, which LLVM turns into full-width vector code
    // (a plain loop over an unknown n gets a narrow vectorisation factor).
    const L: usize = 32;
    let n = c.len();
    let big = prev_min.sat_add(p2);
    let pl = &prev_padded[PAD - 1..PAD - 1 + n];
    let pc = &prev_padded[PAD..PAD + n];
    let pr = &prev_padded[PAD + 1..PAD + 1 + n];
    let out = &mut out[..n];
    let lane = |ci: u8, l: T, cm: T, r: T| {
        let v = cm.min(l.sat_add(p1)).min(r.sat_add(p1)).min(big);
        T::from_cost(ci).add(v.sub(prev_min))
    };
    let full = n / L * L;
    let mirror = if MIRROR { &mut mirror[..n] } else { mirror };
    let mut mv = [T::MAX; L];
    for (blk, ((((ob, cb), lb), mb), rb)) in out[..full]
        .chunks_exact_mut(L)
        .zip(c.chunks_exact(L))
        .zip(pl.chunks_exact(L))
        .zip(pc.chunks_exact(L))
        .zip(pr.chunks_exact(L))
        .enumerate()
    {
        let mut o = [T::MAX; L];
        for (i, v) in o.iter_mut().enumerate() {
            *v = lane(cb[i], lb[i], mb[i], rb[i]);
        }
        for (m, &v) in mv.iter_mut().zip(&o) {
            *m = (*m).min(v);
        }
        ob.copy_from_slice(&o);
        if MIRROR {
            mirror[blk * L..(blk + 1) * L].copy_from_slice(&o);
        }
    }
    let mut m = T::MAX;
    for &v in &mv {
        m = m.min(v);
    }
    for i in full..n {
        let v = lane(c[i], pl[i], pc[i], pr[i]);
        out[i] = v;
        if MIRROR {
            mirror[i] = v;
        }
        m = m.min(v);
    }
    m
}

/// Defines `$name::<G>(isa, args..)` like [`multiversion`], for generic bodies.
macro_rules! multiversion_generic {
    ($name:ident, $avx2:ident, $body:ident, [$($g:tt)*], [$($gn:ident),*], ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code, clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,popcnt")]
        unsafe fn $avx2<$($g)*>($($arg: $ty),*) {
            $body::<$($gn),*>($($arg),*)
        }

        #[allow(clippy::too_many_arguments)]
        fn $name<$($g)*>(isa: Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if isa == Isa::Avx2 {
                // SAFETY: `Isa::Avx2` is only produced by `Isa::detect`, after
                // `is_x86_feature_detected!` confirmed that this CPU supports both "avx2" and
                // "popcnt", the features enabled on the callee; the callee has no other
                // preconditions (it is the safe body below compiled with those features).
                #[allow(unsafe_code)]
                unsafe {
                    $avx2::<$($gn),*>($($arg),*)
                };
                return;
            }
            let _ = isa;
            $body::<$($gn),*>($($arg),*)
        }
    };
}

/// Per-task path state of a vertical strip: previous / current padded arrays and minima.
struct StripBufs<T> {
    prev: Vec<T>,
    cur: Vec<T>,
    min_prev: Vec<T>,
    min_cur: Vec<T>,
}

impl<T: PathCost> StripBufs<T> {
    fn new() -> Self {
        Self {
            prev: Vec::new(),
            cur: Vec::new(),
            min_prev: Vec::new(),
            min_cur: Vec::new(),
        }
    }

    /// Sizes for `sw` columns of `nd` disparities, pads at `T::MAX`.
    fn prepare(&mut self, sw: usize, nd: usize) {
        let n = sw * (nd + 2 * PAD);
        for v in [&mut self.prev, &mut self.cur] {
            v.clear();
            v.resize(n, T::MAX);
        }
        for v in [&mut self.min_prev, &mut self.min_cur] {
            v.clear();
            v.resize(sw, T::MAX);
        }
    }
}

multiversion_generic!(
    vertical_strip,
    vertical_strip_avx2,
    vertical_strip_impl,
    [T: PathCost],
    [T],
    (
        cost: &[u8],
        w: usize,
        h: usize,
        nd: usize,
        x0: usize,
        p1: T,
        p2: T,
        backward: bool,
        out: &mut [T],
        bufs: &mut StripBufs<T>
    )
);

/// The vertical path top-down (or bottom-up when `backward`) over the column strip starting at
/// `x0`, written to `out[y][xs][d]` (`out.len() / (h * nd)` columns).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn vertical_strip_impl<T: PathCost>(
    cost: &[u8],
    w: usize,
    h: usize,
    nd: usize,
    x0: usize,
    p1: T,
    p2: T,
    backward: bool,
    out: &mut [T],
    bufs: &mut StripBufs<T>,
) {
    let sw = out.len() / (h * nd);
    let st = nd + 2 * PAD;
    bufs.prepare(sw, nd);
    let rl = sw * nd;
    for k in 0..h {
        let y = if backward { h - 1 - k } else { k };
        let crow = &cost[(y * w + x0) * nd..(y * w + x0 + sw) * nd];
        let orow = &mut out[y * rl..(y + 1) * rl];
        let StripBufs {
            prev,
            cur,
            min_prev,
            min_cur,
        } = &mut *bufs;
        for xs in 0..sw {
            let c = &crow[xs * nd..(xs + 1) * nd];
            let inner = xs * st + PAD..xs * st + PAD + nd;
            let o = &mut orow[xs * nd..(xs + 1) * nd];
            min_cur[xs] = if k == 0 {
                let m = init_path(c, o);
                cur[inner].copy_from_slice(o);
                m
            } else {
                step_path_mirror(
                    c,
                    &prev[xs * st..(xs + 1) * st],
                    min_prev[xs],
                    p1,
                    p2,
                    &mut cur[inner],
                    o,
                )
            };
        }
        std::mem::swap(&mut bufs.prev, &mut bufs.cur);
        std::mem::swap(&mut bufs.min_prev, &mut bufs.min_cur);
    }
}

multiversion_generic!(
    diagonal_pass,
    diagonal_pass_avx2,
    diagonal_pass_impl,
    [T: PathCost],
    [T],
    (
        cost: &[u8],
        w: usize,
        nd: usize,
        p1: T,
        p2: T,
        backward: bool,
        out: &mut [u16]
    )
);

/// 8 paths: the vertical and the two diagonal paths top-down (or bottom-up when `backward`),
/// summed into `out[y][x][d]`.
#[inline(always)]
fn diagonal_pass_impl<T: PathCost>(
    cost: &[u8],
    w: usize,
    nd: usize,
    p1: T,
    p2: T,
    backward: bool,
    out: &mut [u16],
) {
    let h = out.len() / (w * nd);
    let n = w * nd;
    let st = nd + 2 * PAD;
    let ns = w * st;
    let mut prev = [vec![T::MAX; ns], vec![T::MAX; ns], vec![T::MAX; ns]];
    let mut cur = [vec![T::MAX; ns], vec![T::MAX; ns], vec![T::MAX; ns]];
    let mut min_prev = [vec![T::MAX; w], vec![T::MAX; w], vec![T::MAX; w]];
    let mut min_cur = [vec![T::MAX; w], vec![T::MAX; w], vec![T::MAX; w]];
    for k in 0..h {
        let y = if backward { h - 1 - k } else { k };
        let crow = &cost[y * n..(y + 1) * n];
        for x in 0..w {
            let c = &crow[x * nd..(x + 1) * nd];
            let r = x * st + PAD..x * st + PAD + nd;
            // Path 0 from (x, y -+ 1), path 1 from (x - 1, ..), path 2 from (x + 1, ..).
            for (i, src) in [Some(x), x.checked_sub(1), (x + 1 < w).then_some(x + 1)]
                .into_iter()
                .enumerate()
            {
                min_cur[i][x] = match src {
                    Some(sx) if k > 0 => step_path(
                        c,
                        &prev[i][sx * st..(sx + 1) * st],
                        min_prev[i][sx],
                        p1,
                        p2,
                        &mut cur[i][r.clone()],
                    ),
                    _ => init_path(c, &mut cur[i][r.clone()]),
                };
            }
            let o = &mut out[y * n + x * nd..y * n + (x + 1) * nd];
            for (((oi, &a), &b), &cc) in o
                .iter_mut()
                .zip(&cur[0][r.clone()])
                .zip(&cur[1][r.clone()])
                .zip(&cur[2][r])
            {
                *oi = a.into() + b.into() + cc.into();
            }
        }
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut min_prev, &mut min_cur);
    }
}

/// A summed cost and its disparity packed as `cost << shift | d` (`shift` = bits of `nd - 1`), so
/// one unsigned minimum finds the best cost and, among equal costs, the smallest disparity.
trait SelKey: Copy + Ord + Send + Sync {
    /// Larger than every packed key.
    const MAX: Self;
    /// Packs a summed cost and a disparity.
    fn pack(cost: u16, d: u16, shift: u32) -> Self;
    /// The summed cost.
    fn cost(self, shift: u32) -> u32;
    /// The disparity.
    fn disp(self, mask: u32) -> u32;
    /// All ones when `hide`, else unchanged (branch-free).
    fn hide_if(self, hide: bool) -> Self;
}

impl SelKey for u16 {
    const MAX: Self = u16::MAX;
    #[inline(always)]
    fn pack(cost: u16, d: u16, shift: u32) -> Self {
        (cost << shift) | d
    }
    #[inline(always)]
    fn cost(self, shift: u32) -> u32 {
        u32::from(self >> shift)
    }
    #[inline(always)]
    fn disp(self, mask: u32) -> u32 {
        u32::from(self) & mask
    }
    #[inline(always)]
    fn hide_if(self, hide: bool) -> Self {
        self | 0u16.wrapping_sub(u16::from(hide))
    }
}

impl SelKey for u32 {
    const MAX: Self = u32::MAX;
    #[inline(always)]
    fn pack(cost: u16, d: u16, shift: u32) -> Self {
        (u32::from(cost) << shift) | u32::from(d)
    }
    #[inline(always)]
    fn cost(self, shift: u32) -> u32 {
        self >> shift
    }
    #[inline(always)]
    fn disp(self, mask: u32) -> u32 {
        self & mask
    }
    #[inline(always)]
    fn hide_if(self, hide: bool) -> Self {
        self | 0u32.wrapping_sub(u32::from(hide))
    }
}

/// Bits needed for disparities `0..nd`.
fn disp_bits(nd: usize) -> u32 {
    usize::BITS - (nd - 1).leading_zeros()
}

/// Whether `u16` keys hold every summed cost: each path's cost is at most `census bits + P2`.
fn key_fits_u16(p: &SgmParams) -> bool {
    let max_cost = p.paths * (p.census_width * p.census_height - 1 + usize::from(p.p2));
    (max_cost << disp_bits(p.num_disparities)) + p.num_disparities - 1 < usize::from(u16::MAX)
}

/// `keys = pack(a + b + t + u, d)` lane-wise in blocks of 16; returns the minimum key.
#[inline(always)]
fn sum4_keys<T: PathCost, O: Copy + Into<u16>, K: SelKey>(
    keys: &mut [K],
    a: &[T],
    b: &[T],
    t: &[O],
    u: &[O],
    iota: &[u16],
    shift: u32,
) -> K {
    const L: usize = 16;
    let n = keys.len();
    let (a, b, t, u, iota) = (&a[..n], &b[..n], &t[..n], &u[..n], &iota[..n]);
    let lane = |i: usize| {
        K::pack(
            a[i].into() + b[i].into() + t[i].into() + u[i].into(),
            iota[i],
            shift,
        )
    };
    let full = n / L * L;
    let mut mv = [K::MAX; L];
    for (blk, kc) in keys[..full].chunks_exact_mut(L).enumerate() {
        let base = blk * L;
        let (ac, bc, tc, uc, ic) = (
            &a[base..base + L],
            &b[base..base + L],
            &t[base..base + L],
            &u[base..base + L],
            &iota[base..base + L],
        );
        let mut acc = [K::MAX; L];
        for (i, v) in acc.iter_mut().enumerate() {
            *v = K::pack(
                ac[i].into() + bc[i].into() + tc[i].into() + uc[i].into(),
                ic[i],
                shift,
            );
        }
        for (m, &v) in mv.iter_mut().zip(&acc) {
            *m = (*m).min(v);
        }
        kc.copy_from_slice(&acc);
    }
    let mut m = mv.iter().fold(K::MAX, |x, &y| x.min(y));
    for (i, k) in keys.iter_mut().enumerate().skip(full) {
        *k = lane(i);
        m = m.min(*k);
    }
    m
}

/// `r = min(r, k)` lane-wise in blocks of 16.
#[inline(always)]
fn min_into<K: SelKey>(r: &mut [K], k: &[K]) {
    const L: usize = 16;
    let n = k.len();
    let r = &mut r[..n];
    let full = n / L * L;
    for (rc, kc) in r[..full].chunks_exact_mut(L).zip(k.chunks_exact(L)) {
        let mut acc = [K::MAX; L];
        for (i, v) in acc.iter_mut().enumerate() {
            *v = rc[i].min(kc[i]);
        }
        rc.copy_from_slice(&acc);
    }
    for i in full..n {
        r[i] = r[i].min(k[i]);
    }
}

/// Minimum key outside disparities `d - 1 ..= d + 1` (lanes whose wrapped `k - (d - 1)` is at
/// most 2), in blocks of 16.
#[inline(always)]
fn min_key_outside<K: SelKey>(keys: &[K], iota: &[u16], d: u16) -> K {
    const L: usize = 16;
    let n = keys.len();
    let iota = &iota[..n];
    let dm1 = d.wrapping_sub(1);
    let full = n / L * L;
    let mut mv = [K::MAX; L];
    for (kc, ic) in keys[..full].chunks_exact(L).zip(iota.chunks_exact(L)) {
        let mut acc = [K::MAX; L];
        for (i, v) in acc.iter_mut().enumerate() {
            *v = kc[i].hide_if(ic[i].wrapping_sub(dm1) <= 2);
        }
        for (m, &v) in mv.iter_mut().zip(&acc) {
            *m = (*m).min(v);
        }
    }
    let mut m = mv.iter().fold(K::MAX, |x, &y| x.min(y));
    for i in full..n {
        if iota[i].wrapping_sub(dm1) > 2 {
            m = m.min(keys[i]);
        }
    }
    m
}

/// Number of right-winner slabs in [`RowBufs`].
const RKEY_SLABS: usize = 4;

/// Per-task buffers of the final row pass.
struct RowBufs<T, K> {
    /// Left-to-right path costs of the row, `[x][PAD + d]` (padded).
    hrow: Vec<T>,
    /// Right-to-left path costs of the row, `[x][PAD + d]` (padded).
    hrow_rl: Vec<T>,
    /// Packed summed costs of the current pixel.
    keys: Vec<K>,
    /// Best packed key per right pixel, indexed by `q = w - 1 - xr` (+ nd padding), in
    /// [`RKEY_SLABS`] slabs (pixel `x` updates slab `x % RKEY_SLABS`; the minimum over slabs is
    /// the right winner). Consecutive pixels update overlapping, one-entry-shifted ranges; with
    /// one array each update would wait on the previous one's stores.
    rkey: Vec<K>,
    /// Left integer winner per column, -1 when rejected.
    best: Vec<i32>,
    iota: Vec<u16>,
}

impl<T: PathCost, K: SelKey> RowBufs<T, K> {
    fn new(w: usize, nd: usize) -> Self {
        Self {
            hrow: vec![T::MAX; w * (nd + 2 * PAD)],
            hrow_rl: vec![T::MAX; w * (nd + 2 * PAD)],
            keys: vec![K::MAX; nd],
            rkey: vec![K::MAX; RKEY_SLABS * (w + nd)],
            best: vec![-1; w],
            iota: (0..nd as u16).collect(),
        }
    }
}

/// Where pixel `(x, y)`'s `nd` entries start in a strip-major volume `[strip][y][xs][d]`.
#[inline(always)]
fn strip_offset(x: usize, y: usize, w: usize, h: usize, nd: usize, sw: usize) -> usize {
    let s = x / sw;
    let width = sw.min(w - s * sw);
    s * sw * h * nd + (y * width + x - s * sw) * nd
}

multiversion_generic!(
    final_row,
    final_row_avx2,
    final_row_impl,
    [T: PathCost, O: Copy + Into<u16>, K: SelKey],
    [T, O, K],
    (
        crow: &[u8],
        td: &[O],
        bu: &[O],
        y: usize,
        h: usize,
        sw: usize,
        p: &SgmParams,
        bufs: &mut RowBufs<T, K>,
        drow: &mut [f32]
    )
);

/// The horizontal paths of row `y` (left-to-right into `hrow`, then right-to-left), summed per
/// pixel with the vertical (and diagonal) volumes `td`, `bu` (strip-major, strips `sw` wide) and
/// immediately reduced: winner-takes-all with uniqueness, parabola sub-pixel, the right image's
/// winners (for the left-right check) and the check itself. The summed volume never exists.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn final_row_impl<T: PathCost, O: Copy + Into<u16>, K: SelKey>(
    crow: &[u8],
    td: &[O],
    bu: &[O],
    y: usize,
    h: usize,
    sw: usize,
    p: &SgmParams,
    bufs: &mut RowBufs<T, K>,
    drow: &mut [f32],
) {
    let w = drow.len();
    let nd = p.num_disparities;
    let shift = disp_bits(nd);
    let mask = (1u32 << shift) - 1;
    let p1 = T::from_penalty(p.p1);
    let p2 = T::from_penalty(p.p2);
    let RowBufs {
        hrow,
        hrow_rl,
        keys,
        rkey,
        best,
        iota,
    } = bufs;
    let (keys, iota) = (&mut keys[..nd], &iota[..nd]);
    let st = nd + 2 * PAD;
    // Both horizontal paths at once: two independent dependency chains (each step needs the
    // previous pixel's minimum) interleave, so one hides the other's latency.
    let mut lmin = init_path(&crow[..nd], &mut hrow[PAD..PAD + nd]);
    let xe = (w - 1) * st;
    let mut rmin = init_path(&crow[(w - 1) * nd..], &mut hrow_rl[xe + PAD..xe + PAD + nd]);
    for j in 1..w {
        let (done, rest) = hrow.split_at_mut(j * st);
        lmin = step_path(
            &crow[j * nd..(j + 1) * nd],
            &done[(j - 1) * st..],
            lmin,
            p1,
            p2,
            &mut rest[PAD..PAD + nd],
        );
        let x = w - 1 - j;
        let (rest, done) = hrow_rl.split_at_mut((x + 1) * st);
        rmin = step_path(
            &crow[x * nd..(x + 1) * nd],
            done,
            rmin,
            p1,
            p2,
            &mut rest[x * st + PAD..x * st + PAD + nd],
        );
    }
    // Per-pixel reduction. Right-image keys are indexed by q = w - 1 - xr, so left pixel x's
    // candidates k = 0..nd land on q = w - 1 - x + k; the packed minimum keeps, among equal
    // costs, the smallest disparity (= the smallest x), as a scan with strict `<` would.
    rkey.fill(K::MAX);
    let slab = w + nd;
    let (mut ot, mut xs) = (0, sw);
    for x in 0..w {
        // Offsets advance by nd within a strip; the division runs once per strip.
        if xs == sw {
            ot = strip_offset(x, y, w, h, nd, sw);
            xs = 0;
        } else {
            ot += nd;
        }
        xs += 1;
        let kmin = sum4_keys(
            keys,
            &hrow_rl[x * st + PAD..x * st + PAD + nd],
            &hrow[x * st + PAD..x * st + PAD + nd],
            &td[ot..ot + nd],
            &bu[ot..ot + nd],
            iota,
            shift,
        );
        let q0 = (x % RKEY_SLABS) * slab + w - 1 - x;
        min_into(&mut rkey[q0..q0 + nd], keys);
        let d = kmin.disp(mask) as usize;
        let min = kmin.cost(shift) as i32;
        best[x] = -1;
        drow[x] = f32::NAN;
        if d > x {
            continue;
        }
        if p.uniqueness_pct > 0 {
            let second = min_key_outside(keys, iota, d as u16);
            let second = if second == K::MAX {
                i32::MAX / 100
            } else {
                second.cost(shift) as i32
            };
            if second * (100 - p.uniqueness_pct as i32) < min * 100 {
                continue;
            }
        }
        let mut df = d as f32;
        if p.subpixel && d > 0 && d + 1 < nd {
            df += parabola_offset(
                keys[d - 1].cost(shift) as f32,
                min as f32,
                keys[d + 1].cost(shift) as f32,
            );
        }
        best[x] = d as i32;
        drow[x] = df;
    }
    if p.lr_max_diff_px >= 0 {
        for x in 0..w {
            let d = best[x];
            if d < 0 {
                continue;
            }
            let xr = x - d as usize;
            let q = w - 1 - xr;
            let rk = (0..RKEY_SLABS).fold(K::MAX, |m, i| m.min(rkey[i * slab + q]));
            let dr = rk.disp(mask) as i32;
            if rk == K::MAX || (dr - d).abs() > p.lr_max_diff_px {
                drow[x] = f32::NAN;
            }
        }
    }
}

/// Runs the final row pass over all rows in parallel.
#[allow(clippy::too_many_arguments)]
fn final_rows<T: PathCost, O: Copy + Into<u16> + Sync>(
    isa: Isa,
    cost: &[u8],
    td: &[O],
    bu: &[O],
    w: usize,
    h: usize,
    sw: usize,
    p: &SgmParams,
    disp: &mut [f32],
) {
    let nd = p.num_disparities;
    if key_fits_u16(p) {
        disp.par_chunks_mut(w).enumerate().for_each_init(
            || RowBufs::<T, u16>::new(w, nd),
            |bufs, (y, drow)| {
                let crow = &cost[y * w * nd..(y + 1) * w * nd];
                final_row::<T, O, u16>(isa, crow, td, bu, y, h, sw, p, bufs, drow);
            },
        );
    } else {
        disp.par_chunks_mut(w).enumerate().for_each_init(
            || RowBufs::<T, u32>::new(w, nd),
            |bufs, (y, drow)| {
                let crow = &cost[y * w * nd..(y + 1) * w * nd];
                final_row::<T, O, u32>(isa, crow, td, bu, y, h, sw, p, bufs, drow);
            },
        );
    }
}

/// 4 paths: vertical strips (both directions in parallel), then the fused row pass.
#[allow(clippy::too_many_arguments)]
fn match_4_paths<T: PathCost>(
    isa: Isa,
    cost: &[u8],
    w: usize,
    h: usize,
    p: &SgmParams,
    td: &mut Vec<T>,
    bu: &mut Vec<T>,
    disp: &mut [f32],
) {
    let nd = p.num_disparities;
    let sw = STRIP_W.min(w);
    resize(td, w * h * nd, T::MAX);
    resize(bu, w * h * nd, T::MAX);
    let (p1, p2) = (T::from_penalty(p.p1), T::from_penalty(p.p2));
    let strip_len = sw * h * nd;
    let run = |vol: &mut [T], backward: bool| {
        vol.par_chunks_mut(strip_len).enumerate().for_each_init(
            StripBufs::new,
            |bufs, (s, out)| {
                vertical_strip::<T>(isa, cost, w, h, nd, s * sw, p1, p2, backward, out, bufs);
            },
        );
    };
    rayon::join(|| run(td, false), || run(bu, true));
    final_rows::<T, T>(isa, cost, td, bu, w, h, sw, p, disp);
}

/// 8 paths: the top-down and bottom-up path triples in parallel, then the fused row pass.
#[allow(clippy::too_many_arguments)]
fn match_8_paths<T: PathCost>(
    isa: Isa,
    cost: &[u8],
    w: usize,
    h: usize,
    p: &SgmParams,
    td: &mut Vec<u16>,
    bu: &mut Vec<u16>,
    disp: &mut [f32],
) {
    let nd = p.num_disparities;
    resize(td, w * h * nd, 0);
    resize(bu, w * h * nd, 0);
    let (p1, p2) = (T::from_penalty(p.p1), T::from_penalty(p.p2));
    rayon::join(
        || diagonal_pass::<T>(isa, cost, w, nd, p1, p2, false, td),
        || diagonal_pass::<T>(isa, cost, w, nd, p1, p2, true, bu),
    );
    final_rows::<T, u16>(isa, cost, td, bu, w, h, w, p, disp);
}
/// Horizontal bands the speckle filter labels in parallel (fixed, so the work split, not the
/// result, depends on it: regions crossing band edges are merged exactly afterwards).
const SPECKLE_BANDS: usize = 4;

/// Removes connected regions (4-neighbour, steps <= `range_px`) of at most `max_size` valid
/// pixels. Bands of rows are flood-filled in parallel; small regions touching a band edge are
/// kept pending and merged across the edges with a union-find, so the result equals one
/// whole-image flood fill.
fn filter_speckles(
    disp: &mut [f32],
    w: usize,
    h: usize,
    max_size: usize,
    range_px: f32,
    labels: &mut Vec<u32>,
    bands: usize,
) {
    labels.clear();
    labels.resize(w * h, 0);
    let nb = bands.min(h).max(1);
    let row0 = |b: usize| b * h / nb;
    let mut parts: Vec<(usize, &mut [f32], &mut [u32])> = Vec::with_capacity(nb);
    let (mut drest, mut lrest) = (&mut disp[..], &mut labels[..]);
    for b in 0..nb {
        let rows = row0(b + 1) - row0(b);
        let (d, dr) = std::mem::take(&mut drest).split_at_mut(rows * w);
        let (l, lr) = std::mem::take(&mut lrest).split_at_mut(rows * w);
        parts.push((b, d, l));
        drest = dr;
        lrest = lr;
    }
    let pending: Vec<Vec<Pending>> = parts
        .into_par_iter()
        .map(|(b, d, l)| speckle_band(d, l, w, max_size, range_px, b > 0, b + 1 < nb))
        .collect();
    if nb == 1 {
        return;
    }
    // Union-find over the pending regions of all bands; `big` marks a root joined to a region
    // that was already too large (or to one that is not pending).
    let mut first = Vec::with_capacity(nb);
    let mut n = 0usize;
    for p in &pending {
        first.push(n);
        n += p.len();
    }
    let mut parent: Vec<usize> = (0..n).collect();
    let mut size: Vec<usize> = pending.iter().flatten().map(|r| r.pixels.len()).collect();
    let mut big = vec![false; n];
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    // Label -> pending id per band (u32::MAX: not pending).
    let maps: Vec<Vec<u32>> = pending
        .iter()
        .enumerate()
        .map(|(b, p)| {
            let max_label = p.iter().map(|r| r.label).max().unwrap_or(0) as usize;
            let mut m = vec![u32::MAX; max_label + 1];
            for (k, r) in p.iter().enumerate() {
                m[r.label as usize] = (first[b] + k) as u32;
            }
            m
        })
        .collect();
    let lookup = |b: usize, label: u32| -> Option<usize> {
        maps[b]
            .get(label as usize)
            .copied()
            .filter(|&v| v != u32::MAX)
            .map(|v| v as usize)
    };
    for b in 0..nb - 1 {
        let ya = row0(b + 1) - 1;
        for x in 0..w {
            let (i, j) = (ya * w + x, (ya + 1) * w + x);
            let (di, dj) = (disp[i], disp[j]);
            if !(di.is_finite() && dj.is_finite() && (di - dj).abs() <= range_px) {
                continue;
            }
            match (lookup(b, labels[i]), lookup(b + 1, labels[j])) {
                (Some(a), Some(c)) => {
                    let (ra, rc) = (find(&mut parent, a), find(&mut parent, c));
                    if ra != rc {
                        parent[rc] = ra;
                        size[ra] += size[rc];
                        big[ra] |= big[rc];
                    }
                }
                (Some(a), None) | (None, Some(a)) => {
                    let r = find(&mut parent, a);
                    big[r] = true;
                }
                (None, None) => {}
            }
        }
    }
    for (b, p) in pending.iter().enumerate() {
        let base = row0(b) * w;
        for (k, r) in p.iter().enumerate() {
            let root = find(&mut parent, first[b] + k);
            if !big[root] && size[root] <= max_size {
                for &i in &r.pixels {
                    disp[base + i as usize] = f32::NAN;
                }
            }
        }
    }
}

/// A region of at most the speckle size that touches a band edge: its band-local label and
/// band-local pixel indices.
struct Pending {
    label: u32,
    pixels: Vec<u32>,
}

/// Flood-fills one band (`disp`, `labels` of its rows), removes its small regions that touch
/// no shared band edge (`edge_top`, `edge_bottom`) and returns the small ones that do.
fn speckle_band(
    disp: &mut [f32],
    labels: &mut [u32],
    w: usize,
    max_size: usize,
    range_px: f32,
    edge_top: bool,
    edge_bottom: bool,
) -> Vec<Pending> {
    let h = disp.len() / w;
    let mut pending = Vec::new();
    let mut stack: Vec<(u32, u32)> = Vec::new();
    // Only regions that may be removed need their pixels listed.
    let mut region: Vec<u32> = Vec::with_capacity(max_size + 1);
    let mut next = 1u32;
    for start in 0..w * h {
        if labels[start] != 0 || !disp[start].is_finite() {
            continue;
        }
        labels[start] = next;
        stack.clear();
        stack.push(((start % w) as u32, (start / w) as u32));
        region.clear();
        let mut size = 0usize;
        let mut on_edge = false;
        while let Some((xu, yu)) = stack.pop() {
            let (x, y) = (xu as usize, yu as usize);
            let i = y * w + x;
            size += 1;
            if region.len() <= max_size {
                region.push(i as u32);
            }
            on_edge |= (edge_top && y == 0) || (edge_bottom && y + 1 == h);
            let di = disp[i];
            let mut visit = |j: usize, xj: usize, yj: usize| {
                if labels[j] == 0 && disp[j].is_finite() && (disp[j] - di).abs() <= range_px {
                    labels[j] = next;
                    stack.push((xj as u32, yj as u32));
                }
            };
            if x > 0 {
                visit(i - 1, x - 1, y);
            }
            if x + 1 < w {
                visit(i + 1, x + 1, y);
            }
            if y > 0 {
                visit(i - w, x, y - 1);
            }
            if y + 1 < h {
                visit(i + w, x, y + 1);
            }
        }
        if size <= max_size {
            if on_edge {
                pending.push(Pending {
                    label: next,
                    pixels: region.clone(),
                });
            } else {
                for &i in &region {
                    disp[i as usize] = f32::NAN;
                }
            }
        }
        next = next.wrapping_add(1).max(1);
    }
    pending
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_matches_scalar_reference() {
        let c: Vec<u8> = (0..16).map(|i| ((i * 7) % 13) as u8).collect();
        let prev: Vec<i16> = (0..16).map(|i| ((i * 5) % 11 + 3) as i16).collect();
        let pmin = *prev.iter().min().unwrap();
        let mut prev8 = vec![u8::MAX; 16 + 2 * PAD];
        let mut prev16 = vec![u16::MAX; 16 + 2 * PAD];
        for (d, &v) in prev.iter().enumerate() {
            prev8[PAD + d] = v as u8;
            prev16[PAD + d] = v as u16;
        }
        let mut out8 = vec![0u8; 16];
        let mut out16 = vec![0u16; 16];
        let m8 = step_path(&c, &prev8, pmin as u8, 3, 20, &mut out8);
        let m16 = step_path(&c, &prev16, pmin as u16, 3, 20, &mut out16);
        for d in 0..16 {
            let mut best = prev[d];
            if d > 0 {
                best = best.min(prev[d - 1] + 3);
            }
            if d < 15 {
                best = best.min(prev[d + 1] + 3);
            }
            best = best.min(pmin + 20);
            let want = c[d] as i16 + best - pmin;
            assert_eq!(i16::from(out8[d]), want, "u8 d={d}");
            assert_eq!(out16[d] as i16, want, "u16 d={d}");
        }
        assert_eq!(m8, *out8.iter().min().unwrap());
        assert_eq!(m16, *out16.iter().min().unwrap());
    }

    /// A textured pair with disparity 7 on the left half and 13 on the right half.
    fn two_plane_pair(w: u32, h: u32) -> (GrayImage, GrayImage) {
        let mut st = 0x9e37_79b9u32;
        let tex: Vec<u8> = (0..(w + 40) * h)
            .map(|_| {
                st ^= st << 13;
                st ^= st >> 17;
                st ^= st << 5;
                (st >> 24) as u8
            })
            .collect();
        let left = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([tex[(y * (w + 40) + x + 20) as usize]])
        });
        let right = GrayImage::from_fn(w, h, |x, y| {
            let d = if x < w / 2 { 7 } else { 13 };
            image::Luma([tex[(y * (w + 40) + x + 20 + d) as usize]])
        });
        (left, right)
    }

    #[test]
    fn fused_kernels_match_the_i16_reference_matcher() {
        // 150 px wide: strips of 128 and 22 columns. P2 120 runs u8 path costs, P2 300 u16.
        let (left, right) = two_plane_pair(150, 40);
        let (w, h) = (150usize, 40usize);
        for (paths, p2, nd) in [(4, 120, 32), (4, 300, 32), (8, 120, 24), (8, 300, 17)] {
            let p = SgmParams {
                p2,
                speckle_max_size_px: 0,
                ..SgmParams::default().num_disparities(nd).paths(paths)
            };
            assert_eq!(path_fits_u8(&p), p2 == 120);
            let mut cl = vec![0u64; w * h];
            let mut cr = vec![0u64; w * h];
            census(Isa::Baseline, &left, 9, 7, &mut cl);
            census(Isa::Baseline, &right, 9, 7, &mut cr);
            let mut cost = vec![0u8; w * h * nd];
            cost_volume(Isa::Baseline, &cl, &cr, w, nd, &mut cost);
            let want = super::super::sgm_reference::disparities(&cost, w, h, &p);
            for isa in [Isa::Baseline, Isa::detect()] {
                let mut m = SgmMatcher::new(p).unwrap();
                m.isa = isa;
                let got = m.compute(&left, &right).unwrap();
                let mut valid = 0;
                for (i, (a, b)) in got.as_slice().iter().zip(&want).enumerate() {
                    assert_eq!(a.to_bits(), b.to_bits(), "paths {paths} p2 {p2} px {i}");
                    valid += usize::from(a.is_finite());
                }
                assert!(valid > w * h / 2, "paths {paths} p2 {p2}: {valid} valid");
            }
        }
    }

    #[test]
    fn avx2_and_portable_kernels_give_identical_disparities() {
        // Disparity 7 on the left half, 13 on the right half (an occlusion edge in between).
        let (left, right) = two_plane_pair(160, 60);
        for paths in [4, 8] {
            let p = SgmParams::default().num_disparities(32).paths(paths);
            let mut fast = SgmMatcher::new(p).unwrap();
            let mut portable = SgmMatcher::new(p).unwrap();
            portable.isa = Isa::Baseline;
            let a = fast.compute(&left, &right).unwrap();
            let b = portable.compute(&left, &right).unwrap();
            let (da, db) = (a.as_slice(), b.as_slice());
            assert_eq!(da.len(), db.len());
            let mut valid = 0;
            for (x, y) in da.iter().zip(db) {
                assert_eq!(x.to_bits(), y.to_bits(), "paths {paths}: {x} vs {y}");
                valid += usize::from(x.is_finite());
            }
            assert!(valid > da.len() / 2, "paths {paths}: only {valid} valid");
            assert!((a.get(40, 30).unwrap() - 7.0).abs() < 0.5);
        }
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("popcnt") {
            assert_eq!(Isa::detect(), Isa::Avx2);
        }
    }

    #[test]
    fn speckles_removed() {
        let (w, h) = (10, 10);
        let mut d = vec![5.0f32; w * h];
        d[33] = 20.0;
        d[34] = 20.0;
        let mut labels = Vec::new();
        filter_speckles(&mut d, w, h, 3, 1.0, &mut labels, SPECKLE_BANDS);
        assert!(d[33].is_nan() && d[34].is_nan());
        assert_eq!(d.iter().filter(|v| v.is_finite()).count(), 98);
    }

    #[test]
    fn banded_speckle_filter_equals_whole_image_flood_fill() {
        // Random plateaus and single-pixel noise, so that many regions cross band edges.
        let (w, h) = (97, 61);
        let mut st = 0x2545_f491u32;
        let mut rnd = || {
            st ^= st << 13;
            st ^= st >> 17;
            st ^= st << 5;
            st
        };
        let mut d = vec![0.0f32; w * h];
        for v in d.iter_mut() {
            *v = (rnd() % 6) as f32 * 3.0;
        }
        for _ in 0..40 {
            let (x0, y0, sz) = (
                rnd() as usize % w,
                rnd() as usize % h,
                1 + rnd() as usize % 14,
            );
            let val = (rnd() % 50) as f32 * 0.5;
            for y in y0..(y0 + sz).min(h) {
                for x in x0..(x0 + sz).min(w) {
                    d[y * w + x] = val;
                }
            }
        }
        for v in d.iter_mut() {
            if rnd() % 9 == 0 {
                *v = f32::NAN;
            }
        }
        let mut labels = Vec::new();
        for max_size in [3, 20, 100] {
            let mut want = d.clone();
            filter_speckles(&mut want, w, h, max_size, 1.0, &mut labels, 1);
            let removed = want
                .iter()
                .zip(&d)
                .filter(|(a, b)| a.is_nan() && b.is_finite());
            assert!(removed.count() > 50, "max_size {max_size}: too few removed");
            for bands in [2, 3, 4, 7, 61, 200] {
                let mut got = d.clone();
                filter_speckles(&mut got, w, h, max_size, 1.0, &mut labels, bands);
                for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "max {max_size} bands {bands} px {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn rejects_bad_params() {
        let p = SgmParams::default();
        assert!(SgmParams {
            num_disparities: 1,
            ..p
        }
        .check()
        .is_err());
        assert!(SgmParams {
            census_width: 4,
            ..p
        }
        .check()
        .is_err());
        assert!(SgmParams {
            census_width: 11,
            census_height: 7,
            ..p
        }
        .check()
        .is_err());
        assert!(SgmParams { paths: 6, ..p }.check().is_err());
        assert!(SgmParams { p1: 0, ..p }.check().is_err());
        assert!(SgmParams { p2: 3, p1: 5, ..p }.check().is_err());
        assert!(SgmParams {
            uniqueness_pct: 100,
            ..p
        }
        .check()
        .is_err());
        assert!(SgmParams {
            speckle_range_px: f32::NAN,
            ..p
        }
        .check()
        .is_err());
        assert!(p.check().is_ok());
        let mut m = SgmMatcher::new(p).unwrap();
        let small = GrayImage::new(40, 20);
        assert!(matches!(
            m.compute(&small, &small),
            Err(GeometryError::ImageTooSmall { .. })
        ));
        assert!(matches!(
            m.compute(&small, &GrayImage::new(41, 20)),
            Err(GeometryError::SizeMismatch { .. })
        ));
    }
}
