//! Slip-curve basis (paper Sec. II-B): `G(y) = [g_1(u), ..., g_R(u), 1]` on a fixed affine
//! scaling `u = max((y + offset_deg) / scale_deg, u_min)` of the slope `y` (degrees), so that
//! `log u` is defined. Default: `{u, u^2, e^u, log u, tanh u}` and `u = max((y + 10) / 30, 1e-3)`.

use serde::{Deserialize, Serialize};

use crate::error::ParamError;

/// Largest number of slip-curve coefficients (basis functions plus the constant).
pub const MAX_COEFS: usize = 8;

/// One basis function of the scaled slope `u` (dimensionless).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BasisFn {
    /// `u`.
    Linear,
    /// `u^2`.
    Square,
    /// `u^3`.
    Cube,
    /// `e^u`.
    Exp,
    /// `log u`.
    Log,
    /// `tanh u`.
    Tanh,
    /// `sqrt u`.
    Sqrt,
}

impl BasisFn {
    /// Value of this function at scaled slope `u` (> 0).
    pub fn eval(self, u: f64) -> f64 {
        match self {
            BasisFn::Linear => u,
            BasisFn::Square => u * u,
            BasisFn::Cube => u * u * u,
            BasisFn::Exp => u.exp(),
            BasisFn::Log => u.ln(),
            BasisFn::Tanh => u.tanh(),
            BasisFn::Sqrt => u.sqrt(),
        }
    }
}

/// Fixed affine map of slope (degrees) to the positive scaled slope `u`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlopeScaling {
    /// Offset added to the slope (degrees).
    pub offset_deg: f64,
    /// Divisor of the offset slope (degrees per unit of `u`).
    pub scale_deg: f64,
    /// Lower clamp of `u` (dimensionless, > 0).
    pub u_min: f64,
}

impl Default for SlopeScaling {
    fn default() -> Self {
        SlopeScaling {
            offset_deg: 10.0,
            scale_deg: 30.0,
            u_min: 1e-3,
        }
    }
}

impl SlopeScaling {
    /// Scaled slope `u` for a slope in degrees.
    pub fn u(&self, slope_deg: f64) -> f64 {
        ((slope_deg + self.offset_deg) / self.scale_deg).max(self.u_min)
    }
}

/// The slip-curve basis: functions of `u` plus a constant, and the slope scaling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Basis {
    /// Basis functions (the constant 1 is always appended).
    pub functions: Vec<BasisFn>,
    /// Slope scaling into `u`.
    pub scaling: SlopeScaling,
}

impl Default for Basis {
    fn default() -> Self {
        Basis::paper()
    }
}

impl Basis {
    /// The paper's basis `{u, u^2, e^u, log u, tanh u, 1}` with `u = max((y + 10)/30, 1e-3)`.
    pub fn paper() -> Self {
        Basis {
            functions: vec![
                BasisFn::Linear,
                BasisFn::Square,
                BasisFn::Exp,
                BasisFn::Log,
                BasisFn::Tanh,
            ],
            scaling: SlopeScaling::default(),
        }
    }

    /// Number of curve coefficients (functions + constant).
    pub fn n_coefs(&self) -> usize {
        self.functions.len() + 1
    }

    /// Writes the design row `G(slope_deg)` into `out` (length `n_coefs()`).
    pub fn row(&self, slope_deg: f64, out: &mut [f64]) {
        let u = self.scaling.u(slope_deg);
        for (o, f) in out.iter_mut().zip(&self.functions) {
            *o = f.eval(u);
        }
        if let Some(last) = out.get_mut(self.functions.len()) {
            *last = 1.0;
        }
    }

    /// Curve value `G(slope_deg) . theta`: slip (%) at that slope.
    pub fn eval(&self, slope_deg: f64, theta: &[f64]) -> f64 {
        let u = self.scaling.u(slope_deg);
        let mut s = theta.get(self.functions.len()).copied().unwrap_or(0.0);
        for (f, t) in self.functions.iter().zip(theta) {
            s += f.eval(u) * t;
        }
        s
    }

    /// Validates the basis (number of functions, scaling constants).
    pub fn check(&self) -> Result<(), ParamError> {
        if self.n_coefs() > MAX_COEFS {
            return Err(ParamError::OutOfRange {
                field: "basis.functions",
                value: self.functions.len().to_string(),
                rule: "at most 7 functions",
            });
        }
        let s = &self.scaling;
        if !(s.scale_deg.is_finite() && s.scale_deg > 0.0) {
            return Err(ParamError::OutOfRange {
                field: "basis.scaling.scale_deg",
                value: s.scale_deg.to_string(),
                rule: "finite and > 0",
            });
        }
        if !s.offset_deg.is_finite() {
            return Err(ParamError::OutOfRange {
                field: "basis.scaling.offset_deg",
                value: s.offset_deg.to_string(),
                rule: "finite",
            });
        }
        if !(s.u_min.is_finite() && s.u_min > 0.0) {
            return Err(ParamError::OutOfRange {
                field: "basis.scaling.u_min",
                value: s.u_min.to_string(),
                rule: "finite and > 0",
            });
        }
        Ok(())
    }
}
