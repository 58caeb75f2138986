//! `slipmap replay` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap replay`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap replay`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap replay` is not available in this build yet")
}
