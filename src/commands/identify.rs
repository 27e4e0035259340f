//! `vrd identify`: fit a motor from locked-rotor measurements (the paper's Sections III and VI), the
//! separable `i = F(Phi) + R(x) Phi` (method a, eqs. (15)-(18); method b with the torque too) or a
//! flux map `Phi(x, i)` straight from the flux curves (eq. (37)). The measurement CSVs are read here
//! (the header checked by name, every field a finite number); the motor file of `--out` and the
//! plots are the command line's.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use vr_core::identify::{
    flux_curves, identify as fit_separable, identify_flux_map, periodicity_warnings, simulate_current, FluxCurve,
    FluxMapIdentification, FluxMapOptions, FluxRow, Identification, IdentifyOptions, Method, TorqueRow,
};
use vr_core::{CoreError, Geometry, MagneticModel, PhaseGeometry};

use super::{CommandError, Result};

/// The options of `vrd identify` that the fit and its figures depend on (the Python `identify`'s
/// keywords), with `vrd`'s defaults ([`IdentifyRequest::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifyRequest {
    /// Flux experiment CSV: `position_rad` (or `position_m`), `time_s`, `voltage_v`, `current_a`.
    pub flux: PathBuf,
    /// Torque experiment CSV: `position_rad` (or `position_m`), `current_a`, `torque_nm` (or `force_n`).
    pub torque: Option<PathBuf>,
    /// `separable` or `flux-map`.
    pub model: String,
    /// The separable fit's method, `a` or `b` (default b).
    pub method: Option<String>,
    /// Flux map: current levels above 0 A.
    pub levels: usize,
    /// Rotor teeth (a rotating motor).
    pub teeth: Option<u32>,
    /// Tooth pitch (m; a linear motor).
    pub pitch_m: Option<f64>,
    /// Phases.
    pub phases: u32,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// Harmonics L of the separable fit (default: chosen by BIC).
    pub harmonics: Option<usize>,
    /// Polynomial order H of the separable fit (default: chosen by BIC among monotone fits).
    pub poly: Option<usize>,
    /// The flux limit of a motor file written from the fit (default: the largest measured flux).
    pub flux_limit_wb: Option<f64>,
    /// A poor fit (torque error above 5 %, a tooth count the data contradict) is an error.
    pub strict: bool,
}

impl IdentifyRequest {
    /// A separable fit (method b) of the flux experiment `flux` with `vrd`'s defaults: 3 phases, 20
    /// flux-map levels, no teeth or pitch yet, the resistance still to give.
    pub fn new(flux: impl Into<PathBuf>) -> Self {
        IdentifyRequest {
            flux: flux.into(),
            torque: None,
            model: "separable".into(),
            method: None,
            levels: 20,
            teeth: None,
            pitch_m: None,
            phases: 3,
            resistance_ohm: f64::NAN,
            harmonics: None,
            poly: None,
            flux_limit_wb: None,
            strict: false,
        }
    }

    /// `inputs` of the JSON: these options, and `out`, the motor file written (the command line's).
    pub fn inputs_json(&self, out: Option<&Path>) -> serde_json::Value {
        let path = |p: Option<&Path>| p.map(|p| p.display().to_string());
        serde_json::json!({
            "flux": self.flux.display().to_string(), "torque": path(self.torque.as_deref()), "model": self.model,
            "method": self.method, "levels": self.levels, "teeth": self.teeth, "pitch_m": self.pitch_m,
            "phases": self.phases, "resistance_ohm": self.resistance_ohm, "harmonics": self.harmonics,
            "poly": self.poly, "flux_limit_wb": self.flux_limit_wb, "out": path(out), "strict": self.strict,
        })
    }
}

/// Which model a request fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitKind {
    /// The separable model by this method.
    Separable(Method),
    /// A flux map.
    FluxMap,
}

/// A request checked and its measurements read: what [`Measurements::fit`] fits.
#[derive(Debug, Clone)]
pub struct Measurements {
    /// The model and method.
    pub kind: FitKind,
    /// The motor's geometry (`teeth` or `pitch_m`, and `phases`).
    pub geometry: Geometry,
    /// The flux experiment's rows.
    pub flux_rows: Vec<FluxRow>,
    /// The torque experiment's rows (none without `torque`).
    pub torque_rows: Vec<TorqueRow>,
    started: Instant,
}

