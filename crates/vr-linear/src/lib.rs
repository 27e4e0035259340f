//! # vr-linear: linear variable-reluctance motors
//!
//! A linear VR motor is the paper's model with the mover position `x` (m) for the rotor angle, force
//! (N) for torque, mass (kg) for inertia and `k = 2π / pitch` for the number of teeth (docs/MODEL.md). It
//! goes through the same [`vr_core::PhaseGeometry`] and [`vr_core::MagneticModel`] traits as the
//! rotating RS-1410; nothing downstream knows which it has.
//!
//! ```
//! use vr_core::{MotionKind, PhaseGeometry};
//! let motor = vr_linear::example_linear_motor();
//! assert_eq!(motor.geometry().kind(), MotionKind::Linear);
//! assert!((motor.period() - 0.004).abs() < 1e-15);
//! ```

use vr_core::{Geometry, Mechanics, Motor, MotorParams, PhaseGeometry, SeparableModel};

/// The documented example motor file (RON, contract format).
pub const LINEAR_EXAMPLE_RON: &str = include_str!("../linear-example.ron");

/// Parameters of a separable linear VR motor.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearMotorSpec {
    /// Tooth pitch (m).
    pub pitch_m: f64,
    /// Phases.
    pub phases: u32,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// `F_1..F_H` (A).
    pub iron_poly: Vec<f64>,
    /// `R0` (A/Wb).
    pub r0: f64,
    /// `R_1..R_L` (A/Wb).
    pub reluctance_cos: Vec<f64>,
    /// Flux limit (Wb).
    pub flux_limit_wb: f64,
    /// Mover mass (kg).
    pub mass_kg: f64,
    /// Viscous damping (N·s/m).
    pub damping_n_s_per_m: f64,
}

impl LinearMotorSpec {
    /// The example of `linear-example.ron`.
    pub fn example() -> Self {
        LinearMotorSpec {
            pitch_m: 0.004,
            phases: 3,
            resistance_ohm: 2.0,
            iron_poly: vec![6.0, 0.0, 20.0, 0.0, 100.0],
            r0: 0.0,
            reluctance_cos: vec![-4.0, 0.5, -0.1],
            flux_limit_wb: 0.35,
            mass_kg: 3.0,
            damping_n_s_per_m: 5.0,
        }
    }

    /// Validate into a motor.
    pub fn build(self, name: &str) -> vr_core::Result<Motor<SeparableModel>> {
        let geometry = Geometry::linear(self.pitch_m, self.phases)?;
        let magnetics =
            SeparableModel::new(self.iron_poly, self.r0, self.reluctance_cos, geometry.spatial_frequency())?;
        Motor::new(MotorParams {
            name: name.into(),
            geometry,
            magnetics,
            resistance_ohm: self.resistance_ohm,
            flux_limit_wb: self.flux_limit_wb,
            mechanics: Mechanics { inertia: self.mass_kg, damping: self.damping_n_s_per_m },
        })
    }
}

/// The example linear motor.
pub fn example_linear_motor() -> Motor<SeparableModel> {
    LinearMotorSpec::example().build("Linear VR example (4 mm pitch, 3 phases)").expect("example parameters are valid")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_and_constructor_agree() {
        let a = example_linear_motor();
        let b = vr_core::file::parse_motor(LINEAR_EXAMPLE_RON).unwrap();
        assert_eq!(Some(a.magnetics()), b.magnetics().as_separable());
        assert_eq!(a.mechanics(), b.mechanics());
        assert_eq!(a.geometry(), b.geometry());
        assert_eq!(a.name(), b.name());
    }

    #[test]
    fn documented_figures() {
        let m = example_linear_motor();
        assert!((m.inductance_h(0.0, 0.0) - 1.0 / 2.4).abs() < 1e-9);
        assert!((m.inductance_h(0.002, 0.0) - 1.0 / 10.6).abs() < 1e-9);
        let t = m.max_ripple_free_torque();
        assert!((t - 250.0).abs() < 1.0, "{t}");
    }
}
