//! The fused row pass: both horizontal paths of a row summed with the vertical volumes as
//! packed `cost << bits | d` keys and reduced at once (winner, uniqueness, sub-pixel, left-right).

use super::{
    diagonal_pass, init_path, parabola_offset, resize, step_path, vertical_strip, Isa, PathCost,
    SgmParams, StripBufs, PAD, STRIP_W,
};
use rayon::prelude::*;

/// A summed cost and its disparity packed as `cost << shift | d` (`shift` = bits of `nd - 1`), so
/// one unsigned minimum finds the best cost and, among equal costs, the smallest disparity.
pub(super) trait SelKey: Copy + Ord + Send + Sync {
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
    pub(super) hrow: Vec<T>,
    /// Right-to-left path costs of the row, `[x][PAD + d]` (padded).
    pub(super) hrow_rl: Vec<T>,
    /// Packed summed costs of the current pixel.
    pub(super) keys: Vec<K>,
    /// Best packed key per right pixel, indexed by `q = w - 1 - xr` (+ nd padding), in
    /// [`RKEY_SLABS`] slabs (pixel `x` updates slab `x % RKEY_SLABS`; the minimum over slabs is
    /// the right winner). Consecutive pixels update overlapping, one-entry-shifted ranges; with
    /// one array each update would wait on the previous one's stores.
    pub(super) rkey: Vec<K>,
    /// Left integer winner per column, -1 when rejected.
    pub(super) best: Vec<i32>,
    pub(super) iota: Vec<u16>,
}

impl<T: PathCost, K: SelKey> RowBufs<T, K> {
    pub(super) fn new(w: usize, nd: usize) -> Self {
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
pub(super) fn match_4_paths<T: PathCost>(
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
pub(super) fn match_8_paths<T: PathCost>(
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
