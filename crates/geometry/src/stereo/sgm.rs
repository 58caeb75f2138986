//! Semi-global matching (Hirschmüller 2008) with a census-transform cost.
//!
//! Steps: census transform of both images (window `census_width x census_height`, up to 64
//! bits) → Hamming cost volume `C[y][x][d]` (u8) → path aggregation
//! `L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d±1) + P1, min_k L_r(p-r, k) + P2) - min_k L_r(p-r, k)`
//! along 4 or 8 directions (i16, contiguous over d so the inner loops auto-vectorise) → winner
//! takes all on the summed cost, with a uniqueness ratio, parabola sub-pixel refinement, a
//! left-right consistency check (the right disparity is read from the same summed volume, as in
//! OpenCV's SGBM) and a speckle filter. The forward (top-down) and backward (bottom-up) path sets
//! run in parallel with rayon, and the final selection runs in parallel over rows.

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
    agg_fwd: Vec<i16>,
    agg_bwd: Vec<i16>,
    labels: Vec<u32>,
    stack: Vec<usize>,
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
            agg_fwd: Vec::new(),
            agg_bwd: Vec::new(),
            labels: Vec::new(),
            stack: Vec::new(),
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
        resize(&mut self.agg_fwd, w * h * nd, 0);
        resize(&mut self.agg_bwd, w * h * nd, 0);
        let cost = &self.cost;
        let (fwd, bwd) = (&mut self.agg_fwd, &mut self.agg_bwd);
        rayon::join(
            || aggregate(isa, cost, w, h, nd, &p, false, fwd),
            || aggregate(isa, cost, w, h, nd, &p, true, bwd),
        );
        let mut disp = vec![f32::NAN; w * h];
        select(isa, &self.agg_fwd, &self.agg_bwd, w, nd, &p, &mut disp);
        if p.speckle_max_size_px > 0 {
            filter_speckles(
                &mut disp,
                w,
                h,
                p.speckle_max_size_px,
                p.speckle_range_px,
                &mut self.labels,
                &mut self.stack,
            );
        }
        DisparityMap::from_vec(w, h, disp)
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

/// Padding (entries) on each side of a pixel's path-cost array; pads hold [`PAD_COST`].
const PAD: usize = 8;
/// Cost value in pads: large enough never to win a min, small enough not to overflow with P1.
const PAD_COST: i16 = 16_000;

/// Starts a path: `L_r = C`. `out` holds the nd values; returns their minimum.
#[inline(always)]
fn init_path(c: &[u8], out: &mut [i16]) -> i16 {
    let mut m = i16::MAX;
    for (o, ci) in out.iter_mut().zip(c) {
        *o = i16::from(*ci);
        m = m.min(*o);
    }
    m
}

/// One SGM recurrence step over all disparities; `prev` is the padded previous array
/// (`PAD` entries each side), `out` the nd new values. Returns the minimum of the new costs.
#[inline(always)]
fn step_path(
    c: &[u8],
    prev_padded: &[i16],
    prev_min: i16,
    p1: i16,
    p2: i16,
    out: &mut [i16],
) -> i16 {
    let n = c.len();
    let big = prev_min + p2;
    let pl = &prev_padded[PAD - 1..PAD - 1 + n];
    let pc = &prev_padded[PAD..PAD + n];
    let pr = &prev_padded[PAD + 1..PAD + 1 + n];
    let out = &mut out[..n];
    let mut m = i16::MAX;
    for ((((o, &l), &cm), &r), &ci) in out.iter_mut().zip(pl).zip(pc).zip(pr).zip(c) {
        let v = cm.min(l + p1).min(r + p1).min(big);
        let val = i16::from(ci) + v - prev_min;
        *o = val;
        m = m.min(val);
    }
    m
}

multiversion!(
    aggregate,
    aggregate_avx2,
    aggregate_impl,
    (
        cost: &[u8],
        w: usize,
        h: usize,
        nd: usize,
        p: &SgmParams,
        backward: bool,
        out: &mut [i16]
    )
);

