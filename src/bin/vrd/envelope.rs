//! `vrd envelope`: the torque-speed envelope of angle control beside the ripple-free torque of the
//! torque-sharing profiles under the same bus, the base speed, a table, CSV, JSON and an SVG.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use plotters::prelude::*;
use vr_drive::angles::{envelope, Envelope};
use vr_drive::core::{MotionKind, PhaseGeometry};
use vr_drive::map::parse_range;

/// Options of `vrd envelope`.
#[derive(clap::Args)]
pub struct EnvelopeArgs {
    /// The motor file (RON).
    pub motor: PathBuf,
    /// Inverter bus voltage (V).
    #[arg(long)]
    pub bus_voltage: f64,
    /// Speeds A:B:N (positive).
    #[arg(long)]
    pub speed: String,
    /// hard (default) or soft chopping for angle control.
    #[arg(long, default_value = "hard")]
    pub chopping: String,
    /// Samples per step of the ripple-free designs.
    #[arg(long, default_value_t = 120)]
    pub samples: usize,
    #[command(flatten)]
    pub sim: crate::angles::SimArgs,
    /// Write the points as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the picture (SVG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Most speeds of one envelope (each is an angle search and a bisection of designs).
const MAX_SPEEDS: usize = 50;

pub fn run(a: &EnvelopeArgs) -> Result<()> {
    let motor = crate::load_motor(&a.motor)?;
    let chopping = crate::angles::parse_chopping(&a.chopping)?;
    let o = a.sim.options(&motor, a.bus_voltage, chopping)?;
    let speeds = parse_range("speed", &a.speed).map_err(|e| anyhow!(e))?;
    if speeds.len() > MAX_SPEEDS {
        return Err(anyhow!("--speed {}: at most {MAX_SPEEDS} speeds", a.speed));
    }
    if speeds.iter().any(|w| *w <= 0.0) {
        return Err(anyhow!("--speed {}: speeds must be positive (angle control turns forward)", a.speed));
    }
    if !(3..=vr_drive::control::design::MAX_SAMPLES).contains(&a.samples) {
        return Err(anyhow!("--samples {}: expected 3 to {}", a.samples, vr_drive::control::design::MAX_SAMPLES));
    }
    let spin = crate::spinner("the envelope");
    let env = envelope(&motor, &speeds, &o, a.samples)?;
    if let Some(s) = spin {
        s.finish_and_clear();
    }
    let kind = motor.geometry().kind();
    if let Some(f) = &a.csv {
        let mut w = crate::output::csv_writer();
        for p in &env.points {
            w.serialize(p)?;
        }
        crate::output::finish_csv(w, f)?;
    }
    if let Some(f) = &a.plot {
        plot(&env, a.bus_voltage, kind, motor.name(), f)?;
    }
    if a.json {
        let inputs = serde_json::json!({
            "motor": a.motor.display().to_string(), "bus_voltage_v": a.bus_voltage, "speed": a.speed,
            "chopping": a.chopping, "samples": a.samples, "band_a": a.sim.band, "sample_rate_hz": a.sim.sample_rate,
        });
        println!("{}", serde_json::json!({"inputs": inputs, "base_speed": env.base_speed, "points": env.points}));
        return Ok(());
    }
    let (su, tu) = (kind.speed_unit(), kind.torque_unit());
    println!("{}: torque-speed envelope under {} V", motor.name(), a.bus_voltage);
    println!(
        "{:>12} {:>16} {:>9} {:>9} {:>10} {:>18}",
        format!("speed {su}"),
        format!("angle ctl {tu}"),
        "on °",
        "off °",
        "current A",
        format!("ripple-free {tu}")
    );
    for p in &env.points {
        println!(
            "{:>12.4} {:>16.4} {:>9.3} {:>9.3} {:>10} {:>18.4}",
            p.speed,
            p.angle_control_max_torque,
            p.turn_on_deg,
            p.turn_off_deg,
            p.current_a.map_or_else(|| "pulse".to_string(), |i| format!("{i:.3}")),
            p.ripple_free_max_torque
        );
    }
    match env.base_speed {
        Some(w) => println!("base speed {w:.4} {su}"),
        None => println!("base speed outside {}..{} {su}", speeds[0], speeds[speeds.len() - 1]),
    }
    Ok(())
}

/// Both curves against speed, the regions named, the base speed marked.
fn plot(env: &Envelope, bus: f64, kind: MotionKind, name: &str, path: &Path) -> Result<()> {
    let (su, tu) = (kind.speed_unit(), kind.torque_unit());
    let e = |e: &dyn std::fmt::Display| anyhow!("plot: {e}");
    let w0 = env.points.first().map_or(0.0, |p| p.speed);
    let w1 = env.points.last().map_or(1.0, |p| p.speed);
    let (w0, w1) = if w1 > w0 { (0.0f64.min(w0), w1) } else { (0.0, w0 + 1.0) };
    let tmax = env
        .points
        .iter()
        .map(|p| p.angle_control_max_torque.max(p.ripple_free_max_torque))
        .fold(0.0, f64::max)
        .max(1e-9);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{name}: torque-speed envelope under {bus} V"), ("sans-serif", 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(w0..w1, 0.0..1.08 * tmax)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(format!("speed ({su})"))
            .y_desc(format!("torque ({tu})"))
            .draw()
            .map_err(|x| e(&x))?;
        let ac: Vec<(f64, f64)> = env.points.iter().map(|p| (p.speed, p.angle_control_max_torque)).collect();
        let rf: Vec<(f64, f64)> = env.points.iter().map(|p| (p.speed, p.ripple_free_max_torque)).collect();
        // The regions: ripple-free torque sharing below its curve, angle control only between the two.
        let mut band: Vec<(f64, f64)> = ac.clone();
        band.extend(rf.iter().rev().copied());
        chart.draw_series(std::iter::once(Polygon::new(band, RGBAColor(230, 120, 40, 0.18)))).map_err(|x| e(&x))?;
        let mut under: Vec<(f64, f64)> = rf.clone();
        if let (Some(first), Some(last)) = (rf.first(), rf.last()) {
            under.push((last.0, 0.0));
            under.push((first.0, 0.0));
        }
        chart.draw_series(std::iter::once(Polygon::new(under, RGBAColor(40, 110, 220, 0.18)))).map_err(|x| e(&x))?;
        chart
            .draw_series(LineSeries::new(ac.clone(), RGBColor(200, 80, 20).stroke_width(3)))
            .map_err(|x| e(&x))?
            .label("angle control: largest mean torque")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(200, 80, 20).stroke_width(3)));
        chart
            .draw_series(LineSeries::new(rf.clone(), RGBColor(30, 90, 200).stroke_width(3)))
            .map_err(|x| e(&x))?
            .label("torque sharing: largest ripple-free torque (speed-scheduled, ohmic drop included)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(30, 90, 200).stroke_width(3)));
        chart.draw_series(ac.iter().map(|p| Circle::new(*p, 3, RGBColor(200, 80, 20).filled()))).map_err(|x| e(&x))?;
        chart.draw_series(rf.iter().map(|p| Circle::new(*p, 3, RGBColor(30, 90, 200).filled()))).map_err(|x| e(&x))?;
        // Region names: the ripple-free one where it is tallest, the other at the middle speed.
        let tallest = env.points.iter().max_by(|a, b| a.ripple_free_max_torque.total_cmp(&b.ripple_free_max_torque));
        let style = ("sans-serif", 14).into_font().color(&BLACK);
        if let Some(p) = tallest {
            chart
                .draw_series(std::iter::once(Text::new(
                    "ripple-free region (torque sharing)",
                    (p.speed + 0.02 * (w1 - w0), 0.45 * p.ripple_free_max_torque),
                    style.clone(),
                )))
                .map_err(|x| e(&x))?;
        }
        let mid = env.points.len() / 2;
        if let Some(p) = env.points.get(mid) {
            chart
                .draw_series(std::iter::once(Text::new(
                    "angle control only (torque ripple)",
                    (p.speed, 0.5 * (p.ripple_free_max_torque + p.angle_control_max_torque)),
                    style,
                )))
                .map_err(|x| e(&x))?;
        }
        if let Some(wb) = env.base_speed {
            chart
                .draw_series(LineSeries::new(vec![(wb, 0.0), (wb, 1.08 * tmax)], BLACK.stroke_width(1)))
                .map_err(|x| e(&x))?
                .label(format!("base speed {wb:.1} {su}: torque 2 % below its low-speed value"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    crate::output::write_atomic(path, &[], svg.as_bytes())
}
