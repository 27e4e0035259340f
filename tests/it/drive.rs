//! The closed-loop drive: the paper's sliding-mode figures and the best loop, as regression tests.

use std::f64::consts::PI;

use vr_drive::control::drive::{parse_drive_file, DriveFile, Load, MotorSource, SimSummary};
use vr_drive::control::ControlError;

fn file(name: &str) -> DriveFile {
    let text =
        std::fs::read_to_string(format!("{}/examples/configs/{name}", env!("CARGO_MANIFEST_DIR"))).expect("config");
    let mut f = parse_drive_file(&text).expect("valid drive file");
    f.motor = MotorSource::Builtin("rs1410".into());
    f
}

fn run(mut f: DriveFile, speed: f64) -> vr_drive::control::Result<SimSummary> {
    f.load = Load::ConstantSpeed { speed };
    f.duration_s = 0.03;
    let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?))?;
    Ok(d.run(None)?.0)
}

#[test]
fn sliding_mode_drive_matches_the_paper_figures() {
    // The shipped drive (predictive level choice): below the paper's 7 % at every speed.
    for w in [0.2 * PI, PI, 2.0 * PI] {
        let s = run(file("rs1410-sliding-mode.ron"), w).unwrap();
        assert!(s.torque_ripple_pp_percent <= 7.0 && s.torque_ripple_pp_percent > 3.0, "w {w}: {s:?}");
        assert!((s.torque_mean - 170.0).abs() <= 0.005 * 170.0, "w {w}: {s:?}");
        assert!(s.max_switching_hz <= 25_000.0, "w {w}: {s:?}");
        assert!(s.peak_voltage_v <= 300.0);
    }
    // The literal sign rule against docs/MODEL.md's independent run (6.3, 6.7, 7.1 % p-p, 22-7 kHz):
    // within one point, and the mean torque within 2 %.
    for (w, reference) in [(0.2 * PI, 6.3), (PI, 6.7), (2.0 * PI, 7.1)] {
        let s = run(file("rs1410-sliding-mode-plain.ron"), w).unwrap();
        assert!((s.torque_ripple_pp_percent - reference).abs() <= 1.0, "w {w}: {s:?}");
        assert!((s.torque_mean - 170.0).abs() <= 0.02 * 170.0, "w {w}: {s:?}");
        assert!((5_000.0..=25_000.0).contains(&s.max_switching_hz), "w {w}: {s:?}");
    }
}

#[test]
fn best_loop_is_below_one_and_a_half_percent() {
    for w in [0.2 * PI, PI, 2.0 * PI] {
        let s = run(file("rs1410-best.ron"), w).unwrap();
        assert!(s.torque_ripple_pp_percent <= 1.5, "w {w}: {s:?}");
        assert!(s.max_switching_hz <= 25_000.0 * (1.0 + 1e-9), "w {w}: {s:?}");
        assert!((s.torque_mean - 170.0).abs() <= 0.005 * 170.0, "w {w}: {s:?}");
    }
}

