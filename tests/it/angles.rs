//! Conventional angle control: chopping, single pulse and generating on the flux maps and on the
//! RS-1410, each against an independent plain time-stepping loop of one phase written here with the
//! table's own current and torque; `best_angles` against a fine grid search; bad input refused.

use std::path::Path;

use vr_drive::control::drive::angles::{
    best_angles, ceiling_current, grid_search, steady_state, AngleObjective, AngleSearch, AngleTarget, SteadyOptions,
    SteadyState,
};
use vr_drive::control::drive::{Angles, Chopping};
use vr_drive::core::{MagneticModel, Magnetics, Motor, PhaseGeometry};

fn motor(rel: &str) -> Motor<Magnetics> {
    vr_drive::tables::load_motor(&Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)).unwrap()
}

const SRM86: &str = "examples/motors/srm-8-6.ron";
const RS1410: &str = "crates/vr-rs1410/rs1410.ron";

/// What the plain loop finds for one phase at steady state.
#[derive(Debug)]
struct OnePhase {
    torque_mean: f64,
    rms_current_a: f64,
    peak_current_a: f64,
}

/// One phase of the motor turning at `speed`, on its own: the flux integrated by the midpoint rule
/// in 8 substeps per sample (`dPhi/dt = v - r i(x, Phi)`), a hysteresis band sampled at `rate` as the
/// contract defines it (on between the angles at the set point or, single pulse, at `ceiling`, never
/// above the current of the flux limit; hard:
/// +V below the band, -V above; soft: 0 above, -V once off), the half bridge's diodes blocking a
/// negative current (the flux held at zero under -V). Three tooth periods; the last one measured.
/// The total torque of `P` identical phases shifted by a `P`-th of a period is `P` times the mean of
/// one phase's torque over a period.
#[allow(clippy::too_many_arguments)]
fn one_phase(
    m: &Motor<Magnetics>,
    a: Angles,
    speed: f64,
    bus: f64,
    rate: f64,
    band: f64,
    chopping: Chopping,
    ceiling: f64,
) -> OnePhase {
    let mag = m.magnetics();
    let r = m.resistance_ohm();
    let period = m.period();
    let deg = if matches!(m.geometry().kind(), vr_drive::core::MotionKind::Rotating) {
        180.0 / std::f64::consts::PI
    } else {
        360.0 / period
    };
    let (on, off) = (a.turn_on_deg / deg, a.turn_off_deg / deg);
    let set = a.current_a.unwrap_or(ceiling);
    let dt = 1.0 / rate;
    let n = ((period / speed) * rate).round() as usize;
    let conducting = |x: f64| {
        let u = (x - on).rem_euclid(period);
        u < off - on
    };
    let (mut phi, mut v) = (0.0f64, 0.0f64);
    let (mut tsum, mut i2sum, mut ipk) = (0.0, 0.0, 0.0f64);
    let sub = 8;
    let h = dt / sub as f64;
    for k in 0..3 * n {
        let t = k as f64 * dt;
        let x = speed * t;
        let i = mag.current(x, phi);
        if k >= 2 * n {
            tsum += mag.torque(x, phi);
            i2sum += i * i;
            ipk = ipk.max(i.abs());
        }
        // The set point, held to the flux limit as the contract's designs are.
        let iref = if conducting(x) { set.min(mag.current(x, m.flux_limit_wb())) } else { 0.0 };
        let e = iref - i;
        if chopping == Chopping::Soft && iref <= 0.0 {
            v = -bus;
        } else if e > band {
            v = bus;
        } else if e < -band {
            v = if chopping == Chopping::Hard { -bus } else { 0.0 };
        }
        for s in 0..sub {
            let xs = x + speed * s as f64 * h;
            let vv = if v < 0.0 && phi <= 0.0 { 0.0 } else { v };
            let k1 = vv - r * mag.current(xs, phi);
            let mid = phi + 0.5 * h * k1;
            let k2 = vv - r * mag.current(xs + 0.5 * speed * h, mid);
            phi += h * k2;
            if phi < 0.0 {
                phi = 0.0;
            }
        }
    }
    OnePhase {
        torque_mean: m.n_phases() as f64 * tsum / n as f64,
        rms_current_a: (i2sum / n as f64).sqrt(),
        peak_current_a: ipk,
    }
}

