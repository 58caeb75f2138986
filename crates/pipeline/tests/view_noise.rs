//! The look-ahead view noise (crates/pipeline/src/view_noise.rs) is part of what a pipeline
//! learns: it is reloaded from `data_dir` on start (bit for bit), forgotten by `reset`, and a
//! damaged file is logged and learnt afresh, never fatal.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use slipmap_pipeline::view_noise::{ViewNoise, MIN_PAIRS};
use slipmap_pipeline::{Params, Pipeline};

fn learnt() -> ViewNoise {
    let mut v = ViewNoise::default();
    for i in 0..MIN_PAIRS + 7 {
        let x = (i as f64 * 0.37).sin();
        assert!(v.record(4.6, &[0.2 + x, 0.1, -x], &[0.2, 0.15, 0.0]));
        assert!(v.record(1.4, &[0.21, 0.1 + 0.01 * x, 0.0], &[0.2, 0.1, 0.0]));
    }
    v
}

#[test]
fn restart_reloads_the_view_noise_and_reset_forgets_it() {
    let dir = tempfile::tempdir().unwrap();
    let v = learnt();
    v.save(dir.path()).unwrap();
    let mut p = Pipeline::new(Params::default(), dir.path()).unwrap();
    assert_eq!(p.view_noise().pairs_per_band(), v.pairs_per_band());
    let bits = |n: Option<(Vec<f64>, Vec<f64>)>| {
        let (m, c) = n.unwrap();
        m.iter().chain(&c).map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    assert_eq!(bits(p.view_noise().noise(4)), bits(v.noise(4)));
    assert_eq!(bits(p.view_noise().noise(1)), bits(v.noise(1)));
    // load_on_start off: nothing reloaded
    let fresh = Params {
        load_on_start: false,
        ..Params::default()
    };
    let q = Pipeline::new(fresh, dir.path()).unwrap();
    assert_eq!(q.view_noise().n_pairs(), 0);
    // reset forgets it on disk too
    p.reset().unwrap();
    assert_eq!(p.view_noise().n_pairs(), 0);
    assert!(!ViewNoise::path(dir.path()).exists());
    let again = Pipeline::new(Params::default(), dir.path()).unwrap();
    assert_eq!(again.view_noise().n_pairs(), 0);
}

#[test]
fn a_damaged_view_noise_file_is_learnt_afresh() {
    let dir = tempfile::tempdir().unwrap();
    learnt().save(dir.path()).unwrap();
    let path = ViewNoise::path(dir.path());
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &text[..text.len() / 2]).unwrap();
    let p = Pipeline::new(Params::default(), dir.path()).expect("a damaged file is not fatal");
    assert_eq!(p.view_noise().n_pairs(), 0);
}
