//! The error type of vr-core.

use alloc::string::{String, ToString};

/// Errors of configuration, validation and integration. Model evaluation itself cannot fail.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// A parameter outside its allowed range.
    #[error("{field} = {value}: expected {expected}")]
    OutOfRange {
        /// Dotted path of the field, e.g. `magnetics.iron`.
        field: String,
        /// The offending value, as written.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// Two fields that do not fit together.
    #[error("{field}: {reason}")]
    Inconsistent {
        /// The field that is refused.
        field: String,
        /// Why.
        reason: String,
    },
    /// The current is not strictly increasing in flux somewhere below the flux limit.
    #[error(
        "magnetics: current is not strictly increasing in flux at position {position} and flux {flux_wb} Wb \
         (d current / d flux = {slope} A/Wb); the model must be monotone up to flux_limit_wb{}",
        negative_flux_note(*flux_wb)
    )]
    NotMonotone {
        /// Phase-local position (rad or m).
        position: f64,
        /// Flux linkage (Wb).
        flux_wb: f64,
        /// The slope found there (A/Wb).
        slope: f64,
    },
    /// A table file (flux map, torque table) that cannot be used as it is.
    #[error("{file}{}: {reason}", line_suffix(*.line))]
    Table {
        /// The file.
        file: String,
        /// 1-based line of the offending row (0 when the whole table is meant).
        line: usize,
        /// Why, and what to do.
        reason: String,
    },
    /// An error in a file a loader read (a drive file, or the motor file it names): the message
    /// names the file and, for a syntax error, its line and column (`FILE:LINE:COLUMN: ...`).
    #[error("{0}")]
    InFile(String),
    /// A RON syntax or shape error.
    #[error("{line}:{column}: {message}")]
    Parse {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser said.
        message: String,
    },
    /// The adaptive integrator could not keep its tolerance.
    #[error("step size underflow at t = {t} s (h = {h} s)")]
    StepSizeUnderflow {
        /// Time reached (s).
        t: f64,
        /// Step size when it gave up (s).
        h: f64,
    },
    /// The state became non-finite.
    #[error("state became non-finite at t = {t} s")]
    NonFinite {
        /// Time reached (s).
        t: f64,
    },
    /// Too many steps for the adaptive integrator.
    #[error("more than {max_steps} steps before t = {t} s")]
    TooManySteps {
        /// The limit.
        max_steps: usize,
        /// Time reached (s).
        t: f64,
    },
}

impl CoreError {
    /// Shorthand for [`CoreError::OutOfRange`].
    pub fn out_of_range(field: impl Into<String>, value: impl ToString, expected: impl Into<String>) -> Self {
        CoreError::OutOfRange { field: field.into(), value: readable(value.to_string()), expected: expected.into() }
    }
}

/// A number as a person reads it: `1e200` and `5e-324` in scientific notation, not as the hundreds
/// of digits `f64`'s `Display` writes; any other text unchanged.
pub fn readable(s: String) -> String {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && s.len() > 14 => alloc::format!("{v:e}"),
        _ => s,
    }
}

/// What a failure at negative flux means: models are evaluated on `[-flux_limit_wb, flux_limit_wb]`.
fn negative_flux_note(flux_wb: f64) -> &'static str {
    if flux_wb < 0.0 {
        ", in negative flux too: a phase's flux is evaluated below zero (while it is demagnetized, and \
         by the checks), and the current must be odd in flux there, i(x, -Phi) = -i(x, Phi), not 0 A"
    } else {
        ""
    }
}

/// `:line` for a row of a file, nothing for the whole file (line 0).
fn line_suffix(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        alloc::format!(":{line}")
    }
}

/// Result alias of vr-core.
pub type Result<T> = core::result::Result<T, CoreError>;
