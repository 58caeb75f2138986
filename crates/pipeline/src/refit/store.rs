//! The stored texton sample patches, `data_dir/patches/sample-NNNNNNNN.patch` (see
//! [`crate::refit`]): one small checksummed binary file per sample, written atomically.

use std::fs;
use std::path::{Path, PathBuf};

use crate::error::{PipelineError, Result};
use crate::input::Picture;
use crate::persist::write_atomic_bytes;

fn io_err(path: &Path, e: impl std::fmt::Display) -> PipelineError {
    PipelineError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Folder of `data_dir` holding the stored sample patches (texton features only).
pub const PATCH_DIR: &str = "patches";
/// First bytes of a patch file (format version 1).
const PATCH_MAGIC: &[u8; 8] = b"SMPATCH1";
/// Bytes of a patch file before its pixels: magic, id, stamp, channels, width, height.
const PATCH_HEADER: usize = 8 + 8 + 8 + 1 + 4 + 4;
/// Largest accepted patch side (px); a larger header is treated as corrupt.
const PATCH_MAX_SIDE_PX: u32 = 8192;

/// Why a stored patch file could not be used (counted as `patch_missing` or `patch_corrupt`).
#[derive(Debug, thiserror::Error)]
pub enum PatchFileError {
    /// The file does not exist.
    #[error("patch file {} is missing", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
    },
    /// The file could not be read.
    #[error("patch file {} could not be read", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is truncated, damaged or not a patch file.
    #[error("patch file {} is corrupt: {reason}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: &'static str,
    },
    /// The file holds another sample's patch (e.g. from a run with `load_on_start: false`).
    #[error("patch file {} belongs to sample {found_id} @ {found_stamp_ns} ns, not {id} @ {stamp_ns} ns", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// Sample id expected.
        id: u64,
        /// Sample stamp expected (ns).
        stamp_ns: i64,
        /// Sample id in the file.
        found_id: u64,
        /// Sample stamp in the file (ns).
        found_stamp_ns: i64,
    },
}

impl PatchFileError {
    /// Drop counter name of this error (`patch_missing` or `patch_corrupt`).
    pub fn counter(&self) -> &'static str {
        match self {
            PatchFileError::Missing { .. } => "patch_missing",
            _ => "patch_corrupt",
        }
    }
}

/// FNV-1a (64 bit) of `bytes`: the patch file checksum.
fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Path of sample `id`'s patch file: `data_dir/patches/sample-NNNNNNNN.patch`.
pub fn patch_path(data_dir: &Path, id: u64) -> PathBuf {
    data_dir
        .join(PATCH_DIR)
        .join(format!("sample-{id:08}.patch"))
}

/// The bytes of a patch file: magic, sample id, stamp (ns), channels (1 grey, 3 RGB), width,
/// height (little endian), the pixels row-major, then an FNV-1a 64 checksum of all that.
pub fn encode_patch(id: u64, stamp_ns: i64, picture: &Picture) -> Vec<u8> {
    let (w, h) = picture.size_px();
    let (channels, pixels): (u8, &[u8]) = match picture {
        Picture::Rgb(i) => (3, i.as_raw()),
        Picture::Gray(i) => (1, i.as_raw()),
    };
    let mut b = Vec::with_capacity(PATCH_HEADER + pixels.len() + 8);
    b.extend_from_slice(PATCH_MAGIC);
    b.extend_from_slice(&id.to_le_bytes());
    b.extend_from_slice(&stamp_ns.to_le_bytes());
    b.push(channels);
    b.extend_from_slice(&w.to_le_bytes());
    b.extend_from_slice(&h.to_le_bytes());
    b.extend_from_slice(pixels);
    let sum = fnv1a64(&b);
    b.extend_from_slice(&sum.to_le_bytes());
    b
}

