//! `slipmap bag`: inspect rosbag2 MCAP bags.

use anyhow::Context;
use slipmap_bag::{BagInfo, BagReader};

/// Command-line arguments of `slipmap bag`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do with the bag.
    #[command(subcommand)]
    pub command: BagCommand,
}

/// Subcommands of `slipmap bag`.
#[derive(Debug, clap::Subcommand)]
pub enum BagCommand {
    /// Print topics, types, message counts, rates, duration and compression of a bag.
    Info {
        /// A rosbag2 bag folder (with metadata.yaml) or a single .mcap file.
        path: std::path::PathBuf,
    },
}

/// Runs `slipmap bag`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        BagCommand::Info { path } => {
            let reader = BagReader::open(&path)
                .with_context(|| format!("opening bag {}", path.display()))?;
            let info = reader
                .info()
                .with_context(|| format!("reading bag {}", path.display()))?;
            let files: Vec<String> = reader
                .files()
                .iter()
                .map(|f| f.display().to_string())
                .collect();
            print!(
                "{}",
                format_info(&path.display().to_string(), &files, &info)
            );
            if let Some(e) = &info.error {
                anyhow::bail!("bag {} is truncated or corrupted: {e}", path.display());
            }
            Ok(())
        }
    }
}

/// The `bag info` report as text.
fn format_info(path: &str, files: &[String], info: &BagInfo) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "path:        {path}");
    let _ = writeln!(s, "files:       {}", files.join(", "));
    let _ = writeln!(s, "messages:    {}", info.message_count);
    let secs = |ns: u64| format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000);
    let _ = writeln!(
        s,
        "duration:    {:.3} s (start {} s, end {} s)",
        info.duration_s(),
        secs(info.start_ns),
        secs(info.end_ns)
    );
    let compression = if info.compression.is_empty() {
        "unknown".to_string()
    } else {
        info.compression.join(", ")
    };
    let _ = writeln!(s, "compression: {compression}");
    if !info.files_without_summary.is_empty() {
        let _ = writeln!(
            s,
            "no summary:  {} (cut or unfinished recording)",
            info.files_without_summary.join(", ")
        );
    }
    let topic_w = info
        .topics
        .iter()
        .map(|t| t.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let type_w = info
        .topics
        .iter()
        .map(|t| t.type_name.len())
        .max()
        .unwrap_or(4)
        .max(4);
    let _ = writeln!(s, "topics:      {}", info.topics.len());
    let _ = writeln!(
        s,
        "  {:<topic_w$}  {:<type_w$}  {:>8}  {:>9}  {:>10}",
        "topic", "type", "count", "rate_hz", "bytes"
    );
    for t in &info.topics {
        let _ = writeln!(
            s,
            "  {:<topic_w$}  {:<type_w$}  {:>8}  {:>9.2}  {:>10}",
            t.topic,
            t.type_name,
            t.count,
            t.rate_hz(),
            t.bytes
        );
    }
    if let Some(e) = &info.error {
        let _ = writeln!(s, "error:       {e}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use slipmap_bag::TopicStats;

    #[test]
    fn report_lists_topics_rates_and_compression() {
        let info = BagInfo {
            topics: vec![TopicStats {
                topic: "/imu/data".into(),
                type_name: "sensor_msgs/msg/Imu".into(),
                count: 101,
                first_ns: 0,
                last_ns: 1_000_000_000,
                bytes: 32_400,
            }],
            message_count: 101,
            start_ns: 0,
            end_ns: 1_000_000_000,
            compression: vec!["zstd".into()],
            files_without_summary: vec![],
            error: None,
        };
        let text = format_info("b", &["b/b_0.mcap".into()], &info);
        assert!(
            text.contains("duration:    1.000 s (start 0.000000000 s, end 1.000000000 s)"),
            "{text}"
        );
        assert!(text.contains("compression: zstd"), "{text}");
        assert!(text.contains("sensor_msgs/msg/Imu"), "{text}");
        assert!(text.contains("100.00"), "{text}");
        assert!(text.contains("messages:    101"), "{text}");
    }
}
