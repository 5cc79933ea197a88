//! Everything fmrl asks Z3: exact rationals from `f32`, the control program's logic constraints
//! (used by diagnosis) and, later, the network encoding (used by verification).

pub mod exact;
mod program;

pub use program::{ProgramChecker, ProgramLogic, SymbolicBox};

use z3::ast::Real;

/// Errors from the SMT layer.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SmtError {
    /// A NaN or infinite number cannot be encoded.
    #[error("cannot encode the non-finite value {0} for Z3")]
    NonFinite(f32),
    /// Z3 gave up on a query.
    #[error("Z3 returned unknown: {0}")]
    Unknown(String),
    /// A setting is out of range.
    #[error("invalid setting: {0}")]
    Config(String),
}

/// The exact Z3 rational equal to `x`.
pub fn real(x: f32) -> Result<Real, SmtError> {
    real64(f64::from(x))
}

/// The exact Z3 rational equal to the `f64` `x`.
pub fn real64(x: f64) -> Result<Real, SmtError> {
    let (num, den) = exact::f64_ratio(x).ok_or(SmtError::NonFinite(x as f32))?;
    Real::from_rational_str(&num, &den).ok_or(SmtError::NonFinite(x as f32))
}
