//! A bounded, deterministic mutation run of every fuzz target on stable Rust (CI's fuzz smoke
//! run): `MUTANTS_PER_TARGET` mutants per target (1-8 operations, splices from the next input),
//! taken in turn from the corpus inputs, are fed to the target's body; a panic fails the test and
//! prints the seed. `SLIPMAP_FUZZ_MUTANTS` sets another count for a longer run.

use std::path::Path;

use slipmap_fuzzing::mutate::{mutated, Rng};

const MUTANTS_PER_TARGET: usize = 3000;

fn corpus(name: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/corpus")
        .join(name);
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect()
}

#[test]
fn mutants_of_the_corpus_never_panic_a_target() {
    let per_target = std::env::var("SLIPMAP_FUZZ_MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(MUTANTS_PER_TARGET);
    for (t, (name, run)) in slipmap_fuzzing::TARGETS.iter().enumerate() {
        let inputs = corpus(name);
        assert!(!inputs.is_empty(), "{name}: empty corpus");
        let mut total = 0;
        for m in 0..per_target {
            let i = m % inputs.len();
            let (input, other) = (&inputs[i], &inputs[(i + 1) % inputs.len()]);
            let seed = ((t as u64) << 48) | m as u64;
            let mutant = mutated(input, other, 8, &mut Rng::new(seed));
            let caught = std::panic::catch_unwind(|| run(&mutant));
            assert!(
                caught.is_ok(),
                "{name}: input {i} mutant seed {seed:#x} panicked ({} bytes)",
                mutant.len()
            );
            total += 1;
        }
        eprintln!("{name}: {total} mutants, no panic");
    }
}
