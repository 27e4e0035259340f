//! A flux-map CSV, any text: read as FEA tools write it and, when it reads, built into the model
//! over a 60° step (both alignments), then evaluated; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vr_drive::core::file::TableKind;
use vr_drive::core::tabulated::{Alignment, TabulatedModel};
use vr_drive::core::MagneticModel;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(table) = vr_drive::tables::parse_table(text, "fuzz.csv", TableKind::Flux) else { return };
    for a in [Alignment::At(0.0), Alignment::Auto] {
        if let Ok(m) = TabulatedModel::from_table(&table, std::f64::consts::PI / 3.0, a, None) {
            for k in 0..16 {
                let x = k as f64 * 0.07 - 0.3;
                let phi = k as f64 * 0.05 - 0.2;
                let _ = m.current(x, phi);
                let _ = m.torque(x, phi);
                let _ = m.flux_at_current(x, k as f64);
            }
        }
    }
});
