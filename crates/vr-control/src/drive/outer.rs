//! Outer loops for robot-joint use: the torque command from a constant, a step, a velocity PI or a
//! position PID with feedforward along a trapezoidal or quintic trajectory, with a torque limit.

use serde::{Deserialize, Serialize};
use vr_core::math::powi;

/// Produces the torque command each control period. Object-safe, chosen by drive files.
pub trait OuterLoop: Send {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// The torque command (N·m or N) at time `t` with measured position `x` and speed `w`.
    fn torque(&mut self, t: f64, x: f64, w: f64, dt: f64) -> f64;
    /// The reference the loop tracks at `t`: `(position, speed)`; `None` for an open torque command.
    fn reference(&self, _t: f64) -> Option<(f64, f64)> {
        None
    }
    /// The torque command this loop realizes, as a drive file writes it (`Drive::torque_command`
    /// reads it back); `None` for an outer loop of one's own.
    #[cfg(feature = "std")]
    fn command(&self) -> Option<super::TorqueCommand> {
        None
    }
}

/// A position reference: position, speed and acceleration at a time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Trajectory {
    /// Trapezoidal speed: from `start` to `end`, cruising at `max_speed` with `max_acceleration`,
    /// starting at `t0_s` (a triangle when the distance is too short to cruise).
    Trapezoidal {
        /// Start position.
        start: f64,
        /// End position.
        end: f64,
        /// Cruise speed (positive).
        max_speed: f64,
        /// Acceleration (positive).
        max_acceleration: f64,
        /// Start time (s).
        t0_s: f64,
    },
    /// Quintic polynomial with zero speed and acceleration at both ends, over `duration_s`.
    Quintic {
        /// Start position.
        start: f64,
        /// End position.
        end: f64,
        /// Duration (s).
        duration_s: f64,
        /// Start time (s).
        t0_s: f64,
    },
}

impl Trajectory {
    /// `(position, speed, acceleration)` at `t`.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        match *self {
            Trajectory::Quintic { start, end, duration_s, t0_s } => {
                let s = ((t - t0_s) / duration_s).clamp(0.0, 1.0);
                let d = end - start;
                let p = 10.0 * powi(s, 3) - 15.0 * powi(s, 4) + 6.0 * powi(s, 5);
                let v = (30.0 * powi(s, 2) - 60.0 * powi(s, 3) + 30.0 * powi(s, 4)) / duration_s;
                let a = (60.0 * s - 180.0 * powi(s, 2) + 120.0 * powi(s, 3)) / (duration_s * duration_s);
                if (0.0..1.0).contains(&s) {
                    (start + d * p, d * v, d * a)
                } else {
                    (start + d * p, 0.0, 0.0)
                }
            }
            Trajectory::Trapezoidal { start, end, max_speed, max_acceleration, t0_s } => {
                let d = end - start;
                let dir = d.signum();
                let dist = d.abs();
                let (vm, am) = (max_speed.abs(), max_acceleration.abs());
                // Triangle when the cruise speed is never reached.
                let vp = vm.min(vr_core::math::sqrt(dist * am));
                let ta = vp / am;
                let tc = if vp > 0.0 { (dist - vp * ta) / vp } else { 0.0 };
                let tt = t - t0_s;
                let (p, v, a) = if tt <= 0.0 {
                    (0.0, 0.0, 0.0)
                } else if tt < ta {
                    (0.5 * am * tt * tt, am * tt, am)
                } else if tt < ta + tc {
                    (0.5 * am * ta * ta + vp * (tt - ta), vp, 0.0)
                } else if tt < 2.0 * ta + tc {
                    let r = 2.0 * ta + tc - tt;
                    (dist - 0.5 * am * r * r, am * r, -am)
                } else {
                    (dist, 0.0, 0.0)
                };
                (start + dir * p, dir * v, dir * a)
            }
        }
    }
}

/// A constant or stepped torque command.
#[derive(Debug, Clone)]
pub struct OpenTorque {
    /// Before `at_s`.
    pub before: f64,
    /// From `at_s` on.
    pub after: f64,
    /// Time of the step (s).
    pub at_s: f64,
}

impl OuterLoop for OpenTorque {
    fn name(&self) -> &str {
        "torque command"
    }
    #[cfg(feature = "std")]
    fn command(&self) -> Option<super::TorqueCommand> {
        Some(if self.before == self.after && self.at_s == 0.0 {
            super::TorqueCommand::Constant(self.after)
        } else {
            super::TorqueCommand::Step { before: self.before, after: self.after, at_s: self.at_s }
        })
    }
    fn torque(&mut self, t: f64, _x: f64, _w: f64, _dt: f64) -> f64 {
        if t < self.at_s {
            self.before
        } else {
            self.after
        }
    }
}

/// Velocity PI with a speed step reference, a torque limit and conditional-integration anti-windup.
#[derive(Debug, Clone)]
pub struct VelocityPi {
    /// Proportional gain (N·m·s/rad).
    pub kp: f64,
    /// Integral gain (N·m/rad).
    pub ki: f64,
    /// Speed before the step.
    pub before: f64,
    /// Speed after the step.
    pub after: f64,
    /// Step time (s).
    pub at_s: f64,
    /// Torque limit (positive).
    pub torque_limit: f64,
    integral: f64,
}

