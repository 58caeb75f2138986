//! Reading bags: a single `.mcap` file or a rosbag2 bag folder.
//!
//! Files are read as a stream (the MCAP linear reader), so a file without summary (a recording
//! that was cut) still yields every message of every complete chunk, then a clear
//! [`BagError::Mcap`]. Chunk CRCs are checked before a chunk's messages are yielded, so a
//! corrupted chunk gives an error, not garbage. Several files of a folder are merged by log time.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use slipmap_msgs::RosMessage;

use crate::error::{io_err, BagError, Result};
use crate::metadata::{BagMetadata, MetadataFile};

/// One message read from a bag, still CDR-encoded.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMessage {
    /// Topic name.
    pub topic: Arc<str>,
    /// ROS 2 type name of the channel's schema (`sensor_msgs/msg/Image`; empty if none).
    pub type_name: Arc<str>,
    /// Message encoding of the channel (`cdr` in rosbag2 bags).
    pub encoding: Arc<str>,
    /// Log (receive) time (ns).
    pub log_time_ns: u64,
    /// Publish time (ns).
    pub publish_time_ns: u64,
    /// The serialized message (CDR with its 4-byte encapsulation header).
    pub data: Vec<u8>,
}

impl RawMessage {
    /// Decodes the message as `T`; the channel's type name must be `T::TYPE_NAME`.
    pub fn decode<T: RosMessage>(&self) -> Result<T> {
        if &*self.type_name != T::TYPE_NAME {
            return Err(BagError::TypeMismatch {
                topic: self.topic.to_string(),
                existing: self.type_name.to_string(),
                requested: T::TYPE_NAME.to_string(),
            });
        }
        slipmap_msgs::decode_cdr(&self.data).map_err(|source| BagError::Decode {
            topic: self.topic.to_string(),
            log_time_ns: self.log_time_ns,
            source,
        })
    }
}

/// An opened bag (file list and, for a folder, its metadata.yaml).
#[derive(Debug, Clone)]
pub struct BagReader {
    path: PathBuf,
    files: Vec<PathBuf>,
    metadata: Option<BagMetadata>,
}

impl BagReader {
    /// Opens a `.mcap` file or a rosbag2 bag folder (its metadata.yaml lists the files; without
    /// metadata.yaml, every `*.mcap` in the folder is read, sorted by name).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let meta = std::fs::metadata(&path).map_err(io_err(&path))?;
        if meta.is_file() {
            return Ok(Self {
                files: vec![path.clone()],
                path,
                metadata: None,
            });
        }
        let yaml_path = path.join("metadata.yaml");
        let metadata = if yaml_path.is_file() {
            let text = std::fs::read_to_string(&yaml_path).map_err(io_err(&yaml_path))?;
            let doc: MetadataFile =
                serde_yaml::from_str(&text).map_err(|source| BagError::MetadataYaml {
                    path: yaml_path.clone(),
                    source,
                })?;
            Some(doc.rosbag2_bagfile_information)
        } else {
            None
        };
        let files: Vec<PathBuf> = match &metadata {
            Some(m) => {
                if m.storage_identifier != "mcap" {
                    return Err(BagError::Metadata {
                        path: yaml_path,
                        message: format!(
                            "storage_identifier {:?} is not supported (only mcap)",
                            m.storage_identifier
                        ),
                    });
                }
                m.relative_file_paths
                    .iter()
                    .map(|p| {
                        let name = Path::new(p)
                            .file_name()
                            .map(PathBuf::from)
                            .unwrap_or_default();
                        path.join(name)
                    })
                    .collect()
            }
            None => {
                let mut v: Vec<PathBuf> = std::fs::read_dir(&path)
                    .map_err(io_err(&path))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                    .collect();
                v.sort();
                v
            }
        };
        if files.is_empty() {
            return Err(BagError::NotABag { path });
        }
        for f in &files {
            if !f.is_file() {
                return Err(BagError::Io {
                    path: f.clone(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "file listed in metadata.yaml is missing",
                    ),
                });
            }
        }
        Ok(Self {
            path,
            files,
            metadata,
        })
    }

    /// The path given to [`BagReader::open`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The MCAP files of the bag, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The bag folder's metadata.yaml, if any.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// Iterates over the messages of the selected topics (`None`: all), in log-time order across
    /// files (in file order within a file, which is log-time order for recorded bags). Messages
    /// on other topics are skipped. After an error the iterator ends.
    pub fn messages(&self, topics: Option<&[&str]>) -> Result<Messages> {
        let filter: Option<BTreeSet<String>> =
            topics.map(|t| t.iter().map(|s| s.to_string()).collect());
        let mut streams = Vec::with_capacity(self.files.len());
        for f in &self.files {
            streams.push(FileStream::open(f, filter.clone())?);
        }
        let pending = vec![None; streams.len()];
        Ok(Messages {
            streams,
            pending,
            deferred_error: None,
            done: false,
        })
    }

    /// Reads every message of one topic and decodes it as `T`: (log time ns, message).
    pub fn read_topic<T: RosMessage>(&self, topic: &str) -> Result<Vec<(u64, T)>> {
        let mut out = Vec::new();
        for m in self.messages(Some(&[topic]))? {
            let m = m?;
            out.push((m.log_time_ns, m.decode::<T>()?));
        }
        Ok(out)
    }
}

