//! Error type of slipmap-geometry.

/// Everything that can go wrong in the geometry crate.
#[derive(Debug, thiserror::Error)]
pub enum GeometryError {
    /// A parameter is outside its allowed range.
    #[error("parameter `{field}` = {value} is invalid: must be {rule}")]
    InvalidParam {
        /// Name of the parameter field.
        field: &'static str,
        /// Offending value.
        value: f64,
        /// The rule it breaks, e.g. "> 0".
        rule: &'static str,
    },
    /// The two images of a stereo pair differ in size.
    #[error("stereo pair size mismatch: left {left_w}x{left_h} px, right {right_w}x{right_h} px")]
    SizeMismatch {
        /// Left width (px).
        left_w: u32,
        /// Left height (px).
        left_h: u32,
        /// Right width (px).
        right_w: u32,
        /// Right height (px).
        right_h: u32,
    },
    /// An image buffer is too short for its declared size and encoding.
    #[error("image buffer has {got} bytes, needs {needed} for {width}x{height} px (step {step} bytes, {encoding})")]
    BufferSize {
        /// Bytes present.
        got: usize,
        /// Bytes needed.
        needed: usize,
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Row step (bytes).
        step: usize,
        /// Encoding name.
        encoding: &'static str,
    },
    /// An image is too small for the matcher (needs width > disparities + window).
    #[error("image {width}x{height} px too small for {num_disparities} disparities and a {window}-px window")]
    ImageTooSmall {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Disparity count.
        num_disparities: usize,
        /// Window side (px).
        window: usize,
    },
    /// Malformed PFM bytes.
    #[error("malformed PFM: {0}")]
    Pfm(String),
    /// Malformed calibration text.
    #[error("malformed calibration: {0}; expected key=value lines (cam0=[f 0 cx; 0 f cy; 0 0 1], doffs, baseline in mm) or focal_length_px/cx_px/cy_px/doffs_px/baseline_mm")]
    Calib(String),
    /// Two maps that must share a size do not.
    #[error("disparity map size mismatch: {a_w}x{a_h} px vs {b_w}x{b_h} px")]
    MapSizeMismatch {
        /// First width (px).
        a_w: usize,
        /// First height (px).
        a_h: usize,
        /// Second width (px).
        b_w: usize,
        /// Second height (px).
        b_h: usize,
    },
    /// Too few points for a plane fit.
    #[error("plane fit needs at least {needed} points, got {got}")]
    NotEnoughPoints {
        /// Points available.
        got: usize,
        /// Points required.
        needed: usize,
    },
    /// The plane fit was degenerate (collinear points, or vertical plane).
    #[error("degenerate plane fit: {0}")]
    DegenerateFit(&'static str),
    /// A non-finite number reached an input that needs finite values.
    #[error("non-finite input: {0}")]
    NonFinite(&'static str),
}

/// Result alias of slipmap-geometry.
pub type Result<T> = std::result::Result<T, GeometryError>;

/// Returns an [`GeometryError::InvalidParam`] unless `ok` holds.
pub(crate) fn check_param(
    ok: bool,
    field: &'static str,
    value: f64,
    rule: &'static str,
) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(GeometryError::InvalidParam { field, value, rule })
    }
}
