//! `vrd demo`: the main job on built-in defaults. The RS-1410 reference motor; a locked-rotor campaign
//! from the virtual test bench; identification from it (method B); the three optimal profiles from the
//! identified model; closed-loop runs of the paper's sliding-mode drive and of the best loop at three
//! speeds, the identified model in the controller and the reference motor as the plant.

use std::f64::consts::PI;
use std::path::Path;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use vr_drive::control::design::{DesignPoint, Strategy};
use vr_drive::control::drive::{parse_drive_file, EstimateFile, Load, MotorSource};
use vr_drive::core::file::{parse_motor, MotorFile};
use vr_drive::core::identify::{identify, CampaignOptions, IdentifyOptions, Method};
use vr_drive::core::{Mechanics, Motor, MotorParams, PhaseGeometry};

use vr_drive::figures::design_with_figures;

use crate::profile::{peak_cells, peak_header, plot_profile, with_inputs, write_csv, PEAK_LEGEND};

const SLIDING: &str = include_str!("../../../examples/configs/rs1410-sliding-mode.ron");
const MISMATCH: &str = include_str!("../../../examples/configs/rs1410-best-mismatch.ron");
const SLIDING_PLAIN: &str = include_str!("../../../examples/configs/rs1410-sliding-mode-plain.ron");
const BEST: &str = include_str!("../../../examples/configs/rs1410-best.ron");

/// The bus of the profiles and the closed-loop runs (V).
const BUS_V: f64 = 300.0;

