//! Corrupt length fields (a record, a chunk or a record inside a chunk claiming up to 1 GiB)
//! give a clear error before anything of that size is allocated: the cases run in a child
//! process whose address space is limited (`ulimit -v`) far below the sizes claimed.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::io::Write;
use std::path::Path;

use slipmap_bag::{BagError, BagReader};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
const MIB: u64 = 1 << 20;
const GIB: u64 = 1 << 30;
/// Address space of the child process (KiB): far below every size claimed.
const CHILD_LIMIT_KIB: u64 = 160 << 10;
const CHILD_ENV: &str = "SLIPMAP_BAG_CORRUPT_LENGTHS_CHILD";

fn string(s: &str) -> Vec<u8> {
    let mut v = (s.len() as u32).to_le_bytes().to_vec();
    v.extend_from_slice(s.as_bytes());
    v
}

/// A record: opcode, then `len` as the length field (whatever the body really holds).
fn record(opcode: u8, len: u64, body: &[u8]) -> Vec<u8> {
    let mut v = vec![opcode];
    v.extend_from_slice(&len.to_le_bytes());
    v.extend_from_slice(body);
    v
}

fn header() -> Vec<u8> {
    let mut body = string("ros2");
    body.extend(string("corrupt-lengths-test"));
    record(0x01, body.len() as u64, &body)
}

/// A chunk record claiming `uncompressed_size`, holding `records` compressed as `compression`
/// says (the bytes are not really compressed: the claim is refused first).
fn chunk(compression: &str, uncompressed_size: u64, records: &[u8]) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes()); // message start time
    body.extend_from_slice(&0u64.to_le_bytes()); // message end time
    body.extend_from_slice(&uncompressed_size.to_le_bytes());
    body.extend_from_slice(&0u32.to_le_bytes()); // CRC 0: not checked
    body.extend(string(compression));
    body.extend_from_slice(&(records.len() as u64).to_le_bytes());
    body.extend_from_slice(records);
    record(0x06, body.len() as u64, &body)
}

/// Writes `bytes` to `path`, then extends the file (sparse, zeros) to `len` bytes if larger.
fn write(path: &Path, bytes: &[u8], len: u64) {
    let mut f = std::fs::File::create(path).unwrap();
    f.write_all(bytes).unwrap();
    if len > bytes.len() as u64 {
        f.set_len(len).unwrap();
    }
}

/// Reads every message of the file; the error it ends with.
fn read_error(path: &Path) -> BagError {
    let reader = BagReader::open(path).unwrap();
    let mut err = None;
    let mut n = 0;
    for m in reader.messages(None).unwrap() {
        match m {
            Ok(_) => n += 1,
            Err(e) => err = Some(e),
        }
    }
    assert_eq!(n, 0, "{}", path.display());
    err.unwrap_or_else(|| panic!("{}: no error", path.display()))
}

/// A length error: ours (too long for the file or chunk) or the MCAP reader's record limit.
fn is_length_error(e: &BagError) -> bool {
    matches!(
        e,
        BagError::TooLong { .. }
            | BagError::Mcap {
                source: mcap::McapError::RecordTooLarge { .. } | mcap::McapError::ChunkTooLarge(_),
                ..
            }
    )
}

