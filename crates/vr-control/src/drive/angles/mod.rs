//! Conventional SRM angle control (docs/CONTRACT.md, "Angle control"): each phase is switched on at
//! one angle of its own position and off at another; between the two the inner loop chops the
//! current at a set point ([`super::HysteresisCurrent`], hard or soft), or, without one, the phase
//! runs single pulse; from turn-off the phase sees `-bus` through the diodes until its current is
//! zero (the asymmetric half bridge never reverses it).
//!
//! It is a [`FeedforwardStrategy`] like the torque-sharing profiles: in conduction its flux set
//! point is the flux that carries the current set point at the phase's position (the inverse of
//! (11a) on the controller's model), outside it zero, so that (11a) hands the inner loop the current
//! set point, or zero. The same drive, the same plant, the same inner loops run it.
//!
//! Angles are degrees of the phase's own position, read modulo the tooth period, 0 at the phase's
//! alignment (the model's `x = 0`): mechanical degrees on a rotating motor, and on a linear motor
//! degrees of the tooth pitch (360° a pitch). Turning forward, a phase motors before alignment
//! (negative angles) and generates after it.

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use vr_core::{math, MagneticModel, MotionKind, Motor, PhaseGeometry};

use crate::profile::FeedforwardStrategy;
use crate::{ControlError, Result};

#[cfg(feature = "std")]
mod steady;
#[cfg(feature = "std")]
pub use steady::{
    best_angles, grid_search, steady_state, AngleObjective, AnglePoint, AngleSearch, AngleTarget, BestAngles, IronLoss,
    Losses, SteadyOptions, SteadyState,
};

/// Turn-on and turn-off angles and the chopping current of every phase.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(rename = "Angles", deny_unknown_fields)]
pub struct Angles {
    /// Turn-on angle (degrees of the phase's own position, 0 at alignment).
    pub turn_on_deg: f64,
    /// Turn-off angle (degrees), after the turn-on and less than a tooth period after it.
    pub turn_off_deg: f64,
    /// The current the inner loop chops at (A); `None` for single pulse.
    pub current_a: Option<f64>,
}

/// Degrees per unit of the model's position: `180/π` on a rotating motor (mechanical degrees), `360 /
/// pitch` on a linear one.
pub fn degrees_per_unit<M: MagneticModel>(motor: &Motor<M>) -> f64 {
    match motor.geometry().kind() {
        MotionKind::Rotating => 180.0 / core::f64::consts::PI,
        MotionKind::Linear => 360.0 / motor.period(),
    }
}