/// Decodes a patch file's bytes, checking the checksum and that it is sample `id` @ `stamp_ns`.
pub fn decode_patch(
    bytes: &[u8],
    path: &Path,
    id: u64,
    stamp_ns: i64,
) -> std::result::Result<Picture, PatchFileError> {
    let corrupt = |reason| PatchFileError::Corrupt {
        path: path.to_path_buf(),
        reason,
    };
    if bytes.len() < PATCH_HEADER + 8 || &bytes[..8] != PATCH_MAGIC {
        return Err(corrupt("too short or not a patch file"));
    }
    let (body, tail) = bytes.split_at(bytes.len() - 8);
    let mut sum = [0u8; 8];
    sum.copy_from_slice(tail);
    if fnv1a64(body) != u64::from_le_bytes(sum) {
        return Err(corrupt("checksum mismatch"));
    }
    let u64_at = |o: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&body[o..o + 8]);
        a
    };
    let u32_at = |o: usize| {
        let mut a = [0u8; 4];
        a.copy_from_slice(&body[o..o + 4]);
        u32::from_le_bytes(a)
    };
    let found_id = u64::from_le_bytes(u64_at(8));
    let found_stamp_ns = i64::from_le_bytes(u64_at(16));
    if (found_id, found_stamp_ns) != (id, stamp_ns) {
        return Err(PatchFileError::Mismatch {
            path: path.to_path_buf(),
            id,
            stamp_ns,
            found_id,
            found_stamp_ns,
        });
    }
    let channels = body[24];
    let (w, h) = (u32_at(25), u32_at(29));
    if w == 0 || h == 0 || w > PATCH_MAX_SIDE_PX || h > PATCH_MAX_SIDE_PX {
        return Err(corrupt("bad size"));
    }
    let pixels = body[PATCH_HEADER..].to_vec();
    if pixels.len() != w as usize * h as usize * usize::from(channels) {
        return Err(corrupt("pixel count does not match the size"));
    }
    let picture = match channels {
        3 => image::RgbImage::from_raw(w, h, pixels).map(Picture::Rgb),
        1 => image::GrayImage::from_raw(w, h, pixels).map(Picture::Gray),
        _ => None,
    };
    picture.ok_or_else(|| corrupt("bad channel count"))
}

/// Stores sample `id`'s patch atomically ([`write_atomic_bytes`]); returns its path.
pub fn write_patch(data_dir: &Path, id: u64, stamp_ns: i64, picture: &Picture) -> Result<PathBuf> {
    let path = patch_path(data_dir, id);
    write_atomic_bytes(&path, &encode_patch(id, stamp_ns, picture))?;
    Ok(path)
}

/// Reads sample `id`'s stored patch (made at `stamp_ns`), checking it is intact and its own.
pub fn read_patch(
    data_dir: &Path,
    id: u64,
    stamp_ns: i64,
) -> std::result::Result<Picture, PatchFileError> {
    let path = patch_path(data_dir, id);
    let bytes = match fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(PatchFileError::Missing { path })
        }
        Err(source) => return Err(PatchFileError::Io { path, source }),
    };
    decode_patch(&bytes, &path, id, stamp_ns)
}

/// Deletes every stored patch (the `~/reset` service).
pub fn clear_patches(data_dir: &Path) -> Result<()> {
    let dir = data_dir.join(PATCH_DIR);
    match fs::remove_dir_all(&dir) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_err(&dir, e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_files_round_trip_and_reject_damage() {
        let dir = tempfile::tempdir().unwrap();
        let pic = Picture::Rgb(image::RgbImage::from_fn(5, 3, |x, y| {
            image::Rgb([x as u8, y as u8, 7])
        }));
        let path = write_patch(dir.path(), 3, 42, &pic).unwrap();
        match read_patch(dir.path(), 3, 42).unwrap() {
            Picture::Rgb(i) => assert_eq!(
                i.as_raw(),
                match &pic {
                    Picture::Rgb(p) => p.as_raw(),
                    Picture::Gray(_) => unreachable!(),
                }
            ),
            Picture::Gray(_) => panic!("channels lost"),
        }
        assert!(matches!(
            read_patch(dir.path(), 3, 43),
            Err(PatchFileError::Mismatch { .. })
        ));
        assert_eq!(
            read_patch(dir.path(), 4, 42).unwrap_err().counter(),
            "patch_missing"
        );
        let mut bytes = fs::read(&path).unwrap();
        bytes[PATCH_HEADER + 2] ^= 1;
        fs::write(&path, &bytes).unwrap();
        assert_eq!(
            read_patch(dir.path(), 3, 42).unwrap_err().counter(),
            "patch_corrupt"
        );
        fs::write(&path, b"SMPATCH1").unwrap();
        assert!(read_patch(dir.path(), 3, 42).is_err());
        clear_patches(dir.path()).unwrap();
        assert!(!dir.path().join(PATCH_DIR).exists());
    }
}
