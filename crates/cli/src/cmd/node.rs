//! `slipmap node` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap node`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap node`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap node` is not available in this build yet")
}