impl VelocityPi {
    /// A velocity loop.
    pub fn new(kp: f64, ki: f64, before: f64, after: f64, at_s: f64, torque_limit: f64) -> Self {
        VelocityPi { kp, ki, before, after, at_s, torque_limit, integral: 0.0 }
    }
    fn speed_ref(&self, t: f64) -> f64 {
        if t < self.at_s {
            self.before
        } else {
            self.after
        }
    }
}

impl OuterLoop for VelocityPi {
    fn name(&self) -> &str {
        "velocity PI"
    }
    #[cfg(feature = "std")]
    fn command(&self) -> Option<super::TorqueCommand> {
        let VelocityPi { kp, ki, before, after, at_s, torque_limit, .. } = *self;
        Some(super::TorqueCommand::Velocity { kp, ki, before, after, at_s, torque_limit })
    }
    fn torque(&mut self, t: f64, _x: f64, w: f64, dt: f64) -> f64 {
        let e = self.speed_ref(t) - w;
        let raw = self.kp * e + self.integral + self.ki * e * dt;
        let out = raw.max(-self.torque_limit).min(self.torque_limit);
        // Integrate only while the output is not saturated (or the error pulls it back).
        if raw == out || raw.signum() != e.signum() {
            self.integral += self.ki * e * dt;
        }
        out
    }
    fn reference(&self, t: f64) -> Option<(f64, f64)> {
        Some((f64::NAN, self.speed_ref(t)))
    }
}

/// Position PID along a trajectory, with inertia and damping feedforward (`J a_ref + D v_ref`), a
/// torque limit and conditional-integration anti-windup.
#[derive(Debug, Clone)]
pub struct PositionPid {
    /// Proportional gain (N·m/rad).
    pub kp: f64,
    /// Integral gain (N·m/(rad·s)).
    pub ki: f64,
    /// Derivative gain (N·m·s/rad), on the speed error.
    pub kd: f64,
    /// Inertia for the feedforward (kg·m² or kg).
    pub inertia_ff: f64,
    /// Damping for the feedforward.
    pub damping_ff: f64,
    /// The reference.
    pub trajectory: Trajectory,
    /// Torque limit (positive).
    pub torque_limit: f64,
    integral: f64,
}

impl PositionPid {
    /// A position loop.
    pub fn new(
        kp: f64,
        ki: f64,
        kd: f64,
        inertia_ff: f64,
        damping_ff: f64,
        trajectory: Trajectory,
        torque_limit: f64,
    ) -> Self {
        PositionPid { kp, ki, kd, inertia_ff, damping_ff, trajectory, torque_limit, integral: 0.0 }
    }
}

impl OuterLoop for PositionPid {
    fn name(&self) -> &str {
        "position PID"
    }
    #[cfg(feature = "std")]
    fn command(&self) -> Option<super::TorqueCommand> {
        let PositionPid { kp, ki, kd, inertia_ff, damping_ff, trajectory, torque_limit, .. } = *self;
        Some(super::TorqueCommand::Position { kp, ki, kd, inertia_ff, damping_ff, trajectory, torque_limit })
    }
    fn torque(&mut self, t: f64, x: f64, w: f64, dt: f64) -> f64 {
        let (p, v, a) = self.trajectory.at(t);
        let e = p - x;
        let raw = self.inertia_ff * a
            + self.damping_ff * v
            + self.kp * e
            + self.kd * (v - w)
            + self.integral
            + self.ki * e * dt;
        let out = raw.max(-self.torque_limit).min(self.torque_limit);
        if raw == out || raw.signum() != e.signum() {
            self.integral += self.ki * e * dt;
        }
        out
    }
    fn reference(&self, t: f64) -> Option<(f64, f64)> {
        let (p, v, _) = self.trajectory.at(t);
        Some((p, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectories_start_and_end_at_rest_and_integrate_consistently() {
        for tr in [
            Trajectory::Quintic { start: 0.2, end: 1.2, duration_s: 0.5, t0_s: 0.1 },
            Trajectory::Trapezoidal { start: 0.2, end: 1.2, max_speed: 3.0, max_acceleration: 20.0, t0_s: 0.1 },
            Trajectory::Trapezoidal { start: 1.2, end: 1.1, max_speed: 3.0, max_acceleration: 20.0, t0_s: 0.1 },
        ] {
            let (p0, v0, _) = tr.at(0.0);
            let (p1, v1, _) = tr.at(2.0);
            assert!(v0 == 0.0 && v1 == 0.0);
            // Speed integrates to position, acceleration to speed.
            let (mut p, mut v) = (p0, 0.0);
            let dt = 1e-5;
            for k in 0..200_000 {
                let t = k as f64 * dt;
                let (_, va, aa) = tr.at(t);
                let (_, vb, ab) = tr.at(t + dt);
                p += 0.5 * (va + vb) * dt;
                v += 0.5 * (aa + ab) * dt;
            }
            assert!((p - p1).abs() < 1e-6, "{tr:?}: {p} vs {p1}");
            assert!(v.abs() < 1e-3, "{tr:?}: end speed from the acceleration {v}");
        }
    }

    #[test]
    fn velocity_pi_saturates_and_recovers() {
        let mut pi = VelocityPi::new(5.0, 50.0, 0.0, 10.0, 0.0, 20.0);
        assert_eq!(pi.torque(0.0, 0.0, 0.0, 1e-3), 20.0);
        // A long saturation does not wind the integrator up.
        for _ in 0..1000 {
            pi.torque(0.1, 0.0, 0.0, 1e-3);
        }
        assert!(pi.integral.abs() < 1e-9);
    }
}