#[test]
fn bad_drive_input_is_refused() {
    let mut f = file("rs1410-sliding-mode.ron");
    f.inner_loop =
        vr_drive::control::drive::InnerLoopFile::SlidingModeCurrent { sample_rate_hz: 30_000.0, predictive: false };
    match run(f, PI) {
        Err(ControlError::OutOfRange { field, .. }) => assert_eq!(field, "inner_loop.sample_rate_hz"),
        other => panic!("expected a sample-rate error, got {other:?}"),
    }
    let text =
        std::fs::read_to_string(format!("{}/examples/configs/rs1410-best.ron", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let bad = text.replace("step_s: 1e-6,", "step_s: 1e-6,\n    turbo: true,");
    match parse_drive_file(&bad) {
        Err(ControlError::Parse { line, message, .. }) => {
            assert!(message.contains("turbo") && line > 10, "{line}: {message}")
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    let mut f = file("rs1410-best.ron");
    f.inverter.bus_voltage_v = 0.0;
    assert!(run(f, PI).unwrap_err().to_string().contains("bus_voltage_v"));
    let mut f = file("rs1410-best.ron");
    f.feedforward = vr_drive::control::drive::FeedforwardFile::Profile {
        strategy: "fastest".into(),
        torque: 170.0,
        speed: 1.0,
        samples: 360,
        bus_voltage_v: None,
        interpolation: Default::default(),
    };
    assert!(run(f, PI).unwrap_err().to_string().contains("strategy"));
}

fn with_loop(name: &str, inner: vr_drive::control::drive::InnerLoopFile) -> DriveFile {
    let mut f = file(name);
    f.inner_loop = inner;
    f
}

#[test]
fn every_inner_loop_tracks_and_keeps_the_energy_balance() {
    use vr_drive::control::drive::{FluxObserver, InnerLoopFile};
    let loops = [
        (InnerLoopFile::SlidingModeCurrent { sample_rate_hz: 50_000.0, predictive: false }, 9.0),
        (InnerLoopFile::SlidingModeCurrent { sample_rate_hz: 50_000.0, predictive: true }, 7.0),
        (
            InnerLoopFile::HysteresisCurrent { sample_rate_hz: 50_000.0, band_a: 0.05, chopping: Default::default() },
            10.0,
        ),
        (InnerLoopFile::PiCurrent { pwm_hz: 25_000.0, kp: 300.0, ki: 200_000.0 }, 12.0),
        (InnerLoopFile::DeadbeatFlux { pwm_hz: 25_000.0, observer: FluxObserver::Model }, 1.5),
        (InnerLoopFile::DeadbeatFlux { pwm_hz: 25_000.0, observer: FluxObserver::Integrator }, 1.5),
    ];
    for (inner, ripple_max) in loops {
        let s = run(with_loop("rs1410-best.ron", inner.clone()), PI).unwrap();
        // Each loop holds the torque near its set point (the PI loop's lag costs it some mean torque).
        assert!((s.torque_mean - 170.0).abs() < 0.04 * 170.0, "{inner:?}: {s:?}");
        assert!(s.torque_ripple_pp_percent < ripple_max, "{inner:?}: {s:?}");
        assert!(s.max_switching_hz <= 25_000.0 * (1.0 + 1e-9), "{inner:?}: {s:?}");
        // Closed-loop energy balance: electrical input = copper loss + magnetic energy + mechanical work.
        assert!(s.energy_residual_percent < 1e-3, "{inner:?}: {s:?}");
    }
}

#[test]
fn velocity_step_and_position_trajectory_are_tracked() {
    let mut f = file("rs1410-velocity-step.ron");
    f.motor = MotorSource::Builtin("rs1410".into());
    let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
    let (s, _) = d.run(None).unwrap();
    assert!(s.final_speed_error < 0.01, "{s:?}");
    assert!(s.energy_residual_percent < 1e-3, "{s:?}");
    let f = file("rs1410-position-trajectory.ron");
    let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
    let (s, trace) = d.run(Some(100)).unwrap();
    // 1 rad in 0.5 s against a 30 N·m gravity-like load: within 3 mrad all along.
    assert!(s.max_position_error < 3e-3, "{s:?}");
    let last = trace.unwrap().rows.last().cloned().unwrap();
    assert!((last[1] - 1.0).abs() < 1e-3, "end position {}", last[1]);
}

#[test]
fn delay_noise_quantization_and_the_adaptive_integrator() {
    use vr_drive::control::drive::{Integration, Measurement};
    // One period of computation delay, compensated by the deadbeat loop's prediction.
    let mut f = file("rs1410-best.ron");
    f.computation_delay = true;
    let s = run(f, PI).unwrap();
    // The loop predicts the flux at the start of the period its voltage acts over: as good as
    // without the delay (1.1 % p-p at π rad/s).
    assert!((s.torque_mean - 170.0).abs() < 0.5 && s.torque_ripple_pp_percent < 1.5, "{s:?}");
    // Noisy, quantized sensors: still close to the set point.
    let mut f = file("rs1410-best.ron");
    f.measurement = Measurement { current_noise_a: 0.01, current_quantum_a: 0.005, position_quantum: 6e-6, seed: 3 };
    let s = run(f, PI).unwrap();
    assert!((s.torque_mean - 170.0).abs() < 1.0 && s.torque_ripple_pp_percent < 4.0, "{s:?}");
    // The adaptive integrator agrees with RK4 on the mean torque and keeps the energy balance.
    let mut f = file("rs1410-sliding-mode.ron");
    f.integration = Integration::Adaptive { rtol: 1e-8, atol: 1e-10 };
    let a = run(f, PI).unwrap();
    let r = run(file("rs1410-sliding-mode.ron"), PI).unwrap();
    assert!((a.torque_mean - r.torque_mean).abs() < 0.1, "{a:?} vs {r:?}");
    assert!(a.energy_residual_percent < 0.01, "{a:?}");
    // Bad sensor settings are refused by name.
    let mut f = file("rs1410-best.ron");
    f.measurement.current_noise_a = -1.0;
    assert!(run(f, PI).unwrap_err().to_string().contains("measurement.current_noise_a"));
}

#[test]
fn a_scheduled_family_feedforward_runs_from_a_drive_file() {
    let text = r#"Drive(
        motor: Builtin("rs1410"),
        estimate: Exact,
        feedforward: Scheduled(torque: 170.0, speeds: [0.0, 2.0, 4.0, 6.0], samples: 120, blend: NextFaster),
        inner_loop: DeadbeatFlux(pwm_hz: 25000.0, observer: Model),
        inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge),
        load: ConstantSpeed(speed: 3.0),
        torque_command: Constant(170.0),
        step_s: 1e-6,
        duration_s: 0.02,
    )"#;
    let f = parse_drive_file(text).unwrap();
    let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
    let s = d.run(None).unwrap().0;
    // At 3 rad/s the 4 rad/s profile: far less copper than the voltage optimum (about 205 W), ripple-free
    // within the loop's own error, under the bus.
    assert!(s.torque_ripple_pp_percent <= 2.0, "{s:?}");
    assert!((s.torque_mean - 170.0).abs() <= 0.01 * 170.0, "{s:?}");
    assert!(s.copper_loss_w < 130.0, "{s:?}");
    // A family whose first speed is already beyond the bus is refused, naming the voltage needed.
    let bad = text.replace("speeds: [0.0, 2.0, 4.0, 6.0]", "speeds: [20.0, 30.0]");
    let err = parse_drive_file(&bad)
        .unwrap()
        .into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("needs"), "{err}");
}

#[test]
fn adaptation_makes_the_best_loop_robust_to_a_wrong_model() {
    use vr_drive::control::drive::Measurement;
    // Without adaptation the 10 % error in r and R_1 costs about 9 % p-p.
    let mut f = file("rs1410-best-mismatch.ron");
    f.adaptation = None;
    let s = run(f, PI).unwrap();
    assert!(s.torque_ripple_pp_percent > 5.0 && s.adaptations == 0, "{s:?}");
    // With it: at most 3 % p-p at every speed, and the controller ends with the plant's r and R.
    for w in [0.2 * PI, PI, 2.0 * PI] {
        let mut f = file("rs1410-best-mismatch.ron");
        f.load = Load::ConstantSpeed { speed: w };
        f.duration_s = 0.06;
        let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
        let s = d.run(None).unwrap().0;
        assert!(s.torque_ripple_pp_percent <= 3.0 && s.adaptations >= 1, "w {w}: {s:?}");
        assert!((s.torque_mean - 170.0).abs() <= 0.01 * 170.0, "w {w}: {s:?}");
        assert!((d.estimate.resistance_ohm() - 1.5).abs() < 0.01, "w {w}: r {}", d.estimate.resistance_ohm());
        let sep = d.estimate.magnetics().as_separable().unwrap();
        assert!((sep.airgap().cos()[0] + 6.0).abs() < 0.03, "w {w}: {:?}", sep.airgap().cos());
    }
    // Noisy, quantized sensors: the fits scatter, the ripple stays under 3 %.
    let mut f = file("rs1410-best-mismatch.ron");
    f.measurement = Measurement { current_noise_a: 0.01, current_quantum_a: 0.005, position_quantum: 6e-6, seed: 3 };
    f.load = Load::ConstantSpeed { speed: PI };
    f.duration_s = 0.06;
    let s = f
        .into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?))
        .unwrap()
        .run(None)
        .unwrap()
        .0;
    assert!(s.torque_ripple_pp_percent <= 3.0, "{s:?}");
    // Bad settings are refused by name.
    let mut f = file("rs1410-best-mismatch.ron");
    f.adaptation = Some(vr_drive::control::drive::AdaptationFile { window_s: 0.0 });
    assert!(run(f, PI).unwrap_err().to_string().contains("adaptation.window_s"));
}

