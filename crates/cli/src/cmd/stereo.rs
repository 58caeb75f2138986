//! `slipmap stereo` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap stereo`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap stereo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap stereo` is not available in this build yet")
}
