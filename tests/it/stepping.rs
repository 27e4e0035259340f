//! The stepping API: a running drive advanced period by period is `Drive::run`, and what changes
//! between periods (command, speed, load) acts as the physics says.

use vr_drive::control::drive::{parse_drive_file, Drive, Load, LoadTorque, MotorSource, TorqueCommand};
use vr_drive::core::Magnetics;

fn drive(name: &str, duration_s: f64) -> Drive<Magnetics> {
    let text =
        std::fs::read_to_string(format!("{}/examples/configs/{name}", env!("CARGO_MANIFEST_DIR"))).expect("config");
    let mut f = parse_drive_file(&text).expect("valid drive file");
    f.motor = MotorSource::Builtin("rs1410".into());
    f.duration_s = duration_s;
    f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).expect("drive")
}

#[test]
fn stepping_period_by_period_is_the_run() {
    for name in ["rs1410-best.ron", "rs1410-sliding-mode.ron", "rs1410-velocity-step.ron"] {
        let mut a = drive(name, 0.02);
        let (whole, trace_a) = a.run(Some(7)).unwrap();
        let mut b = drive(name, 0.02);
        let mut running = b.start(Some(7)).unwrap();
        let n = running.planned_periods();
        for _ in 0..n {
            running.step_period().unwrap();
        }
        let (stepped, trace_b) = running.finish();
        let mut stepped_cmp = stepped.clone();
        stepped_cmp.seconds = whole.seconds;
        assert_eq!(whole, stepped_cmp, "{name}");
        // Bit for bit (the reference columns are NaN without a reference).
        let bits = |t: Option<vr_drive::control::drive::Trace>| -> Vec<Vec<u64>> {
            t.unwrap().rows.iter().map(|r| r.iter().map(|v| v.to_bits()).collect()).collect()
        };
        assert!(bits(trace_a) == bits(trace_b), "{name}: traces differ");
        // advance() in uneven chunks lands on the same figures too.
        let c = drive(name, 0.02);
        let mut running = c.into_running(None).unwrap();
        let period = running.period_s();
        let mut taken = 0;
        for dt in [0.3 * period, 17.2 * period, 0.0, 100.0 * period] {
            taken += running.advance(dt).unwrap();
        }
        taken += running.advance((n - taken) as f64 * period).unwrap();
        assert_eq!(taken, n);
        let mut chunked = running.summary();
        chunked.seconds = whole.seconds;
        assert_eq!(whole, chunked, "{name}");
    }
}

#[test]
fn the_state_between_periods_is_the_plant() {
    let mut d = drive("rs1410-best.ron", 0.02);
    let mut running = d.start(None).unwrap();
    running.advance(0.005).unwrap();
    let s = running.state();
    assert!((s.time_s - 0.005).abs() < 1e-12);
    assert_eq!(s.flux_wb.len(), 3);
    // The currents and torque reported are the plant's at the reported flux and position: (11a)
    // and the torque recomputed independently.
    let plant = &running.drive().plant;
    let mut i = [0.0; 3];
    let t = plant.currents_and_torque(s.position, s.flux_wb, &mut i);
    for (a, b) in i.iter().zip(s.current_a) {
        assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{a} {b}");
    }
    assert!((t - s.torque).abs() <= 1e-9 * t.abs().max(1.0));
    // The mean applied voltage of the period, inside the bus.
    assert!(s.voltage_v.iter().all(|v| v.abs() <= 300.0 + 1e-9));
    assert_eq!(s.torque_command, 170.0);
}

#[test]
fn a_new_command_speed_and_load_act_between_periods() {
    let mut d = drive("rs1410-best.ron", 0.04);
    let mut running = d.start(None).unwrap();
    running.advance(0.01).unwrap();
    // A new command: the torque follows it within the loop's ripple.
    running.set_torque_command(TorqueCommand::Constant(80.0)).unwrap();
    running.advance(0.002).unwrap();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for _ in 0..100 {
        running.step_period().unwrap();
        let t = running.state().torque;
        lo = lo.min(t);
        hi = hi.max(t);
    }
    assert!(lo > 78.0 && hi < 82.0, "{lo}..{hi}");
    // A new held speed: the position moves at exactly that speed.
    running.set_speed(3.0).unwrap();
    let x0 = running.state().position;
    running.advance(0.001).unwrap();
    let s = running.state();
    assert!((s.position - x0 - 3.0 * 0.001).abs() < 1e-9, "{}", s.position - x0);
    assert_eq!(s.speed, 3.0);
    // A free load: the speed changes by the integral of (T - T_load) / (J + J_load), checked by the
    // trapezoidal rule on the torque the state reports at each sample.
    let j = running.drive().plant.mechanics().inertia;
    running.set_load(Load::Inertia { extra_inertia: j, torque: LoadTorque::Constant(30.0) }).unwrap();
    let (w0, period) = (running.state().speed, running.period_s());
    let mut integral = 0.0;
    let mut t_prev = running.state().torque;
    for _ in 0..500 {
        running.step_period().unwrap();
        let t = running.state().torque;
        integral += 0.5 * (t_prev + t - 60.0) * period / (2.0 * j);
        t_prev = t;
    }
    let dw = running.state().speed - w0;
    assert!((dw - integral).abs() <= 0.02 * integral.abs(), "dw {dw} against {integral}");
    assert!(dw > 0.0);
    // Setting the speed of a free rotor sets its state.
    running.set_speed(1.0).unwrap();
    assert_eq!(running.state().speed, 1.0);
    let s = running.summary();
    assert!(s.energy_residual_percent < 0.01, "{s:?}");
}

