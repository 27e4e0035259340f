//! Depend on vr-drive as a library: build the RS-1410 drive in code, run it, print the figures.
//!
//! Motor, control, reference, simulate, results.
//!
//! ```sh
//! cargo run --release --example depend_as_library
//! ```

use std::f64::consts::PI;

use vr_drive::control::design::{min_voltage, SlpOptions};
use vr_drive::control::drive::{Bridge, DeadbeatFlux, DriveBuilder, FluxObserver, Inverter, Load, TorqueCommand};
use vr_drive::control::{ProfileTable, TableFeedforward};

/// Run the example.
pub fn main() -> anyhow::Result<()> {
    // Motor: the RS-1410 reference parameters (not manufacturer data).
    let motor = vr_drive::rs1410::rs1410();

    // Control: the minimum-peak-voltage profile at 170 N·m and 2π rad/s, eqs. (29)-(36), as a table
    // scaled by sqrt(K) (20) for lower torques; a deadbeat flux loop with centred PWM at 25 kHz.
    let profile = min_voltage(&motor, 170.0, 2.0 * PI, 360, &SlpOptions::default())?;
    let feedforward = TableFeedforward::new("min-voltage", ProfileTable::new(profile)?);
    let inner = DeadbeatFlux::new(25_000.0, FluxObserver::Model);

    // Reference and load: 120 N·m at a constant π rad/s (a dynamometer).
    let mut drive = DriveBuilder::new(motor)
        .feedforward(Box::new(feedforward))
        .inner_loop(Box::new(inner))
        .inverter(Inverter { bus_voltage_v: 300.0, bridge: Bridge::AsymmetricHalfBridge })
        .load(Load::ConstantSpeed { speed: PI })
        .torque_command(TorqueCommand::Constant(120.0))
        .step_s(1e-6)
        .duration_s(0.04)
        .build()?;

    // Simulate, then the results.
    let (s, _) = drive.run(None)?;
    println!(
        "torque {:.2} N·m, ripple {:.2} % p-p, switching {:.1} kHz, copper loss {:.1} W",
        s.torque_mean,
        s.torque_ripple_pp_percent,
        s.max_switching_hz / 1e3,
        s.copper_loss_w
    );
    anyhow::ensure!((s.torque_mean - 120.0).abs() < 1.0, "the drive should deliver the command");
    Ok(())
}
