//! `vrd profile`: a torque-sharing flux profile, its figures, CSV and plot.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, Result};
use serde::Serialize;
use vr_drive::control::design::{design, DesignPoint, ScheduledFamily, SlpOptions, Strategy};
use vr_drive::control::SampledProfile;
use vr_drive::core::{MagneticModel, Magnetics, Motor, PhaseGeometry};
use vr_drive::map::parse_range;

use crate::plot::{draw, Panel, Series};

/// Options of `vrd profile`.
pub struct ProfileArgs {
    pub design: crate::DesignArgs,
    pub csv: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub json: bool,
    pub compare: bool,
    pub family: Option<String>,
}

#[derive(Serialize)]
struct ProfileJson {
    strategy: String,
    torque_mean: f64,
    torque_ripple_pp_percent: f64,
    mean_copper_loss_w: f64,
    /// `null` when the profile jumps (see `peak_voltage_reason`).
    peak_voltage_v: Option<f64>,
    peak_bus_voltage_v: Option<f64>,
    /// Why the peak voltages are `null`.
    #[serde(skip_serializing_if = "Option::is_none")]
    peak_voltage_reason: Option<String>,
    max_flux_wb: f64,
    min_flux_wb: f64,
    peak_current_a: f64,
    seconds: f64,
    /// What the design could not do as asked (a fallback, say); empty when it did.
    warnings: Vec<String>,
}

/// Design and time one profile; the flag tells whether it jumps (twice the samples double its peak
/// slope), so that its peak voltage is unbounded.
pub fn design_timed(motor: &Motor<Magnetics>, s: Strategy, point: &DesignPoint) -> Result<(SampledProfile, f64, bool)> {
    let t0 = Instant::now();
    let p = design(motor, s, point)?;
    let seconds = t0.elapsed().as_secs_f64();
    let jump = vr_drive::control::design::has_jump(motor, s, point, &p)?;
    Ok((p, seconds, jump))
}

/// A peak voltage for a table: one decimal, or "unbounded".
fn shown_v(v: Option<f64>) -> String {
    v.map_or_else(|| "unbounded".to_string(), |v| format!("{v:.1}"))
}

/// Why a jumping profile has no peak voltage.
const JUMP_REASON: &str = "the profile has a jump or an infinite slope: its peak voltage grows without bound as the \
                           samples are refined (a grid artifact), so no bus carries it at any speed above zero";

/// Why a profile designed without `--speed` has no peak voltage.
const NO_SPEED_REASON: &str =
    "no --speed given: the peak voltage is w max |dPhi/dx| (plus the ohmic drop), so it needs a speed";