#[test]
fn every_inner_loop_follows_a_torque_step() {
    use vr_drive::control::drive::{FluxObserver, InnerLoopFile, TorqueCommand};
    // 100 -> 170 N·m at 10 ms, at π rad/s: how soon the torque (from the traced fluxes) is within a
    // band of the new command for good (the band a little wider than each loop's own ripple), and how
    // far it overshoots. Raising the flux of the conducting phases by sqrt(1.7) at 300 V takes about
    // 0.8 ms: every loop but PI reaches the new torque in about that time.
    let loops = [
        (InnerLoopFile::SlidingModeCurrent { sample_rate_hz: 50_000.0, predictive: false }, 0.05, 1.0e-3),
        (InnerLoopFile::SlidingModeCurrent { sample_rate_hz: 50_000.0, predictive: true }, 0.05, 1.0e-3),
        (
            InnerLoopFile::HysteresisCurrent { sample_rate_hz: 50_000.0, band_a: 0.05, chopping: Default::default() },
            0.05,
            1.0e-3,
        ),
        (InnerLoopFile::PiCurrent { pwm_hz: 25_000.0, kp: 300.0, ki: 200_000.0 }, 0.12, 3.0e-3),
        (InnerLoopFile::DeadbeatFlux { pwm_hz: 25_000.0, observer: FluxObserver::Model }, 0.02, 1.0e-3),
        (InnerLoopFile::DeadbeatFlux { pwm_hz: 25_000.0, observer: FluxObserver::Integrator }, 0.02, 1.0e-3),
    ];
    for (inner, band, settle_max) in loops {
        let mut f = with_loop("rs1410-best.ron", inner.clone());
        f.load = Load::ConstantSpeed { speed: PI };
        f.torque_command = TorqueCommand::Step { before: 100.0, after: 170.0, at_s: 0.01 };
        f.duration_s = 0.02;
        let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
        let (_, trace) = d.run(Some(10)).unwrap();
        let rows = trace.unwrap().rows;
        let before: Vec<f64> = rows.iter().filter(|r| (0.005..0.01).contains(&r[0])).map(|r| r[3]).collect();
        let mean_before = before.iter().sum::<f64>() / before.len() as f64;
        assert!((mean_before - 100.0).abs() < 3.0, "{inner:?}: {mean_before} before the step");
        let after: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] >= 0.01).collect();
        let last_out = after.iter().rposition(|r| (r[3] - 170.0).abs() > band * 170.0);
        let settle = last_out.map_or(0.0, |k| after[k][0] - 0.01);
        let peak = after.iter().map(|r| r[3]).fold(f64::MIN, f64::max);
        assert!(settle <= settle_max, "{inner:?}: settles in {settle} s");
        assert!(peak <= 1.1 * 170.0, "{inner:?}: overshoots to {peak}");
    }
}

