//! Replays the committed fuzz corpora (`fuzz/corpus/<target>/`) and the crashes found and fixed
//! (`fuzz/regressions/<target>/`) through the fuzz targets' bodies: a panic fails the test.
//! Runs on stable in every test run; the coverage-guided fuzzing itself is `fuzz/README.md`.

use std::path::{Path, PathBuf};

fn inputs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.is_file());
    v.sort();
    v
}

#[test]
fn every_corpus_input_and_every_fixed_crash_replays_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    for (name, run) in slipmap_fuzzing::TARGETS {
        let corpus = inputs(&root.join("corpus").join(name));
        // the seeds are committed: an empty corpus means the fuzzing set-up lost its inputs
        assert!(
            corpus.len() >= 3,
            "{name}: {} corpus inputs in fuzz/corpus/{name}",
            corpus.len()
        );
        let crashes = inputs(&root.join("regressions").join(name));
        for path in corpus.iter().chain(&crashes) {
            let data = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            run(&data);
        }
        eprintln!(
            "{name}: {} corpus inputs, {} fixed crashes replayed",
            corpus.len(),
            crashes.len()
        );
    }
}
