//! The `vrd` command line, run as a user runs it.

use std::process::Command;

pub fn vrd(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_vrd"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("vrd runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn info_json_has_the_contract_keys() {
    let (ok, out, err) = vrd(&["info", "crates/vr-rs1410/rs1410.ron", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object on stdout");
    assert_eq!(v["phases"], 3);
    assert!((v["period"].as_f64().unwrap_or(0.0) - 2.0 * std::f64::consts::PI / 150.0).abs() < 1e-12);
    assert!((v["max_ripple_free_torque"].as_f64().unwrap_or(0.0) - 197.1).abs() < 0.05);
}

#[test]
fn check_accepts_shipped_files_and_names_errors() {
    for f in ["crates/vr-rs1410/rs1410.ron", "crates/vr-linear/linear-example.ron"] {
        let (ok, out, err) = vrd(&["check", f]);
        assert!(ok && out.contains("ok"), "{f}: {err}");
    }
    let dir = std::env::temp_dir().join(format!("vrd-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let bad = dir.join("bad.ron");
    std::fs::write(&bad, vr_drive::rs1410::RS1410_RON.replace("resistance_ohm: 1.5", "resistance_ohm: -2.0"))
        .expect("write");
    let (ok, out, err) = vrd(&["check", bad.to_str().unwrap_or_default()]);
    assert!(!ok && out.is_empty());
    assert!(err.contains("resistance_ohm") && err.contains("-2") && err.contains("positive"), "{err}");
    let (ok, _, err) = vrd(&["check", "no/such/file.ron"]);
    assert!(!ok && err.contains("cannot read"), "{err}");
}

#[test]
fn profile_family_gives_the_table_over_speed_and_its_top_speed() {
    let (ok, out, err) = vrd(&[
        "profile",
        "crates/vr-rs1410/rs1410.ron",
        "--strategy",
        "speed-scheduled",
        "--torque",
        "170",
        "--samples",
        "120",
        "--bus-voltage",
        "300",
        "--family",
        "0:9:4",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    let speeds: Vec<f64> = v["speeds"].as_array().unwrap().iter().filter_map(|s| s.as_f64()).collect();
    // 0, 3 and 6 rad/s fit under 300 V; 9 rad/s does not (the voltage optimum needs about 356 V).
    assert_eq!(speeds, vec![0.0, 3.0, 6.0], "{out}");
    assert_eq!(v["top_speed"], 6.0);
    let profiles = v["profiles"].as_array().unwrap();
    let loss: Vec<f64> = profiles.iter().filter_map(|p| p["mean_copper_loss_w"].as_f64()).collect();
    assert!(loss.windows(2).all(|w| w[1] > w[0]), "the loss grows with speed: {loss:?}");
    for (p, w) in profiles.iter().zip(&speeds) {
        assert!(p["peak_bus_voltage_v"].as_f64().unwrap() <= 300.0, "at {w}: {p}");
        assert!(p["torque_ripple_pp_percent"].as_f64().unwrap() <= 1e-4);
    }
    let (ok, _, err) = vrd(&["profile", "crates/vr-rs1410/rs1410.ron", "--torque", "170", "--family", "0:9:4"]);
    assert!(!ok && err.contains("--bus-voltage"), "{err}");
}

#[test]
fn speeds_take_units_torques_take_signs_and_check_speaks_json() {
    // 30 rpm is π rad/s; a negative torque command is a value, not an option.
    let (ok, out, err) = vrd(&[
        "simulate",
        "examples/configs/rs1410-best.ron",
        "--speed",
        "30rpm",
        "--torque",
        "-50",
        "--duration",
        "0.01",
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((v["speed_mean"].as_f64().unwrap() - std::f64::consts::PI).abs() < 1e-9, "{v}");
    assert!((v["torque_mean"].as_f64().unwrap() + 50.0).abs() < 0.5, "{v}");
    // The JSON echoes the inputs it used.
    assert_eq!(v["inputs"]["drive"], "examples/configs/rs1410-best.ron");
    assert_eq!(v["inputs"]["torque_override"], -50.0);
    let (ok, _, err) = vrd(&["profile", "crates/vr-rs1410/rs1410.ron", "--torque", "100", "--speed", "fast"]);
    assert!(!ok && err.contains("not a speed"), "{err}");
    let (ok, out, err) = vrd(&["check", "crates/vr-rs1410/rs1410.ron", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["kind"], "motor");
    assert_eq!(v["phases"], 3);
}

/// Run `vrd` with `--plot` into a scratch SVG named after `tag`; the picture's text.
fn plotted(tag: &str, args: &[&str]) -> String {
    let path = std::env::temp_dir().join(format!("vrd-{tag}-{}.svg", std::process::id()));
    let mut all = args.to_vec();
    all.extend(["--plot", path.to_str().unwrap()]);
    let (ok, _, err) = vrd(&all);
    assert!(ok, "{args:?}: {err}");
    let svg = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_file(&path).ok();
    svg
}

#[test]
fn a_drive_picture_is_decimated_to_what_it_can_show() {
    // 50 000 integration steps recorded, one SVG: under 300 kB.
    let svg = plotted("plot", &["simulate", "examples/configs/rs1410-best.ron"]);
    assert!(svg.len() < 300_000, "{} bytes", svg.len());
    // At a held speed the speed trace is a labelled constant; a reference the run did not have is not
    // listed; the legend sits beside the traces, in its own column.
    assert!(svg.contains("speed = 3.142, constant"), "no constant label");
    assert!(!svg.contains("reference"));
}

#[test]
fn vrd_plot_draws_a_motors_static_characteristics() {
    for motor in ["examples/motors/srm-8-6.ron", "crates/vr-rs1410/rs1410.ron"] {
        let path = std::env::temp_dir().join(format!("vrd-motor-{}-{}.svg", std::process::id(), motor.len()));
        let (ok, _, err) = vrd(&["plot", motor, "--out", path.to_str().unwrap()]);
        assert!(ok, "{err}");
        let svg = std::fs::read_to_string(&path).unwrap();
        for title in ["flux linkage against current", "static torque of one phase", "inductance against position"] {
            assert!(svg.contains(title), "{motor}: no '{title}'");
        }
        std::fs::remove_file(&path).ok();
    }
}

#[test]
fn demo_and_campaign_speak_json_with_their_inputs() {
    let dir = std::env::temp_dir().join(format!("vrd-json-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let (ok, out, err) = vrd(&["campaign", "crates/vr-rs1410/rs1410.ron", "--out", d, "--positions", "6", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["positions"], 6);
    assert_eq!(v["options"]["frequency_hz"], 20.0);
    let (ok, out, err) = vrd(&["demo", "--out", d, "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["profiles"].as_array().unwrap().len(), 3);
    for r in v["runs"].as_array().unwrap() {
        assert!(r["summary"]["torque_mean"].as_f64().unwrap() > 150.0, "{r}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `vrd profile --certify`: the bound is at or below the design's peak, and at or below every
/// classic shape's (a profile the relaxation must admit); the gap is what the two figures say; the
/// flag is refused, naming why, without min-voltage, a speed or a positive torque.
#[test]
fn profile_certify_bounds_min_voltage_from_below() {
    let json = |args: &[&str]| -> serde_json::Value {
        let (ok, out, err) = vrd(args);
        assert!(ok, "{err}");
        serde_json::from_str(&out).unwrap()
    };
    let m = "examples/motors/srm-8-6.ron";
    let base = ["profile", m, "--torque", "9", "--speed", "7.854", "--samples", "60", "--json"];
    let mut certified = base.to_vec();
    certified.extend(["--strategy", "min-voltage", "--certify"]);
    let c = json(&certified);
    let (peak, bound) = (c["peak_voltage_v"].as_f64().unwrap(), c["certified_lower_bound_v"].as_f64().unwrap());
    assert!(bound > 0.0 && bound <= peak, "{bound} {peak}");
    let gap = c["certified_gap_percent"].as_f64().unwrap();
    assert!((gap - 100.0 * (peak - bound) / bound).abs() < 1e-9, "{gap}");
    for shape in ["sinusoidal", "cubic"] {
        let mut args = base.to_vec();
        args.extend(["--strategy", shape]);
        if let Some(v) = json(&args)["peak_voltage_v"].as_f64() {
            assert!(bound <= v, "{shape}: {v} below the bound {bound}");
        }
    }
    let certify = |torque: &str, strategy: &str, speed: Option<&str>| {
        let mut args = vec!["profile", m, "--torque", torque, "--strategy", strategy, "--certify", "--samples", "60"];
        if let Some(w) = speed {
            args.extend(["--speed", w]);
        }
        let (ok, _, err) = vrd(&args);
        assert!(!ok, "{args:?} was accepted");
        err
    };
    assert!(certify("9", "min-copper", Some("7.854")).contains("min-voltage"));
    assert!(certify("-9", "min-voltage", Some("7.854")).contains("positive"));
    assert!(certify("9", "min-voltage", None).contains("--speed"));
}

#[test]
fn profile_needs_a_speed_for_a_peak_voltage_and_json_echoes_its_inputs() {
    let m = "crates/vr-rs1410/rs1410.ron";
    // No speed: no peak voltage (null, and why), not "0.00 V".
    let (ok, out, err) = vrd(&["profile", m, "--strategy", "min-voltage", "--torque", "100", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["peak_voltage_v"].is_null() && v["peak_bus_voltage_v"].is_null(), "{v}");
    assert!(v["peak_voltage_reason"].as_str().unwrap().contains("--speed"), "{v}");
    assert!(v["inputs"]["speed"].is_null());
    let (ok, out, _) = vrd(&["profile", m, "--strategy", "min-voltage", "--torque", "100"]);
    assert!(ok && out.contains("not computed") && !out.contains("0.00 V"), "{out}");
    // A strategy whose design depends on the speed refuses without one, naming the flag.
    let (ok, _, err) = vrd(&["profile", m, "--strategy", "speed-scheduled", "--torque", "100", "--bus-voltage", "300"]);
    assert!(!ok && err.contains("--speed"), "{err}");
    // With a speed in rpm: the figure, at 750 rpm = 78.54 rad/s, is the one at that speed in rad/s.
    let at = |w: &str| -> serde_json::Value {
        let (ok, out, err) =
            vrd(&["profile", m, "--strategy", "min-voltage", "--torque", "100", "--speed", w, "--json"]);
        assert!(ok, "{err}");
        serde_json::from_str(&out).unwrap()
    };
    let (a, b) = (at("750rpm"), at(&format!("{}", 750.0 * std::f64::consts::PI / 30.0)));
    assert!((a["peak_voltage_v"].as_f64().unwrap() - b["peak_voltage_v"].as_f64().unwrap()).abs() < 1e-9);
    // --compare: an object with its inputs, the profiles and what was refused.
    let (ok, out, err) =
        vrd(&["profile", m, "--compare", "--torque", "100", "--speed", "3", "--samples", "180", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["inputs"]["speed"], 3.0);
    assert_eq!(v["inputs"]["samples"], 180);
    assert!(v["profiles"].as_array().unwrap().len() >= 3, "{v}");
    assert!(v["refused"].is_array());
    let (ok, _, err) = vrd(&["profile", m, "--compare", "--torque", "100"]);
    assert!(!ok && err.contains("--speed"), "{err}");
}

#[test]
fn map_heatmaps_have_units_and_a_colour_bar() {
    let svg = plotted(
        "map",
        &[
            "map",
            "crates/vr-rs1410/rs1410.ron",
            "--torque",
            "60:180:3",
            "--speed",
            "0:8:3",
            "--bus-voltage",
            "300",
            "--samples",
            "60",
            "--strategy",
            "min-voltage",
        ],
    );
    for text in ["speed (rad/s)", "torque (N·m)", "loss (W)"] {
        assert!(svg.contains(text), "{text} missing");
    }
    // The bar's 64 colour steps are drawn beside the 9 cells.
    assert!(svg.matches("<rect").count() >= 64 + 9);
}

#[test]
fn every_command_answers_in_json_and_echoes_its_inputs() {
    let dir = std::env::temp_dir().join(format!("vrd-every-json-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let d = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let m = "crates/vr-rs1410/rs1410.ron";
    let (svg, out_c, camp) = (d("motor.svg"), d("table.h"), d("campaign"));
    let (flux, torque) = (d("campaign/flux_experiment.csv"), d("campaign/torque_experiment.csv"));
    let runs: Vec<Vec<&str>> = vec![
        vec!["check", m, "--json"],
        vec!["info", m, "--json"],
        vec!["profile", m, "--torque", "100", "--speed", "1", "--samples", "60", "--json"],
        vec!["simulate", "examples/configs/rs1410-best.ron", "--duration", "0.002", "--json"],
        vec![
            "map",
            m,
            "--torque",
            "100:100:1",
            "--speed",
            "1:1:1",
            "--bus-voltage",
            "300",
            "--samples",
            "60",
            "--json",
        ],
        vec!["export", m, "--strategy", "min-copper", "--torque", "100", "--samples", "60", "--out", &out_c, "--json"],
        vec!["plot", m, "--out", &svg, "--json"],
        vec!["campaign", m, "--out", &camp, "--positions", "12", "--json"],
        vec![
            "identify",
            "--flux",
            &flux,
            "--torque",
            &torque,
            "--method",
            "b",
            "--teeth",
            "150",
            "--phases",
            "3",
            "--resistance",
            "1.5",
            "--json",
        ],
    ];
    for args in runs {
        let (ok, out, err) = vrd(&args);
        assert!(ok, "{args:?}: {err}");
        let v: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}"));
        // The campaign echoes its motor and options, check its file; the rest under `inputs`.
        let echoed = v.get("inputs").is_some() || v.get("file").is_some() || v.get("options").is_some();
        assert!(echoed, "{args:?}: no inputs in {v}");
    }
    assert!(std::fs::read_to_string(&out_c).unwrap().contains("flux"));
    assert!(std::fs::metadata(&svg).unwrap().len() > 1000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_profile_picture_names_its_phases_and_its_speed() {
    let m = "crates/vr-rs1410/rs1410.ron";
    let svg =
        plotted("profile-plot", &["profile", m, "--torque", "100", "--speed", "6.283185307179586", "--samples", "90"]);
    for text in ["phase A", "phase B", "phase C", "at 6.2832 rad/s"] {
        assert!(svg.contains(text), "{text} missing");
    }
    assert!(!svg.contains("phase 0") && !svg.contains("6.283185307179586"));
}

/// `vrd identify`'s errors, word for word (they are the Python package's too): an option names
/// itself, a measurement file its line and column.
#[test]
fn identify_errors_name_the_option_or_the_file_line_and_column() {
    let dir = std::env::temp_dir().join(format!("vrd-identify-errors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let flux = dir.join("flux.csv");
    std::fs::write(&flux, "position_rad,time_s,voltage_v,current_a\n0,0,1,0\n").expect("write");
    let torque = dir.join("torque.csv");
    std::fs::write(&torque, "position_rad,current_a,torque\n0,1,2\n").expect("write");
    let (f, t) = (flux.to_str().unwrap_or_default(), torque.to_str().unwrap_or_default());
    let cases: [(&[&str], String); 4] = [
        (&["--model", "fem"], "error: --model fem: expected separable or flux-map\n".into()),
        (&["--method", "b"], "error: --method b needs --torque FILE\n".into()),
        (&["--pitch", "0.01"], "error: give exactly one of --teeth (rotating) or --pitch (linear)\n".into()),
        (&["--torque", t], format!("error: {t}:1:3: expected column 'torque_nm', found 'torque'\n")),
    ];
    for (extra, want) in cases {
        let mut args = vec!["identify", "--flux", f, "--teeth", "150", "--resistance", "1.5"];
        args.extend_from_slice(extra);
        let (ok, out, err) = vrd(&args);
        assert!(!ok && out.is_empty(), "{extra:?}");
        assert_eq!(err, want, "{extra:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `vrd simulate --json` prints the facade's JSON (`vr_drive::commands::simulate`, what the Python
/// package returns): the same summary of the same run with the same `inputs`, the wall time aside.
#[test]
fn simulate_json_is_the_facades_summary_of_the_same_run() {
    use vr_drive::commands::simulate::{build, summary_json, Overrides};
    let file = "examples/configs/rs1410-best.ron";
    let (ok, out, err) = vrd(&["simulate", file, "--duration", "0.002", "--torque", "120", "--speed", "1.5", "--json"]);
    assert!(ok, "{err}");
    let mut got: serde_json::Value = serde_json::from_str(&out).expect("one JSON object on stdout");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let drive_file = vr_drive::tables::read_drive_file(&root.join(file)).expect("drive file");
    let o = Overrides { speed: Some(1.5), torque: Some(120.0), duration_s: Some(0.002), max_steps: None };
    let path = std::path::Path::new(file);
    let mut d = build(&root.join(file), drive_file, &o, None).expect("builds");
    let (s, _) = d.run(None).expect("runs");
    let mut want = summary_json(&s, path, &o, &d);
    for v in [&mut got, &mut want] {
        v["seconds"] = serde_json::Value::Null;
    }
    assert_eq!(got, want);
    assert_eq!(got["inputs"]["torque_override"], 120.0);
}

/// What loading a drive file's motor noticed (a flux map's repairs) is said by the drive commands
/// too, as by `vrd info` on the motor file: on stderr for `vrd simulate` and `vrd check`, and as
/// `motor_warnings` in `vrd check --json`.
#[test]
fn drive_commands_say_what_loading_their_motor_noticed() {
    let motor = "tests/data/quirks/srm-8-6-quirky.ron";
    let (ok, _, info_err) = vrd(&["info", motor]);
    assert!(ok, "{info_err}");
    let noticed: Vec<&str> = info_err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert!(!noticed.is_empty(), "the quirky table loads without a warning: {info_err}");
    let dir = std::env::temp_dir().join(format!("vrd-motor-warnings-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let drive = dir.join("drive.ron");
    let motor_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(motor);
    std::fs::write(
        &drive,
        format!(
            "Drive(motor: File({:?}), estimate: Exact, \
             feedforward: Profile(strategy: \"min-copper\", torque: 8.0, speed: 10.0, samples: 60, interpolation: Linear), \
             inner_loop: DeadbeatFlux(pwm_hz: 20000.0, observer: Model), \
             inverter: Inverter(bus_voltage_v: 300.0, bridge: AsymmetricHalfBridge), \
             load: ConstantSpeed(speed: 10.0), torque_command: Constant(4.0), step_s: 1e-6, duration_s: 0.002)",
            motor_path.display().to_string()
        ),
    )
    .unwrap();
    let d = drive.to_str().unwrap();
    for args in [vec!["simulate", d, "--json"], vec!["check", d]] {
        let (ok, _, err) = vrd(&args);
        assert!(ok, "{args:?}: {err}");
        // Each of the motor's warnings, after the drive file's name and the motor's.
        for w in &noticed {
            let text = w.splitn(3, ": ").nth(2).expect("warning: file: text");
            assert!(err.lines().any(|l| l.contains("motor \"") && l.ends_with(text)), "{args:?}: no '{text}' in {err}");
        }
    }
    let (ok, out, err) = vrd(&["check", d, "--json"]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["motor_warnings"].as_array().map(Vec::len), Some(noticed.len()), "{j}");
    std::fs::remove_dir_all(&dir).ok();
}
