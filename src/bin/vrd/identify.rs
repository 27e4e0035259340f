//! `vrd identify`: fit F and R from locked-rotor measurements (CSV at the edge, the fit in vr-core).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use vr_drive::commands::identify::{
    aligned_curve, read_measurements, FitKind, Fitted, FluxMapFigures, IdentifyRequest, SeparableFigures,
};
use vr_drive::core::file::{AlignedAt, GeometryFile, MagneticsFile, MechanicsFile, MotorFile};
use vr_drive::core::identify::{simulate_current, FluxCurve, FluxMapIdentification, Identification, TorqueRow};
use vr_drive::core::{Geometry, MagneticModel, Mechanics, MotionKind, Motor, MotorParams, PhaseGeometry};

use crate::output;

use crate::plot::{draw, Panel, Series};

/// Options of `vrd identify`.
#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// Flux experiment CSV: position_rad (or position_m),time_s,voltage_v,current_a.
    #[arg(long)]
    pub flux: PathBuf,
    /// Torque experiment CSV: position_rad,current_a,torque_nm (or position_m,...,force_n).
    #[arg(long)]
    pub torque: Option<PathBuf>,
    /// What to identify: `separable` (the paper's `i = F(Phi) + R(x) Phi`) or `flux-map` (a tabulated
    /// `Phi(x, i)` straight from the flux curves, for a saturating motor that is not separable).
    #[arg(long, default_value = "separable")]
    pub model: String,
    /// Separable fit: a (current and flux, III-A) or b (also torque, III-B; the default).
    #[arg(long)]
    pub method: Option<String>,
    /// Flux map: current levels of the table above 0 A, up to the largest current measured at every
    /// position.
    #[arg(long, default_value_t = 20)]
    pub levels: usize,
    /// Rotor teeth (rotating motor).
    #[arg(long)]
    pub teeth: Option<u32>,
    /// Tooth pitch in m (linear motor).
    #[arg(long)]
    pub pitch: Option<f64>,
    /// Phases.
    #[arg(long, default_value_t = 3)]
    pub phases: u32,
    /// Winding resistance (Ω).
    #[arg(long)]
    pub resistance: f64,
    /// Harmonics L (default: chosen by BIC).
    #[arg(long)]
    pub harmonics: Option<usize>,
    /// Polynomial order H (default: chosen by BIC among monotone fits).
    #[arg(long)]
    pub poly: Option<usize>,
    /// Flux limit for --out (default: the largest measured flux).
    #[arg(long)]
    pub flux_limit: Option<f64>,
    /// Inertia for --out (kg·m² or kg).
    #[arg(long, default_value_t = 0.05)]
    pub inertia: f64,
    /// Damping for --out.
    #[arg(long, default_value_t = 0.0)]
    pub damping: f64,
    /// Write the identified motor file.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the plots (Figs. 6-10) into this folder.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Make a poor fit an error instead of a warning (torque error above 5 %, a tooth count the data
    /// contradict), so that nothing is written with --out.
    #[arg(long)]
    pub strict: bool,
}

impl IdentifyArgs {
    /// The options the fit depends on.
    fn request(&self) -> IdentifyRequest {
        IdentifyRequest {
            flux: self.flux.clone(),
            torque: self.torque.clone(),
            model: self.model.clone(),
            method: self.method.clone(),
            levels: self.levels,
            teeth: self.teeth,
            pitch_m: self.pitch,
            phases: self.phases,
            resistance_ohm: self.resistance,
            harmonics: self.harmonics,
            poly: self.poly,
            flux_limit_wb: self.flux_limit,
            strict: self.strict,
        }
    }
}

pub fn run(a: &IdentifyArgs) -> Result<()> {
    let r = a.request();
    output::register_input(&a.flux);
    if let Some(t) = &a.torque {
        output::register_input(t);
    }
    let m = read_measurements(&r)?;
    let spin = if a.json {
        None
    } else {
        crate::spinner(if m.kind == FitKind::FluxMap { "identifying the flux map" } else { "identifying" })
    };
    let result = m.fit(&r);
    if let Some(s) = spin {
        s.finish_and_clear();
    }
    let identified = result?;
    for w in &identified.warnings {
        eprintln!("warning: {w}");
    }
    match &identified.fitted {
        Fitted::Separable { id, figures } => run_separable(a, &m.geometry, &m.torque_rows, id, figures)?,
        Fitted::FluxMap { id, figures } => run_flux_map(a, &m.geometry, &m.torque_rows, id, figures)?,
    }
    if a.json {
        println!("{}", identified.json(&r, a.out.as_deref()));
    }
    Ok(())
}

