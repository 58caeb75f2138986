//! Census transform of both images and the Hamming cost volume `C[y][x][d]` (u8).

use super::Isa;
use image::GrayImage;
use rayon::prelude::*;

/// Census transform: bit set when the neighbour is darker than the centre; borders replicate.
pub(super) fn census(isa: Isa, img: &GrayImage, cw: usize, ch: usize, out: &mut [u64]) {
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
pub(super) fn cost_volume(isa: Isa, cl: &[u64], cr: &[u64], w: usize, nd: usize, cost: &mut [u8]) {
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
