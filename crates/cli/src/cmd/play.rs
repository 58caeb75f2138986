//! `slipmap play` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap play`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap play`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap play` is not available in this build yet")
}
