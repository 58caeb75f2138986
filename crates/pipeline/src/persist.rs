//! Data that must not be lost (DESIGN.md section 5): the append-only sample log and the model
//! snapshots in the data directory.
//!
//! Layout of `data_dir`:
//! - `samples/segment-NNNNNN.mcap`: MCAP files of `slipmap_msgs/msg/SlipSample` (CDR) on
//!   `/slipmap/samples` (the pipeline's [`Sample`]s, converted at the edge: written as
//!   [`crate::output::sample_msg`] gives them, read back by [`SampleLog::open`]). Every sample is flushed to the OS as its own chunk before `append`
//!   returns, so a crash (even SIGKILL) loses at most the sample being written. A restart reads
//!   every complete sample of every segment (a truncated tail is skipped) and starts a new
//!   segment, so no file is ever rewritten.
//! - `models/model-NNNNNN.json`: versioned model snapshots, each written to a temporary file,
//!   synced and renamed, so a snapshot is either complete or absent.
//! - `patches/sample-NNNNNNNN.patch` (texton features only): the image crop each sample's
//!   features came from ([`write_patch`], [`read_patch`]), so a featurizer refit can re-embed
//!   every stored sample ([`crate::refit`]); `featurizer/` holds the featurizer versions.
//!
//! This writes MCAP with the `mcap` crate directly (a local adapter) because the log needs a
//! flush per message and a reader that tolerates truncation.

use std::collections::{BTreeMap, VecDeque};
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::Point2;
use slipmap_geometry::grid::CellIdx;
use slipmap_msgs::slipmap_msgs::SlipSample;
use slipmap_msgs::RosMessage;

use crate::error::{BoxError, PipelineError, Result};
pub use crate::refit::store::{
    clear_patches, decode_patch, encode_patch, patch_path, read_patch, write_patch, PatchFileError,
    PATCH_DIR,
};
use crate::sample::Sample;

/// Topic of the samples inside the sample log.
pub const SAMPLE_LOG_TOPIC: &str = "/slipmap/samples";

fn io_err(path: &Path, source: std::io::Error) -> PipelineError {
    PipelineError::File {
        path: path.display().to_string(),
        source,
    }
}

fn log_err(path: &Path, source: impl Into<BoxError>) -> PipelineError {
    PipelineError::Log {
        path: path.display().to_string(),
        source: source.into(),
    }
}

