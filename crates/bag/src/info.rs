//! Bag statistics for `slipmap bag info`: topics, types, counts, rates, duration, compression.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use mcap::records::Record;

use crate::error::Result;
use crate::reader::{parse_record, BagReader};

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

/// MCAP magic bytes at both ends of a file.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Footer record (opcode, length, summary start, summary offset start, summary CRC) plus magic.
const FOOTER_AND_MAGIC: u64 = 1 + 8 + 20 + 8;

/// The chunk compressions named by a file's summary (its chunk indexes); `None` when the file
/// has no readable summary. The summary section is read and its records walked here, each
/// record's length and fields checked before the mcap crate parses it (crate `check`).
fn chunk_compressions(path: &Path) -> Option<BTreeSet<String>> {
    let mut file = File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    let footer_at = len.checked_sub(FOOTER_AND_MAGIC)?;
    let mut footer = [0u8; FOOTER_AND_MAGIC as usize];
    file.seek(SeekFrom::Start(footer_at)).ok()?;
    file.read_exact(&mut footer).ok()?;
    if footer[0] != mcap::records::op::FOOTER || &footer[29..] != MAGIC {
        return None;
    }
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().ok()?);
    if summary_start == 0 || summary_start >= footer_at {
        return None;
    }
    let mut summary = vec![0u8; usize::try_from(footer_at - summary_start).ok()?];
    file.seek(SeekFrom::Start(summary_start)).ok()?;
    file.read_exact(&mut summary).ok()?;
    let mut out = BTreeSet::new();
    let mut rest = &summary[..];
    while !rest.is_empty() {
        let opcode = *rest.first()?;
        let body_len =
            usize::try_from(u64::from_le_bytes(rest.get(1..9)?.try_into().ok()?)).ok()?;
        let body = rest.get(9..9usize.checked_add(body_len)?)?;
        rest = &rest[9 + body_len..];
        if opcode != mcap::records::op::CHUNK_INDEX {
            continue;
        }
        if let Ok(Record::ChunkIndex(c)) = parse_record(opcode, body, path, 0) {
            out.insert(if c.compression.is_empty() {
                "none".to_string()
            } else {
                c.compression.clone()
            });
        }
    }
    Some(out)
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
