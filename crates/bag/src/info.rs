//! Bag statistics for `slipmap bag info`: topics, types, counts, rates, duration, compression.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{Read, Seek};
use std::path::Path;

use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

use crate::error::Result;
use crate::reader::BagReader;

/// Statistics of one topic.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicStats {
    /// Topic name.
    pub topic: String,
    /// ROS 2 type name.
    pub type_name: String,
    /// Number of messages.
    pub count: u64,
    /// Log time of the first message (ns).
    pub first_ns: u64,
    /// Log time of the last message (ns).
    pub last_ns: u64,
    /// Total payload bytes.
    pub bytes: u64,
}

impl TopicStats {
    /// Mean message rate (Hz) between the first and last message (0 with fewer than 2 messages).
    pub fn rate_hz(&self) -> f64 {
        if self.count < 2 || self.last_ns <= self.first_ns {
            return 0.0;
        }
        (self.count - 1) as f64 / ((self.last_ns - self.first_ns) as f64 * 1e-9)
    }
}

/// Statistics of a whole bag, from a full streaming read (so it works on cut files too).
#[derive(Debug, Clone, PartialEq)]
pub struct BagInfo {
    /// Per topic, sorted by topic name.
    pub topics: Vec<TopicStats>,
    /// Total number of messages read.
    pub message_count: u64,
    /// Log time of the first message (ns).
    pub start_ns: u64,
    /// Log time of the last message (ns).
    pub end_ns: u64,
    /// Chunk compressions found in the summaries (`none`, `lz4`, `zstd`), sorted.
    pub compression: Vec<String>,
    /// Files without a readable summary section (cut or unfinished recordings).
    pub files_without_summary: Vec<String>,
    /// The error that ended the read, if the bag is truncated or corrupted.
    pub error: Option<String>,
}

impl BagInfo {
    /// Time from the first to the last message (s).
    pub fn duration_s(&self) -> f64 {
        self.end_ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }
}

fn chunk_compressions(path: &Path) -> Option<BTreeSet<String>> {
    let mut file = File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(256 << 20),
    );
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let k = file.read(reader.insert(n)).ok()?;
                reader.notify_read(k);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).ok()?;
                reader.notify_seeked(pos);
            }
        }
    }
    let summary = reader.finish()?;
    Some(
        summary
            .chunk_indexes
            .iter()
            .map(|c| {
                if c.compression.is_empty() {
                    "none".to_string()
                } else {
                    c.compression.clone()
                }
            })
            .collect(),
    )
}

impl BagReader {
    /// Reads the whole bag and gathers its statistics. A truncated or corrupted file still gives
    /// the statistics of every complete message, with [`BagInfo::error`] set.
    pub fn info(&self) -> Result<BagInfo> {
        let mut topics: BTreeMap<String, TopicStats> = BTreeMap::new();
        let mut error = None;
        let mut count = 0_u64;
        let (mut start, mut end) = (u64::MAX, 0_u64);
        for m in self.messages(None)? {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    error = Some(e.to_string());
                    break;
                }
            };
            count += 1;
            start = start.min(m.log_time_ns);
            end = end.max(m.log_time_ns);
            let t = topics
                .entry(m.topic.to_string())
                .or_insert_with(|| TopicStats {
                    topic: m.topic.to_string(),
                    type_name: m.type_name.to_string(),
                    count: 0,
                    first_ns: u64::MAX,
                    last_ns: 0,
                    bytes: 0,
                });
            t.count += 1;
            t.first_ns = t.first_ns.min(m.log_time_ns);
            t.last_ns = t.last_ns.max(m.log_time_ns);
            t.bytes += m.data.len() as u64;
        }
        let mut compression = BTreeSet::new();
        let mut files_without_summary = Vec::new();
        for f in self.files() {
            match chunk_compressions(f) {
                Some(c) => compression.extend(c),
                None => files_without_summary.push(f.display().to_string()),
            }
        }
        if count == 0 {
            start = 0;
        }
        Ok(BagInfo {
            topics: topics.into_values().collect(),
            message_count: count,
            start_ns: start,
            end_ns: end,
            compression: compression.into_iter().collect(),
            files_without_summary,
            error,
        })
    }
}
