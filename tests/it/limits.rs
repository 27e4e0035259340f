//! Honest limits: the bus as the inverter sees it (ohmic drop included), no grid artifacts reported
//! as figures, speed-scheduled continuous in speed and never a silent fallback.

use vr_drive::control::design::{min_copper, min_voltage, speed_scheduled, SlpOptions};

use crate::cli::vrd;

#[test]
fn speed_scheduled_bounds_the_ohmic_drop_too() {
    // A linear motor with r = 2.2 Ω: at 200 N and 0.5 m/s the drop r i is a third of the bus. The
    // profile fits the bus with it; the paper's voltage optimum, which bounds the back-EMF only,
    // does not fit 80 V once the drop is counted.
    let text = vr_drive::linear::LINEAR_EXAMPLE_RON.replace("resistance_ohm: 2.0", "resistance_ohm: 2.2");
    assert_ne!(text, vr_drive::linear::LINEAR_EXAMPLE_RON);
    let m = vr_drive::core::file::parse_motor(&text).unwrap();
    for bus in [80.0, 90.0, 120.0] {
        let p = speed_scheduled(&m, 200.0, 0.5, bus, 360, &SlpOptions::default()).unwrap();
        let f = p.metrics(&m, 0.5);
        assert!(p.notes.is_empty(), "{:?}", p.notes);
        assert!(f.peak_bus_voltage_v.expect("bounded") <= bus, "bus {bus}: {f:?}");
        assert!(
            f.peak_voltage_v.expect("bounded") > f.peak_bus_voltage_v.expect("bounded"),
            "the drop helps the falling flux: {f:?}"
        );
        assert!(f.torque_ripple_pp_percent < 1e-6);
    }
    let v = min_voltage(&m, 200.0, 0.5, 360, &SlpOptions::default()).unwrap().metrics(&m, 0.5);
    assert!(v.peak_voltage_v.expect("bounded") < 80.0 && v.peak_bus_voltage_v.expect("bounded") > 80.0, "{v:?}");
}

#[test]
fn speed_scheduled_loss_is_continuous_and_non_decreasing_in_speed() {
    // The reproducer: 100 N·m at 6.5..7.5 rad/s under 300 V once fell back to the voltage optimum
    // (348 W) at 7 rad/s. Now: no fallback, the loss non-decreasing in speed without steps, never
    // above the voltage optimum's, and the copper optimum's where that fits (speed zero).
    let m = vr_drive::rs1410::rs1410();
    let o = SlpOptions::default();
    let copper = min_copper(&m, 100.0, 360).unwrap().metrics(&m, 0.0).mean_copper_loss_w;
    let at_zero = speed_scheduled(&m, 100.0, 0.0, 300.0, 360, &o).unwrap().metrics(&m, 0.0).mean_copper_loss_w;
    assert!((at_zero - copper).abs() < 1e-9 * copper);
    let mut last = f64::NAN;
    for k in 0..=20 {
        let w = 6.5 + k as f64 * 0.05;
        let p = speed_scheduled(&m, 100.0, w, 300.0, 360, &o).unwrap();
        assert!(p.notes.is_empty(), "at {w}: {:?}", p.notes);
        let loss = p.metrics(&m, w).mean_copper_loss_w;
        let volt = min_voltage(&m, 100.0, w, 360, &o).unwrap().metrics(&m, w).mean_copper_loss_w;
        assert!(loss <= volt, "at {w}: {loss} above the voltage optimum's {volt}");
        assert!(loss >= copper * (1.0 - 1e-9));
        if last.is_finite() {
            assert!(loss >= last * (1.0 - 1e-4), "at {w}: {loss} after {last}");
            assert!(loss <= last * 1.02, "at {w}: a step from {last} to {loss}");
        }
        last = loss;
    }
}

#[test]
fn a_profile_that_jumps_has_no_peak_voltage() {
    // Min-copper and the classic shapes jump (or have infinite slopes): their peak voltage is null
    // with the reason, at any speed above zero; at zero speed the ohmic drop is a figure.
    let run = |strategy: &str, speed: &str| {
        let (ok, out, err) = vrd(&[
            "profile",
            "crates/vr-rs1410/rs1410.ron",
            "--strategy",
            strategy,
            "--torque",
            "170",
            "--speed",
            speed,
            "--json",
        ]);
        assert!(ok, "{err}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    for s in ["min-copper", "linear", "cubic", "sinusoidal", "exponential"] {
        let j = run(s, "6.283185307179586");
        assert!(j["peak_voltage_v"].is_null() && j["peak_bus_voltage_v"].is_null(), "{s}: {j}");
        assert!(j["peak_voltage_reason"].as_str().unwrap().contains("without bound"), "{s}: {j}");
        let still = run(s, "0");
        assert!(still["peak_bus_voltage_v"].as_f64().unwrap() > 0.0, "{s}: {still}");
    }
    let j = run("min-voltage", "6.283185307179586");
    assert!((j["peak_voltage_v"].as_f64().unwrap() - 248.35).abs() < 0.01, "{j}");
}

#[test]
fn min_bus_voltage_needs_less_bus_than_the_papers_objective() {
    // The paper's (29)-(36) bound the back-EMF; min-bus-voltage bounds what the inverter supplies.
    use vr_drive::control::design::min_bus_voltage;
    let m = vr_drive::rs1410::rs1410();
    let w = 2.0 * std::f64::consts::PI;
    let o = SlpOptions::default();
    let paper = min_voltage(&m, 170.0, w, 120, &o).unwrap().metrics(&m, w);
    let bus = min_bus_voltage(&m, 170.0, w, 120, &o).unwrap().metrics(&m, w);
    assert!(
        bus.peak_bus_voltage_v.expect("bounded") < paper.peak_bus_voltage_v.expect("bounded"),
        "{bus:?} vs {paper:?}"
    );
    assert!(bus.torque_ripple_pp_percent < 1e-6);
    // Just below it, no speed-scheduled profile fits.
    let below = 0.99 * bus.peak_bus_voltage_v.expect("bounded");
    assert!(speed_scheduled(&m, 170.0, w, below, 120, &o).map_or(true, |p| !p.notes.is_empty()));
}