/// The separable fit's motor file (`--out`), plots and text.
fn run_separable(
    a: &IdentifyArgs,
    geometry: &Geometry,
    torque_rows: &[TorqueRow],
    id: &Identification,
    j: &SeparableFigures,
) -> Result<()> {
    let aligned = aligned_curve(&id.curves, geometry.period())?;
    if let Some(out) = &a.out {
        let motor = Motor::new(MotorParams {
            name: format!("identified from {} (method {})", a.flux.display(), j.method),
            geometry: *geometry,
            magnetics: id.model.clone(),
            resistance_ohm: a.resistance,
            flux_limit_wb: a.flux_limit.unwrap_or(id.max_flux_wb),
            mechanics: Mechanics { inertia: a.inertia, damping: a.damping },
        })?;
        let text = format!(
            "// Identified by `vrd identify` (method {}); flux limit {} the measured range; mechanics from\n// --inertia/--damping (locked-rotor data says nothing about them).\n{}\n",
            j.method,
            if a.flux_limit.is_some() { "given, not" } else { "from" },
            MotorFile::from_separable(&motor).to_ron()
        );
        let inputs: Vec<&Path> = std::iter::once(a.flux.as_path()).chain(a.torque.as_deref()).collect();
        output::write_atomic(out, &inputs, text.as_bytes())?;
    }
    if let Some(dir) = &a.plot {
        let sim = simulate_current(&id.model, aligned, a.resistance);
        plot(id, torque_rows, aligned, &sim, geometry.period(), geometry.kind(), dir)?;
    }
    if !a.json {
        println!("identified (method {}, L = {}, H = {}) in {:.3} s", j.method, j.harmonics, j.poly, j.seconds);
        println!("  R0                 {:.5} A/Wb", j.r0);
        println!(
            "  R_1..R_L           {:?}",
            j.reluctance_cos.iter().map(|v| (v * 1e5).round() / 1e5).collect::<Vec<_>>()
        );
        println!("  F_1..F_H           {:?}", j.iron_poly.iter().map(|v| (v * 1e4).round() / 1e4).collect::<Vec<_>>());
        println!("  torque error       {:.3} % (of max |T|)", j.torque_error_percent);
        for (i, e) in &j.torque_error_by_current {
            println!("    at {i:6.2} A       {e:.3} %");
        }
        println!("  current error      {:.3} % (model at measured flux)", j.current_error_percent);
        println!(
            "  aligned, simulated {:.3} % (Fig. 10: model integrated under the measured voltage)",
            j.aligned_current_error_percent
        );
    }
    Ok(())
}

