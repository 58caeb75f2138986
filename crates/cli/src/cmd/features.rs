//! `slipmap features` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap features`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap features`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap features` is not available in this build yet")
}
