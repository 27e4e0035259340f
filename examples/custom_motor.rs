//! A motor of one's own, written as its flux linkage: a saturating 6/4 switched-reluctance motor with
//! `psi(i, x) = a(x) (1 - exp(-b i)) + L_u i`, `a(x) = a0 + a1 cos(4 x)` (x = 0 at alignment). The
//! adapter `FluxLinkageModel` inverts it, computes its co-energy and torque; the motor passes the
//! conformance kit, gets ripple-free profiles at several torque levels (the model is not separable,
//! so the feedforward interpolates between levels) and runs in a closed loop.
//!
//! ```sh
//! cargo run --release --example custom_motor
//! ```

use vr_drive::control::design::min_copper;
use vr_drive::control::profile::sqrt_scaling_error;
use vr_drive::prelude::*;

/// One phase of the 6/4: `psi(x, i)` (Wb) at position `x` (rad) and current `i ≥ 0` (A). A drive
/// clones its motor (the plant and the estimate), hence `Clone`.
#[derive(Debug, Clone)]
struct Srm64 {
    /// Mean and swing of the saturation flux `a(x)` (Wb).
    a0_wb: f64,
    a1_wb: f64,
    /// Saturation rate `b` (1/A).
    b_per_a: f64,
    /// Unsaturated (leakage) inductance `L_u` (H).
    lu_h: f64,
}

impl FluxLinkage for Srm64 {
    fn flux_linkage(&self, x: f64, i: f64) -> f64 {
        let a = self.a0_wb + self.a1_wb * (4.0 * x).cos();
        a * (1.0 - (-self.b_per_a * i).exp()) + self.lu_h * i
    }
}

/// Run the example.
pub fn main() -> anyhow::Result<()> {
    let psi = Srm64 { a0_wb: 0.25, a1_wb: 0.2, b_per_a: 0.1, lu_h: 0.01 };
    // 4 rotor teeth: the tooth period is 2π/4; 10 A is a typical current (sets numerical steps).
    let magnetics = FluxLinkageModel::new(psi, std::f64::consts::TAU / 4.0, 10.0)?;
    let motor = Motor::new(MotorParams {
        name: "my 6/4".into(),
        geometry: Geometry::rotating(4, 3)?, // 4 rotor teeth, 3 phases
        magnetics,
        resistance_ohm: 0.5,
        flux_limit_wb: 0.6,
        mechanics: Mechanics { inertia: 0.002, damping: 0.001 },
    })?;
    // The conformance kit: torque against -dW/dx, derivatives, dW/dPhi = i, periodicity, monotonicity.
    let report = conformance::check_motor(&motor, &Default::default())?;
    println!("conformance: torque vs -dW/dx {:.1e}, di/dPhi {:.1e}", report.torque_energy_error, report.dcurrent_error);
    let top = 0.8 * motor.max_ripple_free_torque();
    println!("largest ripple-free torque {:.2} N·m; designing up to {top:.2} N·m", motor.max_ripple_free_torque());
    let m = min_copper(&motor, top, 120)?.metrics(&motor, 5.0);
    println!("min-copper at {top:.2} N·m: {:.2} W, ripple {:.1e} %", m.mean_copper_loss_w, m.torque_ripple_pp_percent);
    // One table scaled by sqrt(K) would be wrong on this saturating model (a drive refuses it):
    let e = sqrt_scaling_error(&ProfileTable::new(min_copper(&motor, top, 120)?)?, &motor, 0.5);
    println!(
        "sqrt(K) at half torque: {:.3} instead of {:.3} N·m ({:.1} % off), {:.1} % p-p",
        e.mean_torque, e.command, e.mean_error_percent, e.ripple_pp_percent
    );
    // The right one for the model, as a drive file builds it: 8 torque levels, Phi² between them.
    let point = DesignPoint { torque: top, speed: 5.0, samples: 120, bus_voltage_v: None };
    let ff = LeveledFeedforward::design(&motor, Strategy::MinCopper, &point, 8, Interpolation::Linear, None)?;
    println!("between levels: ripple {:.2} %, mean {:.2} %", ff.interpolation_error().0, ff.interpolation_error().1);
    let torque = 0.5 * top; // between two levels
    let mut drive = DriveBuilder::new(motor.clone())
        .feedforward(Box::new(ff))
        .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
        .inverter(Inverter { bus_voltage_v: 300.0, bridge: Bridge::FullBridge })
        .load(Load::ConstantSpeed { speed: 5.0 })
        .torque_command(TorqueCommand::Constant(torque))
        .duration_s(0.04)
        .build()?;
    let (s, _) = drive.run(None)?;
    println!("closed loop: {:.3} N·m, ripple {:.2} % p-p", s.torque_mean, s.torque_ripple_pp_percent);
    anyhow::ensure!((s.torque_mean - torque).abs() < 0.02 * torque, "the drive should deliver the command");

    // The same motor named by a drive file: registered by name, `motor: Custom("my-6-4")`.
    let mut motors = MotorRegistry::new();
    motors.register("my-6-4", motor)?;
    let dir = std::env::temp_dir().join(format!("vr-custom-motor-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("my-6-4-drive.ron");
    std::fs::write(
        &path,
        format!(
            r#"Drive(
    motor: Custom("my-6-4"),
    feedforward: Profile(strategy: "min-copper", torque: {top}, speed: 5.0, samples: 120),
    inner_loop: DeadbeatFlux(pwm_hz: 25000.0, observer: Model),
    inverter: Inverter(bus_voltage_v: 300.0, bridge: FullBridge),
    load: ConstantSpeed(speed: 5.0),
    torque_command: Constant({torque}),
    duration_s: 0.02,
)"#
        ),
    )?;
    let mut progress = |p: &vr_drive::control::DesignProgress<'_>| {
        if p.done > 0 {
            println!("  designed {} of {} ({:.2} N·m, {:.1} s)", p.done, p.total, p.torque, p.elapsed_s);
        }
    };
    let drive = vr_drive::tables::load_drive_observed(&path, &motors, Some(&mut progress))?;
    std::fs::remove_dir_all(&dir)?;
    let mut running = drive.into_running(None)?;
    running.advance(0.01)?;
    // A command step; the statistics restart after its transient.
    let new = 0.8 * top;
    running.set_torque_command(TorqueCommand::Constant(new))?;
    running.advance(0.002)?;
    running.restart_statistics();
    running.advance(0.01)?;
    let s = running.summary();
    println!(
        "drive file, after a step to {new:.3} N·m: {:.3} N·m, ripple {:.2} % p-p (command read back: {:?})",
        s.torque_mean,
        s.torque_ripple_pp_percent,
        running.drive().torque_command()
    );
    anyhow::ensure!((s.torque_mean - new).abs() < 0.02 * new, "the drive file's drive should deliver the command");
    Ok(())
}