/// The flux map's motor file and table (`--out`), plots and text.
fn run_flux_map(
    a: &IdentifyArgs,
    geometry: &Geometry,
    torque_rows: &[TorqueRow],
    id: &FluxMapIdentification,
    j: &FluxMapFigures,
) -> Result<()> {
    let aligned = aligned_curve(&id.curves, geometry.period())?;
    if let Some(out) = &a.out {
        let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "identified".into());
        let csv_path = out.with_file_name(format!("{stem}-flux.csv"));
        let inputs: Vec<&Path> = std::iter::once(a.flux.as_path()).chain(a.torque.as_deref()).collect();
        let pos = match geometry.kind() {
            MotionKind::Rotating => "position_rad",
            MotionKind::Linear => "position_m",
        };
        let mut table = format!("{pos},current_a,flux_wb\n");
        for r in &id.table.rows {
            table.push_str(&format!("{:e},{:e},{:e}\n", r.position, r.current_a, r.value));
        }
        let file = MotorFile {
            name: format!("identified flux map from {}", a.flux.display()),
            geometry: match *geometry {
                Geometry::Rotating { teeth, phases } => GeometryFile::Rotating { teeth, phases },
                Geometry::Linear { pitch_m, phases } => GeometryFile::Linear { pitch_m, phases },
            },
            resistance_ohm: a.resistance,
            magnetics: MagneticsFile::Tabulated {
                file: csv_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
                aligned_at: AlignedAt::At(0.0),
                torque_file: None,
            },
            flux_limit_wb: a.flux_limit.unwrap_or(id.max_flux_wb),
            current_limit_a: Some(id.top_current_a),
            iron_loss: None,
            mechanics: match geometry.kind() {
                MotionKind::Rotating => {
                    MechanicsFile::Rotor { inertia_kg_m2: a.inertia, damping_nm_s_per_rad: a.damping }
                }
                MotionKind::Linear => MechanicsFile::Mover { mass_kg: a.inertia, damping_n_s_per_m: a.damping },
            },
        };
        let text = format!(
            "// Identified by `vrd identify --model flux-map`: {} positions x {} current levels up to {:.4} A, the\n\
             // largest current measured at every position (the current limit); flux limit {} the measured range;\n\
             // mechanics from --inertia/--damping (locked-rotor data says nothing about them).\n{}\n",
            j.positions,
            j.current_levels,
            j.top_current_a,
            if a.flux_limit.is_some() { "given, not" } else { "from" },
            file.to_ron()
        );
        // Check that what is written loads back before writing anything.
        let check = file.clone().into_motor_with(|_, _| Ok(id.table.clone()));
        check.map_err(|e| anyhow!("the identified motor does not validate: {e}"))?;
        output::write_atomic(&csv_path, &inputs, table.as_bytes())?;
        output::write_atomic(out, &inputs, text.as_bytes())?;
    }
    if let Some(dir) = &a.plot {
        let sim = simulate_current(&id.model, aligned, a.resistance);
        plot_common(&id.model, &id.curves, torque_rows, (aligned, &sim), geometry.period(), geometry.kind(), dir)?;
    }
    if !a.json {
        println!(
            "identified a flux map ({} positions x {} levels up to {:.3} A) in {:.3} s",
            j.positions, j.current_levels, j.top_current_a, j.seconds
        );
        println!("  largest flux       {:.5} Wb", j.max_flux_wb);
        match j.torque_error_percent {
            Some(e) => {
                println!(
                    "  torque error       {e:.3} % (of max |T|, {} samples; the model never saw them)",
                    j.torque_points
                );
                for (i, e) in &j.torque_error_by_current {
                    println!("    at {i:6.2} A       {e:.3} %");
                }
            }
            None => println!("  torque error       not checked (no torque samples within the table)"),
        }
        println!("  current error      {:.3} % (model at measured flux)", j.current_error_percent);
        println!(
            "  aligned, simulated {:.3} % (model integrated under the measured voltage)",
            j.aligned_current_error_percent
        );
    }
    Ok(())
}

/// Every identification plot, with the Fig. 10 simulation at the curve nearest alignment.
pub fn plot_all(
    id: &Identification,
    torque: &[TorqueRow],
    resistance_ohm: f64,
    period: f64,
    kind: MotionKind,
    dir: &Path,
) -> Result<()> {
    let aligned = aligned_curve(&id.curves, period)?;
    let sim = simulate_current(&id.model, aligned, resistance_ohm);
    plot(id, torque, aligned, &sim, period, kind, dir)
}

fn plot(
    id: &Identification,
    torque: &[TorqueRow],
    aligned: &FluxCurve,
    sim: &[f64],
    period: f64,
    kind: MotionKind,
    dir: &Path,
) -> Result<()> {
    plot_common(&id.model, &id.curves, torque, (aligned, sim), period, kind, dir)?;
    let pu = kind.position_unit();
    let m = &id.model;
    // Fig. 7: R and dR/dx over a step, with the samples.
    let xs: Vec<f64> = (0..=360).map(|n| period * n as f64 / 360.0).collect();
    let r: Vec<(f64, f64)> = xs.iter().map(|x| (*x, m.airgap().value(*x))).collect();
    let dr: Vec<(f64, f64)> = xs.iter().map(|x| (*x, m.airgap().slope(*x))).collect();
    let samp: Vec<(f64, f64)> = id.reluctance_samples.iter().map(|(x, v)| (x.rem_euclid(period), *v)).collect();
    let (title, panel_r, panel_d) = if id.reluctance_samples.is_empty() || m.airgap().r0() == 0.0 {
        (
            "dR/dx samples from (18)",
            vec![Series { label: "R(x)".into(), points: r }],
            vec![Series { label: "dR/dx".into(), points: dr }, Series { label: "samples (18)".into(), points: samp }],
        )
    } else {
        (
            "R° samples from (15)",
            vec![Series { label: "R°(x)".into(), points: r }, Series { label: "samples (15)".into(), points: samp }],
            vec![Series { label: "dR/dx".into(), points: dr }],
        )
    };
    draw(
        &dir.join("fig7-reluctance.svg"),
        &[
            Panel {
                title: format!("R(x) over a step ({title})"),
                x_label: format!("position ({pu})"),
                y_label: "A/Wb".into(),
                series: panel_r,
            },
            Panel {
                title: "dR/dx".into(),
                x_label: format!("position ({pu})"),
                y_label: format!("A/Wb per {pu}"),
                series: panel_d,
            },
        ],
    )?;
    // Fig. 8: F with the samples i - R(x) Phi.
    let mut samples: Vec<(f64, f64)> = Vec::new();
    for c in &id.curves {
        for (p, i) in c.flux_wb.iter().zip(&c.current_corrected_a).step_by(15) {
            samples.push((*p, i - m.airgap().value(c.position) * p));
        }
    }
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    let fmax = id.max_flux_wb;
    let f: Vec<(f64, f64)> = (0..=200)
        .map(|n| {
            let p = -fmax + 2.0 * fmax * n as f64 / 200.0;
            (p, m.iron().value(p))
        })
        .collect();
    draw(
        &dir.join("fig8-iron.svg"),
        &[Panel {
            title: "F(Phi) and the samples i - R(x) Phi".into(),
            x_label: "flux (Wb)".into(),
            y_label: "A".into(),
            series: vec![Series { label: "F".into(), points: f }, Series { label: "samples".into(), points: samples }],
        }],
    )?;
    Ok(())
}

