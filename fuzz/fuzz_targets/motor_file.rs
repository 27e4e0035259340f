//! A motor file, any text: parsed, validated, and if valid evaluated; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vr_drive::core::MagneticModel;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(m) = vr_drive::core::file::parse_motor(text) else { return };
    let mut i = vec![0.0; m.n_phases()];
    for k in 0..8 {
        let x = m.period() * k as f64 / 8.0;
        let phi = m.flux_limit_wb() * (k as f64 / 4.0 - 1.0);
        let _ = m.magnetics().current(x, phi);
        let _ = m.magnetics().torque(x, phi);
        let flux = vec![phi; m.n_phases()];
        let _ = m.currents_and_torque(x, &flux, &mut i);
    }
    let _ = m.peak_torque();
});
