//! Non-negative least squares by Lawson and Hanson's active-set method (Solving Least Squares
//! Problems, 1974, ch. 23), on the normal equations: minimise `x^T A x - 2 b^T x` over `x >= 0`
//! for a symmetric positive definite `A = M^T W M (+ ridge)` and `b = M^T W z`. Used for the
//! paper's `theta_j >= 0` slip curves.

// Index loops mirror the matrix formulas of the numeric kernels.
#![allow(clippy::needless_range_loop)]

use crate::linalg::{cholesky_in_place, cholesky_solve};

/// Largest problem size (number of unknowns) supported.
pub const NNLS_MAX: usize = 16;

/// Solves `min x^T A x - 2 b^T x, x >= 0` (Lawson-Hanson) for the n x n row-major SPD `a`.
/// Returns None if a passive-set subsystem is singular or `n > NNLS_MAX`.
pub fn nnls_gram(a: &[f64], b: &[f64], n: usize, max_iters: usize) -> Option<Vec<f64>> {
    if n > NNLS_MAX || a.len() != n * n || b.len() != n {
        return None;
    }
    let scale = a
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    let tol =
        1e-12 * scale * n as f64 * b.iter().fold(1.0f64, |m, v| m.max(v.abs())) / scale.max(1.0);
    let mut x = vec![0.0; n];
    let mut passive = vec![false; n];
    let mut w = vec![0.0; n];
    let mut s = vec![0.0; n];
    let mut sub = [0.0; NNLS_MAX * NNLS_MAX];
    let mut rhs = [0.0; NNLS_MAX];
    let mut idx = [0usize; NNLS_MAX];
    let gradient = |x: &[f64], w: &mut [f64]| {
        for i in 0..n {
            w[i] = b[i] - (0..n).map(|k| a[i * n + k] * x[k]).sum::<f64>();
        }
    };
    // Solve the unconstrained problem on the passive set; s is zero elsewhere.
    let solve_passive = |passive: &[bool],
                         s: &mut [f64],
                         sub: &mut [f64],
                         rhs: &mut [f64],
                         idx: &mut [usize]|
     -> bool {
        let mut m = 0;
        for i in 0..n {
            if passive[i] {
                idx[m] = i;
                m += 1;
            }
        }
        for r in 0..m {
            for c in 0..m {
                sub[r * m + c] = a[idx[r] * n + idx[c]];
            }
            rhs[r] = b[idx[r]];
        }
        if !cholesky_in_place(&mut sub[..m * m], m) {
            return false;
        }
        cholesky_solve(&sub[..m * m], m, &mut rhs[..m]);
        s.iter_mut().for_each(|v| *v = 0.0);
        for r in 0..m {
            s[idx[r]] = rhs[r];
        }
        true
    };
    let mut iters = 0;
    loop {
        gradient(&x, &mut w);
        let mut best: Option<(usize, f64)> = None;
        for i in 0..n {
            if !passive[i] && w[i] > tol && best.is_none_or(|(_, v)| w[i] > v) {
                best = Some((i, w[i]));
            }
        }
        let Some((t, _)) = best else { break };
        passive[t] = true;
        loop {
            iters += 1;
            if iters > max_iters {
                return Some(x);
            }
            if !solve_passive(&passive, &mut s, &mut sub, &mut rhs, &mut idx) {
                return None;
            }
            let all_pos = (0..n).all(|i| !passive[i] || s[i] > 0.0);
            if all_pos {
                x.copy_from_slice(&s);
                break;
            }
            let mut alpha = f64::INFINITY;
            for i in 0..n {
                if passive[i] && s[i] <= 0.0 {
                    let denom = x[i] - s[i];
                    let r = if denom > 0.0 { x[i] / denom } else { 0.0 };
                    alpha = alpha.min(r);
                }
            }
            for i in 0..n {
                x[i] += alpha * (s[i] - x[i]);
            }
            for i in 0..n {
                if passive[i] && x[i] <= 1e-15 * (1.0 + s[i].abs()) {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
            if !passive.iter().any(|p| *p) {
                break;
            }
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn objective(a: &[f64], b: &[f64], x: &[f64], n: usize) -> f64 {
        let mut o = 0.0;
        for i in 0..n {
            for k in 0..n {
                o += x[i] * a[i * n + k] * x[k];
            }
            o -= 2.0 * b[i] * x[i];
        }
        o
    }

    /// Brute force: for every subset S, the unconstrained minimiser on S (zero elsewhere);
    /// the best feasible (all >= 0) one is the NNLS solution (the problem is strictly convex).
    fn brute_force(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
        let mut best = vec![0.0; n];
        let mut best_obj = 0.0;
        for mask in 1u32..(1 << n) {
            let idx: Vec<usize> = (0..n).filter(|i| mask & (1 << i) != 0).collect();
            let m = idx.len();
            let mut sub = vec![0.0; m * m];
            let mut rhs = vec![0.0; m];
            for r in 0..m {
                for c in 0..m {
                    sub[r * m + c] = a[idx[r] * n + idx[c]];
                }
                rhs[r] = b[idx[r]];
            }
            assert!(cholesky_in_place(&mut sub, m));
            cholesky_solve(&sub, m, &mut rhs);
            if rhs.iter().all(|v| *v >= 0.0) {
                let mut x = vec![0.0; n];
                for r in 0..m {
                    x[idx[r]] = rhs[r];
                }
                let o = objective(a, b, &x, n);
                if o < best_obj {
                    best_obj = o;
                    best = x;
                }
            }
        }
        best
    }

    #[test]
    fn nnls_matches_brute_force_on_random_problems() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut n_with_active_constraint = 0;
        for trial in 0..300 {
            let n = 1 + trial % 6;
            let m = n + 3;
            let mm: Vec<f64> = (0..m * n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let z: Vec<f64> = (0..m).map(|_| rng.gen_range(-2.0..2.0)).collect();
            let mut a = vec![0.0; n * n];
            let mut b = vec![0.0; n];
            for r in 0..m {
                for i in 0..n {
                    b[i] += mm[r * n + i] * z[r];
                    for k in 0..n {
                        a[i * n + k] += mm[r * n + i] * mm[r * n + k];
                    }
                }
            }
            for i in 0..n {
                a[i * n + i] += 1e-6;
            }
            let x = nnls_gram(&a, &b, n, 100).unwrap();
            let xb = brute_force(&a, &b, n);
            assert!(x.iter().all(|v| *v >= 0.0));
            if xb.contains(&0.0) {
                n_with_active_constraint += 1;
            }
            for i in 0..n {
                assert!(
                    (x[i] - xb[i]).abs() < 1e-8 * (1.0 + xb[i].abs()),
                    "trial {trial}: {x:?} vs {xb:?}"
                );
            }
        }
        assert!(
            n_with_active_constraint > 100,
            "too few problems exercised the constraint: {n_with_active_constraint}"
        );
    }

    #[test]
    fn nnls_rejects_bad_shapes() {
        assert!(nnls_gram(&[1.0], &[1.0, 2.0], 1, 10).is_none());
    }
}
