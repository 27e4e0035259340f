//! `vrd map`: operating maps over torque and speed, in parallel on all cores.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;
use vr_drive::control::design::{design, DesignPoint, Strategy};
use vr_drive::core::{Magnetics, Motor, PhaseGeometry};

/// Options of `vrd map`.
pub struct MapArgs {
    pub motor: PathBuf,
    pub torque: String,
    pub speed: String,
    pub bus_voltage: f64,
    pub strategy: Option<String>,
    pub samples: usize,
    pub closed_loop: Option<PathBuf>,
    pub csv: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub json: bool,
}

/// One point of a map.
#[derive(Debug, Clone, Serialize)]
pub struct MapPoint {
    pub strategy: String,
    pub torque: f64,
    pub speed: f64,
    pub feasible: bool,
    pub reason: String,
    pub mean_copper_loss_w: f64,
    pub peak_voltage_v: f64,
    pub peak_current_a: f64,
    pub closed_loop_ripple_pp_percent: Option<f64>,
    pub closed_loop_switching_hz: Option<f64>,
}

/// `A:B:N`: N values from A to B (N >= 1, A <= B).
pub fn parse_range(name: &str, s: &str) -> Result<Vec<f64>> {
    let parts: Vec<&str> = s.split(':').collect();
    if parts.len() != 3 {
        return Err(anyhow!("--{name} {s}: expected A:B:N"));
    }
    let a: f64 = parts[0].trim().parse().map_err(|_| anyhow!("--{name} {s}: '{}' is not a number", parts[0]))?;
    let b: f64 = parts[1].trim().parse().map_err(|_| anyhow!("--{name} {s}: '{}' is not a number", parts[1]))?;
    let n: usize =
        parts[2].trim().parse().map_err(|_| anyhow!("--{name} {s}: N = '{}' is not a whole number", parts[2]))?;
    if n < 1 {
        return Err(anyhow!("--{name} {s}: N must be at least 1"));
    }
    if !(a.is_finite() && b.is_finite()) || a > b {
        return Err(anyhow!("--{name} {s}: A must be at most B"));
    }
    if n == 1 && a != b {
        return Err(anyhow!("--{name} {s}: one point needs A = B"));
    }
    Ok((0..n).map(|k| if n == 1 { a } else { a + (b - a) * k as f64 / (n - 1) as f64 }).collect())
}

fn point_of(motor: &Motor<Magnetics>, s: Strategy, torque: f64, speed: f64, bus: f64, samples: usize) -> MapPoint {
    let mut p = MapPoint {
        strategy: s.cli_name().into(),
        torque,
        speed,
        feasible: false,
        reason: String::new(),
        mean_copper_loss_w: f64::NAN,
        peak_voltage_v: f64::NAN,
        peak_current_a: f64::NAN,
        closed_loop_ripple_pp_percent: None,
        closed_loop_switching_hz: None,
    };
    if torque <= 0.0 {
        p.reason = "torque must be positive".into();
        return p;
    }
    match design(motor, s, &DesignPoint { torque, speed, samples, bus_voltage_v: Some(bus) }) {
        Ok(prof) => {
            let m = prof.metrics(motor, speed);
            p.mean_copper_loss_w = m.mean_copper_loss_w;
            p.peak_voltage_v = m.peak_voltage_v;
            p.peak_current_a = m.peak_current_a;
            p.feasible = m.peak_voltage_v <= bus * (1.0 + 1e-9);
            if !p.feasible {
                p.reason = format!("needs {:.1} V", m.peak_voltage_v);
            }
        }
        Err(e) => p.reason = e.to_string(),
    }
    p
}

