//! Test-only reference: the straightforward i16 semi-global matcher the optimised kernels in
//! `sgm.rs` replaced (two full aggregated volumes, then a separate winner-takes-all pass). The
//! optimised matcher must reproduce its disparities bit for bit.

use super::sgm::{parabola_offset, SgmParams};

/// Padding (entries) on each side of a pixel's path-cost array; pads hold [`PAD_COST`].
const PAD: usize = 8;
/// Cost value in pads: large enough never to win a min, small enough not to overflow with P1.
const PAD_COST: i16 = 16_000;

/// Starts a path: `L_r = C`. `out` holds the nd values; returns their minimum.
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

/// Aggregates the forward (rows top-down, left-to-right) or backward (bottom-up, right-to-left)
/// path set into `out[y][x][d]`: horizontal, vertical and (with 8 paths) the two diagonals.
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

struct SelectBufs {
    s: Vec<i16>,
    rcost: Vec<i16>,
    rdisp: Vec<i16>,
    best: Vec<i32>,
    iota: Vec<i16>,
}

/// `rc = min(rc, s)` and `rd = k` where `s` wins, lane-wise in blocks of 8 (SSE2-friendly).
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
            df += parabola_offset(f32::from(s[d - 1]), f32::from(s[d]), f32::from(s[d + 1]));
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

/// Reference disparities (px, `NaN` invalid, before the speckle filter) from a `[y][x][d]`
/// census cost volume, computed serially.
pub(super) fn disparities(cost: &[u8], w: usize, h: usize, p: &SgmParams) -> Vec<f32> {
    let nd = p.num_disparities;
    let mut fwd = vec![0i16; w * h * nd];
    let mut bwd = vec![0i16; w * h * nd];
    aggregate_impl(cost, w, h, nd, p, false, &mut fwd);
    aggregate_impl(cost, w, h, nd, p, true, &mut bwd);
    let mut disp = vec![f32::NAN; w * h];
    let mut bufs = SelectBufs {
        s: vec![0i16; nd],
        rcost: vec![i16::MAX; w + nd],
        rdisp: vec![0i16; w + nd],
        best: vec![-1i32; w],
        iota: (0..nd as i16).collect(),
    };
    for (y, drow) in disp.chunks_mut(w).enumerate() {
        let base = y * w * nd;
        select_row_impl(
            &fwd[base..base + w * nd],
            &bwd[base..base + w * nd],
            w,
            nd,
            p,
            &mut bufs,
            drow,
        );
    }
    disp
}
