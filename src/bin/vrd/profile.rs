//! `vrd profile`: a torque-sharing flux profile, its figures, CSV and plot.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Result};
use serde::Serialize;
use vr_drive::control::design::{DesignPoint, ScheduledFamily, SlpOptions, Strategy};
use vr_drive::control::SampledProfile;
use vr_drive::core::{MagneticModel, Magnetics, Motor, PhaseGeometry};
use vr_drive::figures::{
    design_signed_with_figures, design_with_figures, ProfileFigures, JUMP_REASON, NO_SPEED_REASON,
};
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
    pub certify: bool,
}

/// A peak voltage for a table: one decimal, or "unbounded".
fn shown_v(v: Option<f64>) -> String {
    v.map_or_else(|| "unbounded".to_string(), |v| format!("{v:.1}"))
}

/// The two peak columns of a table's header, each named for what it is (see [`PEAK_LEGEND`]).
pub fn peak_header() -> String {
    format!("{:>11} {:>9}", "back-EMF V", "bus V")
}

/// A profile's two peaks as table cells under [`peak_header`]: the back-EMF peak and the bus peak.
pub fn peak_cells(f: &ProfileFigures) -> String {
    format!("{:>11} {:>9}", shown_v(f.peak_voltage_v), shown_v(f.peak_bus_voltage_v))
}

/// What the two peak columns of a table are.
pub const PEAK_LEGEND: &str = "back-EMF V = w max|dPhi/dx|, the paper's peak (ohmic drop left out); bus V = max|w \
                               dPhi/dx + r i|, what the inverter supplies\nunbounded: the profile jumps, its peak \
                               voltage is a grid artifact";

