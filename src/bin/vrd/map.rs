//! `vrd map`: operating maps over torque and speed, in parallel on all cores.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use vr_drive::control::design::Strategy;
use vr_drive::core::PhaseGeometry;
use vr_drive::map::{closed_loops_timed, compute, frontier, operating_points, parse_range, set_closed_loops, MapPoint};

/// Options of `vrd map`.
#[derive(clap::Args)]
pub struct MapArgs {
    /// The motor file (RON).
    pub motor: PathBuf,
    /// Torques A:B:N.
    #[arg(long)]
    pub torque: String,
    /// Speeds A:B:N.
    #[arg(long)]
    pub speed: String,
    /// Inverter bus voltage (V).
    #[arg(long)]
    pub bus_voltage: f64,
    /// One strategy (default: all).
    #[arg(long)]
    pub strategy: Option<String>,
    /// Samples per step of each design.
    #[arg(long, default_value_t = 360)]
    pub samples: usize,
    /// Also simulate this drive file at every feasible point (ripple, switching: in the CSV and JSON;
    /// the text table shows them at each torque's highest feasible speed), once per torque and speed.
    #[arg(long)]
    pub closed_loop: Option<PathBuf>,
    /// Write the points as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write heatmaps (SVG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Conventional angle control instead of the profiles: at each point the most efficient angles
    /// and current, the efficiency heatmap, and beside each point the speed-scheduled profile's loss
    /// where it works.
    #[arg(long, conflicts_with_all = ["strategy", "closed_loop"])]
    pub angle_control: bool,
    /// With --angle-control: hard (default) or soft chopping.
    #[arg(long, default_value = "hard")]
    pub chopping: String,
    #[command(flatten)]
    pub sim: crate::angles::SimArgs,
    /// Keep the map's designed profiles (its points' and the closed loop's) in this directory and
    /// reuse them in later runs: a map made again designs nothing (default: `$VRD_PROFILE_CACHE` when
    /// set; within one map each profile is designed once either way).
    #[arg(long)]
    pub profile_cache: Option<PathBuf>,
}

/// Most points of an angle-control map (each is an angle search).
const MAX_ANGLE_POINTS: usize = 400;

/// `vrd map --angle-control`.
fn run_angles(a: &MapArgs, motor: &vr_drive::core::Motor<vr_drive::core::Magnetics>) -> Result<()> {
    let torques = parse_range("torque", &a.torque).map_err(|e| anyhow!(e))?;
    let speeds = parse_range("speed", &a.speed).map_err(|e| anyhow!(e))?;
    if speeds.iter().chain(&torques).any(|v| *v <= 0.0) {
        return Err(anyhow!("--angle-control maps motoring: torques and speeds must be positive"));
    }
    let n = torques.len() * speeds.len();
    if n > MAX_ANGLE_POINTS {
        return Err(anyhow!("{n} points: at most {MAX_ANGLE_POINTS} for --angle-control (each is an angle search)"));
    }
    let chopping = crate::angles::parse_chopping(&a.chopping)?;
    let o = a.sim.options(motor, a.bus_voltage, chopping)?;
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} points {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let points = vr_drive::angles::angle_map(motor, &torques, &speeds, &o, a.samples, &|| bar.inc(1));
    bar.finish_and_clear();
    if let Some(f) = &a.csv {
        let mut w = crate::output::csv_writer();
        for p in &points {
            w.serialize(p)?;
        }
        crate::output::finish_csv(w, f)?;
    }
    let kind = motor.geometry().kind();
    if let Some(f) = &a.plot {
        plot_efficiency(&points, &torques, &speeds, a.bus_voltage, kind, f)?;
    }
    if a.json {
        let inputs = serde_json::json!({
            "motor": a.motor.display().to_string(), "torque": a.torque, "speed": a.speed,
            "bus_voltage_v": a.bus_voltage, "samples": a.samples, "angle_control": true, "chopping": a.chopping,
            "band_a": a.sim.band, "sample_rate_hz": a.sim.sample_rate, "switch_drop_v": a.sim.switch_drop,
            "diode_drop_v": a.sim.diode_drop, "switching_energy_j_per_a": a.sim.switching_energy,
            "iron_loss": o.losses.iron,
        });
        println!("{}", serde_json::json!({"inputs": inputs, "points": points}));
        return Ok(());
    }
    let (su, tu) = (kind.speed_unit(), kind.torque_unit());
    println!(
        "{}: angle control, {} torques x {} speeds, bus {} V",
        motor.name(),
        torques.len(),
        speeds.len(),
        a.bus_voltage
    );
    println!("efficiency % (and the speed-scheduled profile's loss beside angle control's, W) at each torque ({tu}) and speed ({su}):");
    print!("{:>10}", "torque");
    for w in &speeds {
        print!(" {:>22}", format!("{w:.4}"));
    }
    println!();
    for t in &torques {
        print!("{t:10.3}");
        for w in &speeds {
            let cell = points.iter().find(|p| p.torque == *t && p.speed == *w).map_or_else(String::new, |p| {
                if !p.feasible {
                    "none".into()
                } else {
                    match p.torque_sharing_loss_w {
                        Some(l) => format!("{:.1} ({:.1} vs {:.1})", 100.0 * p.efficiency, p.loss_w, l),
                        None => format!("{:.1} ({:.1})", 100.0 * p.efficiency, p.loss_w),
                    }
                }
            });
            print!(" {cell:>22}");
        }
        println!();
    }
    Ok(())
}

