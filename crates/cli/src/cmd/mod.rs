//! One module per subcommand; each exposes `Args` (clap) and `run(Args) -> anyhow::Result<()>`.

pub mod bag;
pub mod bench;
pub mod drive;
pub mod eval;
pub mod features;
pub mod node;
pub mod play;
pub mod predict;
pub mod prequential;
pub mod replay;
pub mod replay_table;
pub mod score;
pub mod sim;
pub mod stereo;
pub mod train;
