//! `slipmap bench em` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap bench em`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap bench em`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap bench em` is not available in this build yet")
}