pub fn run(args: &ProfileArgs) -> Result<()> {
    let a = &args.design;
    let motor = crate::load_motor(&a.motor)?;
    let bus = a.bus_voltage.unwrap_or(300.0);
    if let Some(range) = &args.family {
        return run_family(args, &motor, range);
    }
    if args.compare {
        let speed = a.speed.ok_or_else(|| {
            anyhow!("profile --compare needs --speed W: speed-scheduled's design and every peak voltage depend on it")
        })?;
        let point = DesignPoint { torque: a.torque, speed, samples: a.samples, bus_voltage_v: Some(bus) };
        let mut rows = Vec::new();
        let mut refused = Vec::new();
        for s in Strategy::ALL {
            match design_timed(&motor, s, &point) {
                Ok((p, secs, jump)) => rows.push(json_of(&motor, &p, Some(speed), secs, jump)),
                Err(e) => {
                    eprintln!("{}: {e}", s.cli_name());
                    refused.push(serde_json::json!({"strategy": s.cli_name(), "error": e.to_string()}));
                }
            }
        }
        if args.json {
            let inputs = serde_json::json!({
                "motor": a.motor.display().to_string(), "torque": a.torque, "speed": speed,
                "samples": a.samples, "bus_voltage_v": bus,
            });
            println!("{}", serde_json::json!({"inputs": inputs, "profiles": rows, "refused": refused}));
        } else {
            let tu = motor.geometry().kind().torque_unit();
            println!("{} at {} {tu}, speed {speed}, bus {bus} V, {} samples", motor.name(), a.torque, a.samples);
            println!(
                "{:16} {:>12} {:>12} {:>10} {:>12} {:>10} {:>9}",
                "strategy", "loss (W)", "peak bus V", "peak A", "ripple %", "min Wb", "time s"
            );
            for r in &rows {
                println!(
                    "{:16} {:12.2} {:>12} {:10.2} {:12.2e} {:10.4} {:9.4}",
                    r.strategy,
                    r.mean_copper_loss_w,
                    shown_v(r.peak_bus_voltage_v),
                    r.peak_current_a,
                    r.torque_ripple_pp_percent,
                    r.min_flux_wb,
                    r.seconds
                );
            }
        }
        return Ok(());
    }
    let s = Strategy::from_cli_name(&a.strategy)?;
    let speed = a.design_speed(&a.strategy, "profile")?;
    let point = DesignPoint { torque: a.torque, speed, samples: a.samples, bus_voltage_v: a.bus_voltage };
    let (p, secs, jump) = design_timed(&motor, s, &point)?;
    let j = json_of(&motor, &p, a.speed, secs, jump);
    for w in &j.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(f) = &args.csv {
        write_csv(&motor, &p, f)?;
    }
    if let Some(f) = &args.plot {
        plot_profile(&motor, &p, speed, f)?;
    }
    if args.json {
        let mut v = serde_json::to_value(&j)?;
        if let Some(o) = v.as_object_mut() {
            o.insert(
                "inputs".into(),
                serde_json::json!({
                    "motor": a.motor.display().to_string(), "strategy": a.strategy, "torque": a.torque,
                    "speed": a.speed, "samples": a.samples, "bus_voltage_v": a.bus_voltage,
                }),
            );
        }
        println!("{v}");
    } else {
        let tu = motor.geometry().kind().torque_unit();
        println!("{} profile of {} at {} {tu}, {} samples", p.strategy, motor.name(), a.torque, a.samples);
        println!("  torque ripple      {:.3e} % p-p", j.torque_ripple_pp_percent);
        println!("  mean copper loss   {:.3} W", j.mean_copper_loss_w);
        match (j.peak_voltage_v, j.peak_bus_voltage_v, a.speed) {
            (Some(v), Some(b), Some(w)) => {
                let su = motor.geometry().kind().speed_unit();
                println!("  peak voltage       {v:.2} V at {w:.4} {su} (the bus, ohmic drop included: {b:.2} V)")
            }
            (_, _, None) => println!("  peak voltage       not computed: {NO_SPEED_REASON}"),
            _ => println!("  peak voltage       unbounded: {JUMP_REASON}"),
        }
        println!("  flux               {:.4} .. {:.4} Wb", j.min_flux_wb, j.max_flux_wb);
        println!("  peak current       {:.3} A", j.peak_current_a);
        println!("  designed in        {:.4} s", j.seconds);
    }
    Ok(())
}

#[derive(Serialize)]
struct FamilyJson {
    strategy: &'static str,
    bus_voltage_v: f64,
    top_speed: f64,
    speeds: Vec<f64>,
    profiles: Vec<ProfileJson>,
    seconds: f64,
}

/// `vrd profile --family A:B:N`: the speed-scheduled family, one profile per speed.
fn run_family(args: &ProfileArgs, motor: &Motor<Magnetics>, range: &str) -> Result<()> {
    let a = &args.design;
    let bus = a.bus_voltage.ok_or_else(|| anyhow!("--family needs --bus-voltage (the family is designed under it)"))?;
    if a.strategy != "speed-scheduled" && a.strategy != "min-voltage" {
        return Err(anyhow!("--family is the speed-scheduled strategy; --strategy {} does not apply", a.strategy));
    }
    let speeds = parse_range("family", range).map_err(|e| anyhow!(e))?;
    let t0 = Instant::now();
    let family = ScheduledFamily::design(motor, a.torque, &speeds, bus, a.samples, &SlpOptions::default())?;
    let seconds = t0.elapsed().as_secs_f64();
    let profiles: Vec<ProfileJson> =
        family.profiles.iter().zip(&family.speeds).map(|(p, w)| json_of(motor, p, Some(*w), 0.0, false)).collect();
    if let Some(path) = &args.csv {
        let mut w = crate::output::csv_writer();
        let out_path = path;
        let mut header = vec!["position".to_string()];
        header.extend(family.speeds.iter().map(|s| format!("flux_wb_at_{s}")));
        w.write_record(&header)?;
        let first = &family.profiles[0];
        for n in 0..first.samples() {
            let mut row = vec![first.position(n).to_string()];
            row.extend(family.profiles.iter().map(|p| p.flux_wb[n].to_string()));
            w.write_record(&row)?;
        }
        crate::output::finish_csv(w, out_path)?;
    }
    if args.json {
        let j = FamilyJson {
            strategy: "speed-scheduled",
            bus_voltage_v: bus,
            top_speed: family.top_speed,
            speeds: family.speeds.clone(),
            profiles,
            seconds,
        };
        println!("{}", serde_json::to_string(&j)?);
        return Ok(());
    }
    println!("speed-scheduled family of {} at {} under {bus} V, {} samples", motor.name(), a.torque, a.samples);
    println!("{:>10} {:>12} {:>12} {:>10} {:>10}", "speed", "loss (W)", "peak bus V", "peak A", "min Wb");
    for (w, r) in family.speeds.iter().zip(&profiles) {
        println!(
            "{w:10.4} {:12.2} {:>12} {:10.2} {:10.4}",
            r.mean_copper_loss_w,
            shown_v(r.peak_bus_voltage_v),
            r.peak_current_a,
            r.min_flux_wb
        );
    }
    if family.speeds.len() < speeds.len() {
        println!("above {:.4} even the minimum-peak-voltage profile needs more than {bus} V", family.top_speed);
    }
    println!("designed in {seconds:.3} s");
    Ok(())
}

