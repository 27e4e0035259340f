//! Every drive field checked in one place, naming the field: [`DriveBuilder::build`](super::DriveBuilder)
//! (so `vrd check`, a drive file and the library alike) and [`Drive::run`] use it.

use alloc::format;

use vr_core::{MagneticModel, Motor};

use super::outer::Trajectory;
use super::sim::{Drive, Integration, Load, LoadTorque, TorqueCommand};
use crate::{ControlError, Result};

/// Most integration steps a run may take unless [`Drive::max_steps`] is raised (about ten minutes
/// of wall time on one core at the fast paths' speed).
pub const MAX_STEPS: u64 = 2_000_000_000;

fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ControlError::out_of_range(field, v, "a finite number"))
    }
}

fn positive(field: &str, v: f64, unit: &str) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ControlError::out_of_range(field, v, format!("a positive finite {unit}")))
    }
}

fn non_negative(field: &str, v: f64, unit: &str) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ControlError::out_of_range(field, v, format!("a non-negative finite {unit}")))
    }
}

/// The largest torque a command may ask of `plant` (N·m or N): 100 times all its phases at their
/// peak torque ([`Motor::peak_torque`]), far above anything it gives (the feedforward clamps a
/// command above its design torque) and small enough that every figure of the run stays finite.
pub fn torque_bound<M: MagneticModel>(plant: &Motor<M>) -> f64 {
    let peak = plant.peak_torque().0.abs() * plant.n_phases() as f64;
    if peak.is_finite() && peak > 0.0 {
        100.0 * peak
    } else {
        f64::MAX
    }
}

fn torque(field: &str, v: f64, bound: f64) -> Result<()> {
    if v.is_finite() && v.abs() <= bound {
        Ok(())
    } else {
        Err(ControlError::out_of_range(
            field,
            v,
            format!("a torque within ±{bound:.4e} (100 times the motor's phases at their peak torque)"),
        ))
    }
}

/// A torque command's fields, its torques within `bound` ([`torque_bound`]) in magnitude.
pub fn torque_command(c: &TorqueCommand, bound: f64) -> Result<()> {
    match *c {
        TorqueCommand::Constant(v) => torque("torque_command.Constant", v, bound),
        TorqueCommand::Step { before, after, at_s } => {
            torque("torque_command.Step.before", before, bound)?;
            torque("torque_command.Step.after", after, bound)?;
            non_negative("torque_command.Step.at_s", at_s, "time in s")
        }
        TorqueCommand::Velocity { kp, ki, before, after, at_s, torque_limit } => {
            non_negative("torque_command.Velocity.kp", kp, "gain")?;
            non_negative("torque_command.Velocity.ki", ki, "gain")?;
            finite("torque_command.Velocity.before", before)?;
            finite("torque_command.Velocity.after", after)?;
            non_negative("torque_command.Velocity.at_s", at_s, "time in s")?;
            positive("torque_command.Velocity.torque_limit", torque_limit, "torque")?;
            torque("torque_command.Velocity.torque_limit", torque_limit, bound)
        }
        TorqueCommand::Position { kp, ki, kd, inertia_ff, damping_ff, ref trajectory, torque_limit } => {
            non_negative("torque_command.Position.kp", kp, "gain")?;
            non_negative("torque_command.Position.ki", ki, "gain")?;
            non_negative("torque_command.Position.kd", kd, "gain")?;
            finite("torque_command.Position.inertia_ff", inertia_ff)?;
            finite("torque_command.Position.damping_ff", damping_ff)?;
            positive("torque_command.Position.torque_limit", torque_limit, "torque")?;
            torque("torque_command.Position.torque_limit", torque_limit, bound)?;
            match *trajectory {
                Trajectory::Trapezoidal { start, end, max_speed, max_acceleration, t0_s } => {
                    finite("trajectory.Trapezoidal.start", start)?;
                    finite("trajectory.Trapezoidal.end", end)?;
                    positive("trajectory.Trapezoidal.max_speed", max_speed, "speed")?;
                    positive("trajectory.Trapezoidal.max_acceleration", max_acceleration, "acceleration")?;
                    non_negative("trajectory.Trapezoidal.t0_s", t0_s, "time in s")
                }
                Trajectory::Quintic { start, end, duration_s, t0_s } => {
                    finite("trajectory.Quintic.start", start)?;
                    finite("trajectory.Quintic.end", end)?;
                    positive("trajectory.Quintic.duration_s", duration_s, "time in s")?;
                    non_negative("trajectory.Quintic.t0_s", t0_s, "time in s")
                }
            }
        }
    }
}

