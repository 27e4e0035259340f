//! # vr-rs1410: the RS-1410 reference motor
//!
//! The NSK Motornetics RS-1410 of the paper: 150 rotor teeth (step 2.4°, phase shift 0.8°), three
//! magnetically decoupled phases, double stator.
//!
//! **Reference parameters, not manufacturer data.** The paper gives the structure and the figures but
//! no numbers for `F` and `R`; the set here (docs/MODEL.md) is a plausible stand-in chosen so that the
//! paper's qualitative results hold: about 170 N·m ripple-free, saturation at alignment, a copper-loss
//! profile infeasible at high speed.
//!
//! ```
//! let motor = vr_rs1410::rs1410();
//! assert_eq!(motor.n_phases(), 3);
//! assert!((motor.max_ripple_free_torque() - 197.1).abs() < 0.1);
//! ```

use vr_core::{Geometry, Mechanics, Motor, MotorParams, SeparableModel};

/// The motor file of the reference motor, in the contract's RON format.
pub const RS1410_RON: &str = include_str!("../rs1410.ron");

/// Rotor teeth `M`.
pub const TEETH: u32 = 150;
/// Phases.
pub const PHASES: u32 = 3;
/// Winding resistance (Ω).
pub const RESISTANCE_OHM: f64 = 1.5;
/// `R0` (A/Wb).
pub const R0: f64 = 0.0;
/// `R_1..R_3` (A/Wb).
pub const RELUCTANCE_COS: [f64; 3] = [-6.0, 0.9, -0.2];
/// `F_1..F_5` (A at Phi in Wb).
pub const IRON_POLY: [f64; 5] = [9.0, 0.0, 3.0, 0.0, 10.0];
/// Flux limit (Wb).
pub const FLUX_LIMIT_WB: f64 = 0.85;
/// Rotor inertia (kg·m²).
pub const INERTIA_KG_M2: f64 = 0.05;
/// Damping (N·m·s/rad).
pub const DAMPING_NM_S_PER_RAD: f64 = 0.02;
/// Inverter bus voltage (V).
pub const BUS_VOLTAGE_V: f64 = 300.0;
/// Design torque `T~` (N·m).
pub const DESIGN_TORQUE_NM: f64 = 170.0;
/// Maximum speed (rad/s): 1 rev/s.
pub const MAX_SPEED_RAD_S: f64 = 2.0 * std::f64::consts::PI;
/// Controller sample rate (Hz).
pub const SAMPLE_RATE_HZ: f64 = 50_000.0;

/// The magnetic model of one phase.
pub fn rs1410_magnetics() -> SeparableModel {
    SeparableModel::new(IRON_POLY.to_vec(), R0, RELUCTANCE_COS.to_vec(), f64::from(TEETH))
        .expect("reference coefficients are finite and non-empty")
}

/// The RS-1410 reference motor.
pub fn rs1410() -> Motor<SeparableModel> {
    Motor::new(MotorParams {
        name: "RS-1410 (reference parameters)".into(),
        geometry: Geometry::rotating(TEETH, PHASES).expect("150 teeth, 3 phases is a valid geometry"),
        magnetics: rs1410_magnetics(),
        resistance_ohm: RESISTANCE_OHM,
        flux_limit_wb: FLUX_LIMIT_WB,
        mechanics: Mechanics { inertia: INERTIA_KG_M2, damping: DAMPING_NM_S_PER_RAD },
    })
    .expect("reference parameters are valid")
}

#[cfg(test)]
mod tests {
    use super::*;
    use vr_core::{MagneticModel, PhaseGeometry};

    #[test]
    fn file_and_constructor_agree() {
        let a = rs1410();
        let b = vr_core::file::parse_motor(RS1410_RON).unwrap();
        assert_eq!(a.name(), b.name());
        assert_eq!(Some(a.magnetics()), b.magnetics().as_separable());
        assert_eq!(a.resistance_ohm(), b.resistance_ohm());
        assert_eq!(a.mechanics(), b.mechanics());
        assert_eq!(a.geometry(), b.geometry());
    }

    #[test]
    fn figures_of_model_md() {
        let m = rs1410();
        // Aligned and unaligned inductance at small flux: 0.27 H and 0.062 H.
        assert!((m.inductance_h(0.0, 0.0) - 1.0 / 3.7).abs() < 1e-9);
        let unaligned = m.inductance_h(m.geometry().period() / 2.0, 0.0);
        assert!((unaligned - 0.062).abs() < 0.0005, "{unaligned}");
        assert!((m.max_ripple_free_torque() - 197.1).abs() < 0.05, "{}", m.max_ripple_free_torque());
        // Saturation at alignment: the incremental inductance at the flux limit is well below the small-flux one.
        assert!(m.magnetics().dcurrent_dflux(0.0, 0.85) > 3.0 * m.magnetics().dcurrent_dflux(0.0, 0.0));
    }
}
