//! Implement a motor of your own: a magnetically linear VR motor whose inductance varies as
//! `L(x) = L0 + L1 cos(k x)`, so that `i = Phi / L(x)` and `T = -1/2 d(1/L)/dx Phi²`. It implements
//! the two traits, passes the conformance kit, gets an optimal profile and runs in a drive.
//!
//! ```sh
//! cargo run --release --example custom_motor
//! ```

use vr_drive::control::design::min_copper;
use vr_drive::control::drive::{Bridge, DeadbeatFlux, DriveBuilder, FluxObserver, Inverter, Load, TorqueCommand};
use vr_drive::control::{ProfileTable, TableFeedforward};
use vr_drive::core::conformance::{self, ConformanceOptions};
use vr_drive::core::{Geometry, MagneticModel, Mechanics, Motor, MotorParams, TorqueCoefficient};

/// One phase: `i = Phi / L(x)`, `L(x) = l0 + l1 cos(k x)` (H).
#[derive(Debug, Clone)]
struct CosineInductance {
    l0: f64,
    l1: f64,
    k: f64,
}

impl CosineInductance {
    fn inv_l(&self, x: f64) -> f64 {
        1.0 / (self.l0 + self.l1 * (self.k * x).cos())
    }
    fn dinv_l(&self, x: f64) -> f64 {
        let l = self.l0 + self.l1 * (self.k * x).cos();
        self.l1 * self.k * (self.k * x).sin() / (l * l)
    }
}

impl MagneticModel for CosineInductance {
    fn current(&self, x: f64, phi: f64) -> f64 {
        phi * self.inv_l(x)
    }
    fn dcurrent_dflux(&self, x: f64, _phi: f64) -> f64 {
        self.inv_l(x)
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        -0.5 * self.dinv_l(x) * phi * phi
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        0.5 * self.inv_l(x) * phi * phi
    }
}

impl TorqueCoefficient for CosineInductance {
    fn torque_coefficient(&self, x: f64) -> f64 {
        -0.5 * self.dinv_l(x)
    }
}

/// Run the example.
pub fn main() -> anyhow::Result<()> {
    let teeth = 50;
    let model = CosineInductance { l0: 0.12, l1: 0.06, k: f64::from(teeth) };
    let geometry = Geometry::rotating(teeth, 4)?;
    let period = 2.0 * std::f64::consts::PI / f64::from(teeth);
    // The conformance kit: torque against the energy, derivatives, periodicity, monotonicity.
    let report =
        conformance::check(&model, period, 0.6, &ConformanceOptions::default()).map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("conformance: torque vs -dW/dx {:.1e}, di/dPhi {:.1e}", report.torque_energy_error, report.dcurrent_error);
    let motor = Motor::new(MotorParams {
        name: "my cosine-inductance motor".into(),
        geometry,
        magnetics: model,
        resistance_ohm: 0.8,
        flux_limit_wb: 0.6,
        mechanics: Mechanics { inertia: 0.01, damping: 0.005 },
    })?;
    println!("largest ripple-free torque {:.1} N·m", motor.max_ripple_free_torque());
    // An optimal profile for it, and a drive.
    let torque = 0.6 * motor.max_ripple_free_torque();
    let profile = min_copper(&motor, torque, 240)?;
    let m = profile.metrics(&motor, 1.0);
    println!(
        "min-copper at {torque:.1} N·m: {:.2} W, ripple {:.1e} %",
        m.mean_copper_loss_w, m.torque_ripple_pp_percent
    );
    let mut drive = DriveBuilder::new(motor.clone())
        .feedforward(Box::new(TableFeedforward::new("min-copper", ProfileTable::new(profile)?)))
        .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
        .inverter(Inverter { bus_voltage_v: 300.0, bridge: Bridge::FullBridge })
        .load(Load::ConstantSpeed { speed: 0.5 })
        .torque_command(TorqueCommand::Constant(torque))
        .duration_s(0.04)
        .build()?;
    let (s, _) = drive.run(None)?;
    println!("closed loop: {:.2} N·m, ripple {:.2} % p-p", s.torque_mean, s.torque_ripple_pp_percent);
    anyhow::ensure!((s.torque_mean - torque).abs() < 0.02 * torque, "the drive should deliver the command");
    Ok(())
}