/// Numbered files `prefix-NNNNNN.ext` of a folder, sorted by number.
fn numbered(dir: &Path, prefix: &str, ext: &str) -> Result<Vec<(u64, PathBuf)>> {
    let mut out = Vec::new();
    let rd = match fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(io_err(dir, e)),
    };
    for entry in rd {
        let entry = entry.map_err(|e| io_err(dir, e))?;
        let name = entry.file_name().to_string_lossy().to_string();
        if let Some(num) = name
            .strip_prefix(prefix)
            .and_then(|r| r.strip_suffix(ext))
            .and_then(|n| n.parse::<u64>().ok())
        {
            out.push((num, entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

/// Reads every complete SlipSample from an MCAP file, stopping quietly at a truncated tail.
/// Returns the samples and whether the file was complete.
pub fn read_sample_file(path: &Path) -> Result<(Vec<SlipSample>, bool)> {
    let bytes = fs::read(path).map_err(|e| io_err(path, e))?;
    let mut out = Vec::new();
    if bytes.len() < 8 {
        return Ok((out, false));
    }
    let stream = match mcap::MessageStream::new(&bytes) {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!(path = %path.display(), "skipping a sample log segment that does not start as MCAP: {e}");
            return Ok((out, false));
        }
    };
    let mut complete = true;
    for msg in stream {
        match msg {
            Ok(m) => {
                if m.channel.topic != SAMPLE_LOG_TOPIC {
                    continue;
                }
                match slipmap_msgs::decode_cdr::<SlipSample>(&m.data) {
                    Ok(s) => out.push(s),
                    Err(e) => {
                        tracing::warn!(path = %path.display(), "skipping an undecodable sample: {e}");
                    }
                }
            }
            Err(e) => {
                tracing::info!(path = %path.display(), "sample log ends early (truncated by a crash?): {e}; keeping {} samples", out.len());
                complete = false;
                break;
            }
        }
    }
    Ok((out, complete))
}

/// The pipeline sample of a logged message (the inverse of [`crate::output::sample_msg`]
/// but for the header's frame id).
pub fn sample_from_msg(m: &SlipSample) -> Sample {
    Sample {
        id: m.sample_id,
        stamp_ns: m.header.stamp.to_nanos(),
        cell: CellIdx::new(m.cell_ix, m.cell_iy),
        cell_centre_m: Point2::new(m.cell_x_m, m.cell_y_m),
        cell_m: m.cell_m,
        feature_kind: m.feature_kind.clone(),
        features: m.features.clone(),
        slope_deg: m.slope_deg,
        lateral_slope_deg: m.lateral_slope_deg,
        slip_pct: m.slip_pct,
        slip_std_pct: m.slip_std_pct,
        n_slip_measurements: m.n_slip_measurements,
        observed_stamp_ns: m.observed_stamp.to_nanos(),
        patch_range_m: m.patch_range_m,
        traverse_start_ns: m.traverse_start_stamp.to_nanos(),
        traverse_end_ns: m.traverse_end_stamp.to_nanos(),
    }
}

/// The append-only sample log.
pub struct SampleLog {
    dir: PathBuf,
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// A second handle of the current segment, to cut a failed append off its end.
    file: Option<File>,
    /// Length of the current segment after its last complete sample (bytes).
    good_len: u64,
    channel: u16,
    sequence: u32,
    /// Samples not yet in a segment (a write failed: full or failing disk), oldest first.
    pending: VecDeque<SlipSample>,
    /// `close` was called: appends are refused.
    closed: bool,
}

/// Most samples kept in memory while the disk refuses them (about 300 B each).
const MAX_PENDING: usize = 1 << 20;

impl SampleLog {
    /// Opens the log in `data_dir/samples`, returning every complete sample already logged
    /// (oldest first); new samples go to a new segment.
    pub fn open(data_dir: &Path) -> Result<(Self, Vec<Sample>)> {
        let dir = data_dir.join("samples");
        fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
        let mut samples = Vec::new();
        for (_, p) in &numbered(&dir, "segment-", ".mcap")? {
            let (s, _) = read_sample_file(p)?;
            samples.extend(s.iter().map(sample_from_msg));
        }
        let mut log = Self {
            path: dir.clone(),
            dir,
            writer: None,
            file: None,
            good_len: 0,
            channel: 0,
            sequence: 0,
            pending: VecDeque::new(),
            closed: false,
        };
        log.start_segment()?;
        Ok((log, samples))
    }

    /// Starts the next segment: header, schema and channel written and flushed. A segment that
    /// cannot be started (no space) is removed, so it never reads back as a broken file.
    fn start_segment(&mut self) -> Result<()> {
        let next = numbered(&self.dir, "segment-", ".mcap")?
            .last()
            .map_or(0, |(n, _)| n + 1);
        let path = self.dir.join(format!("segment-{next:06}.mcap"));
        let started = Self::create_segment(&path);
        if started.is_err() {
            let _ = fs::remove_file(&path);
        }
        let (writer, file, channel) = started?;
        self.good_len = file.metadata().map_err(|e| io_err(&path, e))?.len();
        self.path = path;
        self.writer = Some(writer);
        self.file = Some(file);
        self.channel = channel;
        self.sequence = 0;
        Ok(())
    }

    fn create_segment(path: &Path) -> Result<(mcap::Writer<BufWriter<File>>, File, u16)> {
        let file = File::create(path).map_err(|e| io_err(path, e))?;
        let handle = file.try_clone().map_err(|e| io_err(path, e))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("ros2")
            .use_chunks(false)
            .create(BufWriter::new(file))
            .map_err(|e| log_err(path, e))?;
        let schema = writer
            .add_schema(
                SlipSample::TYPE_NAME,
                "ros2msg",
                SlipSample::SCHEMA_TEXT.as_bytes(),
            )
            .map_err(|e| log_err(path, e))?;
        let mut meta = BTreeMap::new();
        meta.insert("offered_qos_profiles".to_string(), String::new());
        let channel = writer
            .add_channel(schema, SAMPLE_LOG_TOPIC, "cdr", &meta)
            .map_err(|e| log_err(path, e))?;
        writer.flush().map_err(|e| log_err(path, e))?;
        Ok((writer, handle, channel))
    }

    /// Folder of the log segments.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Samples waiting for the disk (a write failed; they are written first by the next
    /// append that succeeds).
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Appends one sample (as [`crate::output::sample_msg`] gives it) and flushes it to the OS
    /// before returning. When the disk refuses it (full, failing), the segment is cut back to its
    /// last complete sample and closed, the sample is kept in memory, and the error returned;
    /// the next append starts a new segment and writes every kept sample first, so logging
    /// resumes, in order, when space returns.
    pub fn append(&mut self, sample: &SlipSample) -> Result<()> {
        if self.closed {
            return Err(log_err(&self.path, "log is closed"));
        }
        if self.pending.len() >= MAX_PENDING {
            self.pending.pop_front();
        }
        self.pending.push_back(sample.clone());
        if self.writer.is_none() {
            self.start_segment()?;
        }
        while let Some(next) = self.pending.pop_front() {
            if let Err(e) = self.write_one(&next) {
                self.pending.push_front(next);
                self.abandon_segment();
                return Err(e);
            }
        }
        Ok(())
    }

    fn write_one(&mut self, sample: &SlipSample) -> Result<()> {
        let path = self.path.clone();
        let w = self
            .writer
            .as_mut()
            .ok_or_else(|| log_err(&path, "no open segment"))?;
        let data = slipmap_msgs::encode_cdr(sample).map_err(|e| log_err(&path, e))?;
        let t = sample.header.stamp.to_nanos().max(0) as u64;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channel,
                sequence: self.sequence,
                log_time: t,
                publish_time: t,
            },
            &data,
        )
        .map_err(|e| log_err(&path, e))?;
        w.flush().map_err(|e| log_err(&path, e))?;
        self.sequence = self.sequence.wrapping_add(1);
        if let Some(f) = &self.file {
            self.good_len = f.metadata().map_err(|e| io_err(&path, e))?.len();
        }
        Ok(())
    }

    /// Drops the current segment's writer after a failed write and cuts the file back to its
    /// last complete sample (whatever the writer's drop or the failed write left after it).
    fn abandon_segment(&mut self) {
        drop(self.writer.take());
        if let Some(f) = self.file.take() {
            if let Err(e) = f.set_len(self.good_len) {
                tracing::warn!(path = %self.path.display(), "cutting the failed sample log segment: {e}");
            }
        }
    }

    /// Finishes the current segment (writes its summary); later appends are refused.
    pub fn close(&mut self) -> Result<()> {
        self.closed = true;
        self.file = None;
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| log_err(&self.path, e))?;
            let mut inner = w.into_inner();
            inner.flush().map_err(|e| io_err(&self.path, e))?;
        }
        Ok(())
    }

    /// Deletes every segment (the `~/reset` service) and starts a fresh one.
    pub fn clear(&mut self) -> Result<()> {
        self.close()?;
        for (_, p) in numbered(&self.dir, "segment-", ".mcap")? {
            fs::remove_file(&p).map_err(|e| io_err(&p, e))?;
        }
        let data_dir = self
            .dir
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| self.dir.clone());
        let (fresh, _) = SampleLog::open(&data_dir)?;
        *self = fresh;
        Ok(())
    }
}

