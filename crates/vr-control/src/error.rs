//! The error type of vr-control.

use alloc::string::{String, ToString};

/// Errors of profile design, configuration and simulation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ControlError {
    /// A parameter outside its allowed range.
    #[error("{field} = {value}: expected {expected}")]
    OutOfRange {
        /// The parameter.
        field: String,
        /// Its value.
        value: String,
        /// What is allowed.
        expected: String,
    },
    /// The requested torque cannot be produced ripple-free.
    #[error("torque {requested} is infeasible for the {strategy} strategy: the largest feasible is {largest_feasible:.4} ({reason})")]
    InfeasibleTorque {
        /// Strategy name.
        strategy: String,
        /// Requested torque (N·m or N).
        requested: f64,
        /// Largest torque the strategy can deliver under the same conditions.
        largest_feasible: f64,
        /// Which limit binds.
        reason: String,
    },
    /// The bus voltage is too low for any ripple-free profile at this speed.
    #[error("bus voltage {bus_voltage_v} V is too low at speed {speed}: even the minimum-peak-voltage profile needs {needed_v:.2} V")]
    BusTooLow {
        /// Bus voltage (V).
        bus_voltage_v: f64,
        /// Speed (rad/s or m/s).
        speed: f64,
        /// Peak voltage of the voltage-optimal profile (V).
        needed_v: f64,
    },
    /// An optimizer did not converge or its solver failed.
    #[error("{strategy}: {reason}")]
    Solver {
        /// Strategy name.
        strategy: String,
        /// What went wrong.
        reason: String,
    },
    /// Errors from vr-core.
    #[error(transparent)]
    Core(#[from] vr_core::CoreError),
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
    /// An error inside another file (a motor file a drive file names): the message carries that
    /// file's name and, for a syntax error, its line and column.
    #[error("{0}")]
    InFile(String),
    /// The simulation diverged.
    #[error("simulation diverged at t = {t} s: {reason}")]
    Diverged {
        /// Time (s).
        t: f64,
        /// What was found.
        reason: String,
    },
}

impl ControlError {
    /// Shorthand for [`ControlError::OutOfRange`].
    pub fn out_of_range(field: impl Into<String>, value: impl ToString, expected: impl Into<String>) -> Self {
        ControlError::OutOfRange {
            field: field.into(),
            value: vr_core::error::readable(value.to_string()),
            expected: expected.into(),
        }
    }
}

/// Result alias of vr-control.
pub type Result<T> = core::result::Result<T, ControlError>;
