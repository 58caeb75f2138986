//! Path costs `L_r` and the SGM recurrence: the vertical paths over column strips and the
//! diagonal path triples (8 paths).

use super::SgmParams;

/// Columns per vertical-path strip (4 paths): strips are independent tasks for rayon.
pub(super) const STRIP_W: usize = 128;

/// Element type of one path's costs `L_r`: `u8` when `census bits + P2 <= 255` (then every
/// value fits, so the arithmetic is exact and 32 lanes fit an AVX2 register), else `u16`.
pub(super) trait PathCost: Copy + Ord + Send + Sync + Into<u16> {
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
pub(in crate::stereo) fn parabola_offset(a: f32, b: f32, c: f32) -> f32 {
    let denom = a + c - 2.0 * b;
    if denom > 0.0 {
        ((a - c) / (2.0 * denom)).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// Whether `u8` path costs are exact: every `L_r` lies in `[0, census bits + P2]`.
pub(super) fn path_fits_u8(p: &SgmParams) -> bool {
    (p.census_width * p.census_height - 1) + usize::from(p.p2) <= usize::from(u8::MAX)
}

/// Starts a path: `L_r = C`. `out` receives the nd values; returns their minimum.
#[inline(always)]
pub(super) fn init_path<T: PathCost>(c: &[u8], out: &mut [T]) -> T {
    let mut m = T::MAX;
    for (o, &ci) in out[..c.len()].iter_mut().zip(c) {
        *o = T::from_cost(ci);
        m = m.min(*o);
    }
    m
}

/// Padding (entries) each side of a pixel's path-state array; pads hold `T::MAX`, so the
/// `d ± 1` neighbours of the end disparities never win a minimum and every loop runs over all nd.
pub(super) const PAD: usize = 8;

/// One SGM recurrence step over all `n = c.len()` disparities from the previous pixel's padded
/// costs `prev_padded` (`PAD` entries each side, minimum `prev_min`):
/// `out[d] = C[d] + min(prev[d], prev[d±1] + P1, prev_min + P2) - prev_min`. Returns `min(out)`.
/// Exact for [`PathCost`] types chosen by [`path_fits_u8`] (only pads saturate).
#[inline(always)]
pub(super) fn step_path<T: PathCost>(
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

/// Per-task path state of a vertical strip: previous / current padded arrays and minima.
pub(super) struct StripBufs<T> {
    pub(super) prev: Vec<T>,
    pub(super) cur: Vec<T>,
    pub(super) min_prev: Vec<T>,
    pub(super) min_cur: Vec<T>,
}

impl<T: PathCost> StripBufs<T> {
    pub(super) fn new() -> Self {
        Self {
            prev: Vec::new(),
            cur: Vec::new(),
            min_prev: Vec::new(),
            min_cur: Vec::new(),
        }
    }

    /// Sizes for `sw` columns of `nd` disparities, pads at `T::MAX`.
    pub(super) fn prepare(&mut self, sw: usize, nd: usize) {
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
    pub(super) vertical_strip,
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
    pub(super) diagonal_pass,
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
