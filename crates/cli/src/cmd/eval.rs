//! `slipmap eval` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap eval`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap eval` is not available in this build yet")
}
