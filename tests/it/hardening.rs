//! Hardening: property tests over structured drive files (any numbers, NaN and infinities among
//! them, in the fields a user edits) and the reproducers of the hardening issue, each refused with
//! a message naming the field or option, never a panic, never a NaN in a run that succeeds.

use proptest::prelude::*;
use vr_drive::control::drive::{
    parse_drive_file, DriveFile, InnerLoopFile, Load, LoadTorque, MotorSource, TorqueCommand,
};

use crate::cli::vrd;

fn base() -> DriveFile {
    let text =
        std::fs::read_to_string(format!("{}/examples/configs/rs1410-best.ron", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let mut f = parse_drive_file(&text).unwrap();
    f.motor = MotorSource::Builtin("rs1410".into());
    f.feedforward = vr_drive::control::drive::FeedforwardFile::Profile {
        strategy: "min-copper".into(),
        torque: 170.0,
        speed: 0.0,
        samples: 60,
        bus_voltage_v: None,
        interpolation: Default::default(),
    };
    f
}

/// Numbers a careless user or an attacker writes.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-1.0),
        Just(5e-324),
        Just(1e308),
        Just(-1e308),
        -1e3..1e3f64,
        1e-9..1e-3f64,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
    #[test]
    fn any_numbers_in_a_drive_file_give_a_run_or_an_error_naming_a_field(
        bus in wild(), step in wild(), duration in wild(), speed in wild(), torque in wild(),
        pwm in wild(), limit in wild(), inertia in wild(), which in 0usize..4,
    ) {
        let mut f = base();
        match which {
            0 => {
                f.inverter.bus_voltage_v = bus;
                f.step_s = step;
            }
            1 => {
                f.load = Load::ConstantSpeed { speed };
                f.torque_command = TorqueCommand::Constant(torque);
                f.inner_loop = InnerLoopFile::DeadbeatFlux { pwm_hz: pwm, observer: vr_drive::control::drive::FluxObserver::Model };
            }
            2 => {
                f.load = Load::Inertia { extra_inertia: inertia, torque: LoadTorque::Coulomb { torque, band: speed } };
                f.torque_command = TorqueCommand::Velocity { kp: 10.0, ki: 250.0, before: 0.0, after: speed, at_s: step, torque_limit: limit };
            }
            _ => {
                f.duration_s = duration;
                f.load = Load::Inertia { extra_inertia: 0.05, torque: LoadTorque::Position { amplitude: torque, wavelength: limit } };
            }
        }
        // A short run at most: the property is about validation, not endurance.
        if f.duration_s.is_finite() && f.duration_s > 2e-3 {
            f.duration_s = 2e-3;
        }
        match f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)) {
            Err(e) => {
                let m = e.to_string();
                prop_assert!(m.contains(" = ") || m.contains(':'), "an error that names nothing: {m}");
            }
            Ok(mut d) => {
                prop_assert!(d.validate().is_ok());
                if d.planned_steps() <= 50_000 {
                    match d.run(None) {
                        Ok((s, _)) => {
                            for v in [s.torque_mean, s.copper_loss_w, s.peak_current_a, s.peak_voltage_v, s.energy_residual_percent, s.speed_mean, s.saturated_percent] {
                                prop_assert!(v.is_finite(), "a non-finite figure in {s:?}");
                            }
                            prop_assert!(s.torque_ripple_pp_percent.is_finite() || s.torque_mean == 0.0);
                        }
                        Err(e) => prop_assert!(!e.to_string().is_empty()),
                    }
                }
            }
        }
    }
}

