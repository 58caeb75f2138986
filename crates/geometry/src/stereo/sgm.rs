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
//!
//! Files: this one holds the parameters, the matcher and the run-time ISA dispatch; `sgm/census.rs`
//! the census transform and cost volume, `sgm/paths.rs` the path recurrence and the vertical and
//! diagonal paths, `sgm/rows.rs` the fused row pass and the 4/8-path drivers, `sgm/speckle.rs` the
//! speckle filter.

use image::GrayImage;
use serde::{Deserialize, Serialize};

use crate::error::{check_param, GeometryError, Result};
use crate::stereo::DisparityMap;
use census::{census, cost_volume};
pub(super) use paths::parabola_offset;
use paths::{
    diagonal_pass, init_path, path_fits_u8, step_path, vertical_strip, PathCost, StripBufs, PAD,
    STRIP_W,
};
use rows::{match_4_paths, match_8_paths};
use speckle::{filter_speckles, SPECKLE_BANDS};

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
    ($vis:vis $name:ident, $avx2:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code, clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,popcnt")]
        unsafe fn $avx2($($arg: $ty),*) {
            $body($($arg),*)
        }

        #[allow(clippy::too_many_arguments)]
        $vis fn $name(isa: $crate::stereo::sgm::Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if isa == $crate::stereo::sgm::Isa::Avx2 {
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

/// Defines `$name::<G>(isa, args..)` like [`multiversion`], for generic bodies.
macro_rules! multiversion_generic {
    ($vis:vis $name:ident, $avx2:ident, $body:ident, [$($g:tt)*], [$($gn:ident),*], ($($arg:ident: $ty:ty),*)) => {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code, clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,popcnt")]
        unsafe fn $avx2<$($g)*>($($arg: $ty),*) {
            $body::<$($gn),*>($($arg),*)
        }

        #[allow(clippy::too_many_arguments)]
        $vis fn $name<$($g)*>(isa: $crate::stereo::sgm::Isa, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if isa == $crate::stereo::sgm::Isa::Avx2 {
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

mod census;
mod paths;
mod rows;
mod speckle;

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
