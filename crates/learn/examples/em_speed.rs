//! Times one automatic EM fit (K = 3, d = 2, 100 iterations) at a given N (profiling aid).
use slipmap_learn::em::{bench_em_fixed_iters, simulate_table1, tercile_labels};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let ds = simulate_table1(n, 7);
    let init = tercile_labels(&ds);
    match bench_em_fixed_iters(&ds, &init, 3, 100) {
        Ok(ll) => println!("n {n} ll {ll}"),
        Err(e) => eprintln!("error: {e}"),
    }
}