#[test]
fn every_reproducer_of_the_hardening_issue_is_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("vrd-hard-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let best = std::fs::read_to_string(root.join("examples/configs/rs1410-best.ron"))
        .unwrap()
        .replace("File(\"../../crates/vr-rs1410/rs1410.ron\")", "Builtin(\"rs1410\")");
    let step = std::fs::read_to_string(root.join("examples/configs/rs1410-velocity-step.ron"))
        .unwrap()
        .replace("File(\"../../crates/vr-rs1410/rs1410.ron\")", "Builtin(\"rs1410\")");
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["simulate".into(), write("a.ron", step.replace("torque_limit: 170.0", "torque_limit: -1.0"))],
            "torque_limit",
        ),
        (
            vec!["check".into(), write("b.ron", step.replace("torque_limit: 170.0", "torque_limit: NaN"))],
            "torque_limit",
        ),
        (vec!["check".into(), write("c.ron", best.replace("samples: 360", "samples: 4294967295"))], "samples"),
        (vec!["check".into(), write("d.ron", best.replace("step_s: 1e-6", "step_s: 1e-15"))], "integration steps"),
        (vec!["check".into(), write("e.ron", best.replace("pwm_hz: 25000.0", "pwm_hz: 1e-3"))], "control period"),
        (
            vec![
                "check".into(),
                write(
                    "f.ron",
                    best.replace("step_s: 1e-6", "step_s: 3e-6").replace("pwm_hz: 25000.0", "pwm_hz: 50000.0"),
                ),
            ],
            "sample_rate_hz",
        ),
        (vec!["simulate".into(), write("g.ron", best.clone()), "--duration".into(), "1e9".into()], "--max-steps"),
        (vec!["simulate".into(), write("h.ron", best.clone()), "--speed".into(), "1e12".into()], "speed"),
        (vec!["simulate".into(), write("i.ron", step.clone()), "--torque".into(), "50".into()], "Velocity"),
        (
            vec![
                "map".into(),
                "crates/vr-rs1410/rs1410.ron".into(),
                "--torque".into(),
                "1:170:18446744073709551615".into(),
                "--speed".into(),
                "0:8:2".into(),
                "--bus-voltage".into(),
                "300".into(),
            ],
            "at most",
        ),
        (
            vec![
                "profile".into(),
                "crates/vr-rs1410/rs1410.ron".into(),
                "--strategy".into(),
                "min-copper".into(),
                "--torque".into(),
                "100".into(),
                "--speed".into(),
                "1".into(),
                "--samples".into(),
                "99999999".into(),
            ],
            "samples",
        ),
        (
            vec![
                "campaign".into(),
                "crates/vr-rs1410/rs1410.ron".into(),
                "--out".into(),
                dir.join("c1").to_str().unwrap().into(),
                "--frequency".into(),
                "1e-9".into(),
            ],
            "frequency_hz",
        ),
        (
            vec![
                "campaign".into(),
                "crates/vr-rs1410/rs1410.ron".into(),
                "--out".into(),
                dir.join("c2").to_str().unwrap().into(),
                "--positions".into(),
                "100000000".into(),
            ],
            "flux_positions",
        ),
        (
            vec![
                "campaign".into(),
                "crates/vr-rs1410/rs1410.ron".into(),
                "--out".into(),
                dir.join("c3").to_str().unwrap().into(),
                "--voltage-noise".into(),
                "NaN".into(),
            ],
            "voltage_noise_v",
        ),
        (vec!["info".into(), "/dev/zero".into()], "MB"),
        (
            vec![
                "check".into(),
                write("m.ron", vr_drive::rs1410::RS1410_RON.replace("resistance_ohm: 1.5", "resistance_ohm: 1e308")),
            ],
            "resistance_ohm",
        ),
        (
            vec![
                "check".into(),
                write(
                    "n.ron",
                    best.replace(
                        "ConstantSpeed(speed: 3.141592653589793)",
                        "Inertia(extra_inertia: -1.0, torque: Constant(0.0))",
                    ),
                ),
            ],
            "extra_inertia",
        ),
    ];
    for (args, needle) in cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (ok, _, err) = vrd(&a);
        assert!(!ok, "{a:?} succeeded");
        assert!(!err.contains("panicked"), "{a:?} panicked: {err}");
        assert!(err.contains(needle), "{a:?}: expected '{needle}' in: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn outputs_never_replace_an_input_and_a_failed_write_names_the_file() {
    let dir = std::env::temp_dir().join(format!("vrd-out-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = dir.join("m.ron");
    std::fs::write(&m, vr_drive::rs1410::RS1410_RON).unwrap();
    let ms = m.to_str().unwrap();
    let (ok, _, err) = vrd(&["profile", ms, "--strategy", "min-copper", "--torque", "100", "--csv", ms]);
    assert!(!ok && err.contains("also an input"), "{err}");
    assert_eq!(std::fs::read_to_string(&m).unwrap(), vr_drive::rs1410::RS1410_RON);
    // A device is written in place (never renamed over), and its failure names it.
    if std::path::Path::new("/dev/full").exists() {
        let (ok, _, err) = vrd(&["profile", ms, "--strategy", "min-copper", "--torque", "100", "--csv", "/dev/full"]);
        assert!(!ok && err.contains("/dev/full"), "{err}");
        assert!(!std::fs::metadata("/dev/full").unwrap().is_file(), "/dev/full was replaced by a file");
    }
    // A write that cannot happen leaves no partial file behind.
    let (ok, _, _) =
        vrd(&["profile", ms, "--strategy", "min-copper", "--torque", "100", "--csv", "/nonexistent-dir/p.csv"]);
    assert!(!ok);
    std::fs::remove_dir_all(&dir).ok();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// A running drive given any changes between periods: each is taken or refused with an error,
    /// never a panic, and the run goes on (or reports why it cannot).
    #[test]
    fn a_running_drive_takes_or_refuses_any_change(
        actions in proptest::collection::vec((0usize..5, wild()), 1..8),
    ) {
        use vr_drive::control::drive::{Load, LoadTorque, TorqueCommand};
        let mut d = base().into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)).unwrap();
        // A small cap, so that a wild time step is refused rather than run for minutes.
        d.max_steps = 50_000;
        let mut running = d.start(None).unwrap();
        for (what, v) in actions {
            let r = match what {
                0 => running.advance(v.abs().min(2e-4)).map(|_| ()),
                1 => running.set_speed(v),
                2 => running.set_torque_command(TorqueCommand::Constant(v)),
                3 => running.set_load(Load::Inertia { extra_inertia: v, torque: LoadTorque::Coulomb { torque: 5.0, band: 0.1 } }),
                _ => running.advance(v).map(|_| ()),
            };
            if let Err(e) = r {
                prop_assert!(!e.to_string().is_empty());
            }
        }
        let s = running.summary();
        prop_assert!(s.steps > 0 || s.torque_mean == 0.0);
    }
}
