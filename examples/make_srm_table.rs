//! Make flux-linkage tables of strongly saturated switched reluctance motors, the way an FEA export
//! arrives (`examples/motors/srm-8-6-fluxmap.csv` is the 8/6 one).
//!
//! The tables are not from FEA: they sample the classic analytic SRM model
//! `psi(i, x) = L_u i + a(x) (1 - exp(-b(x) i))`, smooth in position, with `w(θ)` a smooth
//! alignment weight (1 at alignment, 0 unaligned, `θ = M x`), `a(x) = a_0 w`, `b(x) = b_0 (0.6 + 0.4
//! w)`. At alignment and the top current the flux is 3-6 times below the linear extrapolation of the
//! small-current inductance, as in a real machine. Positions in degrees, over one tooth period with
//! the repeated end point, as FEA sweeps are usually written.
//!
//! ```sh
//! cargo run --example make_srm_table > examples/motors/srm-8-6-fluxmap.csv
//! cargo run --example make_srm_table -- 6-4 > examples/motors/srm-6-4-fluxmap.csv
//! cargo run --example make_srm_table -- quirks tests/data/quirks
//! ```
//!
//! `quirks DIR` writes the tables of `tests/data/quirks/` (see its README): an 8/6 and a 12/8 with
//! the quirks of real FEA exports, one at a time and all together, each with its motor file, in a
//! Maxwell-style layout (`Position [deg],Current [A],FluxLinkage [Wb]`), and one table refused on
//! purpose (`srm-8-6-decreasing`: a flux that falls far more than noise does).

use std::fmt::Write;

/// An analytic saturating SRM: `psi(i, x) = L_u i + a_0 w(θ) (1 - exp(-b_0 (0.6 + 0.4 w) i))`.
#[derive(Debug, Clone, Copy)]
pub struct AnalyticSrm {
    /// Rotor teeth.
    pub teeth: u32,
    /// Phases.
    pub phases: u32,
    /// Unaligned inductance (H).
    pub l_u: f64,
    /// Saturation flux at alignment (Wb).
    pub a0: f64,
    /// Saturation rate at alignment (1/A).
    pub b0: f64,
    /// Largest tabulated current (A).
    pub i_max: f64,
}

impl AnalyticSrm {
    /// The 8/6 of `examples/motors/srm-8-6.ron`.
    pub const SRM_8_6: AnalyticSrm = AnalyticSrm { teeth: 6, phases: 4, l_u: 0.008, a0: 0.35, b0: 0.3, i_max: 20.0 };
    /// A 6/4 (strongly saturated).
    pub const SRM_6_4: AnalyticSrm = AnalyticSrm { teeth: 4, phases: 3, l_u: 0.012, a0: 0.6, b0: 0.25, i_max: 30.0 };
    /// A 12/8.
    pub const SRM_12_8: AnalyticSrm = AnalyticSrm { teeth: 8, phases: 3, l_u: 0.006, a0: 0.25, b0: 0.3, i_max: 25.0 };

    /// Alignment weight: 1 at alignment, 0 unaligned, flat near both (a smooth trapezoid).
    pub fn weight(&self, x: f64) -> f64 {
        let th = self.teeth as f64 * x;
        let c = th.cos();
        // (1 + cos)/2 sharpened: keeps w in [0, 1], even, smooth.
        let u = 0.5 * (1.0 + c);
        u * u * (3.0 - 2.0 * u)
    }
    /// Flux linkage (Wb) at phase-local position `x` (rad, 0 at alignment) and current `i` (A).
    pub fn flux(&self, x: f64, i: f64) -> f64 {
        let w = self.weight(x);
        let b = self.b0 * (0.6 + 0.4 * w);
        self.l_u * i + self.a0 * w * (1.0 - (-b * i).exp())
    }
    /// Co-energy `∫_0^i psi dι` by 64-point composite Simpson (an independent quadrature).
    pub fn coenergy(&self, x: f64, i: f64) -> f64 {
        let n = 64;
        let h = i / n as f64;
        let mut s = self.flux(x, 0.0) + self.flux(x, i);
        for k in 1..n {
            s += if k % 2 == 1 { 4.0 } else { 2.0 } * self.flux(x, k as f64 * h);
        }
        s * h / 3.0
    }
    /// Torque `∂W'/∂x` at constant current, by a central difference of the quadrature.
    pub fn torque(&self, x: f64, i: f64) -> f64 {
        let d = 1e-5;
        (self.coenergy(x + d, i) - self.coenergy(x - d, i)) / (2.0 * d)
    }
    /// Tooth period (rad).
    pub fn period(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.teeth as f64
    }
    /// The table as CSV text: `positions` per period (plus the repeated end point), currents from 0 to
    /// `i_max` in `currents - 1` steps, positions in degrees from `start_deg`.
    pub fn table(&self, positions: usize, currents: usize, start_deg: f64) -> String {
        let mut s = String::from("position_deg,current_a,flux_wb\n");
        let step = 360.0 / self.teeth as f64 / positions as f64;
        for a in 0..=positions {
            let deg = start_deg + a as f64 * step;
            for b in 0..currents {
                let i = self.i_max * b as f64 / (currents - 1) as f64;
                let _ = writeln!(s, "{deg:.6},{i:.6},{:.12}", self.flux(deg.to_radians(), i));
            }
        }
        s
    }
}