/// Aggregates the forward (rows top-down, left-to-right) or backward (bottom-up, right-to-left)
/// path set into `out[y][x][d]`: horizontal, vertical and (with 8 paths) the two diagonals.
#[inline(always)]
fn aggregate_impl(
    cost: &[u8],
    w: usize,
    h: usize,
    nd: usize,
    p: &SgmParams,
    backward: bool,
    out: &mut [i16],
) {
    let diag = p.paths == 8;
    let p1 = p.p1 as i16;
    let p2 = p.p2 as i16;
    let st = nd + 2 * PAD;
    let nbuf = if diag { w * st } else { 0 };
    let mut prev_v = vec![PAD_COST; w * st];
    let mut cur_v = vec![PAD_COST; w * st];
    let mut prev_a = vec![PAD_COST; nbuf];
    let mut cur_a = vec![PAD_COST; nbuf];
    let mut prev_b = vec![PAD_COST; nbuf];
    let mut cur_b = vec![PAD_COST; nbuf];
    let nmin = if diag { w } else { 0 };
    let mut min_v = vec![0i16; w];
    let mut min_v_cur = vec![0i16; w];
    let mut min_a = vec![0i16; nmin];
    let mut min_a_cur = vec![0i16; nmin];
    let mut min_b = vec![0i16; nmin];
    let mut min_b_cur = vec![0i16; nmin];
    let mut hprev = vec![PAD_COST; st];
    let mut hcur = vec![PAD_COST; st];
    for k in 0..h {
        let y = if backward { h - 1 - k } else { k };
        let crow = &cost[y * w * nd..(y + 1) * w * nd];
        let orow = &mut out[y * w * nd..(y + 1) * w * nd];
        let first_row = k == 0;
        let mut hmin = 0i16;
        for j in 0..w {
            let x = if backward { w - 1 - j } else { j };
            let c = &crow[x * nd..(x + 1) * nd];
            let inner = x * st + PAD..x * st + PAD + nd;
            // Horizontal path.
            let hc = &mut hcur[PAD..PAD + nd];
            hmin = if j == 0 {
                init_path(c, hc)
            } else {
                step_path(c, &hprev, hmin, p1, p2, hc)
            };
            // Vertical path.
            min_v_cur[x] = if first_row {
                init_path(c, &mut cur_v[inner.clone()])
            } else {
                step_path(
                    c,
                    &prev_v[x * st..(x + 1) * st],
                    min_v[x],
                    p1,
                    p2,
                    &mut cur_v[inner.clone()],
                )
            };
            let o = &mut orow[x * nd..(x + 1) * nd];
            let hv = &hcur[PAD..PAD + nd];
            let cv = &cur_v[inner.clone()];
            if diag {
                min_a_cur[x] = if first_row || x == 0 {
                    init_path(c, &mut cur_a[inner.clone()])
                } else {
                    step_path(
                        c,
                        &prev_a[(x - 1) * st..x * st],
                        min_a[x - 1],
                        p1,
                        p2,
                        &mut cur_a[inner.clone()],
                    )
                };
                min_b_cur[x] = if first_row || x + 1 == w {
                    init_path(c, &mut cur_b[inner.clone()])
                } else {
                    step_path(
                        c,
                        &prev_b[(x + 1) * st..(x + 2) * st],
                        min_b[x + 1],
                        p1,
                        p2,
                        &mut cur_b[inner.clone()],
                    )
                };
                let (ca, cb) = (&cur_a[inner.clone()], &cur_b[inner]);
                for ((((oi, h), v), a), b) in o.iter_mut().zip(hv).zip(cv).zip(ca).zip(cb) {
                    *oi = h + v + a + b;
                }
            } else {
                for ((oi, h), v) in o.iter_mut().zip(hv).zip(cv) {
                    *oi = h + v;
                }
            }
            std::mem::swap(&mut hprev, &mut hcur);
        }
        std::mem::swap(&mut prev_v, &mut cur_v);
        std::mem::swap(&mut min_v, &mut min_v_cur);
        if diag {
            std::mem::swap(&mut prev_a, &mut cur_a);
            std::mem::swap(&mut min_a, &mut min_a_cur);
            std::mem::swap(&mut prev_b, &mut cur_b);
            std::mem::swap(&mut min_b, &mut min_b_cur);
        }
    }
}

