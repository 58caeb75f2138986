//! `slipmap bench node` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap bench node`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap bench node`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap bench node` is not available in this build yet")
}