/// A load's fields.
pub fn load(l: &Load) -> Result<()> {
    match *l {
        Load::ConstantSpeed { speed } => finite("load.ConstantSpeed.speed", speed),
        Load::Inertia { extra_inertia, torque } => {
            non_negative("load.Inertia.extra_inertia", extra_inertia, "inertia (kg·m² or kg)")?;
            match torque {
                LoadTorque::Constant(v) => finite("load.Inertia.torque.Constant", v),
                LoadTorque::Step { before, after, at_s } => {
                    finite("load.Inertia.torque.Step.before", before)?;
                    finite("load.Inertia.torque.Step.after", after)?;
                    non_negative("load.Inertia.torque.Step.at_s", at_s, "time in s")
                }
                LoadTorque::Viscous { coefficient } => finite("load.Inertia.torque.Viscous.coefficient", coefficient),
                LoadTorque::Coulomb { torque, band } => {
                    non_negative("load.Inertia.torque.Coulomb.torque", torque, "friction torque")?;
                    positive("load.Inertia.torque.Coulomb.band", band, "speed band")
                }
                LoadTorque::Position { amplitude, wavelength } => {
                    finite("load.Inertia.torque.Position.amplitude", amplitude)?;
                    positive("load.Inertia.torque.Position.wavelength", wavelength, "length")
                }
            }
        }
    }
}

impl<M: MagneticModel> Drive<M> {
    /// Check every field; the error names it, its value and what is allowed.
    pub fn validate(&self) -> Result<()> {
        let rate = self.inner.sample_rate_hz();
        positive("inner_loop.sample_rate_hz", rate, "rate in Hz")?;
        positive("step_s", self.step_s, "step in s")?;
        positive("inverter.bus_voltage_v", self.inverter.bus_voltage_v, "voltage")?;
        positive("duration_s", self.duration_s, "time in s")?;
        finite("start_position", self.start_position)?;
        let m = self.measurement;
        non_negative("measurement.current_noise_a", m.current_noise_a, "current in A")?;
        non_negative("measurement.current_quantum_a", m.current_quantum_a, "current in A")?;
        non_negative("measurement.position_quantum", m.position_quantum, "position")?;
        if let Integration::Adaptive { rtol, atol } = self.integration {
            positive("integration.Adaptive.rtol", rtol, "tolerance")?;
            positive("integration.Adaptive.atol", atol, "tolerance")?;
        }
        load(&self.load)?;
        let period = 1.0 / rate;
        let subs = (period / self.step_s).round();
        if !(subs >= 1.0) || (subs * self.step_s - period).abs() > 1e-9 * period {
            return Err(ControlError::out_of_range(
                "inner_loop.sample_rate_hz",
                rate,
                format!("a rate whose period is a whole number of integration steps ({} s)", self.step_s),
            ));
        }
        if self.duration_s < period * (1.0 - 1e-9) {
            return Err(ControlError::out_of_range(
                "duration_s",
                self.duration_s,
                format!("at least one control period ({period} s at {rate} Hz)"),
            ));
        }
        let steps = (self.duration_s / period).round() * subs;
        if steps > self.max_steps as f64 {
            return Err(ControlError::out_of_range(
                "duration_s",
                self.duration_s,
                format!(
                    "a run of at most {} integration steps (this one takes {steps:.3e} at {} s each): shorten it, \
                     take longer steps, or raise the cap (Drive::max_steps, `vrd simulate --max-steps`)",
                    self.max_steps, self.step_s
                ),
            ));
        }
        if let Load::ConstantSpeed { speed } = self.load {
            // At least 20 integration steps per tooth period, or the RK4 cannot follow the teeth.
            let limit = self.plant.period() / (20.0 * self.step_s);
            if speed.abs() > limit {
                return Err(ControlError::out_of_range(
                    "load.ConstantSpeed.speed",
                    speed,
                    format!(
                        "at most {limit:.4e} in magnitude: at least 20 steps of {} s per tooth period",
                        self.step_s
                    ),
                ));
            }
        }
        if let Some(a) = &self.adaptation {
            positive("adaptation.window_s", a.window_s, "time in s")?;
            if a.window_s < 10.0 * period || a.window_s > self.duration_s {
                return Err(ControlError::out_of_range(
                    "adaptation.window_s",
                    a.window_s,
                    format!(
                        "between 10 control periods ({} s) and the run's duration ({} s)",
                        10.0 * period,
                        self.duration_s
                    ),
                ));
            }
        }
        Ok(())
    }
}