#[test]
fn a_run_says_what_it_could_not_do() {
    // Within the bus: no warning. At 20 rad/s the 300 V bus cannot carry the min-voltage profile:
    // saturated periods counted, the shortfall of the mean torque named.
    let good = run(file("rs1410-best.ron"), PI).unwrap();
    assert!(good.warnings.is_empty(), "{:?}", good.warnings);
    assert_eq!(good.saturated_percent, 0.0);
    let fast = run(file("rs1410-best.ron"), 20.0).unwrap();
    assert!(fast.saturated_percent > 50.0, "{fast:?}");
    assert!(fast.warnings.iter().any(|w| w.starts_with("bus saturated")), "{:?}", fast.warnings);
    let off = (fast.torque_mean - fast.torque_command_mean).abs() / fast.torque_command_mean;
    assert!(off > 0.01 && fast.warnings.iter().any(|w| w.starts_with("mean torque")), "{:?}", fast.warnings);
    // A command above the profile's design torque is clamped, and says so.
    let mut f = file("rs1410-best.ron");
    f.torque_command = vr_drive::control::drive::TorqueCommand::Constant(400.0);
    let over = run(f, PI).unwrap();
    assert!(over.clamped_percent > 99.0, "{over:?}");
    assert!(over.warnings.iter().any(|w| w.starts_with("command clamped")), "{:?}", over.warnings);
    // Zero torque: no percentage ripple (null), the absolute one, and why.
    let mut f = file("rs1410-best.ron");
    f.torque_command = vr_drive::control::drive::TorqueCommand::Constant(0.0);
    let zero = run(f, PI).unwrap();
    assert!(zero.torque_ripple_pp_percent.is_nan() && zero.torque_ripple_pp.is_finite());
    assert!(zero.warnings.iter().any(|w| w.starts_with("zero mean torque")), "{:?}", zero.warnings);
}