/// The efficiency heatmap of angle control, a colour bar in percent, points it cannot reach grey,
/// and a ring on the points where a ripple-free torque-sharing profile also works.
fn plot_efficiency(
    points: &[vr_drive::angles::AngleMapPoint],
    torques: &[f64],
    speeds: &[f64],
    bus: f64,
    kind: vr_drive::core::MotionKind,
    path: &Path,
) -> Result<()> {
    let (su, tu) = (kind.speed_unit(), kind.torque_unit());
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (820, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
        let (area, bar) = root.split_horizontally(700);
        let (w0, w1) = (speeds[0], *speeds.last().unwrap_or(&speeds[0]));
        let (t0, t1) = (torques[0], *torques.last().unwrap_or(&torques[0]));
        let dw = if speeds.len() > 1 { (w1 - w0) / (speeds.len() - 1) as f64 } else { 1.0 };
        let dt = if torques.len() > 1 { (t1 - t0) / (torques.len() - 1) as f64 } else { 1.0 };
        let (emin, emax) = points
            .iter()
            .filter(|p| p.feasible)
            .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(100.0 * p.efficiency), b.max(100.0 * p.efficiency)));
        let (b0, b1) = if emin > emax {
            (0.0, 100.0)
        } else if emax > emin {
            (emin, emax)
        } else {
            (emin - 0.5, emin + 0.5)
        };
        // Least efficient red, most blue.
        colour_bar(&bar, "efficiency (%)", (b0, b1), |f| heat(1.0 - f))?;
        let mut chart = ChartBuilder::on(&area)
            .caption(
                format!(
                    "angle control: efficiency at {bus} V (grey: unreachable; ring: ripple-free profile works too)"
                ),
                ("sans-serif", 14),
            )
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d((w0 - 0.5 * dw)..(w1 + 0.5 * dw), (t0 - 0.5 * dt)..(t1 + 0.5 * dt))
            .map_err(|e| anyhow!("plot: {e}"))?;
        chart
            .configure_mesh()
            .x_desc(format!("speed ({su})"))
            .y_desc(format!("torque ({tu})"))
            .disable_mesh()
            .draw()
            .map_err(|e| anyhow!("plot: {e}"))?;
        chart
            .draw_series(points.iter().map(|p| {
                let color = if p.feasible {
                    let f = if b1 > b0 { (100.0 * p.efficiency - b0) / (b1 - b0) } else { 0.5 };
                    heat(1.0 - f)
                } else {
                    RGBAColor(200, 200, 200, 1.0)
                };
                Rectangle::new(
                    [(p.speed - 0.5 * dw, p.torque - 0.5 * dt), (p.speed + 0.5 * dw, p.torque + 0.5 * dt)],
                    color.filled(),
                )
            }))
            .map_err(|e| anyhow!("plot: {e}"))?;
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|p| p.torque_sharing_loss_w.is_some())
                    .map(|p| Circle::new((p.speed, p.torque), 5, BLACK.stroke_width(2))),
            )
            .map_err(|e| anyhow!("plot: {e}"))?;
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    crate::output::write_atomic(path, &[], svg.as_bytes())
}

