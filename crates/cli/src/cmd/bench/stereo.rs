//! `slipmap bench stereo` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap bench stereo`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap bench stereo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap bench stereo` is not available in this build yet")
}
