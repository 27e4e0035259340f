//! `identify`: fit a motor from locked-rotor measurements, as `vrd identify ... --json` (the same
//! CSV checks, the same fit calls, the same keys; the motor file `--out` and the plots stay with
//! `vrd`).

use std::path::{Path, PathBuf};

use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::Serialize;
use vr_drive::core::identify::{
    identify as fit_separable, identify_flux_map, simulate_current, FluxCurve, FluxMapOptions, FluxRow,
    IdentifyOptions, Method, TorqueRow,
};
use vr_drive::core::{Geometry, MagneticModel, PhaseGeometry};

use crate::{guard, json_to_py};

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

const MAX_CSV_BYTES: u64 = 512 << 20;

/// A measurement CSV whose header must be exactly `columns` (with the alternatives `alts`), as
/// `vrd identify` reads it (the same messages).
fn read_csv(path: &Path, columns: &[&str], alts: &[(usize, &str)]) -> Result<Vec<Vec<f64>>, String> {
    let text = vr_drive::tables::read_limited(path, MAX_CSV_BYTES).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let header = rdr.headers().map_err(|e| format!("{}: cannot read the header: {e}", path.display()))?.clone();
    if header.len() != columns.len() {
        return Err(format!(
            "{}:1: expected the columns {}, found {}",
            path.display(),
            columns.join(","),
            header.iter().collect::<Vec<_>>().join(",")
        ));
    }
    for (c, (want, got)) in columns.iter().zip(header.iter()).enumerate() {
        let ok = *want == got || alts.iter().any(|(k, a)| *k == c && *a == got);
        if !ok {
            return Err(format!("{}:1:{}: expected column '{want}', found '{got}'", path.display(), c + 1));
        }
    }
    let mut rows = Vec::new();
    for (n, rec) in rdr.records().enumerate() {
        let line = n + 2;
        let rec = rec.map_err(|e| format!("{}:{line}: {e}", path.display()))?;
        if rec.len() != columns.len() {
            return Err(format!("{}:{line}: expected {} fields, found {}", path.display(), columns.len(), rec.len()));
        }
        let mut row = Vec::with_capacity(columns.len());
        for (c, f) in rec.iter().enumerate() {
            let v: f64 = f
                .parse()
                .map_err(|_| format!("{}:{line}:{}: '{f}' is not a number ({})", path.display(), c + 1, columns[c]))?;
            if !v.is_finite() {
                return Err(format!(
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
        return Err(format!("{}: no data rows", path.display()));
    }
    Ok(rows)
}

fn aligned_error<M: MagneticModel>(model: &M, c: &FluxCurve, r: f64, top: Option<f64>) -> f64 {
    let sim = simulate_current(model, c, r);
    let keep = |k: &usize| top.map_or(true, |t| c.current_corrected_a[*k].abs() <= t);
    let idx: Vec<usize> = (0..sim.len()).filter(keep).collect();
    let mx = idx.iter().fold(0.0f64, |m, &k| m.max(c.current_a[k].abs()));
    let ss: f64 = idx.iter().map(|&k| (sim[k] - c.current_a[k]).powi(2)).sum();
    100.0 * (ss / idx.len().max(1) as f64).sqrt() / mx.max(1e-300)
}

fn aligned_curve(curves: &[FluxCurve], period: f64) -> Result<&FluxCurve, String> {
    let dist = |x: f64| {
        let r = x.rem_euclid(period);
        r.min(period - r)
    };
    curves.iter().min_by(|p, q| dist(p.position).total_cmp(&dist(q.position))).ok_or_else(|| "no flux curves".into())
}

fn relabel(msg: &str, flux: &Path, torque: Option<&Path>) -> String {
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

/// The arguments of `vrd identify`.
struct Args {
    flux: PathBuf,
    torque: Option<PathBuf>,
    model: String,
    method: Option<String>,
    levels: usize,
    teeth: Option<u32>,
    pitch: Option<f64>,
    phases: u32,
    resistance: f64,
    harmonics: Option<usize>,
    poly: Option<usize>,
    flux_limit: Option<f64>,
    strict: bool,
}

fn run(a: &Args) -> Result<serde_json::Value, String> {
    let t0 = std::time::Instant::now();
    let flux_map = match a.model.as_str() {
        "separable" => false,
        "flux-map" => true,
        m => return Err(format!("--model {m}: expected separable or flux-map")),
    };
    let method = match (a.method.as_deref(), flux_map) {
        (None | Some("b" | "B"), false) => Method::B,
        (Some("a" | "A"), false) => Method::A,
        (Some(m), false) => return Err(format!("--method {m}: expected a or b")),
        (Some(_), true) => return Err("--method chooses a separable fit; --model flux-map has none".into()),
        (None, true) => Method::A,
    };
    if flux_map && (a.harmonics.is_some() || a.poly.is_some()) {
        return Err("--harmonics and --poly are orders of the separable fit; --model flux-map has none".into());
    }
    let geometry = match (a.teeth, a.pitch) {
        (Some(t), None) => Geometry::rotating(t, a.phases).map_err(|e| e.to_string())?,
        (None, Some(p)) => Geometry::linear(p, a.phases).map_err(|e| e.to_string())?,
        _ => return Err("give exactly one of --teeth (rotating) or --pitch (linear)".into()),
    };
    let flux = read_csv(&a.flux, &["position_rad", "time_s", "voltage_v", "current_a"], &[(0, "position_m")])?;
    let flux_rows: Vec<FluxRow> =
        flux.iter().map(|r| FluxRow { position: r[0], time_s: r[1], voltage_v: r[2], current_a: r[3] }).collect();
    let torque_rows: Vec<TorqueRow> = match &a.torque {
        Some(p) => read_csv(p, &["position_rad", "current_a", "torque_nm"], &[(0, "position_m"), (2, "force_n")])?
            .iter()
            .map(|r| TorqueRow { position: r[0], current_a: r[1], torque: r[2] })
            .collect(),
        None if method == Method::B && !flux_map => return Err("--method b needs --torque FILE".into()),
        None => Vec::new(),
    };
    let mut j = if flux_map {
        let mut o = FluxMapOptions::new(geometry.period(), a.resistance);
        o.current_levels = a.levels;
        let id = identify_flux_map(&flux_rows, &torque_rows, &o)
            .map_err(|e| relabel(&e.to_string(), &a.flux, a.torque.as_deref()))?;
        let seconds = t0.elapsed().as_secs_f64();
        let aligned = aligned_curve(&id.curves, geometry.period())?;
        let aligned_err = aligned_error(&id.model, aligned, a.resistance, Some(id.top_current_a));
        let mut poor = vr_drive::core::identify::periodicity_warnings(&id.curves, geometry.period());
        let torque_error = id.torque_error_percent.is_finite().then_some(id.torque_error_percent);
        if torque_error.is_some_and(|e| e > 5.0) {
            poor.push(format!("the flux map's torque error is {:.1} % (above 5 %)", id.torque_error_percent));
        }
        if a.strict && !poor.is_empty() {
            return Err(format!("{} (--strict)", poor.join("; ")));
        }
        let j = FluxMapJson {
            model: "flux-map",
            positions: id.curves.len(),
            current_levels: a.levels,
            top_current_a: id.top_current_a,
            max_flux_wb: id.max_flux_wb,
            torque_error_percent: torque_error,
            torque_error_by_current: id.torque_error_by_current.clone(),
            torque_points: id.torque_points.0,
            torque_points_left_out: id.torque_points.1,
            current_error_percent: id.current_error_percent,
            aligned_current_error_percent: aligned_err,
            warnings: id.warnings.iter().cloned().chain(poor).collect(),
            seconds,
        };
        serde_json::to_value(&j).map_err(|e| e.to_string())?
    } else {
        let opts = IdentifyOptions {
            method,
            k: geometry.spatial_frequency(),
            resistance_ohm: a.resistance,
            harmonics: a.harmonics,
            poly: a.poly,
        };
        let id = fit_separable(&flux_rows, &torque_rows, &opts).map_err(|e| {
            let msg = relabel(&e.to_string(), &a.flux, a.torque.as_deref());
            let periodic = vr_drive::core::identify::flux_curves(&flux_rows, a.resistance)
                .map(|c| vr_drive::core::identify::periodicity_warnings(&c, geometry.period()))
                .unwrap_or_default();
            match periodic.first() {
                Some(p) => format!("{msg}; and {p}"),
                None => msg,
            }
        })?;
        let periodic = vr_drive::core::identify::periodicity_warnings(&id.curves, geometry.period());
        let seconds = t0.elapsed().as_secs_f64();
        let aligned = aligned_curve(&id.curves, geometry.period())?;
        let j = IdentifyJson {
            method: if method == Method::A { "a" } else { "b" }.to_string(),
            r0: id.model.airgap().r0(),
            reluctance_cos: id.model.airgap().cos().to_vec(),
            iron_poly: id.model.iron().coeffs().to_vec(),
            torque_error_percent: id.torque_error_percent,
            torque_error_by_current: id.torque_error_by_current.clone(),
            current_error_percent: id.current_error_percent,
            aligned_current_error_percent: aligned_error(&id.model, aligned, a.resistance, None),
            harmonics: id.harmonics,
            poly: id.poly,
            max_flux_wb: id.max_flux_wb,
            seconds,
        };
        let mut poor = periodic;
        if j.torque_error_percent > 5.0 {
            poor.push(format!("the separable model's torque error is {:.1} % (above 5 %)", j.torque_error_percent));
        }
        if a.strict && !poor.is_empty() {
            return Err(format!("{} (--strict)", poor.join("; ")));
        }
        serde_json::to_value(&j).map_err(|e| e.to_string())?
    };
    if let Some(o) = j.as_object_mut() {
        let path = |p: &Option<PathBuf>| p.as_ref().map(|p| p.display().to_string());
        o.insert(
            "inputs".into(),
            serde_json::json!({
                "flux": a.flux.display().to_string(), "torque": path(&a.torque), "model": a.model,
                "method": a.method, "levels": a.levels, "teeth": a.teeth, "pitch_m": a.pitch, "phases": a.phases,
                "resistance_ohm": a.resistance, "harmonics": a.harmonics, "poly": a.poly,
                "flux_limit_wb": a.flux_limit, "out": None::<String>, "strict": a.strict,
            }),
        );
    }
    Ok(j)
}

/// Fit a motor from locked-rotor measurements, as `vrd identify --json` with the same options
/// (`flux` and `torque` are the CSV files of the flux and torque experiments; `method` "a" or "b";
/// `model` "separable" or "flux-map"; exactly one of `teeth` and `pitch`). Returns that dict.
#[pyfunction]
#[pyo3(signature = (flux, torque = None, method = None, teeth = None, pitch = None, phases = 3, resistance = None,
                    harmonics = None, poly = None, model = "separable", levels = 20, flux_limit = None, strict = false))]
#[allow(clippy::too_many_arguments)]
pub fn identify<'py>(
    py: Python<'py>,
    flux: PathBuf,
    torque: Option<PathBuf>,
    method: Option<String>,
    teeth: Option<u32>,
    pitch: Option<f64>,
    phases: u32,
    resistance: Option<f64>,
    harmonics: Option<usize>,
    poly: Option<usize>,
    model: &str,
    levels: usize,
    flux_limit: Option<f64>,
    strict: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let resistance = resistance.ok_or_else(|| {
        pyo3::exceptions::PyTypeError::new_err("identify(): missing the winding resistance: resistance=R (Ω)")
    })?;
    let a = Args {
        flux,
        torque,
        model: model.to_string(),
        method,
        levels,
        teeth,
        pitch,
        phases,
        resistance,
        harmonics,
        poly,
        flux_limit,
        strict,
    };
    let j = py.detach(|| guard("identify", || run(&a)))?;
    Ok(json_to_py(py, &j)?.cast_into::<PyDict>()?)
}
