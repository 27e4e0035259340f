//! A dependent crate on the library alone (`default-features = false`) brings a motor of its own,
//! written as `psi(i, x)`, and names it from a drive file: the registry and the loader are the
//! library's, not the command line's.

use vr_drive::prelude::*;

/// A saturating 6/4: `psi = a(x) (1 - exp(-b i)) + L_u i`, `a(x) = 0.25 + 0.2 cos(4 x)` Wb.
#[derive(Debug, Clone)]
struct Srm64;
impl FluxLinkage for Srm64 {
    fn flux_linkage(&self, x: f64, i: f64) -> f64 {
        (0.25 + 0.2 * (4.0 * x).cos()) * -(-0.1 * i).exp_m1() + 0.01 * i
    }
}

#[test]
fn a_drive_file_names_a_motor_of_ones_own() {
    let motor = Motor::new(MotorParams {
        name: "my 6/4".into(),
        geometry: Geometry::rotating(4, 3).unwrap(),
        magnetics: FluxLinkageModel::new(Srm64, std::f64::consts::FRAC_PI_2, 10.0).unwrap(),
        resistance_ohm: 0.5,
        flux_limit_wb: 0.6,
        mechanics: Mechanics { inertia: 0.002, damping: 0.001 },
    })
    .unwrap();
    let mut motors = MotorRegistry::new();
    motors.register("my-6-4", motor).unwrap();
    let dir = std::env::temp_dir().join(format!("library-user-own-motor-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("drive.ron");
    std::fs::write(
        &path,
        r#"Drive(
    motor: Custom("my-6-4"),
    feedforward: Profile(strategy: "min-copper", torque: 8.0, speed: 5.0, samples: 60),
    inner_loop: DeadbeatFlux(pwm_hz: 25000.0, observer: Model),
    inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge),
    load: ConstantSpeed(speed: 5.0),
    torque_command: Constant(6.0),
    duration_s: 0.004,
)"#,
    )
    .unwrap();
    let mut drive = load_drive_with(&path, &motors).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(drive.torque_command(), Some(TorqueCommand::Constant(6.0)));
    let (s, _) = drive.run(None).unwrap();
    assert!((s.torque_mean - 6.0).abs() < 0.12, "{s:?}");
    assert!(s.energy_residual_percent < 1e-3, "{s:?}");
}