#[derive(Debug, Clone)]
struct ChannelInfo {
    topic: Arc<str>,
    type_name: Arc<str>,
    encoding: Arc<str>,
    selected: bool,
}

/// Largest uncompressed size a compressed chunk of `compressed` bytes can decode to: zstd
/// needs at least 4 bytes (block header and one RLE byte) per 128 KiB block, lz4 at least one
/// byte per 255 bytes of a match; an uncompressed chunk holds exactly its bytes.
fn chunk_capacity(compression: &str, compressed: usize) -> u64 {
    let c = compressed as u64;
    match compression {
        "" => c,
        "zstd" => c.saturating_mul(32 << 10).saturating_add(128 << 10),
        "lz4" => c.saturating_mul(256).saturating_add(64 << 10),
        // Unsupported: the chunk reader reports the compression, nothing is decoded.
        _ => c,
    }
}

/// Schemas and channels seen so far in one file, and the topic selection.
struct Catalog {
    schemas: BTreeMap<u16, Arc<str>>,
    channels: BTreeMap<u16, ChannelInfo>,
    filter: Option<BTreeSet<String>>,
    messages_read: u64,
}

impl Catalog {
    /// Takes one record: a selected message is returned, schemas and channels are noted.
    /// Parses one record and [`Catalog::take`]s it; a record that does not parse is an error.
    fn parse_and_take(
        &mut self,
        opcode: u8,
        data: &[u8],
        path: &Path,
    ) -> Option<Result<RawMessage>> {
        match parse_record(opcode, data, path, self.messages_read) {
            Ok(record) => self.take(record, path),
            Err(e) => Some(Err(e)),
        }
    }

    fn take(&mut self, record: Record<'_>, path: &Path) -> Option<Result<RawMessage>> {
        match record {
            Record::Schema { header, .. } => {
                self.schemas
                    .insert(header.id, Arc::from(header.name.as_str()));
            }
            Record::Channel(c) => {
                let type_name = self
                    .schemas
                    .get(&c.schema_id)
                    .cloned()
                    .unwrap_or_else(|| Arc::from(""));
                let selected = self.filter.as_ref().is_none_or(|f| f.contains(&c.topic));
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        topic: Arc::from(c.topic.as_str()),
                        type_name,
                        encoding: Arc::from(c.message_encoding.as_str()),
                        selected,
                    },
                );
            }
            Record::Message { header, data } => {
                let Some(ch) = self.channels.get(&header.channel_id) else {
                    return Some(Err(BagError::UnknownChannel {
                        path: path.to_path_buf(),
                        channel_id: header.channel_id,
                    }));
                };
                if !ch.selected {
                    return None;
                }
                self.messages_read += 1;
                return Some(Ok(RawMessage {
                    topic: ch.topic.clone(),
                    type_name: ch.type_name.clone(),
                    encoding: ch.encoding.clone(),
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: data.into_owned(),
                }));
            }
            _ => {}
        }
        None
    }
}

