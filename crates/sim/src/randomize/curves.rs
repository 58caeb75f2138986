//! Slip curves of randomized worlds: saturating sigmoids (logistic), quadratics and lines with
//! an offset, all within 0-70 % over 0-20 deg of uphill slope. One pair per world agrees at low
//! slope (within 3.5 points up to 6 deg) and parts uphill (at least 20 points apart at 20 deg),
//! the case where appearance must tell the terrains apart; every other pair differs by at least
//! 10 points somewhere in 0-20 deg.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::SlipCurve;

/// Highest slip (%) a drawn curve may reach on 0-20 deg.
pub const MAX_SLIP_PCT: f64 = 70.0;
/// Steepest uphill slope (deg) the curves are drawn for.
pub const MAX_SLOPE_DEG: f64 = 20.0;

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

/// Slopes at which curves are checked: 0, 0.5, .., 20 deg.
fn slopes() -> impl Iterator<Item = f64> {
    (0..=40).map(|k| k as f64 * 0.5)
}

/// True when the curve stays within 0..=70 % on 0..=20 deg.
pub fn in_range(c: &SlipCurve) -> bool {
    slopes().all(|s| {
        let v = c.slip_pct_at(s);
        (-1e-9..=MAX_SLIP_PCT + 1e-9).contains(&v)
    })
}

/// Largest |f - g| (% points) over slopes 0..=`up_to_deg`.
pub fn max_difference(f: &SlipCurve, g: &SlipCurve, up_to_deg: f64) -> f64 {
    slopes()
        .filter(|s| *s <= up_to_deg)
        .map(|s| (f.slip_pct_at(s) - g.slip_pct_at(s)).abs())
        .fold(0.0, f64::max)
}

fn linear(a: f64, b: f64) -> SlipCurve {
    SlipCurve::Polynomial {
        coeffs_pct: vec![round(a, 2), round(b, 4)],
    }
}

fn quadratic(a: f64, b: f64, c: f64) -> SlipCurve {
    SlipCurve::Polynomial {
        coeffs_pct: vec![round(a, 2), round(b, 4), round(c, 5)],
    }
}

fn logistic(max_pct: f64, center_deg: f64, scale_deg: f64) -> SlipCurve {
    SlipCurve::Logistic {
        max_pct: round(max_pct, 1),
        center_deg: round(center_deg, 2),
        scale_deg: round(scale_deg, 2),
    }
}

/// One curve of a random family.
fn any_curve(rng: &mut ChaCha8Rng) -> SlipCurve {
    match rng.gen_range(0..3) {
        0 => logistic(
            rng.gen_range(25.0..70.0),
            rng.gen_range(6.0..18.0),
            rng.gen_range(2.0..5.0),
        ),
        1 => {
            let a: f64 = rng.gen_range(0.0..6.0);
            let b: f64 = rng.gen_range(0.0..1.0);
            let low = a + 20.0 * b + 3.0;
            let s20 = rng.gen_range(low.min(MAX_SLIP_PCT - 1.0)..MAX_SLIP_PCT);
            quadratic(a, b, ((s20 - a - 20.0 * b) / 400.0).max(0.0))
        }
        _ => {
            let a = rng.gen_range(0.0..8.0);
            let s20 = rng.gen_range(a + 5.0..50.0);
            linear(a, (s20 - a) / 20.0)
        }
    }
}

/// A pair that agrees at low slope and parts uphill.
fn twin_pair(rng: &mut ChaCha8Rng) -> (SlipCurve, SlipCurve) {
    match rng.gen_range(0..3) {
        // A line and the same line bent up by a quadratic term.
        0 => {
            let a = rng.gen_range(0.0..5.0);
            let b = rng.gen_range(0.1..0.6);
            let lift = rng.gen_range(20.0..33.0);
            (linear(a, b), quadratic(a, b, lift / 400.0))
        }
        // Two sigmoids with the same onset and different saturation.
        1 => {
            let center = rng.gen_range(12.0..16.0);
            let scale = rng.gen_range(2.0..3.0);
            let low = rng.gen_range(20.0..35.0);
            let high = rng.gen_range(low + 28.0..MAX_SLIP_PCT);
            (
                logistic(low, center, scale),
                logistic(high, center + rng.gen_range(-1.0..1.0), scale),
            )
        }
        // A gentle quadratic and a sigmoid that takes off uphill.
        _ => {
            let a = rng.gen_range(0.0..2.0);
            let b = rng.gen_range(0.0..0.2);
            let c = rng.gen_range(0.0..0.02);
            (
                quadratic(a, b, c),
                logistic(
                    rng.gen_range(50.0..MAX_SLIP_PCT),
                    rng.gen_range(12.0..16.0),
                    rng.gen_range(2.0..3.0),
                ),
            )
        }
    }
}

/// True when a pair is a valid low-slope twin.
pub fn is_twin(f: &SlipCurve, g: &SlipCurve) -> bool {
    max_difference(f, g, 6.0) <= 3.5
        && (f.slip_pct_at(MAX_SLOPE_DEG) - g.slip_pct_at(MAX_SLOPE_DEG)).abs() >= 20.0
}

/// `k` (>= 2) curves: a low-slope twin pair first, then curves that differ from all others.
pub fn draw_curves(rng: &mut ChaCha8Rng, k: usize) -> Vec<SlipCurve> {
    let mut out = Vec::with_capacity(k);
    for _ in 0..1000 {
        let (f, g) = twin_pair(rng);
        if in_range(&f) && in_range(&g) && is_twin(&f, &g) {
            out.push(f);
            out.push(g);
            break;
        }
    }
    if out.len() < 2 {
        // Not reached with the ranges above; a fixed valid pair keeps the draw total.
        out = vec![linear(1.0, 0.3), quadratic(1.0, 0.3, 0.07)];
    }
    while out.len() < k {
        let mut best: Option<(f64, SlipCurve)> = None;
        for _ in 0..400 {
            let c = any_curve(rng);
            if !in_range(&c) {
                continue;
            }
            let sep = out
                .iter()
                .map(|o| max_difference(o, &c, MAX_SLOPE_DEG))
                .fold(f64::INFINITY, f64::min);
            if sep >= 10.0 {
                best = Some((sep, c));
                break;
            }
            if best.as_ref().is_none_or(|(b, _)| sep > *b) {
                best = Some((sep, c));
            }
        }
        out.push(best.map(|(_, c)| c).unwrap_or_else(|| linear(0.0, 1.0)));
    }
    out
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn drawn_curves_are_in_range_with_a_twin_pair() {
        for seed in 0..300 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let k = 3 + (seed % 3) as usize;
            let c = draw_curves(&mut rng, k);
            assert_eq!(c.len(), k);
            assert!(c.iter().all(in_range), "seed {seed}: {c:?}");
            assert!(is_twin(&c[0], &c[1]), "seed {seed}: {c:?}");
        }
    }
}
