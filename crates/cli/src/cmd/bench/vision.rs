//! `slipmap bench vision` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap bench vision`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap bench vision`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap bench vision` is not available in this build yet")
}
