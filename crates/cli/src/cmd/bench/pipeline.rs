//! `slipmap bench pipeline` (being built: see the issue that owns it).

/// Command-line arguments of `slipmap bench pipeline`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `slipmap bench pipeline`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`slipmap bench pipeline` is not available in this build yet")
}