/// Streaming reader of one MCAP file.
///
/// Every allocation is bounded by what the file can hold: a read is only made for bytes that
/// remain in the file (a record claiming more is an error before anything is allocated), and
/// each chunk is decoded by its own reader whose record limit is what that chunk can hold.
struct FileStream {
    path: PathBuf,
    file: File,
    /// File length (bytes; re-read when a read would go past it, for a file still growing).
    len: u64,
    /// Bytes read from the file so far.
    pos: u64,
    reader: LinearReader,
    /// Reader of the chunk being read, if any.
    chunk: Option<LinearReader>,
    catalog: Catalog,
    finished: bool,
}

impl FileStream {
    fn open(path: &Path, filter: Option<BTreeSet<String>>) -> Result<Self> {
        let file = File::open(path).map_err(io_err(path))?;
        let len = file.metadata().map_err(io_err(path))?.len();
        // No record (chunks included: they are emitted whole) is longer than the file.
        let limit = usize::try_from(len).unwrap_or(usize::MAX);
        let options = LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(limit);
        Ok(Self {
            path: path.to_path_buf(),
            file,
            len,
            pos: 0,
            reader: LinearReader::new_with_options(options),
            chunk: None,
            catalog: Catalog {
                schemas: BTreeMap::new(),
                channels: BTreeMap::new(),
                filter,
                messages_read: 0,
            },
            finished: false,
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> BagError {
        BagError::Mcap {
            path: self.path.clone(),
            messages_read: self.catalog.messages_read,
            source,
        }
    }

    /// Refuses a read of `need` bytes that the rest of the file cannot hold (a corrupted or
    /// truncated length), before anything is allocated.
    fn check_room(&mut self, need: usize) -> Result<()> {
        let need = need as u64;
        if need > self.len.saturating_sub(self.pos) {
            // The file may have grown since it was opened (a bag still being recorded).
            if let Ok(m) = self.file.metadata() {
                self.len = m.len();
            }
        }
        let available = self.len.saturating_sub(self.pos);
        if need > available {
            return Err(BagError::TooLong {
                path: self.path.clone(),
                messages_read: self.catalog.messages_read,
                what: "the next record",
                claimed: need,
                available,
            });
        }
        Ok(())
    }

    /// The next selected message, `None` at the end, or an error (after which it is finished).
    fn next_message(&mut self) -> Option<Result<RawMessage>> {
        if self.finished {
            return None;
        }
        let r = self.next_inner();
        if !matches!(r, Some(Ok(_))) {
            self.finished = true;
        }
        r
    }

    fn next_inner(&mut self) -> Option<Result<RawMessage>> {
        loop {
            if let Some(chunk) = self.chunk.as_mut() {
                let (opcode, data) = match chunk.next_event() {
                    None => {
                        self.chunk = None;
                        continue;
                    }
                    Some(Err(e)) => return Some(Err(self.mcap_err(e))),
                    // The whole chunk is loaded: wanting more is its end (or a corrupt length).
                    Some(Ok(LinearReadEvent::ReadRequest(_))) => {
                        chunk.notify_read(0);
                        continue;
                    }
                    Some(Ok(LinearReadEvent::Record { data, opcode })) => (opcode, data),
                };
                if let Some(r) = self.catalog.parse_and_take(opcode, data, &self.path) {
                    return Some(r);
                }
                continue;
            }
            let event = match self.reader.next_event()? {
                Ok(ev) => ev,
                Err(e) => return Some(Err(self.mcap_err(e))),
            };
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(n) => {
                    if let Err(e) = self.check_room(n) {
                        return Some(Err(e));
                    }
                    let buf = self.reader.insert(n);
                    match self.file.read(buf) {
                        Ok(k) => {
                            self.pos += k as u64;
                            self.reader.notify_read(k);
                        }
                        Err(source) => {
                            return Some(Err(BagError::Io {
                                path: self.path.clone(),
                                source,
                            }))
                        }
                    }
                    continue;
                }
                LinearReadEvent::Record { data, opcode } => (opcode, data),
            };
            if opcode == mcap::records::op::CHUNK {
                match open_chunk(data, &self.path, self.catalog.messages_read) {
                    Ok(r) => self.chunk = Some(r),
                    Err(e) => return Some(Err(e)),
                }
                continue;
            }
            if let Some(r) = self.catalog.parse_and_take(opcode, data, &self.path) {
                return Some(r);
            }
        }
    }
}

/// Parses one record with the mcap crate after checking the length claims of its fields
/// (crate `check`): a claim past the record's end is [`BagError::TooLong`], never an allocation.
pub(crate) fn parse_record<'a>(
    opcode: u8,
    data: &'a [u8],
    path: &Path,
    messages_read: u64,
) -> Result<Record<'a>> {
    if let Some(o) = crate::check::overlong_field(opcode, data) {
        return Err(BagError::TooLong {
            path: path.to_path_buf(),
            messages_read,
            what: o.what,
            claimed: o.claimed,
            available: o.available,
        });
    }
    mcap::parse_record(opcode, data).map_err(|source| BagError::Mcap {
        path: path.to_path_buf(),
        messages_read,
        source,
    })
}