/// Largest measurement CSV read (bytes): 512 MB is some 13 million samples, hundreds of times a
/// real campaign.
const MAX_CSV_BYTES: u64 = 512 << 20;

/// An error of the measurement file `path`, `FILE: ...` (or `FILE:LINE:...` when `at` begins with the place).
fn csv_err(path: &Path, at: String) -> CommandError {
    let sep = if at.starts_with(|c: char| c.is_ascii_digit()) { ":" } else { ": " };
    CommandError::Core(CoreError::InFile(format!("{}{sep}{at}", path.display())))
}

/// Read a measurement CSV whose header must be exactly `columns`, column `k` also `alt` for each
/// `(k, alt)` of `alts`; every field a finite number. Errors name the file, line and column.
pub fn read_measurement_csv(path: &Path, columns: &[&str], alts: &[(usize, &str)]) -> Result<Vec<Vec<f64>>> {
    let text = crate::tables::read_limited(path, MAX_CSV_BYTES).map_err(|e| csv_err(path, e))?;
    let mut rdr = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    let header = rdr.headers().map_err(|e| csv_err(path, format!("cannot read the header: {e}")))?.clone();
    if header.len() != columns.len() {
        let found = header.iter().collect::<Vec<_>>().join(",");
        return Err(csv_err(path, format!("1: expected the columns {}, found {found}", columns.join(","))));
    }
    for (c, (want, got)) in columns.iter().zip(header.iter()).enumerate() {
        if !(*want == got || alts.iter().any(|(k, a)| *k == c && *a == got)) {
            return Err(csv_err(path, format!("1:{}: expected column '{want}', found '{got}'", c + 1)));
        }
    }
    let mut rows = Vec::new();
    for (n, rec) in rdr.records().enumerate() {
        let line = n + 2;
        let rec = rec.map_err(|e| csv_err(path, format!("{line}: {e}")))?;
        if rec.len() != columns.len() {
            return Err(csv_err(path, format!("{line}: expected {} fields, found {}", columns.len(), rec.len())));
        }
        let mut row = Vec::with_capacity(columns.len());
        for (c, f) in rec.iter().enumerate() {
            let at = |what: &str| csv_err(path, format!("{line}:{}: '{f}' is not {what} ({})", c + 1, columns[c]));
            let v: f64 = f.parse().map_err(|_| at("a number"))?;
            if !v.is_finite() {
                return Err(at("a finite number"));
            }
            row.push(v);
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(csv_err(path, "no data rows".into()));
    }
    Ok(rows)
}

/// Check the options of `r` (as `vrd identify` does, with its messages) and read the measurements.
pub fn read_measurements(r: &IdentifyRequest) -> Result<Measurements> {
    let started = Instant::now();
    let flux_map = match r.model.as_str() {
        "separable" => false,
        "flux-map" => true,
        m => return Err(CommandError::option("--model", format!("--model {m}: expected separable or flux-map"))),
    };
    let kind = match (r.method.as_deref(), flux_map) {
        (None | Some("b" | "B"), false) => FitKind::Separable(Method::B),
        (Some("a" | "A"), false) => FitKind::Separable(Method::A),
        (Some(m), false) => return Err(CommandError::option("--method", format!("--method {m}: expected a or b"))),
        (Some(_), true) => {
            return Err(CommandError::option("--method", "--method chooses a separable fit; --model flux-map has none"))
        }
        (None, true) => FitKind::FluxMap,
    };
    if flux_map && (r.harmonics.is_some() || r.poly.is_some()) {
        let option = if r.harmonics.is_some() { "--harmonics" } else { "--poly" };
        return Err(CommandError::option(
            option,
            "--harmonics and --poly are orders of the separable fit; --model flux-map has none",
        ));
    }
    let geometry = match (r.teeth, r.pitch_m) {
        (Some(t), None) => Geometry::rotating(t, r.phases)?,
        (None, Some(p)) => Geometry::linear(p, r.phases)?,
        _ => return Err(CommandError::option("--teeth", "give exactly one of --teeth (rotating) or --pitch (linear)")),
    };
    let flux =
        read_measurement_csv(&r.flux, &["position_rad", "time_s", "voltage_v", "current_a"], &[(0, "position_m")])?;
    let flux_rows =
        flux.iter().map(|r| FluxRow { position: r[0], time_s: r[1], voltage_v: r[2], current_a: r[3] }).collect();
    let torque_rows = match &r.torque {
        Some(p) => {
            read_measurement_csv(p, &["position_rad", "current_a", "torque_nm"], &[(0, "position_m"), (2, "force_n")])?
                .iter()
                .map(|r| TorqueRow { position: r[0], current_a: r[1], torque: r[2] })
                .collect()
        }
        None if kind == FitKind::Separable(Method::B) => {
            return Err(CommandError::option("--torque", "--method b needs --torque FILE"))
        }
        None => Vec::new(),
    };
    Ok(Measurements { kind, geometry, flux_rows, torque_rows, started })
}

/// The figures of a separable fit: the JSON of `vrd identify --json` (less `inputs`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeparableFigures {
    /// `a` or `b`.
    pub method: String,
    /// `R°`'s mean (A/Wb).
    pub r0: f64,
    /// `R_1..R_L`, the cosine coefficients of `R(x)` (A/Wb).
    pub reluctance_cos: Vec<f64>,
    /// `F_1..F_H`, the odd polynomial `F(Phi)` (A/Wb^h).
    pub iron_poly: Vec<f64>,
    /// RMS torque error, percent of the largest measured |T|.
    pub torque_error_percent: f64,
    /// The same per current level: (A, %).
    pub torque_error_by_current: Vec<(f64, f64)>,
    /// RMS current error of the model at the measured flux, percent.
    pub current_error_percent: f64,
    /// Fig. 10: the current under the measured voltage at the curve nearest alignment, simulated
    /// less measured, RMS percent of the largest measured current.
    pub aligned_current_error_percent: f64,
    /// L.
    pub harmonics: usize,
    /// H.
    pub poly: usize,
    /// The largest measured flux (Wb).
    pub max_flux_wb: f64,
    /// Wall time of reading and fitting (s).
    pub seconds: f64,
}

