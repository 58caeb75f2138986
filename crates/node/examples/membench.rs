//! Throwaway experiment.
fn main() {
    let which = match std::env::args().nth(1).as_deref() {
        Some("plain") => slipmap_node::bench::BenchWriter::PlainTransientLocal,
        Some("limits") => slipmap_node::bench::BenchWriter::LimitsOnly,
        _ => slipmap_node::bench::BenchWriter::Bounded,
    };
    let secs: f64 = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let dds = slipmap_node::dds::DdsConfig { domain_id: 77, localhost_only: true };
    let s = slipmap_node::bench::costmap_memory_run(&dds, which, secs, 100.0, 200, 2.0, |s| println!("{:.1} {:.1}MB {}", s.t_s, s.rss_kb as f64/1024.0, s.published)).unwrap();
    println!("slope {:.1} kB/s", slipmap_node::bench::rss_slope_kb_per_s(&s, 2.0));
}
