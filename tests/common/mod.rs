//! Helpers shared by the workspace end-to-end tests in this folder (compiled into each test).
#![allow(dead_code)]

use std::path::PathBuf;

/// The workspace root (the folder holding the top-level Cargo.toml).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The `slipmap` binary cargo built for this test run.
pub fn slipmap_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_slipmap"))
}

/// The shared data folder beside the checkout (`../shared/data`), if present.
pub fn shared_data() -> Option<PathBuf> {
    let p = workspace_root().join("../shared/data");
    p.is_dir().then_some(p)
}

/// The Python interpreter with the interop packages (`SLIPMAP_PYTHON`, set by tests/run.sh).
/// Under CI (`CI=true`) a missing interpreter is an error; elsewhere `Ok(None)` and the caller skips.
pub fn interop_python() -> Result<Option<PathBuf>, String> {
    match std::env::var_os("SLIPMAP_PYTHON") {
        Some(p) if PathBuf::from(&p).exists() => Ok(Some(PathBuf::from(p))),
        _ if std::env::var("CI").map(|v| v == "true").unwrap_or(false) => {
            Err("SLIPMAP_PYTHON is not set under CI: run the suite with tests/run.sh".into())
        }
        _ => Ok(None),
    }
}
