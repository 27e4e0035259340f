//! Design of torque-sharing flux profiles (paper, Sections IV-V, and beyond).
//!
//! All strategies work on the same grid: `N` samples of one step (a multiple of the phase count `P`),
//! phase `j` at sample `n + j N/P`. The torque constraint (31), (34b) then splits into `N/P`
//! independent groups of `P` samples, `{g, g + N/P, ..., g + (P-1) N/P}`.

mod bound;
mod bus_sqp;
mod classic;
mod convex;
mod copper;
mod grid;
mod kernel;
mod lp;
pub(crate) mod scheduled;
mod under_bus;
mod voltage;

pub use classic::{best_classic, classic, ClassicObjective, ClassicOptions, ClassicShape};
pub use copper::min_copper;
pub use scheduled::{min_bus_voltage, speed_scheduled, ScheduledDesigner, ScheduledFamily};
pub use voltage::{min_voltage, min_voltage_lower_bound, SlpOptions};

use vr_core::{MagneticModel, Motor, SeparableModel};

pub(crate) use grid::Grid;
pub use grid::MAX_SAMPLES;

use crate::profile::SampledProfile;
use crate::{ControlError, Result};

/// The strategies `vrd profile --strategy` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
pub enum Strategy {
    /// Minimum copper loss, eqs. (21)-(25).
    MinCopper,
    /// Minimum peak voltage, eqs. (29)-(36).
    MinVoltage,
    /// Minimum copper loss under the bus voltage at a speed (the paper's "combined approach").
    SpeedScheduled,
    /// The smallest peak of what the inverter really supplies, `|w dPhi/dx + r i|` (the ohmic drop
    /// included, which (29)-(36) leave out), and the least lossy profile there. Not in
    /// [`Strategy::ALL`] (it solves a speed-scheduled problem per bisection step).
    MinBusVoltage,
    /// A classic torque-sharing shape.
    Classic(ClassicShape),
}

impl Strategy {
    /// Every strategy, in the order of `vrd profile --compare`.
    pub const ALL: [Strategy; 7] = [
        Strategy::MinCopper,
        Strategy::MinVoltage,
        Strategy::SpeedScheduled,
        Strategy::Classic(ClassicShape::Linear),
        Strategy::Classic(ClassicShape::Cubic),
        Strategy::Classic(ClassicShape::Sinusoidal),
        Strategy::Classic(ClassicShape::Exponential),
    ];
    /// The command-line name.
    pub fn cli_name(self) -> &'static str {
        match self {
            Strategy::MinCopper => "min-copper",
            Strategy::MinVoltage => "min-voltage",
            Strategy::SpeedScheduled => "speed-scheduled",
            Strategy::MinBusVoltage => "min-bus-voltage",
            Strategy::Classic(ClassicShape::Linear) => "linear",
            Strategy::Classic(ClassicShape::Cubic) => "cubic",
            Strategy::Classic(ClassicShape::Sinusoidal) => "sinusoidal",
            Strategy::Classic(ClassicShape::Exponential) => "exponential",
        }
    }
    /// From the command-line name.
    pub fn from_cli_name(s: &str) -> Result<Self> {
        Strategy::ALL.into_iter().chain([Strategy::MinBusVoltage]).find(|k| k.cli_name() == s).ok_or_else(|| {
            ControlError::out_of_range(
                "strategy",
                s,
                "one of min-copper, min-voltage, speed-scheduled, min-bus-voltage, linear, cubic, sinusoidal, \
                 exponential",
            )
        })
    }
}

/// A design point: what every strategy is asked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignPoint {
    /// Torque `T~` (N·m or N), positive.
    pub torque: f64,
    /// Speed (rad/s or m/s), non-negative: the peak voltage is evaluated there.
    pub speed: f64,
    /// Samples per step, a multiple of the phase count.
    pub samples: usize,
    /// Inverter bus voltage (V), for the speed-scheduled strategy.
    pub bus_voltage_v: Option<f64>,
}