/// Most points of one map (designs run at about a millisecond each, closed loops far longer).
const MAX_MAP_POINTS: usize = 20_000;

pub fn run(a: &MapArgs) -> Result<()> {
    if !(a.bus_voltage.is_finite() && a.bus_voltage > 0.0) {
        return Err(anyhow!("--bus-voltage {}: must be above zero", a.bus_voltage));
    }
    crate::simulate::use_profile_cache(a.profile_cache.as_deref())?;
    let motor = crate::load_motor(&a.motor)?;
    if a.angle_control {
        return run_angles(a, &motor);
    }
    let torques = parse_range("torque", &a.torque).map_err(|e| anyhow!(e))?;
    let speeds = parse_range("speed", &a.speed).map_err(|e| anyhow!(e))?;
    if speeds.iter().any(|w| *w < 0.0) {
        return Err(anyhow!("--speed {}: speeds must not be negative", a.speed));
    }
    let strategies: Vec<Strategy> = match &a.strategy {
        Some(s) => vec![Strategy::from_cli_name(s)?],
        None => Strategy::ALL.to_vec(),
    };
    let points = strategies.len() * torques.len() * speeds.len();
    if points > MAX_MAP_POINTS {
        return Err(anyhow!(
            "{points} map points ({} strategies x {} torques x {} speeds): at most {MAX_MAP_POINTS}; use fewer \
             points or one --strategy",
            strategies.len(),
            torques.len(),
            speeds.len()
        ));
    }
    let drive = match &a.closed_loop {
        Some(p) => {
            let file = crate::simulate::load_drive_file(p)?;
            // A file that does not build is refused before the map (its profile, designed here, is
            // in the cache for the closed loops).
            crate::simulate::build(p, file.clone())?;
            Some((p.clone(), file))
        }
        None => None,
    };
    // The text table shows the highest feasible speed at each torque: the points from the top speed
    // down to the first feasible one are all it needs; the CSV, JSON and plot show every point.
    let whole = a.json || a.csv.is_some() || a.plot.is_some();
    let bar = ProgressBar::new(if whole { points as u64 } else { 0 });
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message("points");
    let each = |_: &mut MapPoint| {
        if !whole {
            bar.inc_length(1);
        }
        bar.inc(1);
    };
    let mut points = if whole {
        compute(&motor, &strategies, &torques, &speeds, a.bus_voltage, a.samples, &each)
    } else {
        frontier(&motor, &strategies, &torques, &speeds, a.bus_voltage, a.samples, &each)
    };
    let mut throughput = None;
    if let Some((path, file)) = &drive {
        let ops = operating_points(&points);
        bar.set_position(0);
        bar.set_length(ops.len() as u64);
        bar.set_message("closed loops");
        let (runs, speed) = closed_loops_timed(path, file, &ops, &|| bar.inc(1));
        throughput = Some(speed);
        set_closed_loops(&mut points, &ops, &runs);
        // One error for the runs that failed, not one per point.
        if let Some(Err(e)) = runs.iter().find(|r| r.is_err()) {
            let failed = runs.iter().filter(|r| r.is_err()).count();
            eprintln!("warning: {failed} of {} closed loops failed (their figures are empty): {e}", runs.len());
        }
    }
    bar.finish_and_clear();
    if let Some(f) = &a.csv {
        let mut w = crate::output::csv_writer();
        let out_path = f;
        for p in &points {
            w.serialize(p)?;
        }
        crate::output::finish_csv(w, out_path)?;
    }
    if let Some(f) = &a.plot {
        plot(&points, &strategies, &torques, &speeds, a.bus_voltage, motor.geometry().kind(), f)?;
    }
    if a.json {
        let inputs = serde_json::json!({
            "motor": a.motor.display().to_string(), "torque": a.torque, "speed": a.speed,
            "bus_voltage_v": a.bus_voltage, "samples": a.samples,
            "strategies": strategies.iter().map(|s| s.cli_name()).collect::<Vec<_>>(),
            "closed_loop": a.closed_loop.as_ref().map(|p| p.display().to_string()),
        });
        let mut out = serde_json::json!({"inputs": inputs, "points": points});
        if let Some(t) = &throughput {
            out["closed_loops"] = serde_json::to_value(t)?;
        }
        println!("{out}");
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
    // The feasible point of the highest speed, per torque and strategy.
    let top = |t: f64, s: &Strategy| {
        points
            .iter()
            .filter(|p| p.strategy == s.cli_name() && p.torque == t && p.feasible)
            .max_by(|a, b| a.speed.total_cmp(&b.speed))
    };
    for t in &torques {
        print!("{t:10.2}");
        for s in &strategies {
            match top(*t, s) {
                Some(p) => print!(" {:16.4}", p.speed),
                None => print!(" {:>16}", "none"),
            }
        }
        println!();
    }
    if let Some(path) = &a.closed_loop {
        println!("closed loop ({}) at that speed: torque ripple (% p-p) and max switching (kHz):", path.display());
        print!("{:>10}", "torque");
        for s in &strategies {
            print!(" {:>16}", s.cli_name());
        }
        println!();
        for t in &torques {
            print!("{t:10.2}");
            for s in &strategies {
                let cell = match top(*t, s) {
                    None => "none".to_string(),
                    Some(p) => match (p.closed_loop_ripple_pp_percent, p.closed_loop_switching_hz) {
                        (Some(r), Some(f)) => format!("{r:.2} {:.1}", f / 1e3),
                        _ => "failed".to_string(),
                    },
                };
                print!(" {cell:>16}");
            }
            println!();
        }
    }
    if let Some(t) = &throughput {
        println!("{}", throughput_line(t));
    }
    Ok(())
}

/// The closed loops' throughput in words (`vrd map --closed-loop`'s last line).
fn throughput_line(t: &vr_drive::map::Throughput) -> String {
    let failed = if t.failed > 0 { format!(", {} failed", t.failed) } else { String::new() };
    let rate = match t.simulated_s_per_wall_s_per_core {
        Some(r) => format!("{r:.2} simulated s per wall s per core"),
        None => "no throughput (nothing ran)".into(),
    };
    format!(
        "closed loops: {} runs{failed}, {:.3} simulated s in {:.3} s wall on {} cores: {rate}",
        t.runs, t.simulated_s, t.wall_s, t.lanes
    )
}

/// The heatmap's colour for a fraction `f` of the loss range: blue (least) to red (most).
/// A vertical colour bar over `range` on `area`, its colour at each fraction `f` of the range.
fn colour_bar(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    caption: &str,
    (b0, b1): (f64, f64),
    colour: impl Fn(f64) -> RGBAColor,
) -> Result<()> {
    let mut cb = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 13))
        .margin_top(40)
        .margin_bottom(40)
        .margin_right(8)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..1.0, b0..b1)
        .map_err(|e| anyhow!("plot: {e}"))?;
    cb.configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .disable_y_mesh()
        .y_labels(5)
        .draw()
        .map_err(|e| anyhow!("plot: {e}"))?;
    let steps = 64;
    cb.draw_series((0..steps).map(|k| {
        let (f0, f1) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
        Rectangle::new([(0.0, b0 + f0 * (b1 - b0)), (1.0, b0 + f1 * (b1 - b0))], colour(f0).filled())
    }))
    .map_err(|e| anyhow!("plot: {e}"))?;
    Ok(())
}