pub fn run(a: &MapArgs) -> Result<()> {
    if !(a.bus_voltage.is_finite() && a.bus_voltage > 0.0) {
        return Err(anyhow!("--bus-voltage {}: must be above zero", a.bus_voltage));
    }
    let motor = crate::load_motor(&a.motor)?;
    let torques = parse_range("torque", &a.torque)?;
    let speeds = parse_range("speed", &a.speed)?;
    if speeds.iter().any(|w| *w < 0.0) {
        return Err(anyhow!("--speed {}: speeds must not be negative", a.speed));
    }
    let strategies: Vec<Strategy> = match &a.strategy {
        Some(s) => vec![Strategy::from_cli_name(s)?],
        None => Strategy::ALL.to_vec(),
    };
    let drive = match &a.closed_loop {
        Some(p) => Some((p.clone(), crate::simulate::load_drive_file(p)?)),
        None => None,
    };
    let mut jobs: Vec<(Strategy, f64, f64)> = Vec::new();
    for s in &strategies {
        for t in &torques {
            for w in &speeds {
                jobs.push((*s, *t, *w));
            }
        }
    }
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} points {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let points: Vec<MapPoint> = jobs
        .par_iter()
        .map(|&(s, t, w)| {
            let mut p = point_of(&motor, s, t, w, a.bus_voltage, a.samples);
            if let (true, Some((path, file))) = (p.feasible, &drive) {
                let mut f = file.clone();
                f.load = vr_drive::control::drive::Load::ConstantSpeed { speed: w };
                f.torque_command = vr_drive::control::drive::TorqueCommand::Constant(t);
                if let Ok(mut d) = crate::simulate::build(path, f) {
                    if let Ok((sum, _)) = d.run(None) {
                        p.closed_loop_ripple_pp_percent = Some(sum.torque_ripple_pp_percent);
                        p.closed_loop_switching_hz = Some(sum.max_switching_hz);
                    }
                }
            }
            bar.inc(1);
            p
        })
        .collect();
    bar.finish_and_clear();
    if let Some(f) = &a.csv {
        let mut w = csv::Writer::from_path(f).with_context(|| format!("cannot write {}", f.display()))?;
        for p in &points {
            w.serialize(p)?;
        }
        w.flush()?;
    }
    if let Some(f) = &a.plot {
        plot(&points, &strategies, &torques, &speeds, a.bus_voltage, f)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&points)?);
        return Ok(());
    }
    let tu = motor.geometry().kind();
    println!("{}: {} torques x {} speeds, bus {} V", motor.name(), torques.len(), speeds.len(), a.bus_voltage);
    println!("highest feasible speed ({}) at each torque ({}):", tu.speed_unit(), tu.torque_unit());
    print!("{:>10}", "torque");
    for s in &strategies {
        print!(" {:>16}", s.cli_name());
    }
    println!();
    for t in &torques {
        print!("{t:10.2}");
        for s in &strategies {
            let best = points
                .iter()
                .filter(|p| p.strategy == s.cli_name() && p.torque == *t && p.feasible)
                .map(|p| p.speed)
                .fold(f64::NAN, f64::max);
            if best.is_nan() {
                print!(" {:>16}", "none");
            } else {
                print!(" {best:16.4}");
            }
        }
        println!();
    }
    Ok(())
}

/// One heatmap of the mean copper loss per strategy, infeasible points grey, the boundary drawn.
fn plot(
    points: &[MapPoint],
    strategies: &[Strategy],
    torques: &[f64],
    speeds: &[f64],
    bus: f64,
    path: &Path,
) -> Result<()> {
    let rows = strategies.len() as u32;
    let root = SVGBackend::new(path, (800, 320 * rows)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
    let areas = root.split_evenly((strategies.len(), 1));
    let (w0, w1) = (speeds[0], *speeds.last().unwrap_or(&speeds[0]));
    let (t0, t1) = (torques[0], *torques.last().unwrap_or(&torques[0]));
    let dw = if speeds.len() > 1 { (w1 - w0) / (speeds.len() - 1) as f64 } else { 1.0 };
    let dt = if torques.len() > 1 { (t1 - t0) / (torques.len() - 1) as f64 } else { 1.0 };
    for (area, s) in areas.iter().zip(strategies) {
        let pts: Vec<&MapPoint> = points.iter().filter(|p| p.strategy == s.cli_name()).collect();
        let (lmin, lmax) = pts
            .iter()
            .filter(|p| p.feasible)
            .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.mean_copper_loss_w), b.max(p.mean_copper_loss_w)));
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{}: mean copper loss (W), grey = infeasible at {bus} V", s.cli_name()),
                ("sans-serif", 15),
            )
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d((w0 - 0.5 * dw)..(w1 + 0.5 * dw), (t0 - 0.5 * dt)..(t1 + 0.5 * dt))
            .map_err(|e| anyhow!("plot: {e}"))?;
        chart
            .configure_mesh()
            .x_desc("speed")
            .y_desc("torque")
            .disable_mesh()
            .draw()
            .map_err(|e| anyhow!("plot: {e}"))?;
        chart
            .draw_series(pts.iter().map(|p| {
                let color = if p.feasible {
                    let f = if lmax > lmin { (p.mean_copper_loss_w - lmin) / (lmax - lmin) } else { 0.5 };
                    HSLColor(0.66 - 0.66 * f, 0.8, 0.5).to_rgba()
                } else {
                    RGBAColor(200, 200, 200, 1.0)
                };
                Rectangle::new(
                    [(p.speed - 0.5 * dw, p.torque - 0.5 * dt), (p.speed + 0.5 * dw, p.torque + 0.5 * dt)],
                    color.filled(),
                )
            }))
            .map_err(|e| anyhow!("plot: {e}"))?;
        // The feasibility boundary: the highest feasible speed at each torque.
        let boundary: Vec<(f64, f64)> = torques
            .iter()
            .filter_map(|t| {
                let w = pts.iter().filter(|p| p.torque == *t && p.feasible).map(|p| p.speed).fold(f64::NAN, f64::max);
                (!w.is_nan()).then_some((w + 0.5 * dw, *t))
            })
            .collect();
        chart.draw_series(LineSeries::new(boundary, BLACK.stroke_width(3))).map_err(|e| anyhow!("plot: {e}"))?;
    }
    root.present().map_err(|e| anyhow!("plot: {e}"))?;
    Ok(())
}
