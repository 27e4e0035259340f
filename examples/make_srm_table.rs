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
//!
//! `unseen DIR` writes the machines and layouts of `tests/it/unseen_tables.rs` ([`unseen_files`]):
//! geometries and tables unlike the shipped ones (a 16/12, a 5-phase 10/8, an asymmetric 2-phase
//! 4/2, a coarse 6/4, mild and strong saturation, half periods, no end row or no 0 A row, a
//! Maxwell header, alignment off the first position, `Auto`, a 181 x 41 table).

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
/// quirky tables and their motor files into DIR; with `unseen DIR`, the machines of
/// [`unseen_files`].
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
    } else if args.get(1).map(String::as_str) == Some("unseen") {
        let dir = std::path::PathBuf::from(args.get(2).map(String::as_str).unwrap_or("."));
        for (name, text) in unseen_files() {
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

/// How an FEA tool lays a table out: which positions and currents, which header.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// Position steps over the span (one tooth period, or half of one).
    pub steps: usize,
    /// Current steps from 0 to `i_max`.
    pub current_steps: usize,
    /// The span is half a period from alignment (the loader mirrors it).
    pub half: bool,
    /// The repeated end row (one span after the first) is written.
    pub end_row: bool,
    /// The 0 A row is written.
    pub zero_row: bool,
    /// The negative currents too, as the odd mirror (`psi(-i) = -psi(i)`).
    pub negative: bool,
    /// The first position, in degrees of the table's own frame.
    pub start_deg: f64,
    /// Where full alignment is, in degrees of the table's own frame.
    pub aligned_deg: f64,
    /// The header line.
    pub header: &'static str,
    /// Positions in radians (the header must say so).
    pub radians: bool,
}

impl Layout {
    /// One period of 1° steps from alignment with the end row, 1 A steps from 0 A, degrees.
    pub const PLAIN: Layout = Layout {
        steps: 60,
        current_steps: 20,
        half: false,
        end_row: true,
        zero_row: true,
        negative: false,
        start_deg: 0.0,
        aligned_deg: 0.0,
        header: "position_deg,current_a,flux_wb",
        radians: false,
    };
}

/// A machine whose unaligned position is not half a period from alignment (a stepped air gap, as
/// 2-phase motors have so that they start from any position): the weight of [`AnalyticSrm`] taken
/// at a warped angle, the fall from alignment to the least inductance over `fall` of the period
/// and the rise back over the rest (`fall = 0.5` is the symmetric machine).
#[derive(Debug, Clone, Copy)]
pub struct Unseen {
    /// The magnetic curves.
    pub srm: AnalyticSrm,
    /// Fraction of the period from alignment to the least inductance (0.5: symmetric).
    pub fall: f64,
}

impl Unseen {
    /// The electrical angle the symmetric weight is taken at, for `θ = M x` (piecewise linear: the
    /// weight is flat at both joins, so the flux stays smooth).
    fn warped(&self, x: f64) -> f64 {
        use std::f64::consts::PI;
        let th = (self.srm.teeth as f64 * x).rem_euclid(2.0 * PI);
        let a = 2.0 * PI * self.fall;
        if th <= a {
            PI * th / a
        } else {
            PI + PI * (th - a) / (2.0 * PI - a)
        }
    }
    /// Flux linkage (Wb) at phase-local position `x` (rad, 0 at alignment) and current `i >= 0` (A).
    pub fn flux(&self, x: f64, i: f64) -> f64 {
        let x = self.warped(x) / self.srm.teeth as f64;
        self.srm.flux(x, i)
    }
    /// The table as text in `layout`.
    pub fn table(&self, layout: &Layout) -> String {
        let mut s = format!("{}\n", layout.header);
        let period_deg = 360.0 / self.srm.teeth as f64;
        let span = if layout.half { 0.5 * period_deg } else { period_deg };
        let rows = if layout.end_row || layout.half { layout.steps + 1 } else { layout.steps };
        let mut levels: Vec<f64> =
            (0..=layout.current_steps).map(|b| self.srm.i_max * b as f64 / layout.current_steps as f64).collect();
        if !layout.zero_row {
            levels.remove(0);
        }
        if layout.negative {
            let neg: Vec<f64> = levels.iter().rev().filter(|i| **i > 0.0).map(|i| -i).collect();
            levels = neg.into_iter().chain(levels).collect();
        }
        for a in 0..rows {
            let deg = layout.start_deg + a as f64 * span / layout.steps as f64;
            let x = (deg - layout.aligned_deg).to_radians();
            for i in &levels {
                let phi = self.flux(x, i.abs()).copysign(*i);
                let pos = if layout.radians { deg.to_radians() } else { deg };
                let _ = writeln!(s, "{pos:.9},{i:.6},{phi:.12}");
            }
        }
        s
    }
    /// A motor file for the flux map `file` in `layout` (the flux limit at the table's top).
    pub fn motor_file(&self, name: &str, file: &str, resistance_ohm: f64, aligned_at: &str) -> String {
        let top =
            (0..=360).map(|k| self.flux(k as f64 * self.srm.period() / 360.0, self.srm.i_max)).fold(0.0, f64::max);
        format!(
            "// {name}: a synthetic flux map (examples/make_srm_table.rs unseen) unlike the shipped ones.\n\
             Motor(\n    name: \"{name}\",\n    geometry: Rotating(teeth: {}, phases: {}),\n    resistance_ohm: {resistance_ohm},\n    \
             magnetics: Tabulated(file: \"{file}\", aligned_at: {aligned_at}),\n    flux_limit_wb: {:.3},\n    current_limit_a: {:.1},\n    \
             mechanics: Rotor(inertia_kg_m2: 0.002, damping_nm_s_per_rad: 0.001),\n)\n",
            self.srm.teeth,
            self.srm.phases,
            (top * 1000.0).ceil() / 1000.0,
            self.srm.i_max
        )
    }
}

/// The machines of `tests/it/unseen_tables.rs`: (file stem, machine, layout, resistance, the
/// motor file's `aligned_at`). Each differs from the shipped tables in one or two ways.
pub fn unseen_machines() -> Vec<(&'static str, Unseen, Layout, f64, &'static str)> {
    let sym = |srm: AnalyticSrm| Unseen { srm, fall: 0.5 };
    let plain = Layout::PLAIN;
    let maxwell = "Moving1.Position[deg],I_aa[A],FluxLinkage(A)[Wb]";
    vec![
        // A 4-phase 16/12: 30° period in 0.5° steps, 0-30 A, the end row, degrees.
        (
            "srm-16-12",
            sym(AnalyticSrm { teeth: 12, phases: 4, l_u: 0.004, a0: 0.2, b0: 0.25, i_max: 30.0 }),
            Layout { current_steps: 30, ..plain },
            0.3,
            "0.0",
        ),
        // A 5-phase 10/8, a Maxwell export: no end row, no 0 A row, the odd negative half.
        (
            "srm-10-8",
            sym(AnalyticSrm { teeth: 8, phases: 5, l_u: 0.005, a0: 0.3, b0: 0.3, i_max: 20.0 }),
            Layout { steps: 45, zero_row: false, end_row: false, negative: true, header: maxwell, ..plain },
            0.5,
            "0.0",
        ),
        // A 2-phase 4/2 with a stepped gap: the least inductance 35 % of the period after
        // alignment, not half; 2° steps over 180°.
        (
            "srm-4-2",
            Unseen { srm: AnalyticSrm { teeth: 2, phases: 2, l_u: 0.02, a0: 0.8, b0: 0.2, i_max: 20.0 }, fall: 0.35 },
            Layout { steps: 90, ..plain },
            1.0,
            "0.0",
        ),
        // The 6/4 on a coarse grid: 11 positions (9° steps with the end row) x 8 currents.
        ("srm-6-4-coarse", sym(AnalyticSrm::SRM_6_4), Layout { steps: 10, current_steps: 7, ..plain }, 0.5, "0.0"),
        // Mild saturation: the flux at the top current 80 % of the small-current line's.
        (
            "srm-8-6-mild",
            sym(AnalyticSrm { teeth: 6, phases: 4, l_u: 0.008, a0: 1.2, b0: 0.02, i_max: 20.0 }),
            plain,
            0.4,
            "0.0",
        ),
        // Strong saturation: the knee at 2 A of 20 A.
        (
            "srm-8-6-strong",
            sym(AnalyticSrm { teeth: 6, phases: 4, l_u: 0.004, a0: 0.35, b0: 1.0, i_max: 20.0 }),
            plain,
            0.4,
            "0.0",
        ),
        // Half a period from alignment, no 0 A row, radians.
        (
            "srm-8-6-half",
            sym(AnalyticSrm::SRM_8_6),
            Layout {
                steps: 30,
                half: true,
                zero_row: false,
                header: "position_rad,current_a,flux_wb",
                radians: true,
                ..plain
            },
            0.4,
            "0.0",
        ),
        // A sweep from the unaligned position (alignment at 22.5° of the table), no end row.
        (
            "srm-12-8-offset",
            sym(AnalyticSrm::SRM_12_8),
            Layout { steps: 45, current_steps: 25, end_row: false, aligned_deg: 22.5, ..plain },
            0.35,
            "22.5",
        ),
        // A sweep from -7.5° with the end row, the alignment found (`Auto`), a Maxwell header.
        (
            "srm-12-8-auto",
            sym(AnalyticSrm::SRM_12_8),
            Layout { steps: 90, current_steps: 25, start_deg: -7.5, header: maxwell, ..plain },
            0.35,
            "Auto",
        ),
        // A very fine table: 181 positions (1/3° with the end row) x 41 currents.
        ("srm-8-6-fine", sym(AnalyticSrm::SRM_8_6), Layout { steps: 180, current_steps: 40, ..plain }, 0.4, "0.0"),
    ]
}

/// Every file of [`unseen_machines`]: (file name, text), a motor file and its table each.
pub fn unseen_files() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (stem, m, layout, r, aligned_at) in unseen_machines() {
        let csv = format!("{stem}-fluxmap.csv");
        let name = format!("{} SRM (unseen layout)", &stem[4..]);
        out.push((format!("{stem}.ron"), m.motor_file(&name, &csv, r, aligned_at)));
        out.push((csv, m.table(&layout)));
    }
    out
}