/// The figures of a flux-map fit: the JSON of `vrd identify --model flux-map --json` (less `inputs`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FluxMapFigures {
    /// `flux-map`.
    pub model: &'static str,
    /// Blocked positions (flux curves).
    pub positions: usize,
    /// Current levels of the table above 0 A.
    pub current_levels: usize,
    /// The table's top current: the largest measured at every position (A).
    pub top_current_a: f64,
    /// The largest measured flux (Wb).
    pub max_flux_wb: f64,
    /// RMS torque error against the torque experiment, percent (`None`: no sample within the table).
    pub torque_error_percent: Option<f64>,
    /// The same per current level: (A, %).
    pub torque_error_by_current: Vec<(f64, f64)>,
    /// Torque samples compared.
    pub torque_points: usize,
    /// Torque samples above the table's current, left out.
    pub torque_points_left_out: usize,
    /// RMS current error of the model at the measured flux, percent.
    pub current_error_percent: f64,
    /// Fig. 10's figure over the samples within the table.
    pub aligned_current_error_percent: f64,
    /// What the fit and the checks noticed (`vrd` prints each as a warning).
    pub warnings: Vec<String>,
    /// Wall time of reading and fitting (s).
    pub seconds: f64,
}

/// A fit and its figures.
#[derive(Debug, Clone)]
pub enum Fitted {
    /// The separable model.
    Separable {
        /// The identification (model, curves, samples).
        id: Box<Identification>,
        /// Its figures.
        figures: SeparableFigures,
    },
    /// A flux map.
    FluxMap {
        /// The identification (model, table, curves).
        id: Box<FluxMapIdentification>,
        /// Its figures.
        figures: FluxMapFigures,
    },
}

/// What [`Measurements::fit`] gives: the fit, and the warnings `vrd` prints (`warning: ...`).
#[derive(Debug, Clone)]
pub struct Identified {
    /// The fit and its figures.
    pub fitted: Fitted,
    /// Poor-fit warnings: a tooth count the data contradict, a torque error above 5 % (for a flux
    /// map, the figures' own `warnings`).
    pub warnings: Vec<String>,
}

impl Identified {
    /// The flux curves, one per blocked position.
    pub fn curves(&self) -> &[FluxCurve] {
        match &self.fitted {
            Fitted::Separable { id, .. } => &id.curves,
            Fitted::FluxMap { id, .. } => &id.curves,
        }
    }

