//! `slipmap predict` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap predict`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap predict`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap predict` is not available in this build yet")
}
