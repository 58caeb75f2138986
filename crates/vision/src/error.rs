//! Errors of the vision crate.

/// Everything that can go wrong while computing appearance features.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// `rg` was asked of a grey (mono) patch.
    #[error("rg needs colour: the patch is grey (mono or R = G = B everywhere); use `texton` features for grey cameras")]
    NeedsColour,
    /// A patch has no pixels.
    #[error("empty patch ({width_px} x {height_px} px)")]
    EmptyPatch {
        /// Patch width (px).
        width_px: u32,
        /// Patch height (px).
        height_px: u32,
    },
    /// Every pixel of a patch is (nearly) black, so normalised colour is undefined.
    #[error("patch has no usable pixel: all {n_pixels} pixels have R + G + B < {min_sum}")]
    AllBlack {
        /// Number of pixels in the patch.
        n_pixels: usize,
        /// Threshold on R + G + B (8-bit units).
        min_sum: u32,
    },
    /// A fit was asked with no training data.
    #[error("empty training set: {what}")]
    EmptyTraining {
        /// What was missing.
        what: &'static str,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter {field} = {value}: must be {rule}")]
    InvalidParam {
        /// Parameter name.
        field: &'static str,
        /// Offending value, formatted.
        value: String,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// Too few points for the requested neighbourhood size.
    #[error("too few points for Isomap: {n_points} points, need more than n_neighbors = {n_neighbors} (lower n_neighbors or add data)")]
    TooFewPoints {
        /// Number of points given.
        n_points: usize,
        /// Neighbourhood size asked.
        n_neighbors: usize,
    },
    /// A point or descriptor has the wrong length.
    #[error("dimension mismatch: expected {expected} values, got {got}")]
    DimMismatch {
        /// Expected length.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A point holds NaN or infinity.
    #[error("non-finite value in point {index}")]
    NonFinite {
        /// Index of the offending point.
        index: usize,
    },
    /// The texton dictionary was learnt on colour patches but a grey patch was given.
    #[error("texton dictionary was learnt with colour channels but the patch is grey; refit on grey patches")]
    ChannelMismatch,
    /// Classical MDS found fewer positive eigenvalues than output dimensions.
    #[error("Isomap: only {positive} positive eigenvalues for {wanted} output dimensions (data too degenerate; lower n_components)")]
    Degenerate {
        /// Positive eigenvalues found.
        positive: usize,
        /// Output dimensions requested.
        wanted: usize,
    },
    /// The iterative eigen solver did not converge.
    #[error(
        "Isomap eigen solver did not converge in {iters} iterations (residual {residual:.3e})"
    )]
    NoConvergence {
        /// Iterations run.
        iters: usize,
        /// Final relative residual.
        residual: f64,
    },
}

/// Result alias of the vision crate.
pub type Result<T> = std::result::Result<T, VisionError>;
