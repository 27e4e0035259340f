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
//! ```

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

/// The shipped 8/6 table: 1° steps over 60° with the end point, 0 to 20 A in 1 A steps.
pub fn table() -> String {
    AnalyticSrm::SRM_8_6.table(60, 21, 0.0)
}

/// The shipped 6/4 table: 1° steps over 90° with the end point, 0 to 30 A in 1 A steps.
pub fn table_6_4() -> String {
    AnalyticSrm::SRM_6_4.table(90, 31, 0.0)
}

/// Print the 8/6 table, or the 6/4 one with the argument `6-4`.
pub fn main() {
    if std::env::args().nth(1).as_deref() == Some("6-4") {
        print!("{}", table_6_4());
    } else {
        print!("{}", table());
    }
}