#[test]
fn coulomb_friction_holds_the_rotor_instead_of_driving_it_backwards() {
    // The velocity-step example: 20 N·m of friction, the reference 0 until 10 ms. A constant 20 N·m
    // load drove the rotor to -1.2 rad/s before the step; friction cannot.
    let f = file("rs1410-velocity-step.ron");
    let mut d = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
    let (s, trace) = d.run(Some(50)).unwrap();
    let trace = trace.unwrap();
    let min = trace.column("velocity").unwrap().fold(f64::INFINITY, f64::min);
    assert!(trace.column("no such column").is_none());
    assert!(min >= -1e-6, "the rotor turned backwards: {min} rad/s");
    assert!(s.final_speed_error < 0.01, "{s:?}");
}

#[test]
fn the_ripple_is_judged_against_what_the_loop_expects_of_its_own_switching() {
    // The shipped loops stay within twice their own expectation (about the command, for the outer
    // loops' varying commands) and do not warn; the sliding mode's ripple, which is its switching,
    // scales as the expectation does with the sample rate.
    for name in ["rs1410-best.ron", "rs1410-sliding-mode.ron", "rs1410-sliding-mode-plain.ron"] {
        let s = run(file(name), PI).unwrap();
        let ratio = s.torque_ripple_about_command_pp / s.torque_ripple_expected_pp;
        assert!(ratio > 0.2 && ratio <= 2.0, "{name}: {ratio} {s:?}");
        assert!(!s.warnings.iter().any(|w| w.starts_with("torque ripple")), "{name}: {:?}", s.warnings);
        assert_eq!(s.torque_ripple_about_command_pp, s.torque_ripple_pp, "constant command");
    }
    for rate in [25_000.0, 100_000.0] {
        let mut f = file("rs1410-sliding-mode-plain.ron");
        f.inner_loop =
            vr_drive::control::drive::InnerLoopFile::SlidingModeCurrent { sample_rate_hz: rate, predictive: false };
        let s = run(f, PI).unwrap();
        let ratio = s.torque_ripple_pp / s.torque_ripple_expected_pp;
        assert!(ratio > 0.3 && ratio <= 2.0, "{rate} Hz: {ratio} {s:?}");
    }
    // A controller whose model is 10 % off (no adaptation): the ripple is the feedforward's, not the
    // loop's, and the run says so.
    let mut f = file("rs1410-best-mismatch.ron");
    f.adaptation = None;
    let s = run(f, PI).unwrap();
    assert!(s.torque_ripple_pp > 2.0 * s.torque_ripple_expected_pp, "{s:?}");
    let w = s.warnings.iter().find(|w| w.starts_with("torque ripple about the command")).expect("a warning");
    assert!(w.contains("deadbeat flux") && w.contains("25000 Hz"), "{w}");
    // The PI loop's lag is tracking error, not switching ripple: it is named too.
    let pi = vr_drive::control::drive::InnerLoopFile::PiCurrent { pwm_hz: 25_000.0, kp: 300.0, ki: 200_000.0 };
    let s = run(with_loop("rs1410-best.ron", pi), PI).unwrap();
    assert!(s.torque_ripple_pp > 2.0 * s.torque_ripple_expected_pp, "{s:?}");
    assert!(s.warnings.iter().any(|w| w.contains("PI current") && w.contains("tracking lag")), "{:?}", s.warnings);
}
