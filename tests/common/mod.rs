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

/// A child process killed (SIGKILL) and reaped when dropped, so a failing test leaves no node
/// or publisher behind on its ROS domain.
pub struct Proc(pub std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `slipmap ARGS` from the workspace root on ROS domain `domain`, loopback only, with the
/// log filter `rust_log`; stdout discarded, stderr inherited.
pub fn spawn_slipmap(domain: u16, rust_log: &str, args: &[&str]) -> Proc {
    let child = std::process::Command::new(slipmap_bin())
        .args(args)
        .current_dir(workspace_root())
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_LOCALHOST_ONLY", "1")
        .env("RUST_LOG", rust_log)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", slipmap_bin().display()));
    Proc(child)
}
