//! `vrd demo`: the main job on built-in defaults: the RS-1410, both optimal profiles and the
//! speed-scheduled one, closed-loop runs of the paper's drive and of the best loop at three speeds.

use std::f64::consts::PI;
use std::path::Path;

use anyhow::{Context, Result};
use vr_drive::control::design::{DesignPoint, Strategy};
use vr_drive::control::drive::{parse_drive_file, Load, MotorSource};
use vr_drive::core::file::parse_motor;

use crate::profile::{design_timed, plot_profile, write_csv};

const SLIDING: &str = include_str!("../../../examples/configs/rs1410-sliding-mode.ron");
const BEST: &str = include_str!("../../../examples/configs/rs1410-best.ron");

pub fn run(out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let motor = parse_motor(vr_drive::rs1410::RS1410_RON)?;
    crate::info::print_info(&crate::info::motor_info(&motor));
    println!("  (reference parameters of MODEL.md, not manufacturer data)\n");

    println!("[1/2] torque-sharing profiles at 170 N·m, 360 samples per step");
    let w = 2.0 * PI;
    let mut rows = Vec::new();
    for (s, speed) in [(Strategy::MinCopper, w), (Strategy::MinVoltage, w), (Strategy::SpeedScheduled, PI)] {
        let point = DesignPoint { torque: 170.0, speed, samples: 360, bus_voltage_v: Some(300.0) };
        let (p, secs) = design_timed(&motor, s, &point)?;
        let m = p.metrics(&motor, speed);
        write_csv(&motor, &p, &out.join(format!("profile-{}.csv", s.cli_name())))?;
        plot_profile(&motor, &p, speed, &out.join(format!("profile-{}.svg", s.cli_name())))?;
        rows.push((s.cli_name(), speed, m, secs));
    }
    println!("{:16} {:>9} {:>10} {:>10} {:>10} {:>9}", "profile", "speed", "loss W", "peak V", "ripple %", "min Wb");
    for (name, speed, m, _) in &rows {
        println!(
            "{:16} {:9.4} {:10.2} {:10.1} {:10.1e} {:9.3}",
            name, speed, m.mean_copper_loss_w, m.peak_voltage_v, m.torque_ripple_pp_percent, m.min_flux_wb
        );
    }
    let ratio = rows[1].2.mean_copper_loss_w / rows[0].2.mean_copper_loss_w;
    println!("loss ratio voltage-optimal / copper-optimal: {ratio:.2} (paper: about 1.7; MODEL.md reference 1.81)\n");

    println!("[2/2] closed loop at 170 N·m, constant speed, 300 V bus");
    println!("{:28} {:>9} {:>10} {:>10} {:>11}", "drive", "speed", "T mean", "ripple %", "switch kHz");
    for (name, text) in [("paper: sliding-mode current", SLIDING), ("best: deadbeat flux, PWM", BEST)] {
        for speed in [0.2 * PI, PI, 2.0 * PI] {
            let mut f = parse_drive_file(text)?;
            f.motor = MotorSource::Builtin("rs1410".into());
            f.load = Load::ConstantSpeed { speed };
            f.duration_s = 0.04;
            let mut d = f.into_drive(crate::simulate::resolver(Path::new(".")))?;
            let trace_it = speed == PI;
            let (s, trace) = d.run(if trace_it { Some(1) } else { None })?;
            if let Some(tr) = trace {
                let tag = if text == SLIDING { "sliding-mode" } else { "best" };
                crate::simulate::write_trace(&tr, &out.join(format!("drive-{tag}.csv")))?;
                crate::simulate::plot_trace(&tr, &out.join(format!("drive-{tag}.svg")))?;
            }
            println!(
                "{:28} {:9.4} {:10.2} {:10.2} {:11.1}",
                name,
                speed,
                s.torque_mean,
                s.torque_ripple_pp_percent,
                s.max_switching_hz / 1e3
            );
        }
    }
    println!("paper: below 7 % p-p with the sliding-mode current loop, switching below 25 kHz");
    println!("\npictures and CSV in {}", out.display());
    Ok(())
}
