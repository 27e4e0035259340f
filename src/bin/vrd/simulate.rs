//! `vrd simulate`: a closed-loop drive run from a drive file.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use vr_drive::commands::simulate::{self, Overrides};
use vr_drive::control::drive::{Drive, DriveFile, Load, Trace};
use vr_drive::core::Magnetics;

use crate::plot::{draw, Panel, Series};

/// Options of `vrd simulate`.
#[derive(clap::Args)]
pub struct SimulateArgs {
    /// The drive file (RON).
    pub drive: PathBuf,
    /// Override the constant-speed load: rad/s (m/s), or with a unit (`750rpm`).
    #[arg(long, allow_negative_numbers = true, value_parser = crate::parse_speed)]
    pub speed: Option<f64>,
    /// Override the torque command (constant).
    #[arg(long, allow_negative_numbers = true)]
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
    /// The most integration steps the run may take (raises the default cap of 2e9).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Keep designed profiles in this directory and reuse them in later runs (default:
    /// `$VRD_PROFILE_CACHE` when set, else none).
    #[arg(long)]
    pub profile_cache: Option<PathBuf>,
}

/// Back the design cache with a directory: `dir`, or `$VRD_PROFILE_CACHE` when it is set.
pub fn use_profile_cache(dir: Option<&Path>) -> Result<()> {
    vr_drive::cache::use_disk_store(dir).map(|_| ()).map_err(|e| {
        anyhow!("--profile-cache {}: {e}", dir.map_or_else(|| "$VRD_PROFILE_CACHE".into(), |d| d.display().to_string()))
    })
}

/// Read and parse a drive file (the facade's loader: size-capped, line and column on error).
pub fn load_drive_file(path: &Path) -> Result<DriveFile> {
    crate::output::register_input(path);
    vr_drive::tables::read_drive_file(path).map_err(|e| anyhow!("{e}"))
}

/// Run `build` with a progress bar on a terminal for the design of the feedforward's profiles (a
/// flux map's 8 torque levels take seconds).
fn with_design_bar<T, E: Into<anyhow::Error>>(
    build: impl FnOnce(vr_drive::control::profile::ProgressFn<'_>) -> std::result::Result<T, E>,
) -> Result<T> {
    let bar = crate::progress_bar(1, "designing the feedforward's profiles");
    let mut observe = |p: &vr_drive::control::DesignProgress<'_>| {
        if let Some(b) = &bar {
            b.set_length(p.total as u64);
            b.set_position(p.done as u64);
        }
    };
    let drive = build(&mut observe);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    drive.map_err(Into::into)
}

/// Build a drive from its file (motor files relative to it, flux maps, built-in motors by name),
/// the design of its feedforward shown as a progress bar on a terminal.
pub fn build(path: &Path, file: DriveFile) -> Result<Drive<Magnetics>> {
    let registry = vr_drive::tables::MotorRegistry::new();
    let d = with_design_bar(|observe| vr_drive::tables::build_drive_observed(path, file, &registry, Some(observe)))?;
    motor_warnings(path, &d);
    Ok(d)
}

/// What loading a drive file's motor noticed (a flux map's repairs: the same lines `vrd info`
/// prints for the motor file), on stderr.
pub fn motor_warnings(path: &Path, d: &Drive<Magnetics>) {
    for w in d.plant.warnings() {
        eprintln!("warning: {}: motor \"{}\": {w}", path.display(), d.plant.name());
    }
}