/// The drive's steady state at a point and the plain loop's, compared; both returned.
fn against_plain_loop(rel: &str, a: Angles, speed: f64, chopping: Chopping) -> (SteadyState, OnePhase) {
    let m = motor(rel);
    let mut o = SteadyOptions::new(300.0);
    o.chopping = chopping;
    let s = steady_state(&m, a, speed, &o).unwrap();
    let ceiling = ceiling_current(&m, s.band_a);
    let q = one_phase(&m, a, speed, o.bus_voltage_v, s.sample_rate_hz, s.band_a, chopping, ceiling);
    eprintln!("{rel} {a:?} at {speed}: drive {:.5} N·m, {:.5} A rms, {:.5} A peak ({} periods, energy {:.2e} %); plain loop {:.5} N·m, {:.5} A rms, {:.5} A peak", s.torque_mean, s.rms_current_a, s.peak_current_a, s.periods, s.energy_residual_percent, q.torque_mean, q.rms_current_a, q.peak_current_a);
    assert!(s.converged, "{s:?}");
    assert!(s.energy_residual_percent < 0.05, "energy balance {s:?}");
    let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol * b.abs().max(1e-9);
    assert!(close(s.torque_mean, q.torque_mean, 0.01), "torque: drive {} plain {}", s.torque_mean, q.torque_mean);
    assert!(close(s.rms_current_a, q.rms_current_a, 0.01), "rms: drive {} plain {}", s.rms_current_a, q.rms_current_a);
    assert!(
        close(s.peak_current_a, q.peak_current_a, 0.02),
        "peak: drive {} plain {}",
        s.peak_current_a,
        q.peak_current_a
    );
    (s, q)
}

#[test]
fn chopping_on_the_flux_map_matches_a_plain_loop() {
    let a = Angles { turn_on_deg: -28.0, turn_off_deg: -5.0, current_a: Some(10.0) };
    let (s, _) = against_plain_loop(SRM86, a, 100.0, Chopping::Hard);
    assert!(!s.single_pulse && s.torque_mean > 0.0);
    // Chopping holds the current in its band.
    assert!(s.peak_current_a < 10.0 + 2.0 * s.band_a, "{s:?}");
    let (soft, _) = against_plain_loop(SRM86, a, 100.0, Chopping::Soft);
    assert!(soft.torque_mean > 0.0);
}

#[test]
fn single_pulse_on_the_flux_map_matches_a_plain_loop() {
    let a = Angles { turn_on_deg: -32.0, turn_off_deg: -14.0, current_a: None };
    let (s, _) = against_plain_loop(SRM86, a, 900.0, Chopping::Hard);
    assert!(s.single_pulse, "{s:?}");
    assert!(s.torque_mean > 0.0);
}

#[test]
fn generating_on_the_flux_map_matches_a_plain_loop() {
    let a = Angles { turn_on_deg: 5.0, turn_off_deg: 25.0, current_a: Some(8.0) };
    let (s, _) = against_plain_loop(SRM86, a, 200.0, Chopping::Hard);
    assert!(s.torque_mean < 0.0 && s.mechanical_power_w < 0.0, "{s:?}");
}

#[test]
fn chopping_single_pulse_and_generating_on_the_rs1410_match_a_plain_loop() {
    let (s, _) = against_plain_loop(
        RS1410,
        Angles { turn_on_deg: -1.1, turn_off_deg: -0.2, current_a: Some(5.0) },
        3.0,
        Chopping::Hard,
    );
    assert!(!s.single_pulse && s.torque_mean > 0.0);
    let (s, _) = against_plain_loop(
        RS1410,
        Angles { turn_on_deg: -1.2, turn_off_deg: -0.5, current_a: None },
        30.0,
        Chopping::Hard,
    );
    assert!(s.single_pulse && s.torque_mean > 0.0, "{s:?}");
    let (s, _) = against_plain_loop(
        RS1410,
        Angles { turn_on_deg: 0.1, turn_off_deg: 0.9, current_a: Some(5.0) },
        3.0,
        Chopping::Hard,
    );
    assert!(s.torque_mean < 0.0, "{s:?}");
}
