//! `vrd simulate`: a closed-loop drive run from a drive file.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use vr_drive::control::drive::{parse_drive_file, Drive, DriveFile, Load, MotorSource, TorqueCommand, Trace};
use vr_drive::core::{Magnetics, Motor};

use crate::plot::{draw, Panel, Series};

/// Options of `vrd simulate`.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// The drive file (RON).
    pub drive: PathBuf,
    /// Override the constant-speed load (rad/s or m/s).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Override the torque command (constant).
    #[arg(long)]
    pub torque: Option<f64>,
    /// Override the run length (s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Write the trace as CSV.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write an SVG plot (Fig. 13).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Record every N-th integration step.
    #[arg(long)]
    pub decimate: Option<usize>,
}

/// Resolve a drive file's motor source relative to the file's folder.
pub fn resolver(base: &Path) -> impl Fn(&MotorSource) -> vr_drive::control::Result<Motor<Magnetics>> + '_ {
    move |src| {
        let (text, dir) = match src {
            MotorSource::Builtin(name) => match name.as_str() {
                "rs1410" => (vr_drive::rs1410::RS1410_RON.to_string(), base.to_path_buf()),
                "linear-example" => (vr_drive::linear::LINEAR_EXAMPLE_RON.to_string(), base.to_path_buf()),
                other => {
                    return Err(vr_drive::control::ControlError::out_of_range(
                        "motor.Builtin",
                        other,
                        "rs1410 or linear-example",
                    ))
                }
            },
            MotorSource::File(f) => {
                let p = base.join(f);
                let text = std::fs::read_to_string(&p).map_err(|e| {
                    vr_drive::control::ControlError::out_of_range(
                        "motor.File",
                        p.display(),
                        format!("a readable motor file ({e})"),
                    )
                })?;
                (text, p.parent().map(Path::to_path_buf).unwrap_or_default())
            }
            MotorSource::Inline(m) => {
                return Ok(m.clone().into_motor_with(|f, kind| vr_drive::tables::read_table(&base.join(f), kind))?)
            }
        };
        Ok(vr_drive::tables::motor_from_text(&text, &dir)?)
    }
}

/// Parse a drive file with the command-line overrides applied.
pub fn load_drive_file(path: &Path) -> Result<DriveFile> {
    let text = crate::read_text(path)?;
    parse_drive_file(&text).map_err(|e| anyhow!("{}:{e}", path.display()))
}

/// Build a drive from its file.
pub fn build(path: &Path, file: DriveFile) -> Result<Drive<Magnetics>> {
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    file.into_drive(resolver(&base)).map_err(|e| anyhow!("{}: {e}", path.display()))
}

