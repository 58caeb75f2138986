//! Criterion bench `em_fit`: the automatic-supervision EM (K = 3, d = 2, 100 iterations, no
//! convergence test) from a fixed initialisation (terciles of f0), as shared/ref/time_em.py
//! times the Python reference; N = 1e3, 1e4, 1e5, 1e6 samples of the paper's Sec. II-D
//! simulation. The anchor (Python) runs in `slipmap bench em`, which prints the ratio.
#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use slipmap_learn::em::{bench_em_fixed_iters, simulate_table1, tercile_labels};

fn em_fit(c: &mut Criterion) {
    let mut group = c.benchmark_group("em_fit");
    group.sample_size(10);
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        let ds = simulate_table1(n, 7);
        let init = tercile_labels(&ds);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| bench_em_fixed_iters(&ds, &init, 3, 100).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, em_fit);
criterion_main!(benches);