fn json_of(motor: &Motor<Magnetics>, p: &SampledProfile, speed: Option<f64>, seconds: f64, jump: bool) -> ProfileJson {
    let m = p.metrics(motor, speed.unwrap_or(0.0));
    // At speed zero there is no back-EMF: the figure is the ohmic drop, jump or not.
    let unbounded = jump && speed != Some(0.0);
    let reason = match speed {
        None => Some(NO_SPEED_REASON.to_string()),
        Some(_) if unbounded => Some(JUMP_REASON.to_string()),
        Some(_) => None,
    };
    let shown = reason.is_none();
    ProfileJson {
        strategy: p.strategy.clone(),
        torque_mean: m.mean_torque,
        torque_ripple_pp_percent: m.torque_ripple_pp_percent,
        mean_copper_loss_w: m.mean_copper_loss_w,
        peak_voltage_v: shown.then_some(m.peak_voltage_v),
        peak_bus_voltage_v: shown.then_some(m.peak_bus_voltage_v),
        peak_voltage_reason: reason,
        max_flux_wb: m.max_flux_wb,
        min_flux_wb: m.min_flux_wb,
        peak_current_a: m.peak_current_a,
        seconds,
        warnings: p.notes.clone(),
    }
}

/// The contract's profile CSV: `position,flux_wb,current_a` for phase 0.
pub fn write_csv(motor: &Motor<Magnetics>, p: &SampledProfile, path: &Path) -> Result<()> {
    let mut w = crate::output::csv_writer();
    let out_path = path;
    w.write_record(["position", "flux_wb", "current_a"])?;
    let i = p.current_a(motor);
    for (n, (f, c)) in p.flux_wb.iter().zip(&i).enumerate() {
        w.write_record([format!("{}", p.position(n)), format!("{f}"), format!("{c}")])?;
    }
    crate::output::finish_csv(w, out_path)?;
    Ok(())
}

/// Flux and current of each phase, each phase's torque and their sum, and the voltage w dPhi/dx.
pub fn plot_profile(motor: &Motor<Magnetics>, p: &SampledProfile, speed: f64, path: &Path) -> Result<()> {
    let n = p.samples();
    let kind = motor.geometry().kind();
    let deg = kind == vr_drive::core::MotionKind::Rotating;
    let xs = |k: usize| if deg { p.position(k).to_degrees() } else { p.position(k) * 1e3 };
    let x_label = if deg { "position (°)" } else { "position (mm)" };
    let phases = p.n_phases;
    let per_phase = |f: &dyn Fn(usize, usize) -> f64, name: &str| -> Vec<Series> {
        (0..phases)
            .map(|j| Series {
                label: format!("{name} {}", crate::plot::phase_label(j)),
                points: (0..n).map(|k| (xs(k), f(k, j))).collect(),
            })
            .collect()
    };
    let flux = per_phase(&|k, j| p.phase_flux(k, j), "phase");
    let current = per_phase(
        &|k, j| motor.magnetics().current(motor.phase_position(p.position(k), j), p.phase_flux(k, j)),
        "phase",
    );
    let mut torque = per_phase(
        &|k, j| motor.magnetics().torque(motor.phase_position(p.position(k), j), p.phase_flux(k, j)),
        "phase",
    );
    let total = p.torque_at_samples(motor);
    torque.push(Series { label: "sum".into(), points: (0..n).map(|k| (xs(k), total[k])).collect() });
    let d = 2.0 * p.spacing();
    let voltage = per_phase(&|k, j| speed * (p.phase_flux(k + 1, j) - p.phase_flux(k + n - 1, j)) / d, "phase");
    let tu = kind.torque_unit();
    draw(
        path,
        &[
            Panel {
                title: format!("{}: flux per phase", p.strategy),
                x_label: x_label.into(),
                y_label: "Wb".into(),
                series: flux,
            },
            Panel {
                title: "current per phase (11a)".into(),
                x_label: x_label.into(),
                y_label: "A".into(),
                series: current,
            },
            Panel {
                title: "torque per phase and sum".into(),
                x_label: x_label.into(),
                y_label: tu.into(),
                series: torque,
            },
            Panel {
                title: format!("voltage w dPhi/dx at {speed:.4} {}", kind.speed_unit()),
                x_label: x_label.into(),
                y_label: "V".into(),
                series: voltage,
            },
        ],
    )
}
