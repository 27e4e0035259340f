//! `vrd identify`: fit F and R from locked-rotor measurements (CSV at the edge, the fit in vr-core).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use serde::Serialize;
use vr_drive::core::file::MotorFile;
use vr_drive::core::identify::{
    identify, simulate_current, FluxRow, Identification, IdentifyOptions, Method, TorqueRow,
};
use vr_drive::core::{Geometry, MagneticModel, Mechanics, Motor, MotorParams, PhaseGeometry};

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
    /// a (current and flux, III-A) or b (also torque, III-B).
    #[arg(long, default_value = "b")]
    pub method: String,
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

/// Read a CSV whose header must be exactly `columns` (the first may also be `alt_first`, the last `alt_last`).
fn read_csv(path: &Path, columns: &[&str], alts: &[(usize, &str)]) -> Result<Vec<Vec<f64>>> {
    let mut rdr = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("cannot read {}", path.display()))?;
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
    let method = match a.method.as_str() {
        "a" | "A" => Method::A,
        "b" | "B" => Method::B,
        m => return Err(anyhow!("--method {m}: expected a or b")),
    };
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
        None if method == Method::B => return Err(anyhow!("--method b needs --torque FILE")),
        None => Vec::new(),
    };
    let opts = IdentifyOptions {
        method,
        k: geometry.spatial_frequency(),
        resistance_ohm: a.resistance,
        harmonics: a.harmonics,
        poly: a.poly,
    };
    let id = identify(&flux_rows, &torque_rows, &opts).map_err(|e| {
        // Row indices from the library become CSV lines (header is line 1).
        anyhow!("{}", relabel(&e.to_string(), &a.flux, a.torque.as_deref()))
    })?;
    let seconds = t0.elapsed().as_secs_f64();
    // Fig. 10 at the aligned position (the curve nearest x = 0).
    let aligned = id
        .curves
        .iter()
        .min_by(|p, q| dist(p.position, geometry.period()).total_cmp(&dist(q.position, geometry.period())))
        .ok_or_else(|| anyhow!("no flux curves"))?;
    let sim = simulate_current(&id.model, aligned, a.resistance);
    let mx = aligned.current_a.iter().fold(0.0f64, |m, i| m.max(i.abs()));
    let rms = (sim.iter().zip(&aligned.current_a).map(|(s, m)| (s - m).powi(2)).sum::<f64>() / sim.len() as f64).sqrt();
    let aligned_err = 100.0 * rms / mx.max(1e-300);
    let j = IdentifyJson {
        method: a.method.to_lowercase(),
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
    if j.torque_error_percent > 5.0 {
        eprintln!(
            "warning: the separable model's torque error is {:.1} % (above 5 %): this motor is not separable \
             (saturation changes the torque shape); use its flux map instead (a Tabulated motor file, \
             CONTRACT.md \"Flux-map motors\")",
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
        std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))?;
    }
    if let Some(dir) = &a.plot {
        plot(&id, &torque_rows, aligned, &sim, geometry.period(), dir)?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&j)?);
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

/// Every identification plot, with the Fig. 10 simulation at the curve nearest alignment.
pub fn plot_all(id: &Identification, torque: &[TorqueRow], resistance_ohm: f64, period: f64, dir: &Path) -> Result<()> {
    let aligned = id
        .curves
        .iter()
        .min_by(|p, q| dist(p.position, period).total_cmp(&dist(q.position, period)))
        .ok_or_else(|| anyhow!("no flux curves"))?;
    let sim = simulate_current(&id.model, aligned, resistance_ohm);
    plot(id, torque, aligned, &sim, period, dir)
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
    aligned: &vr_drive::core::identify::FluxCurve,
    sim: &[f64],
    period: f64,
    dir: &Path,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let m = &id.model;
    // Fig. 6: flux against current at each position (every third curve for legibility).
    let series = id
        .curves
        .iter()
        .step_by((id.curves.len() / 6).max(1))
        .map(|c| Series {
            label: format!("x = {:.4}", c.position),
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
                x_label: "position".into(),
                y_label: "A/Wb".into(),
                series: panel_r,
            },
            Panel {
                title: "dR/dx".into(),
                x_label: "position".into(),
                y_label: "A/Wb per unit".into(),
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
                x_label: "position".into(),
                y_label: "torque".into(),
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
            title: format!("current under the measured voltage at x = {}", aligned.position),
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
