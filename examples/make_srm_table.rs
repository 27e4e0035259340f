//! Make the flux map of the example four-phase 8/6 switched reluctance motor
//! (`examples/motors/srm-8-6-fluxmap.csv`), the way an FEA export or a measurement would arrive.
//!
//! The table is not from FEA: it samples the classic saturating model
//! `Phi(i, x) = L_u i + w(x) Psi_s (1 - exp(-i (L_a - L_u) / Psi_s))`, with `w(x) = (1 + cos(6 x)) / 2`
//! (6 rotor teeth, full alignment at x = 0), unaligned inductance `L_u = 8 mH`, aligned small-signal
//! inductance `L_a = 60 mH`, saturation flux `Psi_s = 0.35 Wb`, at 24 positions over one step (60°)
//! and currents from 0 to 20 A in 1 A steps.
//!
//! ```sh
//! cargo run --example make_srm_table > examples/motors/srm-8-6-fluxmap.csv
//! ```

use std::fmt::Write;

/// The table as CSV text.
pub fn table() -> String {
    let (lu, la, psi_s) = (0.008, 0.060, 0.35);
    let period = 2.0 * std::f64::consts::PI / 6.0;
    let mut s = String::from("position_rad,current_a,flux_wb\n");
    for a in 0..24 {
        let x = period * a as f64 / 24.0;
        let w = 0.5 * (1.0 + (6.0 * x).cos());
        for b in 0..=20 {
            let i = b as f64;
            let phi = lu * i + w * psi_s * (1.0 - (-i * (la - lu) / psi_s).exp());
            let _ = writeln!(s, "{x:.10},{i:.1},{phi:.10}");
        }
    }
    s
}

/// Print the table.
pub fn main() {
    print!("{}", table());
}