    /// The JSON object of `vrd identify --json`: the figures, and `inputs` ([`IdentifyRequest::inputs_json`]).
    pub fn json(&self, r: &IdentifyRequest, out: Option<&Path>) -> serde_json::Value {
        let mut v = match &self.fitted {
            Fitted::Separable { figures, .. } => serde_json::to_value(figures),
            Fitted::FluxMap { figures, .. } => serde_json::to_value(figures),
        }
        .unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("inputs".into(), r.inputs_json(out));
        }
        v
    }
}

/// The flux curve nearest alignment (x = 0 modulo the period): Fig. 10's.
pub fn aligned_curve(curves: &[FluxCurve], period: f64) -> Result<&FluxCurve> {
    let dist = |x: f64| {
        let r = x.rem_euclid(period);
        r.min(period - r)
    };
    curves
        .iter()
        .min_by(|p, q| dist(p.position).total_cmp(&dist(q.position)))
        .ok_or_else(|| CommandError::Core(CoreError::InFile("no flux curves".into())))
}

/// Fig. 10's figure: RMS of simulated less measured current at one position, percent of the largest
/// measured current; with `top`, over the samples within the model's data only.
pub fn aligned_error<M: MagneticModel>(model: &M, c: &FluxCurve, resistance_ohm: f64, top: Option<f64>) -> f64 {
    let sim = simulate_current(model, c, resistance_ohm);
    let keep = |k: &usize| top.map_or(true, |t| c.current_corrected_a[*k].abs() <= t);
    let idx: Vec<usize> = (0..sim.len()).filter(keep).collect();
    let mx = idx.iter().fold(0.0f64, |m, &k| m.max(c.current_a[k].abs()));
    let ss: f64 = idx.iter().map(|&k| (sim[k] - c.current_a[k]).powi(2)).sum();
    100.0 * (ss / idx.len().max(1) as f64).sqrt() / mx.max(1e-300)
}

/// A fit's message with its rows as CSV lines: "flux row N" becomes `FLUX:LINE` (the header is line
/// 1), "torque row N" `TORQUE:LINE`; a message that names no file is prefixed with the flux file.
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

/// "... (--strict)": the poor-fit warnings as the error of a strict request.
fn strict_error(poor: &[String]) -> CommandError {
    CommandError::option("--strict", format!("{} (--strict)", poor.join("; ")))
}