impl Drop for SampleLog {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            tracing::warn!("closing the sample log: {}", crate::refit::error_chain(&e));
        }
    }
}

/// Deletes the file at `path`; a file that is not there is no error.
pub fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(PipelineError::File {
            path: path.display().to_string(),
            source: e,
        }),
        _ => Ok(()),
    }
}

/// Writes `text` to `path` atomically: temporary file in the same folder, fsync, rename.
pub fn write_atomic(path: &Path, text: &str) -> Result<()> {
    write_atomic_bytes(path, text.as_bytes())
}

/// Writes `bytes` to `path` atomically: `path` + `.tmp` in the same folder, fsync, rename.
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().ok_or_else(|| PipelineError::Io {
        path: path.display().to_string(),
        reason: "no parent folder".into(),
    })?;
    fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    {
        let mut f = File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
        f.write_all(bytes).map_err(|e| io_err(&tmp, e))?;
        f.sync_all().map_err(|e| io_err(&tmp, e))?;
    }
    fs::rename(&tmp, path).map_err(|e| io_err(path, e))?;
    Ok(())
}

/// Writes model snapshot `version` (JSON text) as `data_dir/models/model-NNNNNN.json`.
pub fn write_model_snapshot(data_dir: &Path, version: u32, json: &str) -> Result<PathBuf> {
    let path = data_dir
        .join("models")
        .join(format!("model-{version:06}.json"));
    write_atomic(&path, json)?;
    Ok(path)
}

/// Version of the newest model snapshot file, if any (its text is not read).
pub fn latest_model_version(data_dir: &Path) -> Result<Option<u32>> {
    Ok(model_snapshots(data_dir)?.last().map(|(v, _)| *v))
}

/// The model snapshot files (version, path), oldest first; their text is not read.
pub fn model_snapshots(data_dir: &Path) -> Result<Vec<(u32, PathBuf)>> {
    let files = numbered(&data_dir.join("models"), "model-", ".json")?;
    Ok(files
        .into_iter()
        .map(|(n, p)| (n.min(u64::from(u32::MAX)) as u32, p))
        .collect())
}