pub fn run(a: &SimulateArgs) -> Result<()> {
    use_profile_cache(a.profile_cache.as_deref())?;
    let file = load_drive_file(&a.drive)?;
    let o = Overrides { speed: a.speed, torque: a.torque, duration_s: a.duration, max_steps: a.max_steps };
    let mut drive = with_design_bar(|observe| simulate::build(&a.drive, file, &o, Some(observe)))?;
    motor_warnings(&a.drive, &drive);
    let steps = drive.planned_steps();
    // About 500 ns a step on a flux map at the fast path, less on the separable model; the default
    // integration takes one step per segment, at most 2 P + 1 segments in a period.
    let estimate_s = match drive.integration {
        vr_drive::control::drive::Integration::Segments => {
            let periods = drive.duration_s * drive.inner.sample_rate_hz();
            periods * (2 * drive.plant.n_phases() + 1) as f64 * 5e-7
        }
        _ => steps as f64 * 5e-7,
    };
    if estimate_s > 5.0 {
        eprintln!("this run takes about {estimate_s:.0} s");
    }
    if let Some(bar) = (!a.json && estimate_s > 1.0).then(|| crate::progress_bar(1000, "of the run")).flatten() {
        drive.progress = Some(Box::new(move |f| {
            bar.set_position((f * 1000.0) as u64);
            if f >= 0.99 {
                bar.finish_and_clear();
            }
        }));
    }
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
        plot_trace(tr, vr_drive::core::PhaseGeometry::kind(drive.plant.geometry()), f)?;
    }
    if a.json {
        // The summary, and the inputs it came from (the file and the overrides given).
        let j = simulate::summary_json(&s, &a.drive, &o, &drive);
        println!("{j}");
    } else {
        let kind = vr_drive::core::PhaseGeometry::kind(drive.plant.geometry());
        let (tu, su) = (kind.torque_unit(), kind.speed_unit());
        let load = match drive.load {
            Load::ConstantSpeed { speed } => format!("held at {speed:.4} {su}"),
            Load::Inertia { .. } => format!("free (mean {:.4} {su})", s.speed_mean),
        };
        println!("{} + {} on {}", drive.feedforward.name(), drive.inner.name(), drive.plant.name());
        println!(
            "  {} s, speed {load}, bus {} V, mean command {:.3} {tu}",
            drive.duration_s, drive.inverter.bus_voltage_v, s.torque_command_mean
        );
        println!("  torque mean        {:.3} {tu}", s.torque_mean);
        if s.torque_ripple_pp_percent.is_finite() {
            println!("  torque ripple      {:.3} % p-p", s.torque_ripple_pp_percent);
        } else {
            println!("  torque ripple      {:.4} {tu} p-p (zero mean: no percentage)", s.torque_ripple_pp);
        }
        println!(
            "  ripple expected    {:.4} {tu} p-p of the loop's switching ({:.4} {tu} p-p about the command)",
            s.torque_ripple_expected_pp, s.torque_ripple_about_command_pp
        );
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

/// The contract's trace CSV.
pub fn write_trace(tr: &Trace, path: &Path) -> Result<()> {
    let mut w = crate::output::csv_writer();
    let out_path = path;
    w.write_record(tr.header())?;
    for row in &tr.rows {
        // No reference (an open torque command): an empty field, not "NaN".
        w.write_record(row.iter().map(|v| if v.is_finite() { format!("{v}") } else { String::new() }))?;
    }
    crate::output::finish_csv(w, out_path)?;
    Ok(())
}

fn finite(v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.into_iter().filter(|p| p.1.is_finite()).collect()
}

/// Fig. 13: torque, phase-0 current error, phase-0 current set point and actual; units from the motor's
/// kind, references drawn only where there are any.
pub fn plot_trace(tr: &Trace, kind: vr_drive::core::MotionKind, path: &Path) -> Result<()> {
    let p = tr.n_phases;
    let (tu, su, pu) = (kind.torque_unit(), kind.speed_unit(), kind.position_unit());
    let with_reference = |label: &str, own: Vec<(f64, f64)>, reference: Vec<(f64, f64)>| {
        let mut v = vec![Series { label: label.into(), points: own }];
        if !reference.is_empty() {
            v.push(Series { label: "reference".into(), points: reference });
        }
        v
    };
    let col = |c: usize| -> Vec<(f64, f64)> { tr.rows.iter().map(|r| (r[0] * 1e3, r[c])).collect() };
    let err: Vec<(f64, f64)> = tr.rows.iter().map(|r| (r[0] * 1e3, r[4 + 3 * p] - r[4 + p])).collect();
    draw(
        path,
        &[
            Panel {
                title: "torque".into(),
                x_label: "time (ms)".into(),
                y_label: tu.into(),
                series: vec![Series { label: "torque".into(), points: col(3) }],
            },
            Panel {
                title: "phase A current error (set point - actual)".into(),
                x_label: "time (ms)".into(),
                y_label: "A".into(),
                series: vec![Series { label: "error".into(), points: err }],
            },
            Panel {
                title: "phase A current".into(),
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
                y_label: su.into(),
                series: with_reference("speed", col(2), finite(col(6 + 4 * p))),
            },
            Panel {
                title: "position".into(),
                x_label: "time (ms)".into(),
                y_label: pu.into(),
                series: with_reference("position", col(1), finite(col(5 + 4 * p))),
            },
        ],
    )
}
