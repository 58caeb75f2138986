//! Development harness: texton histograms of one run of a patch table, as CSV on stdout.
//! `cargo run --release --example dump_hist -- TABLE.csv RUN`
#![allow(missing_docs, clippy::unwrap_used)]
use slipmap_vision::{PatchRef, TextonDictionary, TextonParams};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let path = std::path::Path::new(&a[1]);
    let run = &a[2];
    let dir = path.parent().unwrap();
    let text = std::fs::read_to_string(path).unwrap();
    let mut rows = Vec::new();
    for l in text.lines().skip(1) {
        let c: Vec<&str> = l.split(',').collect();
        if c[0] != run { continue; }
        let img = image::open(dir.join(c[2])).unwrap().to_rgb8();
        let n = |i: usize| c[i].parse::<u32>().unwrap();
        let p = image::imageops::crop_imm(&img, n(3), n(4), n(5), n(6)).to_image();
        rows.push((c[1].to_string(), c[9].to_string(), p, c[2].to_string()));
    }
    let train: Vec<PatchRef> = rows.iter().filter(|r| r.0 == "train").map(|r| (&r.2).into()).collect();
    let t = std::time::Instant::now();
    let cw: f64 = a.get(3).map_or(2.0, |s| s.parse().unwrap());
    let d = TextonDictionary::fit(&TextonParams { colour_weight: cw, ..TextonParams::default() }, &train).unwrap();
    eprintln!("dict {:?}", t.elapsed());
    for r in &rows {
        let h = d.histogram((&r.2).into()).unwrap();
        let hs: Vec<String> = h.iter().map(|v| format!("{v:.5}")).collect();
        println!("{},{},{},{}", r.0, r.1, r.3, hs.join(","));
    }
}
