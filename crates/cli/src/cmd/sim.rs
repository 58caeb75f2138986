//! `slipmap sim` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap sim`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap sim` is not available in this build yet")
}