/// Design a profile with any strategy, default options.
pub fn design<M: MagneticModel>(motor: &Motor<M>, strategy: Strategy, point: &DesignPoint) -> Result<SampledProfile> {
    match strategy {
        Strategy::MinCopper => min_copper(motor, point.torque, point.samples),
        Strategy::MinVoltage => min_voltage(motor, point.torque, point.speed, point.samples, &SlpOptions::default()),
        Strategy::SpeedScheduled => {
            let bus = point.bus_voltage_v.ok_or_else(|| {
                ControlError::out_of_range("bus_voltage_v", "none", "a bus voltage for the speed-scheduled strategy")
            })?;
            speed_scheduled(motor, point.torque, point.speed, bus, point.samples, &SlpOptions::default())
        }
        Strategy::MinBusVoltage => {
            scheduled::min_bus_voltage(motor, point.torque, point.speed, point.samples, &SlpOptions::default())
        }
        Strategy::Classic(shape) => classic(motor, shape, point.torque, point.samples, &ClassicOptions::default()),
    }
}

/// Whether `profile`, designed by `strategy` at `point`, has a jump or an infinite slope, so that its
/// peak voltage is a grid artifact (it grows without bound as the samples are refined, and no speed
/// above zero is really within any bus). Min-voltage, speed-scheduled and min-bus-voltage bound
/// their slope; the others are designed again on twice and four times the samples: a smooth profile
/// keeps its peak slope (to second order), a jump doubles it at every refinement, a square-root edge
/// (`sqrt(T / h)` where `h` vanishes) multiplies it by 1.41; a steep edge the grid does not resolve
/// grows at the first refinement only.
pub fn has_jump<M: MagneticModel>(
    motor: &Motor<M>,
    strategy: Strategy,
    point: &DesignPoint,
    profile: &SampledProfile,
) -> Result<bool> {
    if matches!(strategy, Strategy::MinVoltage | Strategy::SpeedScheduled | Strategy::MinBusVoltage) {
        return Ok(false);
    }
    let fine = design(motor, strategy, &DesignPoint { samples: 2 * point.samples, ..*point })?;
    if !jumps(profile, &fine) {
        return Ok(false);
    }
    // A steep but finite slope that the coarse grid does not resolve also grows at the first
    // refinement; it stops growing at the next, where a jump or a square-root edge goes on.
    if 4 * point.samples > MAX_SAMPLES {
        return Ok(true);
    }
    let finer = design(motor, strategy, &DesignPoint { samples: 4 * point.samples, ..*point })?;
    Ok(jumps(&fine, &finer))
}

/// `fine` (twice the samples of `coarse`) has a peak slope 20 % larger or more: unbounded.
pub fn jumps(coarse: &SampledProfile, fine: &SampledProfile) -> bool {
    slope_grows(coarse.peak_slope(), fine.peak_slope())
}

/// [`jumps`]'s test on the two peak slopes: the one on twice the samples is 20 % larger or more.
pub(crate) fn slope_grows(coarse: f64, fine: f64) -> bool {
    fine > 1.2 * coarse
}

/// The paper's separable model, when a design may use its torque `Phi² h(x)` (and the `sqrt(K)`
/// scaling of eq. (20)): the model is separable and no current limit cuts the flux below the flux
/// limit. `None` for every other model, whose own torque `T(x, Phi)` is used instead.
pub fn separable_torque<M: MagneticModel>(motor: &Motor<M>) -> Option<&SeparableModel> {
    motor.magnetics().as_separable().filter(|_| motor.current_limit_a().is_none())
}

/// The slope the optimizers bound: `max_n max(|Phi(n+1) - Phi(n-1)|, 2 |Phi(n+1) - Phi(n)|)` on a
/// periodic grid. The central difference alone (the contract's peak-voltage figure) does not see an
/// alternating odd/even pattern, which an optimizer would otherwise exploit (the two half-grids then
/// decouple); bounding twice the forward difference as well keeps the profile smooth at the sample
/// scale, and bounds the central difference with it.
pub(crate) fn peak_difference(phi: &[f64]) -> f64 {
    let n = phi.len();
    (0..n)
        .map(|k| {
            let c = (phi[(k + 1) % n] - phi[(k + n - 1) % n]).abs();
            let f = 2.0 * (phi[(k + 1) % n] - phi[k]).abs();
            c.max(f)
        })
        .fold(0.0, f64::max)
}

/// Mean copper loss of a profile on the grid (W).
pub(crate) fn mean_loss<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &[f64]) -> f64 {
    let s: f64 = phi.iter().enumerate().map(|(n, f)| motor.magnetics().current(grid.position(n), *f).powi(2)).sum();
    motor.resistance_ohm() * grid.p as f64 * s / grid.n as f64
}