/// `figures` as a JSON object with what it was designed from under `inputs` (`vrd profile --json`).
pub fn with_inputs(figures: &ProfileFigures, inputs: serde_json::Value) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(figures)?;
    if let Some(o) = v.as_object_mut() {
        o.insert("inputs".into(), inputs);
    }
    Ok(v)
}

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
            match design_with_figures(&motor, s, &point, Some(speed)) {
                Ok((_, f)) => rows.push(f),
                Err(e) => {
                    eprintln!("{}: {e}", s.cli_name());
                    refused.push(serde_json::json!({"strategy": s.cli_name(), "error": e.to_string()}));
                }
            }
        }
        // The best classic shapes of the scan the voltage-limited designs are checked against, by
        // each of their objectives.
        use vr_control::design::ClassicObjective;
        for (objective, label) in [
            (ClassicObjective::BackEmf, "best back-EMF"),
            (ClassicObjective::BusPeak, "best bus"),
            (ClassicObjective::LossUnderBus(bus), "best fitting"),
        ] {
            match vr_drive::figures::best_classic_with_figures(&motor, &point, objective, Some(speed)) {
                Ok(Some((_, mut f))) => {
                    f.strategy = format!("{label} {}", f.strategy);
                    rows.push(f);
                }
                Ok(None) => {
                    refused.push(serde_json::json!({"strategy": label, "error": "no classic shape of the scan fits"}))
                }
                Err(e) => refused.push(serde_json::json!({"strategy": label, "error": e.to_string()})),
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
                "{:26} {:>12} {} {:>10} {:>12} {:>10} {:>9}",
                "strategy",
                "loss (W)",
                peak_header(),
                "peak A",
                "ripple %",
                "min Wb",
                "time s"
            );
            for r in &rows {
                println!(
                    "{:26} {:12.2} {} {:10.2} {:12.2e} {:10.4} {:9.4}",
                    r.strategy,
                    r.mean_copper_loss_w,
                    peak_cells(r),
                    r.peak_current_a,
                    r.torque_ripple_pp_percent,
                    r.min_flux_wb,
                    r.seconds
                );
            }
            println!("{PEAK_LEGEND}");
        }
        return Ok(());
    }
    let s = Strategy::from_cli_name(&a.strategy)?;
    let speed = a.design_speed(&a.strategy, "profile")?;
    let point = DesignPoint { torque: a.torque, speed, samples: a.samples, bus_voltage_v: a.bus_voltage };
    // Checked before the design: a refused --certify costs no design.
    let certify_speed = if args.certify {
        if s != Strategy::MinVoltage {
            bail!("--certify is for --strategy min-voltage (got {}): it bounds the peak back-EMF", a.strategy);
        }
        if !(a.torque > 0.0) {
            bail!("--certify takes a positive (motoring) --torque, got {}", a.torque);
        }
        Some(a.speed.ok_or_else(|| anyhow!("--certify needs --speed W: the bound is a peak voltage at that speed"))?)
    } else {
        None
    };
    let (p, j) = design_signed_with_figures(&motor, s, &point, a.speed)?;
    let certificate = match certify_speed {
        Some(w) => {
            let bound = vr_drive::control::design::min_voltage_lower_bound(&motor, a.torque, w, a.samples)?;
            let peak = j.peak_voltage_v;
            let gap = peak.filter(|_| bound > 0.0).map(|v| 100.0 * (v - bound) / bound);
            Some((bound, gap))
        }
        None => None,
    };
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
        let inputs = serde_json::json!({
            "motor": a.motor.display().to_string(), "strategy": a.strategy, "torque": a.torque,
            "speed": a.speed, "samples": a.samples, "bus_voltage_v": a.bus_voltage,
        });
        let mut v = with_inputs(&j, inputs)?;
        if let (Some((bound, gap)), Some(o)) = (certificate, v.as_object_mut()) {
            o.insert("certified_lower_bound_v".into(), serde_json::json!(bound));
            o.insert("certified_gap_percent".into(), serde_json::json!(gap));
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
                println!("  back-EMF peak      {v:.2} V at {w:.4} {su} (w max|dPhi/dx|, the paper's peak voltage)");
                println!("  bus peak           {b:.2} V (max|w dPhi/dx + r i|, the ohmic drop included)");
            }
            (_, _, None) => println!("  peak voltage       not computed: {NO_SPEED_REASON}"),
            _ => println!("  peak voltage       unbounded (back-EMF and bus): {JUMP_REASON}"),
        }
        println!("  flux               {:.4} .. {:.4} Wb", j.min_flux_wb, j.max_flux_wb);
        println!("  peak current       {:.3} A", j.peak_current_a);
        println!("  designed in        {:.4} s", j.seconds);
        if let Some((bound, gap)) = certificate {
            let above = gap.map_or_else(|| "unbounded".to_string(), |g| format!("{g:.2} %"));
            println!(
                "  certified bound    {bound:.3} V: no ripple-free profile has a lower back-EMF peak; this one is {above} above it"
            );
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct FamilyJson {
    strategy: &'static str,
    bus_voltage_v: f64,
    top_speed: f64,
    speeds: Vec<f64>,
    profiles: Vec<ProfileFigures>,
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
    // A speed-scheduled profile bounds its slope: it never jumps.
    let profiles: Vec<ProfileFigures> = family
        .profiles
        .iter()
        .zip(&family.speeds)
        .map(|(p, w)| ProfileFigures::of(motor, p, Some(*w), false, 0.0))
        .collect();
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
    println!("{:>10} {:>12} {} {:>10} {:>10}", "speed", "loss (W)", peak_header(), "peak A", "min Wb");
    for (w, r) in family.speeds.iter().zip(&profiles) {
        println!(
            "{w:10.4} {:12.2} {} {:10.2} {:10.4}",
            r.mean_copper_loss_w,
            peak_cells(r),
            r.peak_current_a,
            r.min_flux_wb
        );
    }
    println!("{PEAK_LEGEND}");
    if family.speeds.len() < speeds.len() {
        println!("above {:.4} even the minimum-peak-voltage profile needs more than {bus} V", family.top_speed);
    }
    println!("designed in {seconds:.3} s");
    Ok(())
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
