//! A locked-rotor campaign, any bytes read as rows of numbers: the flux experiment (`position,
//! time_s, voltage_v, current_a`) and the torque experiment (`position, current_a, torque`), split at
//! a line `--`; identified by method A, method B and as a flux map; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vr_drive::core::identify::{identify, identify_flux_map, FluxMapOptions, FluxRow, IdentifyOptions, Method, TorqueRow};

fn numbers(line: &str) -> Vec<f64> {
    line.split(',').filter_map(|f| f.trim().parse().ok()).collect()
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let (flux_text, torque_text) = text.split_once("\n--\n").unwrap_or((text, ""));
    let flux: Vec<FluxRow> = flux_text
        .lines()
        .map(numbers)
        .filter(|v| v.len() == 4)
        .map(|v| FluxRow { position: v[0], time_s: v[1], voltage_v: v[2], current_a: v[3] })
        .collect();
    let torque: Vec<TorqueRow> = torque_text
        .lines()
        .map(numbers)
        .filter(|v| v.len() == 3)
        .map(|v| TorqueRow { position: v[0], current_a: v[1], torque: v[2] })
        .collect();
    if flux.len() > 20_000 {
        return;
    }
    let k = 150.0;
    for method in [Method::A, Method::B] {
        let o = IdentifyOptions { method, k, resistance_ohm: 1.5, harmonics: None, poly: None };
        let _ = identify(&flux, &torque, &o);
    }
    let _ = identify_flux_map(&flux, &torque, &FluxMapOptions::new(2.0 * std::f64::consts::PI / k, 1.5));
});
