//! Phase geometry: how many phases, the tooth pitch, where each phase sits.

use core::f64::consts::PI;

/// Rotating or linear motion, with the units that go with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MotionKind {
    /// Position in rad, torque in N·m, inertia in kg·m², speed in rad/s.
    Rotating,
    /// Position in m, force in N, mass in kg, speed in m/s.
    Linear,
}

impl MotionKind {
    /// Unit of position.
    pub fn position_unit(self) -> &'static str {
        match self {
            MotionKind::Rotating => "rad",
            MotionKind::Linear => "m",
        }
    }
    /// Unit of torque (or force).
    pub fn torque_unit(self) -> &'static str {
        match self {
            MotionKind::Rotating => "N·m",
            MotionKind::Linear => "N",
        }
    }
    /// Unit of speed.
    pub fn speed_unit(self) -> &'static str {
        match self {
            MotionKind::Rotating => "rad/s",
            MotionKind::Linear => "m/s",
        }
    }
    /// Unit of inertia (or mass).
    pub fn inertia_unit(self) -> &'static str {
        match self {
            MotionKind::Rotating => "kg·m²",
            MotionKind::Linear => "kg",
        }
    }
}

/// Where the phases of a motor sit along the tooth period.
///
/// Phase `j` sees the phase-local position `x_j = x + j * shift`, with `shift = period / n_phases`
/// and `period = 2π / k`; `x_j = 0` is full alignment of phase `j`'s teeth (docs/MODEL.md).
///
/// ```
/// use vr_core::{Geometry, PhaseGeometry};
/// let g = Geometry::rotating(150, 3).unwrap();
/// assert!((g.period() - 2.0 * std::f64::consts::PI / 150.0).abs() < 1e-15);
/// assert!((g.phase_position(0.0, 1) - g.period() / 3.0).abs() < 1e-15);
/// ```
pub trait PhaseGeometry {
    /// Number of magnetically decoupled phases (at least 2).
    fn n_phases(&self) -> usize;
    /// Spatial frequency of the teeth `k`: rotor teeth `M` (1/rad) or `2π/pitch` (1/m).
    fn spatial_frequency(&self) -> f64;
    /// Rotating or linear.
    fn kind(&self) -> MotionKind;
    /// One motor step (tooth period) `2π/k`, in rad or m.
    fn period(&self) -> f64 {
        2.0 * PI / self.spatial_frequency()
    }
    /// Shift between adjacent phases, `period / n_phases`.
    fn phase_shift(&self) -> f64 {
        self.period() / self.n_phases() as f64
    }
    /// Phase-local position of phase `j` at motor position `x`.
    fn phase_position(&self, x: f64, j: usize) -> f64 {
        x + j as f64 * self.phase_shift()
    }
}

/// The geometry of a motor file: rotating with `teeth` rotor teeth, or linear with a tooth pitch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Geometry {
    /// Rotating motor.
    Rotating {
        /// Rotor teeth `M`.
        teeth: u32,
        /// Phases.
        phases: u32,
    },
    /// Linear motor.
    Linear {
        /// Tooth pitch (m).
        pitch_m: f64,
        /// Phases.
        phases: u32,
    },
}

impl Geometry {
    /// A rotating geometry; at least one tooth and two phases.
    pub fn rotating(teeth: u32, phases: u32) -> crate::Result<Self> {
        if teeth < 1 {
            return Err(crate::CoreError::out_of_range("geometry.teeth", teeth, "at least 1"));
        }
        check_phases(phases)?;
        Ok(Geometry::Rotating { teeth, phases })
    }
    /// A linear geometry; positive finite pitch and at least two phases.
    pub fn linear(pitch_m: f64, phases: u32) -> crate::Result<Self> {
        if !(pitch_m.is_finite() && pitch_m > 0.0) {
            return Err(crate::CoreError::out_of_range("geometry.pitch_m", pitch_m, "a positive finite length in m"));
        }
        check_phases(phases)?;
        Ok(Geometry::Linear { pitch_m, phases })
    }
}

fn check_phases(phases: u32) -> crate::Result<()> {
    if !(2..=64).contains(&phases) {
        return Err(crate::CoreError::out_of_range("geometry.phases", phases, "an integer from 2 to 64"));
    }
    Ok(())
}

impl PhaseGeometry for Geometry {
    fn n_phases(&self) -> usize {
        match *self {
            Geometry::Rotating { phases, .. } | Geometry::Linear { phases, .. } => phases as usize,
        }
    }
    fn spatial_frequency(&self) -> f64 {
        match *self {
            Geometry::Rotating { teeth, .. } => f64::from(teeth),
            Geometry::Linear { pitch_m, .. } => 2.0 * PI / pitch_m,
        }
    }
    fn kind(&self) -> MotionKind {
        match self {
            Geometry::Rotating { .. } => MotionKind::Rotating,
            Geometry::Linear { .. } => MotionKind::Linear,
        }
    }
}

impl<T: PhaseGeometry + ?Sized> PhaseGeometry for &T {
    fn n_phases(&self) -> usize {
        (**self).n_phases()
    }
    fn spatial_frequency(&self) -> f64 {
        (**self).spatial_frequency()
    }
    fn kind(&self) -> MotionKind {
        (**self).kind()
    }
    fn period(&self) -> f64 {
        (**self).period()
    }
    fn phase_shift(&self) -> f64 {
        (**self).phase_shift()
    }
    fn phase_position(&self, x: f64, j: usize) -> f64 {
        (**self).phase_position(x, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rs1410_step_and_shift() {
        let g = Geometry::rotating(150, 3).unwrap();
        assert!((g.period().to_degrees() - 2.4).abs() < 1e-12);
        assert!((g.phase_shift().to_degrees() - 0.8).abs() < 1e-12);
        assert_eq!(g.kind(), MotionKind::Rotating);
    }

    #[test]
    fn linear_period_is_pitch() {
        let g = Geometry::linear(0.004, 3).unwrap();
        assert!((g.period() - 0.004).abs() < 1e-15);
        assert_eq!(g.kind().torque_unit(), "N");
    }

    #[test]
    fn refuses_bad_geometry() {
        assert!(Geometry::rotating(0, 3).is_err());
        assert!(Geometry::rotating(150, 1).is_err());
        assert!(Geometry::linear(0.0, 3).is_err());
        assert!(Geometry::linear(f64::NAN, 3).is_err());
        assert!(Geometry::linear(-1.0, 3).is_err());
    }
}
