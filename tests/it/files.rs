//! Motor files: the contract's shape, every validation branch, and random mutations that never panic.

use proptest::prelude::*;
use vr_drive::core::file::parse_motor;
use vr_drive::core::{CoreError, PhaseGeometry};

const VALID: &str = vr_drive::rs1410::RS1410_RON;

/// Replace `from` by `to` in the valid file and return the error message.
fn error_of(from: &str, to: &str) -> String {
    let text = VALID.replacen(from, to, 1);
    assert_ne!(text, VALID, "pattern {from} not in the file");
    match parse_motor(&text) {
        Ok(_) => panic!("{from} -> {to} should be refused"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn every_field_is_validated_with_a_named_error() {
    let cases: &[(&str, &str, &[&str])] = &[
        ("phases: 3", "phases: 1", &["geometry.phases", "1", "2 to 64"]),
        ("teeth: 150", "teeth: 0", &["geometry.teeth", "0", "at least 1"]),
        ("resistance_ohm: 1.5", "resistance_ohm: -1.5", &["resistance_ohm", "-1.5", "positive"]),
        ("resistance_ohm: 1.5", "resistance_ohm: 0.0", &["resistance_ohm", "0", "positive"]),
        ("flux_limit_wb: 0.85", "flux_limit_wb: 0.0", &["flux_limit_wb", "0", "positive"]),
        ("inertia_kg_m2: 0.05", "inertia_kg_m2: -0.05", &["mechanics.inertia_kg_m2", "-0.05", "positive"]),
        (
            "damping_nm_s_per_rad: 0.02",
            "damping_nm_s_per_rad: -1.0",
            &["mechanics.damping_nm_s_per_rad", "-1", "non-negative"],
        ),
        ("Polynomial([9.0, 0.0, 3.0, 0.0, 10.0])", "Polynomial([])", &["magnetics.iron", "non-empty"]),
        ("cos: [-6.0, 0.9, -0.2]", "cos: []", &["magnetics.airgap.cos", "non-empty"]),
        ("cos: [-6.0, 0.9, -0.2]", "cos: [-6.0, NaN, -0.2]", &["magnetics.airgap.cos[1]", "NaN", "finite"]),
        ("r0: 0.0", "r0: inf", &["magnetics.airgap.r0", "inf", "finite"]),
        // F_1 + R(0) < 0: the current folds back near alignment.
        ("Polynomial([9.0,", "Polynomial([4.0,", &["not strictly increasing", "flux_limit_wb"]),
        // A large negative cubic term folds F back before the flux limit.
        ("0.0, 3.0, 0.0, 10.0]", "0.0, -30.0, 0.0, 10.0]", &["not strictly increasing"]),
        (
            "Rotor(inertia_kg_m2: 0.05, damping_nm_s_per_rad: 0.02)",
            "Mover(mass_kg: 3.0, damping_n_s_per_m: 5.0)",
            &["mechanics", "Rotating geometry needs Rotor"],
        ),
    ];
    for (from, to, needles) in cases {
        let msg = error_of(from, to);
        for n in *needles {
            assert!(msg.contains(n), "{from} -> {to}: {msg:?} lacks {n:?}");
        }
    }
}

#[test]
fn syntax_and_unknown_fields_give_line_and_column() {
    let text = VALID.replacen("resistance_ohm: 1.5,", "resistance_ohm: 1.5,\n    colour: \"red\",", 1);
    match parse_motor(&text) {
        Err(CoreError::Parse { line, column, message }) => {
            assert_eq!(line, text.lines().position(|l| l.contains("colour")).map(|n| n + 1).unwrap_or(0));
            assert!(column > 1, "{column}");
            assert!(message.contains("colour"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    let text = VALID.replacen("phases: 3)", "phases: 3", 1);
    assert!(matches!(parse_motor(&text), Err(CoreError::Parse { line: 6.., .. })));
    let text = VALID.replacen("1.5", "\"1.5\"", 1);
    assert!(matches!(parse_motor(&text), Err(CoreError::Parse { .. })));
}

#[test]
fn the_contract_shape_with_a_linear_geometry_parses() {
    let m = parse_motor(vr_drive::linear::LINEAR_EXAMPLE_RON).expect("valid");
    assert_eq!(m.geometry().kind(), vr_drive::core::MotionKind::Linear);
}

/// One random edit of the text: delete, insert, replace, duplicate a span, or swap a number.
fn mutate(text: &str, ops: &[(u8, usize, usize, u8)]) -> String {
    let mut s: Vec<u8> = text.as_bytes().to_vec();
    const ALPHABET: &[u8] = b"()[]{},:.-+0123456789eE \n\"abcdefghijklmnopqrstuvwxyzNaInf_";
    const NUMBERS: &[&str] =
        &["0", "-0.0", "1e308", "-1e308", "NaN", "inf", "-inf", "1e-320", "4294967296", "-3", "0.5", "1000000.0", "-1"];
    for &(op, a, b, c) in ops {
        if s.is_empty() {
            break;
        }
        let i = a % s.len();
        let j = (i + b % 16).min(s.len());
        match op % 5 {
            0 => {
                s.drain(i..j);
            }
            1 => s.insert(i, ALPHABET[c as usize % ALPHABET.len()]),
            2 => s[i] = ALPHABET[c as usize % ALPHABET.len()],
            3 => {
                let span: Vec<u8> = s[i..j].to_vec();
                s.splice(i..i, span);
            }
            _ => {
                // Replace the number that starts at or after i.
                if let Some(start) = s[i..].iter().position(|ch| ch.is_ascii_digit()).map(|p| p + i) {
                    let end = s[start..]
                        .iter()
                        .position(|ch| !(ch.is_ascii_digit() || *ch == b'.'))
                        .map_or(s.len(), |p| p + start);
                    s.splice(start..end, NUMBERS[c as usize % NUMBERS.len()].bytes());
                }
            }
        }
    }
    String::from_utf8_lossy(&s).into_owned()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mutated_motor_files_never_panic(ops in proptest::collection::vec((any::<u8>(), any::<usize>(), any::<usize>(), any::<u8>()), 1..4)) {
        let text = mutate(VALID, &ops);
        // Ok or Err, never a panic; an Ok motor keeps its invariants.
        if let Ok(m) = parse_motor(&text) {
            prop_assert!(m.resistance_ohm() > 0.0 && m.flux_limit_wb() > 0.0 && m.n_phases() >= 2);
        }
    }
}

#[test]
fn drive_files_take_speeds_in_rpm_for_rotating_motors_only() {
    use vr_drive::control::drive::{parse_drive_file, Load, TorqueCommand};
    let text = |motor: &str, speed: &str| {
        format!(
            "Drive(motor: Builtin(\"{motor}\"),
              feedforward: Profile(strategy: \"min-copper\", torque: 50.0, speed: {speed}, samples: 60),
              inner_loop: DeadbeatFlux(pwm_hz: 25000.0, observer: Model),
              inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge),
              load: ConstantSpeed(speed: {speed}),
              torque_command: Velocity(kp: 1.0, ki: 0.0, before: 0.0, after: {speed}, at_s: 0.0, torque_limit: 50.0),
              duration_s: 0.01)"
        )
    };
    // 750 rpm is 78.54 rad/s, in every speed field; a number stays rad/s.
    let f = parse_drive_file(&text("rs1410", "Rpm(750)")).unwrap();
    let w = 750.0 * std::f64::consts::PI / 30.0;
    assert!(matches!(f.load, Load::ConstantSpeed { speed } if (speed - w).abs() < 1e-12), "{:?}", f.load);
    assert!(matches!(f.torque_command, TorqueCommand::Velocity { before, after, .. }
        if before == 0.0 && (after - w).abs() < 1e-12));
    assert!(f.uses_rpm);
    let g = parse_drive_file(&text("rs1410", "78.5")).unwrap();
    assert!(matches!(g.load, Load::ConstantSpeed { speed } if speed == 78.5) && !g.uses_rpm);
    // A linear motor refuses Rpm, naming what it needs.
    let lin = parse_drive_file(&text("linear-example", "Rpm(60)")).unwrap();
    let e = lin.into_drive(vr_drive::tables::motor_resolver(std::path::Path::new("."))).err().unwrap().to_string();
    assert!(e.contains("m/s") && e.contains("Rpm"), "{e}");
    // Anything else is a parse error with its line and column.
    let e = parse_drive_file(&text("rs1410", "Rpm(\"fast\")")).unwrap_err().to_string();
    assert!(e.contains("Rpm(n)") && e.contains(':'), "{e}");
}