fn heat(f: f64) -> RGBAColor {
    HSLColor(0.66 - 0.66 * f.clamp(0.0, 1.0), 0.8, 0.5).to_rgba()
}

/// One heatmap of the mean copper loss per strategy, infeasible points grey, the boundary drawn,
/// with a colour bar in W beside it.
fn plot(
    points: &[MapPoint],
    strategies: &[Strategy],
    torques: &[f64],
    speeds: &[f64],
    bus: f64,
    kind: vr_drive::core::MotionKind,
    path: &Path,
) -> Result<()> {
    let (su, tu) = (kind.speed_unit(), kind.torque_unit());
    let rows = strategies.len() as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 320 * rows)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
        let areas = root.split_evenly((strategies.len(), 1));
        let (w0, w1) = (speeds[0], *speeds.last().unwrap_or(&speeds[0]));
        let (t0, t1) = (torques[0], *torques.last().unwrap_or(&torques[0]));
        let dw = if speeds.len() > 1 { (w1 - w0) / (speeds.len() - 1) as f64 } else { 1.0 };
        let dt = if torques.len() > 1 { (t1 - t0) / (torques.len() - 1) as f64 } else { 1.0 };
        for (row, s) in areas.iter().zip(strategies) {
            let (area, bar) = row.split_horizontally(680);
            let pts: Vec<&MapPoint> = points.iter().filter(|p| p.strategy == s.cli_name()).collect();
            let (lmin, lmax) = pts
                .iter()
                .filter(|p| p.feasible)
                .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.mean_copper_loss_w), b.max(p.mean_copper_loss_w)));
            // The colour bar: the loss range of the feasible points, in W.
            if lmin <= lmax {
                let (b0, b1) = if lmax > lmin { (lmin, lmax) } else { (lmin - 0.5, lmin + 0.5) };
                colour_bar(&bar, "loss (W)", (b0, b1), heat)?;
            }
            let mut chart = ChartBuilder::on(&area)
                .caption(
                    format!("{}: mean copper loss, grey = infeasible at {bus} V", s.cli_name()),
                    ("sans-serif", 15),
                )
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(56)
                .build_cartesian_2d((w0 - 0.5 * dw)..(w1 + 0.5 * dw), (t0 - 0.5 * dt)..(t1 + 0.5 * dt))
                .map_err(|e| anyhow!("plot: {e}"))?;
            chart
                .configure_mesh()
                .x_desc(format!("speed ({su})"))
                .y_desc(format!("torque ({tu})"))
                .disable_mesh()
                .draw()
                .map_err(|e| anyhow!("plot: {e}"))?;
            chart
                .draw_series(pts.iter().map(|p| {
                    let color = if p.feasible {
                        let f = if lmax > lmin { (p.mean_copper_loss_w - lmin) / (lmax - lmin) } else { 0.5 };
                        heat(f)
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
                    let w =
                        pts.iter().filter(|p| p.torque == *t && p.feasible).map(|p| p.speed).fold(f64::NAN, f64::max);
                    (!w.is_nan()).then_some((w + 0.5 * dw, *t))
                })
                .collect();
            chart.draw_series(LineSeries::new(boundary, BLACK.stroke_width(3))).map_err(|e| anyhow!("plot: {e}"))?;
        }
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    crate::output::write_atomic(path, &[], svg.as_bytes())
}