pub fn run(out: &Path, json: bool) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let motor = parse_motor(vr_drive::rs1410::RS1410_RON)?;
    if !json {
        crate::info::print_info(&crate::info::motor_info(&motor));
        println!("  (reference parameters of docs/MODEL.md, not manufacturer data)\n");
    }
    let bar = if json { ProgressBar::hidden() } else { ProgressBar::new(12) };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()),
    );

    // 1. The virtual test bench and identification.
    bar.set_message("locked-rotor campaign");
    let camp_dir = out.join("campaign");
    let (flux, torque) = crate::campaign::run(&motor, &camp_dir, &CampaignOptions::default())?;
    bar.inc(1);
    bar.set_message("identification");
    let t0 = std::time::Instant::now();
    let opts = IdentifyOptions {
        method: Method::B,
        k: motor.geometry().spatial_frequency(),
        resistance_ohm: 1.5,
        harmonics: None,
        poly: None,
    };
    let id = identify(&flux, &torque, &opts)?;
    let id_secs = t0.elapsed().as_secs_f64();
    let file = MotorFile::from_separable(&Motor::new(MotorParams {
        name: "RS-1410 identified by the demo".into(),
        geometry: *motor.geometry(),
        magnetics: id.model.clone(),
        resistance_ohm: 1.5,
        flux_limit_wb: motor.flux_limit_wb(),
        mechanics: Mechanics { inertia: 0.05, damping: 0.02 },
    })?);
    let identified_ron = out.join("identified.ron");
    std::fs::write(&identified_ron, file.to_ron())?;
    // The profiles are designed on the motor read back from that file, as `vrd profile` reads it:
    // the table's figures are the ones `vrd profile DIR/identified.ron --json` gives.
    let identified = parse_motor(&file.to_ron())?;
    crate::identify::plot_all(
        &id,
        &torque,
        1.5,
        motor.period(),
        vr_drive::core::PhaseGeometry::kind(motor.geometry()),
        &out.join("identification"),
    )?;
    bar.inc(1);

    // 2. Profiles from the identified model, reported as `vrd profile` reports them.
    let w = 2.0 * PI;
    let mut rows = Vec::new();
    for (s, speed) in [(Strategy::MinCopper, w), (Strategy::MinVoltage, w), (Strategy::SpeedScheduled, PI)] {
        bar.set_message(format!("profile {}", s.cli_name()));
        let point = DesignPoint { torque: 170.0, speed, samples: 360, bus_voltage_v: Some(BUS_V) };
        let (p, f) = design_with_figures(&identified, s, &point, Some(speed))?;
        // The ripple the reference motor (the plant) gives with that profile: what the identification
        // error costs.
        let on_reference = p.metrics(&motor, speed).torque_ripple_pp_percent;
        write_csv(&motor, &p, &out.join(format!("profile-{}.csv", s.cli_name())))?;
        plot_profile(&motor, &p, speed, &out.join(format!("profile-{}.svg", s.cli_name())))?;
        rows.push((point, f, on_reference));
        bar.inc(1);
    }

    // 3. Closed loop: the identified model in the controller, the reference motor as the plant.
    let mut runs = Vec::new();
    for (name, text) in [
        ("paper: sliding mode, sign rule", SLIDING_PLAIN),
        ("sliding mode, predictive level", SLIDING),
        ("best: deadbeat flux, PWM", BEST),
        ("best, r and R_1 10 % off, adaptive", MISMATCH),
    ] {
        for speed in [0.2 * PI, PI, 2.0 * PI] {
            bar.set_message(format!("{name} at {speed:.3} rad/s"));
            let mut f = parse_drive_file(text)?;
            f.motor = MotorSource::Builtin("rs1410".into());
            if text != MISMATCH {
                f.estimate = EstimateFile::Motor(file.clone());
            }
            f.load = Load::ConstantSpeed { speed };
            // The adaptive drive fits its model every 10 ms: let it settle within the first quarter.
            f.duration_s = if text == MISMATCH { 0.08 } else { 0.04 };
            let mut d = f.into_drive(vr_drive::tables::motor_resolver(Path::new(".")))?;
            let trace_it = speed == PI && (text == SLIDING || text == BEST);
            let (s, trace) = d.run(if trace_it { Some(1) } else { None })?;
            if let Some(tr) = trace {
                let tag = if text == SLIDING { "sliding-mode" } else { "best" };
                crate::simulate::write_trace(&tr, &out.join(format!("drive-{tag}.csv")))?;
                let kind = vr_drive::core::PhaseGeometry::kind(d.plant.geometry());
                crate::simulate::plot_trace(&tr, kind, &out.join(format!("drive-{tag}.svg")))?;
            }
            runs.push((name, speed, s));
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    if json {
        let j = serde_json::json!({
            "motor": motor.name(),
            "out": out.display().to_string(),
            "identification": {
                "method": "b",
                "reluctance_cos": id.model.airgap().cos(),
                "iron_poly": id.model.iron().coeffs(),
                "torque_error_percent": id.torque_error_percent,
                "current_error_percent": id.current_error_percent,
                "seconds": id_secs,
            },
            "profiles": rows.iter().map(|(point, f, on_reference)| {
                let inputs = serde_json::json!({
                    "motor": identified_ron.display().to_string(), "strategy": f.strategy, "torque": point.torque,
                    "speed": point.speed, "samples": point.samples, "bus_voltage_v": point.bus_voltage_v,
                });
                let mut v = with_inputs(f, inputs)?;
                if let Some(o) = v.as_object_mut() {
                    let keys = [
                        ("speed", point.speed.into()),
                        ("torque", point.torque.into()),
                        ("samples", point.samples.into()),
                        ("reference_motor_torque_ripple_pp_percent", (*on_reference).into()),
                    ];
                    o.extend(keys.into_iter().map(|(k, x): (&str, serde_json::Value)| (k.to_string(), x)));
                }
                Ok(v)
            }).collect::<Result<Vec<_>>>()?,
            "runs": runs.iter().map(|(name, speed, s)| serde_json::json!({
                "drive": name, "speed": speed, "torque_command": 170.0, "bus_voltage_v": 300.0, "summary": s,
            })).collect::<Vec<_>>(),
        });
        println!("{j}");
        return Ok(());
    }

    println!("identification (virtual test bench, method B, {id_secs:.3} s)");
    println!(
        "  R_1..R_L   {:?}  (reference -6.0, 0.9, -0.2)",
        id.model.airgap().cos().iter().map(|v| (v * 1e4).round() / 1e4).collect::<Vec<_>>()
    );
    println!(
        "  torque error {:.2} %   current error {:.2} %   (paper: 6.1 % torque, 4.2 % current, on the real motor)\n",
        id.torque_error_percent, id.current_error_percent
    );
    println!(
        "profiles at 170 N·m, {BUS_V} V bus, 360 samples, designed on the identified model: the figures of `vrd \
         profile {} --json`",
        identified_ron.display()
    );
    println!(
        "{:16} {:>9} {:>10} {} {:>10} {:>9} {:>12}",
        "profile",
        "speed",
        "loss W",
        peak_header(),
        "ripple %",
        "min Wb",
        "ref ripple %"
    );
    for (point, f, on_reference) in &rows {
        println!(
            "{:16} {:9.4} {:10.2} {} {:10.2e} {:9.3} {:12.2e}",
            f.strategy,
            point.speed,
            f.mean_copper_loss_w,
            peak_cells(f),
            f.torque_ripple_pp_percent,
            f.min_flux_wb,
            on_reference
        );
    }
    println!("{PEAK_LEGEND}\nref ripple %: the same profile's torque ripple on the reference motor (the plant)");
    let ratio = rows[1].1.mean_copper_loss_w / rows[0].1.mean_copper_loss_w;
    println!(
        "loss ratio voltage-optimal / copper-optimal: {ratio:.2} (paper: about 1.7; docs/MODEL.md reference 1.81)\n"
    );
    println!("closed loop at 170 N·m, constant speed, 300 V bus");
    println!("{:36} {:>9} {:>10} {:>10} {:>11}", "drive", "speed", "T mean", "ripple %", "switch kHz");
    for (name, speed, s) in &runs {
        println!(
            "{:36} {:9.4} {:10.2} {:10.2} {:11.1}",
            name,
            speed,
            s.torque_mean,
            s.torque_ripple_pp_percent,
            s.max_switching_hz / 1e3
        );
    }
    println!("paper: below 7 % p-p with the sliding-mode current loop, switching below 25 kHz");
    println!("\npictures and CSV in {}", out.display());
    Ok(())
}