fn cases(dir: &Path) {
    let start: Vec<u8> = MAGIC.iter().copied().chain(header()).collect();
    let with = |tail: &[u8]| -> Vec<u8> { start.iter().chain(tail).copied().collect() };
    let mut n = 0;
    let mut check = |name: &str, bytes: &[u8], len: u64, want_ours: bool| {
        n += 1;
        let path = dir.join(format!("{n}-{name}.mcap"));
        write(&path, bytes, len);
        let e = read_error(&path);
        assert!(is_length_error(&e), "{name}: {e}");
        if want_ours {
            assert!(matches!(e, BagError::TooLong { .. }), "{name}: {e}");
        }
        let text = e.to_string();
        assert!(text.contains(&path.display().to_string()), "{name}: {text}");
        eprintln!("{name}: {text}");
    };
    for claim in [200 * MIB, GIB] {
        // A top-level record claiming more than the small file holds.
        check("record", &with(&record(0x03, claim, &[0; 16])), 0, false);
        // In a 300 MiB (sparse) file: a record longer than the file, and one shorter than the
        // file that still does not fit in what remains of it after the header.
        let big = 300 * MIB;
        if claim > big {
            check(
                "record-in-big-file",
                &with(&record(0x03, claim, &[0; 16])),
                big,
                false,
            );
        }
        let rest = &with(&record(0x03, big - 16, &[0; 16]));
        check("record-past-the-end-of-big-file", rest, big, true);
        // Chunks claiming a huge uncompressed size for a few bytes of data.
        for compression in ["", "zstd", "lz4"] {
            let c = chunk(compression, claim, &[0; 16]);
            check(&format!("chunk-{compression}"), &with(&c), 0, true);
        }
        // A record inside a (valid, uncompressed) chunk claiming more than the chunk holds.
        let inner = record(0x03, claim, &[0; 16]);
        let c = chunk("", inner.len() as u64, &inner);
        check("record-in-chunk", &with(&c), 0, false);
        // Records of the right length whose string or map fields claim `claim` bytes (the mcap
        // parser reserved a field's claimed length before reading it: found by fuzz/ `bag`).
        let claim32 = u32::try_from(claim).unwrap().to_le_bytes();
        let mut topic = vec![1, 0, 1, 0];
        topic.extend(claim32);
        topic.extend(b"/imu");
        check(
            "channel-topic",
            &with(&record(0x04, topic.len() as u64, &topic)),
            0,
            true,
        );
        let mut meta = string("rosbag2");
        meta.extend(8u32.to_le_bytes());
        meta.extend(claim32);
        meta.extend(b"keys");
        check(
            "metadata-map-key",
            &with(&record(0x0c, meta.len() as u64, &meta)),
            0,
            true,
        );
        let mut schema = vec![1, 0];
        schema.extend(claim32);
        schema.extend(b"sensor_msgs/msg/Imu");
        let inner = record(0x03, schema.len() as u64, &schema);
        let c = chunk("", inner.len() as u64, &inner);
        check("schema-name-in-chunk", &with(&c), 0, true);
        // The summary (read by `info`): a chunk index whose compression string is overlong.
        let mut index = vec![0u8; 32];
        index.extend(0u32.to_le_bytes()); // no message index offsets
        index.extend(0u64.to_le_bytes()); // message index length
        index.extend(claim32);
        index.extend(b"zstd");
        let summary = record(0x08, index.len() as u64, &index);
        let summary_start = start.len() as u64 + 1 + 8 + 4; // after a data end record
        let mut file = with(&record(0x0f, 4, &[0; 4]));
        file.extend(&summary);
        let mut footer = summary_start.to_le_bytes().to_vec();
        footer.extend(0u64.to_le_bytes());
        footer.extend(0u32.to_le_bytes());
        file.extend(record(0x02, 20, &footer));
        file.extend(MAGIC);
        let path = dir.join(format!("summary-chunk-index-{claim}.mcap"));
        write(&path, &file, 0);
        let info = BagReader::open(&path).unwrap().info().unwrap();
        assert_eq!(info.message_count, 0);
        assert!(info.compression.is_empty(), "{:?}", info.compression);
    }
}

#[test]
fn corrupt_lengths_are_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    if std::env::var_os(CHILD_ENV).is_some() {
        cases(dir.path());
        return;
    }
    // The cases themselves, then again in a child with a small address space: an allocation
    // of a claimed size (>= 200 MiB) would abort it.
    cases(dir.path());
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {CHILD_LIMIT_KIB} && exec \"$0\" \"$@\""))
        .arg(&exe)
        .args([
            "--exact",
            "corrupt_lengths_are_refused_before_allocating",
            "--test-threads=1",
            "--nocapture",
        ])
        .env(CHILD_ENV, "1")
        .env("MALLOC_ARENA_MAX", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "child under ulimit -v {CHILD_LIMIT_KIB} failed ({}):\n{}\n{stderr}",
        out.status,
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(stderr.contains("chunk-zstd"), "{stderr}");
}