impl Measurements {
    /// Fit the measurements as `r` asks (`r` is the request they were read for): the figures, and
    /// the poor-fit warnings (with `r.strict`, an error instead).
    pub fn fit(&self, r: &IdentifyRequest) -> Result<Identified> {
        let period = self.geometry.period();
        let file_err = |msg: String| CommandError::Core(CoreError::InFile(msg));
        match self.kind {
            FitKind::FluxMap => {
                let mut o = FluxMapOptions::new(period, r.resistance_ohm);
                o.current_levels = r.levels;
                let id = identify_flux_map(&self.flux_rows, &self.torque_rows, &o)
                    .map_err(|e| file_err(relabel(&e.to_string(), &r.flux, r.torque.as_deref())))?;
                let seconds = self.started.elapsed().as_secs_f64();
                let aligned = aligned_curve(&id.curves, period)?;
                let aligned_err = aligned_error(&id.model, aligned, r.resistance_ohm, Some(id.top_current_a));
                let mut poor = periodicity_warnings(&id.curves, period);
                let torque_error = id.torque_error_percent.is_finite().then_some(id.torque_error_percent);
                if torque_error.is_some_and(|e| e > 5.0) {
                    poor.push(format!("the flux map's torque error is {:.1} % (above 5 %)", id.torque_error_percent));
                }
                if r.strict && !poor.is_empty() {
                    return Err(strict_error(&poor));
                }
                let figures = FluxMapFigures {
                    model: "flux-map",
                    positions: id.curves.len(),
                    current_levels: r.levels,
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
                let warnings = figures.warnings.clone();
                Ok(Identified { fitted: Fitted::FluxMap { id: Box::new(id), figures }, warnings })
            }
            FitKind::Separable(method) => {
                let opts = IdentifyOptions {
                    method,
                    k: self.geometry.spatial_frequency(),
                    resistance_ohm: r.resistance_ohm,
                    harmonics: r.harmonics,
                    poly: r.poly,
                };
                let id = fit_separable(&self.flux_rows, &self.torque_rows, &opts).map_err(|e| {
                    // A tooth count the data contradict makes any fit meaningless: say so with the fit's error.
                    let msg = relabel(&e.to_string(), &r.flux, r.torque.as_deref());
                    let periodic = flux_curves(&self.flux_rows, r.resistance_ohm)
                        .map(|c| periodicity_warnings(&c, period))
                        .unwrap_or_default();
                    file_err(match periodic.first() {
                        Some(p) => format!("{msg}; and {p}"),
                        None => msg,
                    })
                })?;
                let periodic = periodicity_warnings(&id.curves, period);
                let seconds = self.started.elapsed().as_secs_f64();
                let aligned = aligned_curve(&id.curves, period)?;
                let figures = SeparableFigures {
                    method: if method == Method::A { "a" } else { "b" }.to_string(),
                    r0: id.model.airgap().r0(),
                    reluctance_cos: id.model.airgap().cos().to_vec(),
                    iron_poly: id.model.iron().coeffs().to_vec(),
                    torque_error_percent: id.torque_error_percent,
                    torque_error_by_current: id.torque_error_by_current.clone(),
                    current_error_percent: id.current_error_percent,
                    aligned_current_error_percent: aligned_error(&id.model, aligned, r.resistance_ohm, None),
                    harmonics: id.harmonics,
                    poly: id.poly,
                    max_flux_wb: id.max_flux_wb,
                    seconds,
                };
                let torque_poor = figures.torque_error_percent > 5.0;
                let short =
                    format!("the separable model's torque error is {:.1} % (above 5 %)", figures.torque_error_percent);
                if r.strict && (torque_poor || !periodic.is_empty()) {
                    let poor: Vec<String> = periodic.iter().cloned().chain(torque_poor.then_some(short)).collect();
                    return Err(strict_error(&poor));
                }
                // With a tooth count the data contradict, the torque error is its consequence and
                // said briefly; alone, it means the motor is not separable, and what to do instead.
                let warnings = if !periodic.is_empty() {
                    periodic.into_iter().chain(torque_poor.then_some(short)).collect()
                } else if torque_poor {
                    vec![format!(
                        "the separable model's torque error is {:.1} % (above 5 %): this motor is not separable \
                         (saturation changes the torque shape); identify its flux map instead: `vrd identify \
                         --model flux-map` (with a campaign to a current peak, `vrd campaign --peak-current`)",
                        figures.torque_error_percent
                    )]
                } else {
                    Vec::new()
                };
                Ok(Identified { fitted: Fitted::Separable { id: Box::new(id), figures }, warnings })
            }
        }
    }
}

/// Check `r`, read its measurements and fit them: [`read_measurements`] then [`Measurements::fit`].
pub fn identify(r: &IdentifyRequest) -> Result<Identified> {
    read_measurements(r)?.fit(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use vr_core::identify::{campaign, CampaignOptions};
    use vr_core::{Magnetics, Motor};

    fn root() -> &'static Path {
        Path::new(env!("CARGO_MANIFEST_DIR"))
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("vr-drive-identify-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A noise-free locked-rotor campaign of `motor` written as the shared campaigns are: the flux and
    /// torque experiment CSVs in `dir`.
    fn write_campaign(motor: &Motor<Magnetics>, o: &CampaignOptions, dir: &Path) -> (PathBuf, PathBuf) {
        let (flux, torque) = campaign(motor.magnetics(), motor.period(), motor.resistance_ohm(), o).unwrap();
        let mut f = String::from("position_rad,time_s,voltage_v,current_a\n");
        for r in &flux {
            f += &format!("{},{},{},{}\n", r.position, r.time_s, r.voltage_v, r.current_a);
        }
        let mut t = String::from("position_rad,current_a,torque_nm\n");
        for r in &torque {
            t += &format!("{},{},{}\n", r.position, r.current_a, r.torque);
        }
        let (fp, tp) = (dir.join("flux_experiment.csv"), dir.join("torque_experiment.csv"));
        std::fs::write(&fp, f).unwrap();
        std::fs::write(&tp, t).unwrap();
        (fp, tp)
    }

    fn noise_free(positions: usize) -> CampaignOptions {
        CampaignOptions {
            flux_positions: positions,
            torque_positions: 2 * positions,
            voltage_noise_v: 0.0,
            current_noise_a: 0.0,
            current_offset_a: 0.0,
            torque_noise: (0.0, 0.0),
            ..Default::default()
        }
    }

    /// The RS-1410's own campaign, fitted by method b, gives back its current `i(x, Phi)` over a step
    /// and the flux range (to 1 % of the largest current there), and the JSON names what was asked.
    #[test]
    fn the_separable_fit_of_a_noise_free_rs1410_campaign_is_the_motor() {
        let motor = crate::tables::load_motor(&root().join("crates/vr-rs1410/rs1410.ron")).unwrap();
        let dir = scratch("rs1410");
        let (flux, torque) = write_campaign(&motor, &noise_free(12), &dir);
        let r = IdentifyRequest {
            torque: Some(torque),
            teeth: Some(150),
            resistance_ohm: 1.5,
            ..IdentifyRequest::new(&flux)
        };
        let id = identify(&r).unwrap();
        let Fitted::Separable { id: fit, figures } = &id.fitted else { panic!("not separable") };
        assert!(id.warnings.is_empty(), "{:?}", id.warnings);
        assert!(figures.torque_error_percent < 1.0, "{}", figures.torque_error_percent);
        let top = 0.8 * motor.flux_limit_wb().min(figures.max_flux_wb);
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        for kx in 0..24 {
            let x = motor.period() * kx as f64 / 24.0;
            for kp in 0..=10 {
                let phi = top * kp as f64 / 10.0;
                let want = motor.magnetics().current(x, phi);
                worst = worst.max((fit.model.current(x, phi) - want).abs());
                largest = largest.max(want.abs());
            }
        }
        assert!(worst < 0.01 * largest, "{worst} A off, of {largest} A");
        let j = id.json(&r, None);
        assert_eq!((&j["method"], &j["inputs"]["teeth"], &j["inputs"]["out"]), (&"b".into(), &150.into(), &().into()));
        assert_eq!(j["inputs"]["torque"], r.torque.as_ref().unwrap().display().to_string());
        std::fs::remove_dir_all(&dir).ok();
    }

    /// The saturating 8/6 motor's campaign to a 20 A peak, fitted as a flux map, gives back its
    /// `Phi(x, i)` (to 2 % of the largest flux) within the table's current; a separable fit of the
    /// same data says it is not separable.
    #[test]
    fn the_flux_map_of_a_saturating_motor_is_the_motor_and_the_separable_fit_says_it_is_not_one() {
        let motor = crate::tables::load_motor(&root().join("examples/motors/srm-8-6.ron")).unwrap();
        let dir = scratch("srm86");
        let o = CampaignOptions { peak_current_a: Some(20.0), ..noise_free(12) };
        let (flux, torque) = write_campaign(&motor, &o, &dir);
        let base = IdentifyRequest {
            torque: Some(torque),
            teeth: Some(6),
            phases: 4,
            resistance_ohm: motor.resistance_ohm(),
            ..IdentifyRequest::new(&flux)
        };
        let r = IdentifyRequest { model: "flux-map".into(), levels: 10, ..base.clone() };
        let id = identify(&r).unwrap();
        let Fitted::FluxMap { id: fit, figures } = &id.fitted else { panic!("not a flux map") };
        assert_eq!((figures.positions, figures.current_levels), (12, 10));
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        for c in &fit.curves {
            for k in 1..=8 {
                let i = figures.top_current_a * k as f64 / 8.0;
                let want = motor.magnetics().flux_at_current(c.position, i);
                worst = worst.max((fit.model.flux_at_current(c.position, i) - want).abs());
                largest = largest.max(want);
            }
        }
        assert!(worst < 0.02 * largest, "{worst} Wb off, of {largest} Wb");
        assert_eq!(id.json(&r, None)["model"], "flux-map");
        let sep = identify(&base).unwrap();
        assert!(sep.warnings.iter().any(|w| w.contains("this motor is not separable")), "{:?}", sep.warnings);
        let strict = identify(&IdentifyRequest { strict: true, ..base }).unwrap_err();
        assert!(matches!(strict, CommandError::Option { option: "--strict", .. }), "{strict:?}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Every refused option names itself: in the error's `option`, and in its message.
    #[test]
    fn bad_options_name_the_option() {
        let dir = scratch("options");
        let flux = dir.join("flux.csv");
        std::fs::write(&flux, "position_rad,time_s,voltage_v,current_a\n0,0,1,0\n").unwrap();
        let r = IdentifyRequest { teeth: Some(150), resistance_ohm: 1.5, ..IdentifyRequest::new(&flux) };
        let cases: [(IdentifyRequest, &str, &str); 8] = [
            (
                IdentifyRequest { model: "fem".into(), ..r.clone() },
                "--model",
                "--model fem: expected separable or flux-map",
            ),
            (IdentifyRequest { method: Some("c".into()), ..r.clone() }, "--method", "--method c: expected a or b"),
            (
                IdentifyRequest { model: "flux-map".into(), method: Some("a".into()), ..r.clone() },
                "--method",
                "--method chooses a separable fit; --model flux-map has none",
            ),
            (
                IdentifyRequest { model: "flux-map".into(), poly: Some(3), ..r.clone() },
                "--poly",
                "--harmonics and --poly are orders of the separable fit; --model flux-map has none",
            ),
            (
                IdentifyRequest { model: "flux-map".into(), harmonics: Some(3), ..r.clone() },
                "--harmonics",
                "--harmonics and --poly are orders",
            ),
            (
                IdentifyRequest { pitch_m: Some(0.01), ..r.clone() },
                "--teeth",
                "give exactly one of --teeth (rotating) or --pitch",
            ),
            (IdentifyRequest { teeth: None, ..r.clone() }, "--teeth", "give exactly one of --teeth"),
            (IdentifyRequest { method: Some("b".into()), ..r.clone() }, "--torque", "--method b needs --torque FILE"),
        ];
        for (req, option, message) in cases {
            let e = read_measurements(&req).unwrap_err();
            assert!(matches!(&e, CommandError::Option { option: o, .. } if *o == option), "{e:?}");
            assert!(e.to_string().starts_with(message), "{e}");
        }
        // A geometry vr-core refuses: its field, value and what is allowed.
        let e = read_measurements(&IdentifyRequest { teeth: Some(0), method: Some("a".into()), ..r }).unwrap_err();
        assert!(
            matches!(&e, CommandError::Core(CoreError::OutOfRange { field, .. }) if field.contains("teeth")),
            "{e:?}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A measurement CSV's errors name the file, the line and the column (the header is line 1).
    #[test]
    fn bad_measurement_files_name_the_file_line_and_column() {
        let dir = scratch("csv");
        let cols = ["position_rad", "current_a", "torque_nm"];
        let alts = [(0, "position_m"), (2, "force_n")];
        let cases = [
            (
                "position_rad,current_a\n0,1\n",
                ":1: expected the columns position_rad,current_a,torque_nm, found position_rad,current_a",
            ),
            ("position_rad,current_a,torque\n0,1,2\n", ":1:3: expected column 'torque_nm', found 'torque'"),
            ("position_m,current_a,force_n\n0,1,2\n0,1,x\n", ":3:3: 'x' is not a number (torque_nm)"),
            ("position_rad,current_a,torque_nm\n0,inf,2\n", ":2:2: 'inf' is not a finite number (current_a)"),
            ("position_rad,current_a,torque_nm\n0,1,2\n0,1\n", ":3: "),
            ("position_rad,current_a,torque_nm\n", ": no data rows"),
        ];
        for (k, (text, want)) in cases.iter().enumerate() {
            let p = dir.join(format!("t{k}.csv"));
            std::fs::write(&p, text).unwrap();
            let e = read_measurement_csv(&p, &cols, &alts).unwrap_err().to_string();
            assert_eq!(e.strip_prefix(&p.display().to_string()).map(|r| r.starts_with(want)), Some(true), "{e}");
        }
        let ok = dir.join("ok.csv");
        std::fs::write(&ok, "position_m, current_a ,force_n\n0.5,1,-2e-3\n").unwrap();
        assert_eq!(read_measurement_csv(&ok, &cols, &alts).unwrap(), vec![vec![0.5, 1.0, -2e-3]]);
        let e = read_measurement_csv(&dir.join("none.csv"), &cols, &alts).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: cannot read", dir.join("none.csv").display())), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// A fit's row numbers become the CSV's lines, and a message naming no file gets the flux file's name.
    #[test]
    fn a_fit_error_names_the_line_of_its_file() {
        let (f, t) = (Path::new("f.csv"), Path::new("t.csv"));
        assert_eq!(relabel("flux row 3: bad", f, Some(t)), "f.csv:5: bad");
        assert_eq!(relabel("torque row 0 is odd", f, Some(t)), "f.csv: t.csv:2 is odd");
        assert_eq!(relabel("too few positions", f, None), "f.csv: too few positions");
    }
}
