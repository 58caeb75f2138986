//! Appearance features for terrain patches (DESIGN.md §1, paper Sec. III): normalised colour
//! `rg`, texton histograms (Varma-Zisserman, the paper's ref. \[24\]) and Isomap with landmarks and
//! out-of-sample embedding.
//!
//! Pure: takes borrowed image patches ([`PatchRef`]) and vectors, never opens files, never reads
//! the clock, never depends on ROS or bag code. Main entry point: [`FeaturizerParams::fit`] ->
//! [`Featurizer`], then [`Featurizer::transform`] per patch.

pub mod error;
pub mod featurizer;
pub mod filters;
pub mod ground;
pub mod isomap;
mod kmeans;
pub mod patch;
pub mod rg;
pub mod texton;

pub use error::{Result, VisionError};
pub use featurizer::{FeatureKind, Featurizer, FeaturizerParams};
pub use filters::FilterBank;
pub use ground::{ground_features, GroundPatch, IntegralImage};
pub use isomap::{Components, Isomap, IsomapParams, Landmarks};
pub use patch::{Patch, PatchRef, Plane};
pub use rg::mean_rg;
pub use texton::{TextonDictionary, TextonParams};
