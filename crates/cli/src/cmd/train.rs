//! `slipmap train` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap train`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap train`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap train` is not available in this build yet")
}
