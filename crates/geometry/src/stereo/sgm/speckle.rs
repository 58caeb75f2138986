//! Speckle filter: small connected disparity regions removed, row bands flood-filled in
//! parallel and merged across band edges.

use rayon::prelude::*;

/// Horizontal bands the speckle filter labels in parallel (fixed, so the work split, not the
/// result, depends on it: regions crossing band edges are merged exactly afterwards).
pub(super) const SPECKLE_BANDS: usize = 4;

/// Removes connected regions (4-neighbour, steps <= `range_px`) of at most `max_size` valid
/// pixels. Bands of rows are flood-filled in parallel; small regions touching a band edge are
/// kept pending and merged across the edges with a union-find, so the result equals one
/// whole-image flood fill.
pub(super) fn filter_speckles(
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
    pub(super) label: u32,
    pub(super) pixels: Vec<u32>,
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