/// Winner-takes-all with uniqueness, sub-pixel parabola and left-right check, parallel over rows.
fn select(
    isa: Isa,
    fwd: &[i16],
    bwd: &[i16],
    w: usize,
    nd: usize,
    p: &SgmParams,
    disp: &mut [f32],
) {
    disp.par_chunks_mut(w).enumerate().for_each_init(
        || SelectBufs {
            s: vec![0i16; nd],
            rcost: vec![i16::MAX; w + nd],
            rdisp: vec![0i16; w + nd],
            best: vec![-1i32; w],
            iota: (0..nd as i16).collect(),
        },
        |bufs, (y, drow)| {
            let base = y * w * nd;
            select_row(
                isa,
                &fwd[base..base + w * nd],
                &bwd[base..base + w * nd],
                w,
                nd,
                p,
                bufs,
                drow,
            );
        },
    );
}

struct SelectBufs {
    s: Vec<i16>,
    rcost: Vec<i16>,
    rdisp: Vec<i16>,
    best: Vec<i32>,
    iota: Vec<i16>,
}

/// `rc = min(rc, s)` and `rd = k` where `s` wins, lane-wise in blocks of 8 (SSE2-friendly).
#[inline(always)]
fn update_right(rc: &mut [i16], rd: &mut [i16], s: &[i16], iota: &[i16]) {
    let n = s.len();
    let blocks = n / 8;
    for b in 0..blocks {
        let r = b * 8..b * 8 + 8;
        let (Ok(c8), Ok(d8), Ok(s8), Ok(k8)) = (
            <&mut [i16; 8]>::try_from(&mut rc[r.clone()]),
            <&mut [i16; 8]>::try_from(&mut rd[r.clone()]),
            <&[i16; 8]>::try_from(&s[r.clone()]),
            <&[i16; 8]>::try_from(&iota[r]),
        ) else {
            continue;
        };
        let (cv, dv) = (*c8, *d8);
        let mut nc = [0i16; 8];
        let mut ndv = [0i16; 8];
        for i in 0..8 {
            let m = -i16::from(s8[i] < cv[i]);
            ndv[i] = (k8[i] & m) | (dv[i] & !m);
            nc[i] = cv[i].min(s8[i]);
        }
        *c8 = nc;
        *d8 = ndv;
    }
    for i in blocks * 8..n {
        if s[i] < rc[i] {
            rc[i] = s[i];
            rd[i] = iota[i];
        }
    }
}

multiversion!(
    select_row,
    select_row_avx2,
    select_row_impl,
    (
        fwd: &[i16],
        bwd: &[i16],
        w: usize,
        nd: usize,
        p: &SgmParams,
        bufs: &mut SelectBufs,
        drow: &mut [f32]
    )
);

#[inline(always)]
fn select_row_impl(
    fwd: &[i16],
    bwd: &[i16],
    w: usize,
    nd: usize,
    p: &SgmParams,
    bufs: &mut SelectBufs,
    drow: &mut [f32],
) {
    let SelectBufs {
        s,
        rcost,
        rdisp,
        best,
        iota,
    } = bufs;
    // Right-image costs are indexed by q = w - 1 - xr (+ nd padding), so for left pixel x the
    // candidates k = 0..nd land on the contiguous range q = w - 1 - x + k.
    rcost.fill(i16::MAX);
    rdisp.fill(-1);
    let s = &mut s[..nd];
    let iota = &iota[..nd];
    for x in 0..w {
        let f = &fwd[x * nd..(x + 1) * nd];
        let b = &bwd[x * nd..(x + 1) * nd];
        let mut min = i16::MAX;
        for ((si, fi), bi) in s.iter_mut().zip(f).zip(b) {
            *si = fi + bi;
            min = min.min(*si);
        }
        // Argmin without an early-exit scan: smallest index holding the minimum.
        let mut d16 = i16::MAX;
        for (sv, k) in s.iter().zip(iota) {
            let m = -i16::from(*sv == min); // all ones on a hit
            d16 = d16.min((*k & m) | (i16::MAX & !m));
        }
        let d = d16.max(0) as usize;
        let q0 = w - 1 - x;
        let rc = &mut rcost[q0..q0 + nd];
        let rd = &mut rdisp[q0..q0 + nd];
        update_right(rc, rd, s, iota);
        best[x] = -1;
        drow[x] = f32::NAN;
        if d > x || d >= nd {
            continue;
        }
        if p.uniqueness_pct > 0 {
            let lo = s[..d.saturating_sub(1)]
                .iter()
                .copied()
                .min()
                .unwrap_or(i16::MAX);
            let hi = s
                .get(d + 2..)
                .and_then(|t| t.iter().copied().min())
                .unwrap_or(i16::MAX);
            let second = i32::from(lo.min(hi));
            if second * (100 - p.uniqueness_pct as i32) < i32::from(min) * 100 {
                continue;
            }
        }
        let mut df = d as f32;
        if p.subpixel && d > 0 && d + 1 < nd {
            let (a, bb, c) = (f32::from(s[d - 1]), f32::from(s[d]), f32::from(s[d + 1]));
            let denom = a + c - 2.0 * bb;
            if denom > 0.0 {
                df += ((a - c) / (2.0 * denom)).clamp(-0.5, 0.5);
            }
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
            let dr = i32::from(rdisp[w - 1 - xr]);
            if dr < 0 || (dr - d).abs() > p.lr_max_diff_px {
                drow[x] = f32::NAN;
            }
        }
    }
}