/// The plots of any model: flux curves (Fig. 6), torque measured and estimated (Fig. 9), the current
/// under the measured voltage (Fig. 10).
fn plot_common<M: MagneticModel>(
    m: &M,
    curves: &[FluxCurve],
    torque: &[TorqueRow],
    fig10: (&FluxCurve, &[f64]),
    period: f64,
    kind: MotionKind,
    dir: &Path,
) -> Result<()> {
    let (aligned, sim) = fig10;
    let (pu, tu) = (kind.position_unit(), kind.torque_unit());
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // Fig. 6: flux against current at each position (every third curve for legibility).
    let series = curves
        .iter()
        .step_by((curves.len() / 6).max(1))
        .map(|c| Series {
            label: format!("x = {:.4} {pu}", c.position),
            points: c.current_corrected_a.iter().copied().zip(c.flux_wb.iter().copied()).collect(),
        })
        .collect();
    draw(
        &dir.join("fig6-flux-curves.svg"),
        &[Panel {
            title: "flux against current (37)".into(),
            x_label: "current (A)".into(),
            y_label: "flux (Wb)".into(),
            series,
        }],
    )?;
    let xs: Vec<f64> = (0..=360).map(|n| period * n as f64 / 360.0).collect();
    // Fig. 9: torque measured and estimated per current level.
    let mut levels: Vec<f64> = torque.iter().map(|t| t.current_a).collect();
    levels.sort_by(f64::total_cmp);
    levels.dedup();
    let mut series = Vec::new();
    for l in &levels {
        let mut meas: Vec<(f64, f64)> =
            torque.iter().filter(|t| t.current_a == *l).map(|t| (t.position, t.torque)).collect();
        meas.sort_by(|a, b| a.0.total_cmp(&b.0));
        let est: Vec<(f64, f64)> = xs.iter().map(|x| (*x, m.torque(*x, m.flux_at_current(*x, *l)))).collect();
        series.push(Series { label: format!("measured {l} A"), points: meas });
        series.push(Series { label: format!("model {l} A"), points: est });
    }
    if !series.is_empty() {
        draw(
            &dir.join("fig9-torque.svg"),
            &[Panel {
                title: "torque, measured and estimated".into(),
                x_label: format!("position ({pu})"),
                y_label: format!("torque ({tu})"),
                series,
            }],
        )?;
    }
    // Fig. 10: current at the aligned position, measured and simulated.
    let meas: Vec<(f64, f64)> = aligned.time_s.iter().copied().zip(aligned.current_a.iter().copied()).collect();
    let simp: Vec<(f64, f64)> = aligned.time_s.iter().copied().zip(sim.iter().copied()).collect();
    draw(
        &dir.join("fig10-current.svg"),
        &[Panel {
            title: format!("current under the measured voltage at x = {:.4} {pu}", aligned.position),
            x_label: "time (s)".into(),
            y_label: "A".into(),
            series: vec![
                Series { label: "measured".into(), points: meas },
                Series { label: "model".into(), points: simp },
            ],
        }],
    )?;
    Ok(())
}