/// The quirks of a real FEA export (all off by default).
#[derive(Debug, Clone, Copy, Default)]
pub struct Quirks {
    /// True alignment at this position (deg) while the motor file states 0.
    pub shift_deg: f64,
    /// The repeated end row's flux times this (1 for none).
    pub end_row_factor: f64,
    /// The first row's flux times this (1 for none).
    pub first_row_factor: f64,
    /// Relative standard deviation of the current column, per row.
    pub current_noise: f64,
    /// Relative standard deviation of the flux column, per row.
    pub flux_noise: f64,
    /// Over the top 20 % of currents, the unsaturated slope `L_u` cut to 30 %.
    pub flat_top: bool,
    /// Seed of the noise.
    pub seed: u64,
}

/// Deterministic standard normal numbers: SplitMix64 and Box-Muller.
struct Normal(u64);
impl Normal {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn sample(&mut self) -> f64 {
        let (u, v) = (1.0 - self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

impl AnalyticSrm {
    /// The flux with the top 20 % of currents rising more slowly when `flat_top`: above
    /// `0.8 i_max` the unsaturated slope `L_u` is cut to 30 % (deep saturation).
    pub fn flux_quirky(&self, x: f64, i: f64, flat_top: bool) -> f64 {
        let knee = 0.8 * self.i_max;
        let cut = if flat_top && i > knee { 0.7 * self.l_u * (i - knee) } else { 0.0 };
        self.flux(x, i) - cut
    }
    /// The table as an FEA tool with `q`'s quirks writes it: positions in degrees over one period
    /// with the repeated end point, `currents` from 0 to `i_max`, a Maxwell-style header.
    pub fn quirky_table(&self, positions: usize, currents: usize, q: &Quirks) -> String {
        let mut s = String::from("Position [deg],Current [A],FluxLinkage [Wb]\n");
        let mut rng = Normal(q.seed);
        let step = 360.0 / self.teeth as f64 / positions as f64;
        for a in 0..=positions {
            let deg = a as f64 * step;
            let factor = match a {
                0 if q.first_row_factor != 0.0 => q.first_row_factor,
                _ if a == positions && q.end_row_factor != 0.0 => q.end_row_factor,
                _ => 1.0,
            };
            for b in 0..currents {
                let set = self.i_max * b as f64 / (currents - 1) as f64;
                let flux = self.flux_quirky((deg - q.shift_deg).to_radians(), set, q.flat_top);
                let i = set * (1.0 + q.current_noise * rng.sample());
                let phi = flux * factor * (1.0 + q.flux_noise * rng.sample());
                let _ = writeln!(s, "{deg:.4},{i:.6},{phi:.9}");
            }
        }
        s
    }
    /// A motor file for a flux map `file` of this machine (the flux limit at the table's top).
    pub fn motor_file(&self, name: &str, file: &str, resistance_ohm: f64, flat_top: bool) -> String {
        let kind = name.split(' ').next().unwrap_or("");
        let top = self.flux_quirky(0.0, self.i_max, flat_top);
        format!(
            "// {name}: a synthetic {} flux map with the quirks of a real FEA export (tests/data/quirks/README.md).\n\
             Motor(\n    name: \"{name}\",\n    geometry: Rotating(teeth: {}, phases: {}),\n    resistance_ohm: {resistance_ohm},\n    \
             magnetics: Tabulated(file: \"{file}\", aligned_at: 0.0),\n    flux_limit_wb: {:.2},\n    current_limit_a: {:.1},\n    \
             mechanics: Rotor(inertia_kg_m2: 0.002, damping_nm_s_per_rad: 0.001),\n)\n",
            kind,
            self.teeth,
            self.phases,
            (top * 100.0).ceil() / 100.0,
            self.i_max
        )
    }
}

/// The quirk variants shipped in `tests/data/quirks/`: (suffix, quirks). The noise is 0.2 %, the
/// end row 4 % off, the alignment 0.5° off.
pub fn quirk_variants() -> Vec<(&'static str, Quirks)> {
    let none = Quirks { end_row_factor: 1.0, first_row_factor: 1.0, ..Quirks::default() };
    vec![
        ("end-row", Quirks { end_row_factor: 1.04, ..none }),
        ("noisy-current", Quirks { current_noise: 0.002, seed: 11, ..none }),
        ("shifted", Quirks { shift_deg: 0.5, ..none }),
        ("flat-noisy", Quirks { flux_noise: 0.002, flat_top: true, seed: 23, ..none }),
        (
            "quirky",
            Quirks {
                shift_deg: 0.5,
                end_row_factor: 1.04,
                current_noise: 0.002,
                flux_noise: 0.002,
                flat_top: true,
                seed: 37,
                ..none
            },
        ),
    ]
}

/// The machines of `tests/data/quirks/`: (file stem, machine, positions per period, currents,
/// resistance).
pub fn quirk_machines() -> [(&'static str, AnalyticSrm, usize, usize, f64); 2] {
    [("srm-8-6", AnalyticSrm::SRM_8_6, 60, 21, 0.4), ("srm-12-8", AnalyticSrm::SRM_12_8, 45, 26, 0.35)]
}

/// Every file of `tests/data/quirks/` but the README: (file name, text).
pub fn quirk_files() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (stem, m, nx, ni, r) in quirk_machines() {
        for (suffix, q) in quirk_variants() {
            let csv = format!("{stem}-{suffix}-fluxmap.csv");
            let name = format!("{} SRM ({suffix} flux map)", &stem[4..].replace('-', "/"));
            out.push((format!("{stem}-{suffix}.ron"), m.motor_file(&name, &csv, r, q.flat_top)));
            out.push((csv, m.quirky_table(nx, ni, &q)));
        }
    }
    out
}

/// A table that is refused on purpose, as a failed FEA solve writes one: the clean 8/6 with the
/// flux at 30° and 18 A fallen 5 % below the 17 A row's (far more than noise: making the curve
/// increasing would change a flux by 4.3 %, beyond the 1 % a noisy table is corrected by).
/// Returns the text and the 1-based line of that row.
pub fn decreasing_table() -> (String, usize) {
    let (m, nx, ni) = (AnalyticSrm::SRM_8_6, 60, 21);
    let text = m.quirky_table(nx, ni, &Quirks { end_row_factor: 1.0, first_row_factor: 1.0, ..Quirks::default() });
    let (a, b) = (30, 18);
    let line = 2 + a * ni + b;
    let below: f64 =
        text.lines().nth(line - 2).and_then(|l| l.split(',').nth(2)).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    let out: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(k, l)| {
            if k + 1 == line {
                let mut f: Vec<&str> = l.split(',').collect();
                let v = format!("{:.9}", 0.95 * below);
                f[2] = &v;
                f.join(",")
            } else {
                l.to_string()
            }
        })
        .collect();
    (out.join("\n") + "\n", line)
}

/// The files of `tests/data/quirks/` that are refused on purpose: (file name, text).
pub fn refused_files() -> Vec<(String, String)> {
    let m = AnalyticSrm::SRM_8_6;
    let name = "8/6 SRM (decreasing flux map, refused on purpose)";
    vec![
        ("srm-8-6-decreasing.ron".into(), m.motor_file(name, "srm-8-6-decreasing-fluxmap.csv", 0.4, false)),
        ("srm-8-6-decreasing-fluxmap.csv".into(), decreasing_table().0),
    ]
}

/// The shipped 8/6 table: 1° steps over 60° with the end point, 0 to 20 A in 1 A steps.
pub fn table() -> String {
    AnalyticSrm::SRM_8_6.table(60, 21, 0.0)
}

/// The shipped 6/4 table: 1° steps over 90° with the end point, 0 to 30 A in 1 A steps.
pub fn table_6_4() -> String {
    AnalyticSrm::SRM_6_4.table(90, 31, 0.0)
}

/// Print the 8/6 table, or the 6/4 one with the argument `6-4`; with `quirks DIR`, write the
/// quirky tables and their motor files into DIR.
pub fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("quirks") {
        let dir = std::path::PathBuf::from(args.get(2).map(String::as_str).unwrap_or("tests/data/quirks"));
        for (name, text) in quirk_files().into_iter().chain(refused_files()) {
            if let Err(e) = std::fs::write(dir.join(&name), text) {
                eprintln!("cannot write {}: {e}", dir.join(&name).display());
                std::process::exit(1);
            }
        }
    } else if args.get(1).map(String::as_str) == Some("6-4") {
        print!("{}", table_6_4());
    } else {
        print!("{}", table());
    }
}
