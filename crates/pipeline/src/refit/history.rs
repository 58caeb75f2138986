//! Featurizer versions in `data_dir/featurizer/` (texton refit, see [`crate::refit`]): the
//! version files, the manifest of committed versions, and which one a restart takes.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use slipmap_vision::{Featurizer, VisionError};

use crate::error::PipelineError;
use crate::persist;

/// Folder of `data_dir` holding the featurizer versions and the manifest.
pub const FEATURIZER_DIR: &str = "featurizer";
/// The manifest of committed featurizer versions, in [`FEATURIZER_DIR`].
pub const MANIFEST_FILE: &str = "manifest.json";
/// The single featurizer file of earlier versions (read as version 1 when no manifest exists).
pub const LEGACY_FEATURIZER_FILE: &str = "featurizer.json";

/// One committed featurizer version (an entry of the manifest).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FeaturizerEntry {
    /// Featurizer version (1 = the first fit).
    pub version: u32,
    /// Patches it was fit on.
    pub fit_size: usize,
    /// Stored patches (banked crops for the first fit) the refit rule counts from.
    pub base_n: usize,
    /// First model version trained on its features (0 = any).
    pub first_model_version: u32,
}

/// `featurizer/manifest.json`: the committed featurizer versions, oldest first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format of the file (1).
    pub format: u32,
    /// Committed versions, by increasing version.
    pub entries: Vec<FeaturizerEntry>,
}

#[derive(Serialize)]
struct FileOut<'a> {
    format: u32,
    version: u32,
    fit_size: usize,
    base_n: usize,
    featurizer: &'a Featurizer,
}

#[derive(Deserialize)]
struct FileIn {
    version: u32,
    featurizer: Featurizer,
}

/// What can go wrong fitting, saving or loading a featurizer version.
#[derive(Debug, thiserror::Error)]
pub enum RefitError {
    /// The texton dictionary or Isomap fit failed.
    #[error("texton featurizer fit on {n} patches failed")]
    Fit {
        /// Patches fitted on.
        n: usize,
        /// The vision error.
        #[source]
        source: VisionError,
    },
    /// No stored patch could be read.
    #[error("no readable stored patch to fit on")]
    NoPatches,
    /// A featurizer or manifest file could not be read.
    #[error("cannot read {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A featurizer or manifest file is not valid JSON of its kind (or cannot be serialised).
    #[error("bad featurizer JSON {}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser error.
        #[source]
        source: serde_json::Error,
    },
    /// A featurizer or manifest file could not be written.
    #[error("cannot write a featurizer file")]
    Write {
        /// The write error.
        #[source]
        source: PipelineError,
    },
    /// Training on the re-embedded features failed.
    #[error("training on the re-embedded samples failed")]
    Train {
        /// The training error.
        #[source]
        source: PipelineError,
    },
}

/// `e` and its sources, joined by `: ` (for logs and the string errors of the pipeline).
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}

/// Path of featurizer version `version`.
pub fn featurizer_path(data_dir: &Path, version: u32) -> PathBuf {
    data_dir
        .join(FEATURIZER_DIR)
        .join(format!("featurizer-{version:06}.json"))
}