impl Angles {
    /// Check the angles and the current against the motor: a conduction of positive length, less
    /// than a tooth period; a current set point positive and (with the band of the loop above it) at
    /// most the motor's current limit. The error names the field, its value and what is allowed.
    pub fn check<M: MagneticModel>(&self, motor: &Motor<M>, band_a: f64) -> Result<()> {
        let period_deg = motor.period() * degrees_per_unit(motor);
        for (field, v) in [("turn_on_deg", self.turn_on_deg), ("turn_off_deg", self.turn_off_deg)] {
            if !v.is_finite() {
                return Err(ControlError::out_of_range(field, v, "a finite angle in degrees"));
            }
        }
        let dwell = self.turn_off_deg - self.turn_on_deg;
        if !(dwell > 0.0) {
            return Err(ControlError::out_of_range(
                "turn_off_deg",
                self.turn_off_deg,
                format!(
                    "an angle after turn_on_deg = {}: with these angles no phase ever conducts (write a turn-off \
                     after the turn-on, e.g. {} for a turn-on of {} on this {period_deg:.4}° tooth period)",
                    self.turn_on_deg,
                    self.turn_off_deg
                        + period_deg * math::floor((self.turn_on_deg - self.turn_off_deg) / period_deg + 1.0),
                    self.turn_on_deg
                ),
            ));
        }
        if dwell >= period_deg {
            return Err(ControlError::out_of_range(
                "turn_off_deg",
                self.turn_off_deg,
                format!(
                    "less than one tooth period ({period_deg:.4}°) after turn_on_deg = {}: the conduction from {}° to \
                     {}° overlaps itself over a whole period",
                    self.turn_on_deg, self.turn_on_deg, self.turn_off_deg
                ),
            ));
        }
        if let Some(i) = self.current_a {
            if !(i.is_finite() && i > 0.0) {
                return Err(ControlError::out_of_range(
                    "current_a",
                    i,
                    "a positive current in A, or None for single pulse",
                ));
            }
            if let Some(limit) = motor.current_limit_a() {
                if i + band_a > limit * (1.0 + 1e-12) {
                    return Err(ControlError::out_of_range(
                        "current_a",
                        i,
                        format!(
                            "at most the motor's current limit {limit} A less the hysteresis band {band_a} A ({} A)",
                            limit - band_a
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The current set point in conduction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SetPoint {
    /// Chop at this current (A).
    Current(f64),
}

/// The largest chopping current angle control may ask of `motor` with a band of `band_a`: its current
/// limit less twice the band (the band and the overshoot of a sample), or, without a limit, the
/// largest current the flux limit allows anywhere. Single pulse chops there: the converter's
/// over-current protection. At every position the set point is also held to the flux limit (the
/// flux set point is never above it), as the torque-sharing designs are.
pub fn ceiling_current<M: MagneticModel>(motor: &Motor<M>, band_a: f64) -> f64 {
    match motor.current_limit_a() {
        Some(l) => (l - 2.0 * band_a).max(0.5 * l),
        None => {
            let n = 72;
            let lim = motor.flux_limit_wb();
            (0..n)
                .map(|k| motor.magnetics().current(k as f64 * motor.period() / n as f64, lim).abs())
                .fold(0.0, f64::max)
        }
    }
}

/// One conduction window in model units.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    on: f64,
    dwell: f64,
    set: SetPoint,
}

/// Angles and currents over torque and speed: the table a drive looks up to follow a torque command
/// with angle control (bilinear between the nodes; outside the table the nearest edge, and a command
/// beyond the torques is reported saturated).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(rename = "AngleTable", deny_unknown_fields)]
pub struct AngleTable {
    /// Torques of the nodes (N·m or N), increasing (negative for generating).
    pub torques: Vec<f64>,
    /// Speeds of the nodes (rad/s or m/s), increasing, non-negative (the magnitude of the speed is
    /// looked up).
    pub speeds: Vec<f64>,
    /// `torques.len() * speeds.len()` angles, torque-major: node `(t, w)` at `t * speeds.len() + w`.
    pub angles: Vec<Angles>,
}

impl AngleTable {
    /// Check the shape and every node (as [`Angles::check`]).
    pub fn check<M: MagneticModel>(&self, motor: &Motor<M>, band_a: f64) -> Result<()> {
        let increasing = |v: &[f64]| v.iter().all(|x| x.is_finite()) && v.windows(2).all(|w| w[1] > w[0]);
        if self.torques.is_empty() || !increasing(&self.torques) {
            return Err(ControlError::out_of_range(
                "torques",
                format!("{:?}", self.torques),
                "increasing finite torques, at least one",
            ));
        }
        if self.speeds.is_empty() || !increasing(&self.speeds) || self.speeds[0] < 0.0 {
            return Err(ControlError::out_of_range(
                "speeds",
                format!("{:?}", self.speeds),
                "increasing non-negative finite speeds, at least one",
            ));
        }
        let n = self.torques.len() * self.speeds.len();
        if self.angles.len() != n {
            return Err(ControlError::out_of_range(
                "angles",
                format!("{} nodes", self.angles.len()),
                format!("{n} nodes, one per torque and speed ({} x {})", self.torques.len(), self.speeds.len()),
            ));
        }
        for (k, a) in self.angles.iter().enumerate() {
            a.check(motor, band_a).map_err(|e| match e {
                ControlError::OutOfRange { field, value, expected } => ControlError::OutOfRange {
                    field: format!(
                        "angles[{k}] (torque {}, speed {}).{field}",
                        self.torques[k / self.speeds.len()],
                        self.speeds[k % self.speeds.len()]
                    ),
                    value,
                    expected,
                },
                other => other,
            })?;
        }
        Ok(())
    }
}

/// Where the bracket of `v` in increasing `nodes` lies: `(lower, upper, weight, clamped)`.
fn bracket(nodes: &[f64], v: f64) -> (usize, usize, f64, bool) {
    let last = nodes.len() - 1;
    if v <= nodes[0] {
        return (0, 0, 0.0, v < nodes[0]);
    }
    if v >= nodes[last] {
        return (last, last, 0.0, v > nodes[last]);
    }
    let k = nodes.partition_point(|n| *n <= v);
    let (a, b) = (nodes[k - 1], nodes[k]);
    (k - 1, k, (v - a) / (b - a), false)
}

#[derive(Debug, Clone)]
enum Law {
    Fixed(Window),
    Table { table: AngleTable, to_unit: f64, ceiling_a: f64 },
}

/// Conventional angle control as a feedforward strategy: fixed [`Angles`], or an [`AngleTable`] over
/// torque and speed. Built on the controller's model of the motor.
#[derive(Debug, Clone)]
pub struct AngleFeedforward<M> {
    name: String,
    estimate: Motor<M>,
    law: Law,
    notes: Vec<String>,
}

impl<M: MagneticModel> AngleFeedforward<M> {
    /// The ceiling of single pulse on `motor` ([`ceiling_current`]).
    fn ceiling(motor: &Motor<M>, band_a: f64) -> SetPoint {
        SetPoint::Current(ceiling_current(motor, band_a))
    }

    /// Fixed angles on `estimate` (the controller's model), checked by [`Angles::check`] with the
    /// inner loop's hysteresis band `band_a` (A; 0 for a loop without one).
    pub fn fixed(estimate: Motor<M>, angles: Angles, band_a: f64) -> Result<Self> {
        angles.check(&estimate, band_a)?;
        let to_unit = 1.0 / degrees_per_unit(&estimate);
        let ceiling = Self::ceiling(&estimate, band_a);
        let window = Window {
            on: angles.turn_on_deg * to_unit,
            dwell: (angles.turn_off_deg - angles.turn_on_deg) * to_unit,
            set: angles.current_a.map_or(ceiling, SetPoint::Current),
        };
        let name = match angles.current_a {
            Some(i) => format!("angles {}°..{}° at {i} A", angles.turn_on_deg, angles.turn_off_deg),
            None => format!("angles {}°..{}° single pulse", angles.turn_on_deg, angles.turn_off_deg),
        };
        Ok(AngleFeedforward { name, estimate, law: Law::Fixed(window), notes: Vec::new() })
    }

    /// A table of angles over torque and speed on `estimate`, checked by [`AngleTable::check`].
    pub fn table(estimate: Motor<M>, table: AngleTable, band_a: f64) -> Result<Self> {
        table.check(&estimate, band_a)?;
        let to_unit = 1.0 / degrees_per_unit(&estimate);
        let ceiling = Self::ceiling(&estimate, band_a);
        let SetPoint::Current(ceiling_a) = ceiling;
        Ok(AngleFeedforward {
            name: "angle table".into(),
            estimate,
            law: Law::Table { table, to_unit, ceiling_a },
            notes: Vec::new(),
        })
    }

    /// Add a note the runs report as a warning.
    #[must_use]
    pub fn with_note(mut self, note: String) -> Self {
        self.notes.push(note);
        self
    }

    /// The conduction window (turn-on and turn-off in degrees) and the set point at a torque and
    /// speed, with the saturation flag.
    pub fn angles_at(&self, torque: f64, speed: f64) -> (f64, f64, SetPoint, bool) {
        let (w, sat) = self.window(torque, speed);
        let d = degrees_per_unit(&self.estimate);
        (w.on * d, (w.on + w.dwell) * d, w.set, sat)
    }

    /// True when the conduction (or a table node's) starts after alignment: generating.
    pub fn generating(&self) -> bool {
        match &self.law {
            Law::Fixed(w) => starts_generating(w.on, self.estimate.period()),
            Law::Table { table, to_unit, .. } => {
                table.angles.iter().any(|a| starts_generating(a.turn_on_deg * to_unit, self.estimate.period()))
            }
        }
    }

    #[inline]
    fn window(&self, torque: f64, speed: f64) -> (Window, bool) {
        match &self.law {
            Law::Fixed(w) => (*w, false),
            Law::Table { table, to_unit, ceiling_a } => {
                let (t0, t1, wt, sat) = bracket(&table.torques, torque);
                let (s0, s1, ws, _) = bracket(&table.speeds, speed.abs());
                let ns = table.speeds.len();
                let node = |t: usize, s: usize| {
                    let a = &table.angles[t * ns + s];
                    (a.turn_on_deg, a.turn_off_deg, a.current_a.unwrap_or(*ceiling_a))
                };
                let lerp = |a: (f64, f64, f64), b: (f64, f64, f64), w: f64| {
                    (a.0 + w * (b.0 - a.0), a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2))
                };
                let lo = lerp(node(t0, s0), node(t0, s1), ws);
                let hi = lerp(node(t1, s0), node(t1, s1), ws);
                let (on, off, i) = lerp(lo, hi, wt);
                let set = SetPoint::Current(i.min(*ceiling_a));
                (Window { on: on * to_unit, dwell: (off - on) * to_unit, set }, sat)
            }
        }
    }
}

/// Whether a conduction from `on` (model units, modulo the period) for `dwell` starts after
/// alignment (in the half period after it).
fn starts_generating(on: f64, period: f64) -> bool {
    on - period * math::floor(on / period + 0.5) >= 0.0
}

impl<M: MagneticModel + Send + Sync> FeedforwardStrategy for AngleFeedforward<M> {
    fn name(&self) -> &str {
        &self.name
    }
    #[inline]
    fn flux_set_points(&self, torque: f64, x: f64, speed: f64, flux: &mut [f64]) -> bool {
        let (w, sat) = self.window(torque, speed);
        let period = self.estimate.period();
        let inv = 1.0 / period;
        for (j, f) in flux.iter_mut().enumerate() {
            let xj = self.estimate.phase_position(x, j);
            let u = xj - w.on;
            let u = u - period * math::floor_fast(u * inv);
            *f = if u < w.dwell {
                // The current set point, and never above the flux limit (where the torque-sharing
                // designs stop too).
                let SetPoint::Current(i) = w.set;
                self.estimate.magnetics().flux_at_current(xj, i).min(self.estimate.flux_limit_wb())
            } else {
                0.0
            };
        }
        sat
    }
    fn angle_control(&self) -> bool {
        true
    }
    fn notes(&self) -> Vec<String> {
        self.notes.clone()
    }
}