/// Removes connected regions (4-neighbour, steps <= `range_px`) of at most `max_size` valid pixels.
fn filter_speckles(
    disp: &mut [f32],
    w: usize,
    h: usize,
    max_size: usize,
    range_px: f32,
    labels: &mut Vec<u32>,
    stack: &mut Vec<usize>,
) {
    labels.clear();
    labels.resize(w * h, 0);
    let mut region = Vec::new();
    let mut next = 1u32;
    for start in 0..w * h {
        if labels[start] != 0 || !disp[start].is_finite() {
            continue;
        }
        labels[start] = next;
        stack.clear();
        stack.push(start);
        region.clear();
        while let Some(i) = stack.pop() {
            region.push(i);
            let di = disp[i];
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if labels[j] == 0 && disp[j].is_finite() && (disp[j] - di).abs() <= range_px {
                    labels[j] = next;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if region.len() <= max_size {
            for &i in &region {
                disp[i] = f32::NAN;
            }
        }
        next = next.wrapping_add(1).max(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_matches_scalar_reference() {
        let c: Vec<u8> = (0..16).map(|i| ((i * 7) % 13) as u8).collect();
        let prev: Vec<i16> = (0..16).map(|i| ((i * 5) % 11 + 3) as i16).collect();
        let pmin = *prev.iter().min().unwrap();
        let mut padded = vec![PAD_COST; 16 + 2 * PAD];
        padded[PAD..PAD + 16].copy_from_slice(&prev);
        let mut out = vec![0i16; 16];
        let m = step_path(&c, &padded, pmin, 3, 20, &mut out);
        for d in 0..16 {
            let mut best = prev[d];
            if d > 0 {
                best = best.min(prev[d - 1] + 3);
            }
            if d < 15 {
                best = best.min(prev[d + 1] + 3);
            }
            best = best.min(pmin + 20);
            assert_eq!(out[d], c[d] as i16 + best - pmin, "d={d}");
        }
        assert_eq!(m, *out.iter().min().unwrap());
    }

    #[test]
    fn avx2_and_portable_kernels_give_identical_disparities() {
        let (w, h) = (160u32, 60u32);
        let mut st = 0x9e37_79b9u32;
        let tex: Vec<u8> = (0..(w + 40) * h)
            .map(|_| {
                st ^= st << 13;
                st ^= st >> 17;
                st ^= st << 5;
                (st >> 24) as u8
            })
            .collect();
        // Disparity 7 on the left half, 13 on the right half (an occlusion edge in between).
        let left = GrayImage::from_fn(w, h, |x, y| {
            image::Luma([tex[(y * (w + 40) + x + 20) as usize]])
        });
        let right = GrayImage::from_fn(w, h, |x, y| {
            let d = if x < w / 2 { 7 } else { 13 };
            image::Luma([tex[(y * (w + 40) + x + 20 + d) as usize]])
        });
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
        let mut stack = Vec::new();
        filter_speckles(&mut d, w, h, 3, 1.0, &mut labels, &mut stack);
        assert!(d[33].is_nan() && d[34].is_nan());
        assert_eq!(d.iter().filter(|v| v.is_finite()).count(), 98);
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