/// A reader of one chunk record (`body`: the record without opcode and length), its CRC
/// checked before any record is yielded; a chunk claiming more than it can hold (see
/// [`chunk_capacity`]) is an error before anything is decompressed.
fn open_chunk(body: &[u8], path: &Path, messages_read: u64) -> Result<LinearReader> {
    let mcap_err = |source| BagError::Mcap {
        path: path.to_path_buf(),
        messages_read,
        source,
    };
    let (claimed, capacity) =
        match parse_record(mcap::records::op::CHUNK, body, path, messages_read)? {
            Record::Chunk { header, data } => (
                header.uncompressed_size,
                chunk_capacity(&header.compression, data.len()),
            ),
            _ => return Err(mcap_err(mcap::McapError::UnexpectedEoc)),
        };
    if claimed > capacity {
        return Err(BagError::TooLong {
            path: path.to_path_buf(),
            messages_read,
            what: "a chunk's uncompressed size",
            claimed,
            available: capacity,
        });
    }
    let limit = usize::try_from(claimed.max(body.len() as u64)).unwrap_or(usize::MAX);
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_validate_chunk_crcs(true)
        .with_record_length_limit(limit);
    let mut reader = LinearReader::new_with_options(options);
    let n = body.len() + 9;
    let buf = reader.insert(n);
    buf[0] = mcap::records::op::CHUNK;
    buf[1..9].copy_from_slice(&(body.len() as u64).to_le_bytes());
    buf[9..n].copy_from_slice(body);
    reader.notify_read(n);
    Ok(reader)
}

/// Iterator over the messages of a bag (see [`BagReader::messages`]).
pub struct Messages {
    streams: Vec<FileStream>,
    /// Next message of each stream, if fetched.
    pending: Vec<Option<RawMessage>>,
    deferred_error: Option<BagError>,
    done: bool,
}

impl Iterator for Messages {
    type Item = Result<RawMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        // Refill: every live stream has its next message pending (errors are deferred so that
        // the other files' messages are still delivered first).
        for (i, s) in self.streams.iter_mut().enumerate() {
            if self.pending[i].is_none() {
                match s.next_message() {
                    Some(Ok(m)) => self.pending[i] = Some(m),
                    Some(Err(e)) if self.deferred_error.is_none() => self.deferred_error = Some(e),
                    Some(Err(e)) => {
                        tracing::warn!(error = %e, "another file of the bag failed too")
                    }
                    None => {}
                }
            }
        }
        let best = self
            .pending
            .iter()
            .enumerate()
            .filter_map(|(i, m)| m.as_ref().map(|m| (m.log_time_ns, i)))
            .min();
        match best {
            Some((_, i)) => self.pending[i].take().map(Ok),
            None => {
                self.done = true;
                self.deferred_error.take().map(Err)
            }
        }
    }
}
