//! `slipmap bag` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap bag`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap bag`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap bag` is not available in this build yet")
}