pub fn run(a: &SimulateArgs) -> Result<()> {
    let mut file = load_drive_file(&a.drive)?;
    if let Some(w) = a.speed {
        file.load = match file.load {
            Load::ConstantSpeed { .. } => Load::ConstantSpeed { speed: w },
            other => return Err(anyhow!("--speed overrides a constant-speed load, and this drive has {other:?}")),
        };
    }
    if let Some(t) = a.torque {
        match file.torque_command {
            TorqueCommand::Constant(_) => file.torque_command = TorqueCommand::Constant(t),
            ref other => {
                return Err(anyhow!(
                    "--torque overrides a constant torque command, and this drive's command is {}: edit its \
                     torque_command to run it open-loop",
                    command_kind(other)
                ))
            }
        }
    }
    if let Some(d) = a.duration {
        file.duration_s = d;
    }
    let mut drive = build(&a.drive, file)?;
    let want_trace = a.csv.is_some() || a.plot.is_some();
    let decimate = if want_trace { Some(a.decimate.unwrap_or(1)) } else { None };
    let (s, trace) = drive.run(decimate)?;
    for w in &s.warnings {
        eprintln!("warning: {w}");
    }
    if let (Some(f), Some(tr)) = (&a.csv, &trace) {
        write_trace(tr, f)?;
    }
    if let (Some(f), Some(tr)) = (&a.plot, &trace) {
        plot_trace(tr, f)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!("{} + {} on {}", drive.feedforward.name(), drive.inner.name(), drive.plant.name());
        println!("  torque mean        {:.3}", s.torque_mean);
        if s.torque_ripple_pp_percent.is_finite() {
            println!("  torque ripple      {:.3} % p-p", s.torque_ripple_pp_percent);
        } else {
            println!("  torque ripple      {:.4} p-p (zero mean: no percentage)", s.torque_ripple_pp);
        }
        println!("  max switching      {:.0} Hz", s.max_switching_hz);
        println!("  copper loss        {:.2} W", s.copper_loss_w);
        println!("  peak current       {:.3} A", s.peak_current_a);
        println!("  peak voltage       {:.1} V", s.peak_voltage_v);
        if s.max_position_error > 0.0 {
            println!("  max position error {:.3e}", s.max_position_error);
        }
        println!("  final speed error  {:.3e}", s.final_speed_error);
        println!("  energy residual    {:.2e} %", s.energy_residual_percent);
        println!("  steps              {} in {:.3} s", s.steps, s.seconds);
        if s.saturated_percent > 0.0 {
            println!("  bus saturated      {:.1} % of controller periods", s.saturated_percent);
        }
    }
    Ok(())
}

/// The variant name of a torque command, for messages.
fn command_kind(c: &TorqueCommand) -> String {
    let d = format!("{c:?}");
    d.split(|ch: char| !ch.is_alphanumeric()).next().unwrap_or("another command").to_string()
}

/// The contract's trace CSV.
pub fn write_trace(tr: &Trace, path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("cannot write {}", path.display()))?;
    w.write_record(tr.header())?;
    for row in &tr.rows {
        w.write_record(row.iter().map(|v| format!("{v}")))?;
    }
    w.flush()?;
    Ok(())
}

fn finite(v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.into_iter().filter(|p| p.1.is_finite()).collect()
}

/// Fig. 13: torque, phase-0 current error, phase-0 current set point and actual.
pub fn plot_trace(tr: &Trace, path: &Path) -> Result<()> {
    let p = tr.n_phases;
    let col = |c: usize| -> Vec<(f64, f64)> { tr.rows.iter().map(|r| (r[0] * 1e3, r[c])).collect() };
    let err: Vec<(f64, f64)> = tr.rows.iter().map(|r| (r[0] * 1e3, r[4 + 3 * p] - r[4 + p])).collect();
    draw(
        path,
        &[
            Panel {
                title: "torque".into(),
                x_label: "time (ms)".into(),
                y_label: "N·m".into(),
                series: vec![Series { label: "torque".into(), points: col(3) }],
            },
            Panel {
                title: "phase 0 current error (set point - actual)".into(),
                x_label: "time (ms)".into(),
                y_label: "A".into(),
                series: vec![Series { label: "error".into(), points: err }],
            },
            Panel {
                title: "phase 0 current".into(),
                x_label: "time (ms)".into(),
                y_label: "A".into(),
                series: vec![
                    Series { label: "set point".into(), points: col(4 + 3 * p) },
                    Series { label: "actual".into(), points: col(4 + p) },
                ],
            },
            Panel {
                title: "speed".into(),
                x_label: "time (ms)".into(),
                y_label: "rad/s or m/s".into(),
                series: vec![
                    Series { label: "speed".into(), points: col(2) },
                    Series { label: "reference".into(), points: finite(col(6 + 4 * p)) },
                ],
            },
            Panel {
                title: "position".into(),
                x_label: "time (ms)".into(),
                y_label: "rad or m".into(),
                series: vec![
                    Series { label: "position".into(), points: col(1) },
                    Series { label: "reference".into(), points: finite(col(5 + 4 * p)) },
                ],
            },
        ],
    )
}