/// Reads a model snapshot's text.
pub fn read_model_snapshot(path: &Path) -> Result<String> {
    fs::read_to_string(path).map_err(|e| io_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(i: u64) -> SlipSample {
        let mut s = SlipSample {
            sample_id: i,
            slip_pct: i as f64,
            features: vec![0.3, 0.4],
            ..Default::default()
        };
        s.header.stamp =
            slipmap_msgs::builtin_interfaces::Time::from_nanos(i as i64 * 1_000_000_000);
        s
    }

    #[test]
    fn a_segment_cut_inside_its_header_is_skipped_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut log, _) = SampleLog::open(dir.path()).unwrap();
            log.append(&sample(1)).unwrap();
        }
        // a crash while a new segment was being started: 12 bytes of magic and header
        let cut = dir.path().join("samples/segment-000001.mcap");
        fs::write(&cut, b"\x89MCAP0\r\n\x01\x10\x00\x00").unwrap();
        fs::write(
            dir.path().join("samples/segment-000002.mcap"),
            b"not an mcap file",
        )
        .unwrap();
        let (_log, old) = SampleLog::open(dir.path()).unwrap();
        assert_eq!(old.iter().map(|s| s.id).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn log_survives_restarts_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut log, old) = SampleLog::open(dir.path()).unwrap();
            assert!(old.is_empty());
            for i in 0..5 {
                log.append(&sample(i)).unwrap();
            }
            // simulate a crash: no close, no drop
            std::mem::forget(log);
        }
        let (mut log, old) = SampleLog::open(dir.path()).unwrap();
        assert_eq!(
            old.iter().map(|s| s.id).collect::<Vec<_>>(),
            vec![0, 1, 2, 3, 4]
        );
        log.append(&sample(5)).unwrap();
        drop(log);
        // truncate the first segment in the middle of its last record
        let seg0 = dir.path().join("samples/segment-000000.mcap");
        let len = fs::metadata(&seg0).unwrap().len();
        let f = fs::OpenOptions::new().write(true).open(&seg0).unwrap();
        f.set_len(len - 7).unwrap();
        let (_log, old) = SampleLog::open(dir.path()).unwrap();
        let ids: Vec<u64> = old.iter().map(|s| s.id).collect();
        assert_eq!(
            ids,
            vec![0, 1, 2, 3, 5],
            "only the record cut in half is lost"
        );
    }

    #[test]
    fn samples_round_trip_through_the_message() {
        let mut m = sample(7);
        m.header.frame_id = "odom".into();
        m.cell_ix = -3;
        m.cell_iy = 12;
        m.cell_x_m = -1.0;
        m.cell_y_m = 5.0;
        m.cell_m = 0.4;
        m.feature_kind = "rg".into();
        m.slope_deg = 4.5;
        m.lateral_slope_deg = -1.25;
        m.slip_std_pct = 3.0;
        m.n_slip_measurements = 9;
        m.observed_stamp = slipmap_msgs::builtin_interfaces::Time::from_nanos(5_500_000_001);
        m.patch_range_m = 1.45;
        m.traverse_start_stamp = slipmap_msgs::builtin_interfaces::Time::from_nanos(6_000_000_000);
        m.traverse_end_stamp = slipmap_msgs::builtin_interfaces::Time::from_nanos(6_900_000_000);
        let s = sample_from_msg(&m);
        assert_eq!(s.id, 7);
        assert_eq!(s.cell, CellIdx::new(-3, 12));
        assert_eq!(s.traverse_end_ns, 6_900_000_000);
        assert_eq!(crate::output::sample_msg(&s, "odom"), m);
    }

    #[test]
    fn model_snapshots_are_atomic_and_listed_by_version() {
        let dir = tempfile::tempdir().unwrap();
        assert!(model_snapshots(dir.path()).unwrap().is_empty());
        write_model_snapshot(dir.path(), 12, "{\"a\":12}").unwrap();
        write_model_snapshot(dir.path(), 1, "{\"a\":1}").unwrap();
        fs::write(dir.path().join("models/model-000013.json.tmp"), "{\"half").unwrap();
        let v = model_snapshots(dir.path()).unwrap();
        assert_eq!(v.iter().map(|x| x.0).collect::<Vec<_>>(), [1, 12]);
        assert_eq!(read_model_snapshot(&v[1].1).unwrap(), "{\"a\":12}");
    }
}