/// Reads the manifest (`None` when absent).
pub fn read_manifest(data_dir: &Path) -> Result<Option<Manifest>, RefitError> {
    let path = data_dir.join(FEATURIZER_DIR).join(MANIFEST_FILE);
    match std::fs::read_to_string(&path) {
        Ok(t) => serde_json::from_str(&t)
            .map(Some)
            .map_err(|source| RefitError::Json { path, source }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(RefitError::Read { path, source }),
    }
}

/// Adds (or replaces) `entry` in the manifest, written atomically.
pub fn commit_entry(data_dir: &Path, entry: FeaturizerEntry) -> Result<(), RefitError> {
    let mut m = read_manifest(data_dir).unwrap_or_else(|e| {
        tracing::warn!(
            "rewriting an unreadable featurizer manifest: {}",
            error_chain(&e)
        );
        None
    });
    let m = m.get_or_insert_with(Manifest::default);
    m.format = 1;
    m.entries.retain(|e| e.version != entry.version);
    m.entries.push(entry);
    m.entries.sort_by_key(|e| e.version);
    let path = data_dir.join(FEATURIZER_DIR).join(MANIFEST_FILE);
    let text = serde_json::to_string_pretty(m).map_err(|source| RefitError::Json {
        path: path.clone(),
        source,
    })?;
    persist::write_atomic(&path, &text).map_err(|source| RefitError::Write { source })
}

/// The entry a restart uses: the newest whose first model version is at most `latest_model`
/// (the newest model snapshot), else (no snapshot, or all newer) the newest.
pub fn select_entry(
    entries: &[FeaturizerEntry],
    latest_model: Option<u32>,
) -> Option<FeaturizerEntry> {
    let newest = entries.iter().max_by_key(|e| e.version).copied();
    let Some(m) = latest_model else { return newest };
    entries
        .iter()
        .filter(|e| e.first_model_version <= m)
        .max_by_key(|e| e.version)
        .copied()
        .or(newest)
}

/// Writes featurizer `entry.version` and returns it parsed back from its text, so the one in use
/// and the one a restart reads are the same bits.
pub fn save_featurizer(
    data_dir: &Path,
    entry: &FeaturizerEntry,
    f: &Featurizer,
) -> Result<Featurizer, RefitError> {
    let path = featurizer_path(data_dir, entry.version);
    let out = FileOut {
        format: 1,
        version: entry.version,
        fit_size: entry.fit_size,
        base_n: entry.base_n,
        featurizer: f,
    };
    let json = |source| RefitError::Json {
        path: path.clone(),
        source,
    };
    let text = serde_json::to_string(&out).map_err(json)?;
    persist::write_atomic(&path, &text).map_err(|source| RefitError::Write { source })?;
    let back: FileIn = serde_json::from_str(&text).map_err(json)?;
    Ok(back.featurizer)
}

/// A featurizer version read back on start.
#[derive(Debug)]
pub struct LoadedFeaturizer {
    /// Its manifest entry.
    pub entry: FeaturizerEntry,
    /// The featurizer.
    pub featurizer: Featurizer,
    /// When the version the model needs could not be read and an older one is used: the first
    /// model version trained on a newer featurizer (models from this version on do not fit it).
    pub models_from: Option<u32>,
}

/// Reads featurizer version `entry.version`.
fn read_version(data_dir: &Path, entry: &FeaturizerEntry) -> Result<Featurizer, RefitError> {
    let path = featurizer_path(data_dir, entry.version);
    let text = std::fs::read_to_string(&path).map_err(|source| RefitError::Read {
        path: path.clone(),
        source,
    })?;
    let f: FileIn =
        serde_json::from_str(&text).map_err(|source| RefitError::Json { path, source })?;
    debug_assert_eq!(f.version, entry.version);
    Ok(f.featurizer)
}

/// Loads the featurizer a restart uses with model version `model` ([`select_entry`]; the legacy
/// `featurizer.json` as version 1 when there is no manifest); `None` when there is none. A
/// version file that cannot be read or parsed is skipped with a warning and the next older
/// version is used (its `models_from` then says which models no longer fit).
pub fn load_featurizer(
    data_dir: &Path,
    model: Option<u32>,
) -> Result<Option<LoadedFeaturizer>, RefitError> {
    if let Some(m) = read_manifest(data_dir)? {
        let Some(selected) = select_entry(&m.entries, model) else {
            return Ok(None);
        };
        let mut tried: Vec<FeaturizerEntry> = m.entries.clone();
        tried.retain(|e| e.version <= selected.version);
        tried.sort_by_key(|e| std::cmp::Reverse(e.version));
        let mut last_err = None;
        for (i, entry) in tried.iter().enumerate() {
            match read_version(data_dir, entry) {
                Ok(featurizer) => {
                    let models_from = (i > 0).then(|| tried[i - 1].first_model_version);
                    return Ok(Some(LoadedFeaturizer {
                        entry: *entry,
                        featurizer,
                        models_from,
                    }));
                }
                Err(e) => {
                    tracing::warn!(
                        version = entry.version,
                        "skipping texton featurizer version: {}",
                        error_chain(&e)
                    );
                    last_err = Some(e);
                }
            }
        }
        return Err(last_err.unwrap_or(RefitError::NoPatches));
    }
    let path = data_dir.join(LEGACY_FEATURIZER_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(RefitError::Read { path, source }),
    };
    let f: Featurizer =
        serde_json::from_str(&text).map_err(|source| RefitError::Json { path, source })?;
    let n = f.train_features().len();
    let entry = FeaturizerEntry {
        version: 1,
        fit_size: n,
        base_n: n,
        first_model_version: 0,
    };
    Ok(Some(LoadedFeaturizer {
        entry,
        featurizer: f,
        models_from: None,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn restart_takes_the_featurizer_of_the_newest_model() {
        let e = |version, first_model_version| FeaturizerEntry {
            version,
            fit_size: 1,
            base_n: 1,
            first_model_version,
        };
        let es = [e(1, 0), e(2, 5), e(3, 9)];
        assert_eq!(select_entry(&es, None).map(|x| x.version), Some(3));
        assert_eq!(select_entry(&es, Some(8)).map(|x| x.version), Some(2));
        assert_eq!(select_entry(&es, Some(9)).map(|x| x.version), Some(3));
        assert_eq!(select_entry(&es, Some(4)).map(|x| x.version), Some(1));
        assert_eq!(select_entry(&[], Some(4)), None);
    }
}