#[test]
fn bad_changes_are_refused_and_leave_the_run_as_it_was() {
    let mut d = drive("rs1410-best.ron", 0.02);
    let mut running = d.start(None).unwrap();
    running.advance(0.001).unwrap();
    let before = running.state().position;
    let e = running.set_speed(f64::NAN).unwrap_err().to_string();
    assert!(e.contains("load.ConstantSpeed.speed"), "{e}");
    let e = running.set_speed(1e9).unwrap_err().to_string();
    assert!(e.contains("load.ConstantSpeed.speed") && e.contains("at most"), "{e}");
    let e = running
        .set_load(Load::Inertia { extra_inertia: -1.0, torque: LoadTorque::Constant(0.0) })
        .unwrap_err()
        .to_string();
    assert!(e.contains("load.Inertia.extra_inertia"), "{e}");
    let e = running.set_torque_command(TorqueCommand::Constant(f64::INFINITY)).unwrap_err().to_string();
    assert!(e.contains("torque_command.Constant"), "{e}");
    assert!(running.advance(-1.0).is_err() && running.advance(f64::NAN).is_err());
    let e = running.advance(1e300).unwrap_err().to_string();
    assert!(e.contains("dt_s") && e.contains("max_steps"), "{e}");
    assert_eq!(running.state().position, before);
    assert!(matches!(running.drive().load, Load::ConstantSpeed { .. }));
    running.advance(0.001).unwrap();
}

#[test]
fn every_loop_is_built_from_its_own_parameters_on_any_phase_count() {
    use vr_drive::control::drive::{
        DeadbeatFlux, FluxObserver, HysteresisCurrent, InnerLoop, PiCurrent, PredictiveSlidingMode, SlidingModeCurrent,
    };
    // The 4-phase flux-map drive with each loop built as every other is: its own parameters only,
    // the phase count and the controller's model from the drive.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/srm-8-6-deadbeat.ron");
    let mut d = vr_drive::tables::load_drive(&path).unwrap();
    d.duration_s = 0.01;
    let loops: Vec<(Box<dyn InnerLoop>, f64)> = vec![
        (Box::new(SlidingModeCurrent::new(40_000.0)), 0.10),
        (Box::new(PredictiveSlidingMode::new(40_000.0)), 0.10),
        (Box::new(HysteresisCurrent::new(40_000.0, 0.1)), 0.10),
        (Box::new(PiCurrent::new(20_000.0, 100.0, 50_000.0)), 0.10),
        (Box::new(DeadbeatFlux::new(20_000.0, FluxObserver::Model)), 0.01),
        (Box::new(DeadbeatFlux::new(20_000.0, FluxObserver::Integrator)), 0.01),
    ];
    for (inner, tolerance) in loops {
        let name = inner.name().to_string();
        d.inner = inner;
        let (s, trace) = d.run(Some(25)).unwrap();
        assert!((s.torque_mean - 9.0).abs() <= tolerance * 9.0, "{name}: {s:?}");
        assert!(s.energy_residual_percent < 1e-3, "{name}: {s:?}");
        // The trace, row by row and by name: four phases, a fifth is none, and the rows agree with
        // the named columns.
        let trace = trace.unwrap();
        let row = trace.iter().nth(10).unwrap();
        assert!(row.flux_wb(3).is_some() && row.flux_wb(4).is_none());
        assert_eq!(row.torque_command(), 9.0);
        let currents: Vec<f64> = trace.column("current_3").unwrap().collect();
        assert_eq!(trace.iter().map(|r| r.current_a(3).unwrap()).collect::<Vec<_>>(), currents);
        assert_eq!(trace.len(), currents.len());
    }
}

#[test]
fn a_stepped_library_drive_matches_vrd_simulate() {
    let rel = "examples/configs/srm-8-6-deadbeat.ron";
    let (ok, out, err) = crate::cli::vrd(&["simulate", rel, "--duration", "0.01", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let mut d = vr_drive::tables::load_drive(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)).unwrap();
    d.duration_s = 0.01;
    let mut running = d.start(None).unwrap();
    running.advance(0.01).unwrap();
    let s = running.summary();
    for (key, mine) in [
        ("torque_mean", s.torque_mean),
        ("torque_ripple_pp_percent", s.torque_ripple_pp_percent),
        ("copper_loss_w", s.copper_loss_w),
        ("peak_current_a", s.peak_current_a),
        ("max_switching_hz", s.max_switching_hz),
    ] {
        let theirs = v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"));
        assert!((theirs - mine).abs() <= 1e-12 * mine.abs().max(1.0), "{key}: vrd {theirs}, library {mine}");
    }
}
