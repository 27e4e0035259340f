//! `vrd identify`: fit F and R from locked-rotor measurements (CSV at the edge, the fit in vr-core).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use serde::Serialize;
use vr_drive::core::file::{AlignedAt, GeometryFile, MagneticsFile, MechanicsFile, MotorFile};
use vr_drive::core::identify::{
    identify, identify_flux_map, simulate_current, FluxCurve, FluxMapOptions, FluxRow, Identification, IdentifyOptions,
    Method, TorqueRow,
};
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

#[derive(Serialize)]
struct IdentifyJson {
    method: String,
    r0: f64,
    reluctance_cos: Vec<f64>,
    iron_poly: Vec<f64>,
    torque_error_percent: f64,
    torque_error_by_current: Vec<(f64, f64)>,
    current_error_percent: f64,
    aligned_current_error_percent: f64,
    harmonics: usize,
    poly: usize,
    max_flux_wb: f64,
    seconds: f64,
}

/// Largest measurement CSV read (bytes).
const MAX_CSV_BYTES: u64 = 512 << 20;

/// Read a CSV whose header must be exactly `columns` (the first may also be `alt_first`, the last `alt_last`).
fn read_csv(path: &Path, columns: &[&str], alts: &[(usize, &str)]) -> Result<Vec<Vec<f64>>> {
    // 512 MB is some 13 million samples, hundreds of times a real campaign.
    output::register_input(path);
    let text = vr_drive::tables::read_limited(path, MAX_CSV_BYTES).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let header = rdr.headers().with_context(|| format!("{}: cannot read the header", path.display()))?.clone();
    if header.len() != columns.len() {
        return Err(anyhow!(
            "{}:1: expected the columns {}, found {}",
            path.display(),
            columns.join(","),
            header.iter().collect::<Vec<_>>().join(",")
        ));
    }
    for (c, (want, got)) in columns.iter().zip(header.iter()).enumerate() {
        let ok = *want == got || alts.iter().any(|(k, a)| *k == c && *a == got);
        if !ok {
            return Err(anyhow!("{}:1:{}: expected column '{want}', found '{got}'", path.display(), c + 1));
        }
    }
    let mut rows = Vec::new();
    for (n, rec) in rdr.records().enumerate() {
        let line = n + 2;
        let rec = rec.map_err(|e| anyhow!("{}:{line}: {e}", path.display()))?;
        if rec.len() != columns.len() {
            return Err(anyhow!("{}:{line}: expected {} fields, found {}", path.display(), columns.len(), rec.len()));
        }
        let mut row = Vec::with_capacity(columns.len());
        for (c, f) in rec.iter().enumerate() {
            let v: f64 = f
                .parse()
                .map_err(|_| anyhow!("{}:{line}:{}: '{f}' is not a number ({})", path.display(), c + 1, columns[c]))?;
            if !v.is_finite() {
                return Err(anyhow!(
                    "{}:{line}:{}: '{f}' is not a finite number ({})",
                    path.display(),
                    c + 1,
                    columns[c]
                ));
            }
            row.push(v);
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(anyhow!("{}: no data rows", path.display()));
    }
    Ok(rows)
}

pub fn run(a: &IdentifyArgs) -> Result<()> {
    let t0 = std::time::Instant::now();
    let flux_map = match a.model.as_str() {
        "separable" => false,
        "flux-map" => true,
        m => return Err(anyhow!("--model {m}: expected separable or flux-map")),
    };
    let method = match (a.method.as_deref(), flux_map) {
        (None | Some("b" | "B"), false) => Method::B,
        (Some("a" | "A"), false) => Method::A,
        (Some(m), false) => return Err(anyhow!("--method {m}: expected a or b")),
        (Some(_), true) => return Err(anyhow!("--method chooses a separable fit; --model flux-map has none")),
        (None, true) => Method::A,
    };
    if flux_map && (a.harmonics.is_some() || a.poly.is_some()) {
        return Err(anyhow!("--harmonics and --poly are orders of the separable fit; --model flux-map has none"));
    }
    let geometry = match (a.teeth, a.pitch) {
        (Some(t), None) => Geometry::rotating(t, a.phases)?,
        (None, Some(p)) => Geometry::linear(p, a.phases)?,
        _ => return Err(anyhow!("give exactly one of --teeth (rotating) or --pitch (linear)")),
    };
    let flux = read_csv(&a.flux, &["position_rad", "time_s", "voltage_v", "current_a"], &[(0, "position_m")])?;
    let flux_rows: Vec<FluxRow> =
        flux.iter().map(|r| FluxRow { position: r[0], time_s: r[1], voltage_v: r[2], current_a: r[3] }).collect();
    let torque_rows: Vec<TorqueRow> = match &a.torque {
        Some(p) => read_csv(p, &["position_rad", "current_a", "torque_nm"], &[(0, "position_m"), (2, "force_n")])?
            .iter()
            .map(|r| TorqueRow { position: r[0], current_a: r[1], torque: r[2] })
            .collect(),
        None if method == Method::B && !flux_map => return Err(anyhow!("--method b needs --torque FILE")),
        None => Vec::new(),
    };
    if flux_map {
        return run_flux_map(a, &geometry, &flux_rows, &torque_rows, t0);
    }
    let method_name = if method == Method::A { "a" } else { "b" };
    let opts = IdentifyOptions {
        method,
        k: geometry.spatial_frequency(),
        resistance_ohm: a.resistance,
        harmonics: a.harmonics,
        poly: a.poly,
    };
    let spin = if a.json { None } else { crate::spinner("identifying") };
    let result = identify(&flux_rows, &torque_rows, &opts);
    if let Some(s) = spin {
        s.finish_and_clear();
    }
    let id = result.map_err(|e| {
        // Row indices from the library become CSV lines (header is line 1). A tooth count the data
        // contradict makes any fit meaningless: say so with the fit's error.
        let msg = relabel(&e.to_string(), &a.flux, a.torque.as_deref());
        let periodic = vr_drive::core::identify::flux_curves(&flux_rows, a.resistance)
            .map(|c| vr_drive::core::identify::periodicity_warnings(&c, geometry.period()))
            .unwrap_or_default();
        match periodic.first() {
            Some(p) => anyhow!("{msg}; and {p}"),
            None => anyhow!("{msg}"),
        }
    })?;
    let periodic = vr_drive::core::identify::periodicity_warnings(&id.curves, geometry.period());
    let seconds = t0.elapsed().as_secs_f64();
    // Fig. 10 at the aligned position (the curve nearest x = 0).
    let aligned = aligned_curve(&id.curves, geometry.period())?;
    let aligned_err = aligned_error(&id.model, aligned, a.resistance, None);
    let j = IdentifyJson {
        method: method_name.to_string(),
        r0: id.model.airgap().r0(),
        reluctance_cos: id.model.airgap().cos().to_vec(),
        iron_poly: id.model.iron().coeffs().to_vec(),
        torque_error_percent: id.torque_error_percent,
        torque_error_by_current: id.torque_error_by_current.clone(),
        current_error_percent: id.current_error_percent,
        aligned_current_error_percent: aligned_err,
        harmonics: id.harmonics,
        poly: id.poly,
        max_flux_wb: id.max_flux_wb,
        seconds,
    };
    let mut poor = periodic.clone();
    if j.torque_error_percent > 5.0 {
        poor.push(format!("the separable model's torque error is {:.1} % (above 5 %)", j.torque_error_percent));
    }
    if a.strict && !poor.is_empty() {
        return Err(anyhow!("{} (--strict)", poor.join("; ")));
    }
    for w in poor.iter().filter(|w| !w.starts_with("the separable model's torque error") || !periodic.is_empty()) {
        eprintln!("warning: {w}");
    }
    if j.torque_error_percent > 5.0 && periodic.is_empty() {
        eprintln!(
            "warning: the separable model's torque error is {:.1} % (above 5 %): this motor is not separable \
             (saturation changes the torque shape); identify its flux map instead: `vrd identify --model \
             flux-map` (with a campaign to a current peak, `vrd campaign --peak-current`)",
            j.torque_error_percent
        );
    }
    if let Some(out) = &a.out {
        let motor = Motor::new(MotorParams {
            name: format!("identified from {} (method {})", a.flux.display(), j.method),
            geometry,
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
        plot(&id, &torque_rows, aligned, &sim, geometry.period(), geometry.kind(), dir)?;
    }
    if a.json {
        println!("{}", with_inputs(&j, a)?);
    } else {
        println!("identified (method {}, L = {}, H = {}) in {:.3} s", j.method, j.harmonics, j.poly, seconds);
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

#[derive(Serialize)]
struct FluxMapJson {
    model: &'static str,
    positions: usize,
    current_levels: usize,
    top_current_a: f64,
    max_flux_wb: f64,
    torque_error_percent: Option<f64>,
    torque_error_by_current: Vec<(f64, f64)>,
    torque_points: usize,
    torque_points_left_out: usize,
    current_error_percent: f64,
    aligned_current_error_percent: f64,
    warnings: Vec<String>,
    seconds: f64,
}

/// `--model flux-map`: a tabulated motor straight from the flux curves, checked on the torque experiment.
fn run_flux_map(
    a: &IdentifyArgs,
    geometry: &Geometry,
    flux_rows: &[FluxRow],
    torque_rows: &[TorqueRow],
    t0: std::time::Instant,
) -> Result<()> {
    let mut o = FluxMapOptions::new(geometry.period(), a.resistance);
    o.current_levels = a.levels;
    let spin = if a.json { None } else { crate::spinner("identifying the flux map") };
    let result = identify_flux_map(flux_rows, torque_rows, &o);
    if let Some(s) = spin {
        s.finish_and_clear();
    }
    let id = result.map_err(|e| anyhow!("{}", relabel(&e.to_string(), &a.flux, a.torque.as_deref())))?;
    let seconds = t0.elapsed().as_secs_f64();
    let aligned = aligned_curve(&id.curves, geometry.period())?;
    let aligned_err = aligned_error(&id.model, aligned, a.resistance, Some(id.top_current_a));
    let j = FluxMapJson {
        model: "flux-map",
        positions: id.curves.len(),
        current_levels: a.levels,
        top_current_a: id.top_current_a,
        max_flux_wb: id.max_flux_wb,
        torque_error_percent: id.torque_error_percent.is_finite().then_some(id.torque_error_percent),
        torque_error_by_current: id.torque_error_by_current.clone(),
        torque_points: id.torque_points.0,
        torque_points_left_out: id.torque_points.1,
        current_error_percent: id.current_error_percent,
        aligned_current_error_percent: aligned_err,
        warnings: id.warnings.clone(),
        seconds,
    };
    let mut poor = vr_drive::core::identify::periodicity_warnings(&id.curves, geometry.period());
    if j.torque_error_percent.is_some_and(|e| e > 5.0) {
        poor.push(format!("the flux map's torque error is {:.1} % (above 5 %)", id.torque_error_percent));
    }
    if a.strict && !poor.is_empty() {
        return Err(anyhow!("{} (--strict)", poor.join("; ")));
    }
    let j = FluxMapJson { warnings: j.warnings.iter().cloned().chain(poor).collect(), ..j };
    for w in &j.warnings {
        eprintln!("warning: {w}");
    }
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
    if a.json {
        println!("{}", with_inputs(&j, a)?);
    } else {
        println!(
            "identified a flux map ({} positions x {} levels up to {:.3} A) in {:.3} s",
            j.positions, j.current_levels, j.top_current_a, seconds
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
        println!("  aligned, simulated {:.3} % (model integrated under the measured voltage)", aligned_err);
    }
    Ok(())
}

/// Fig. 10's figure: RMS of simulated less measured current at one position, percent of the largest
/// measured current; with `top`, over the samples within the model's data only.
fn aligned_error<M: MagneticModel>(model: &M, c: &FluxCurve, r: f64, top: Option<f64>) -> f64 {
    let sim = simulate_current(model, c, r);
    let keep = |k: &usize| top.map_or(true, |t| c.current_corrected_a[*k].abs() <= t);
    let idx: Vec<usize> = (0..sim.len()).filter(keep).collect();
    let mx = idx.iter().fold(0.0f64, |m, &k| m.max(c.current_a[k].abs()));
    let ss: f64 = idx.iter().map(|&k| (sim[k] - c.current_a[k]).powi(2)).sum();
    100.0 * (ss / idx.len().max(1) as f64).sqrt() / mx.max(1e-300)
}

/// The JSON of a result with the inputs it used.
fn with_inputs<T: Serialize>(j: &T, a: &IdentifyArgs) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(j)?;
    if let Some(o) = v.as_object_mut() {
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        o.insert(
            "inputs".into(),
            serde_json::json!({
                "flux": a.flux.display().to_string(), "torque": path(&a.torque), "model": a.model,
                "method": a.method, "levels": a.levels, "teeth": a.teeth, "pitch_m": a.pitch, "phases": a.phases,
                "resistance_ohm": a.resistance, "harmonics": a.harmonics, "poly": a.poly,
                "flux_limit_wb": a.flux_limit, "out": path(&a.out), "strict": a.strict,
            }),
        );
    }
    Ok(v)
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

/// The flux curve nearest alignment (x = 0 modulo the period): Fig. 10's.
fn aligned_curve(curves: &[FluxCurve], period: f64) -> Result<&FluxCurve> {
    curves
        .iter()
        .min_by(|p, q| dist(p.position, period).total_cmp(&dist(q.position, period)))
        .ok_or_else(|| anyhow!("no flux curves"))
}

fn dist(x: f64, period: f64) -> f64 {
    let r = x.rem_euclid(period);
    r.min(period - r)
}

fn relabel(msg: &str, flux: &Path, torque: Option<&Path>) -> String {
    // "flux row N" -> "FILE:LINE", "torque row N" -> "FILE:LINE".
    let mut out = msg.to_string();
    for (tag, file) in [("flux row ", Some(flux)), ("torque row ", torque)] {
        let Some(file) = file else { continue };
        if let Some(p) = out.find(tag) {
            let rest = &out[p + tag.len()..];
            let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
            if let Ok(n) = digits.parse::<usize>() {
                out = format!("{}{}:{}{}", &out[..p], file.display(), n + 2, &rest[digits.len()..]);
            }
        }
    }
    if !out.contains(&flux.display().to_string()) {
        out = format!("{}: {out}", flux.display());
    }
    out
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
