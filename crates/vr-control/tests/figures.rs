//! Profile figures on the RS-1410 against docs/MODEL.md, and the physics every strategy must keep.
#![allow(clippy::unwrap_used, missing_docs)]

use std::f64::consts::PI;
use vr_control::design::*;
use vr_control::{ControlError, ProfileTable, SampledProfile};
use vr_core::{Geometry, MagneticModel, Mechanics, Motor, MotorParams, SeparableModel, TorqueCoefficient};

const W: f64 = 2.0 * PI;

fn rs() -> Motor<SeparableModel> {
    vr_rs1410::rs1410()
}

/// A four-phase motor with more harmonics, to make sure nothing assumes three phases or three terms.
fn four_phase() -> Motor<SeparableModel> {
    Motor::new(MotorParams {
        name: "four-phase test motor".into(),
        geometry: Geometry::rotating(50, 4).unwrap(),
        magnetics: SeparableModel::new(vec![8.0, 0.0, 4.0, 0.0, 12.0], 0.0, vec![-5.0, 0.8, -0.3, 0.1, -0.05], 50.0)
            .unwrap(),
        resistance_ohm: 1.0,
        flux_limit_wb: 0.8,
        mechanics: Mechanics { inertia: 0.02, damping: 0.01 },
    })
    .unwrap()
}

fn point(torque: f64, speed: f64, samples: usize) -> DesignPoint {
    DesignPoint { torque, speed, samples, bus_voltage_v: Some(300.0) }
}

#[test]
fn min_copper_meets_model_md() {
    let m = rs();
    let p = min_copper(&m, 170.0, 360).unwrap();
    let f = p.metrics(&m, W);
    assert!(f.mean_copper_loss_w <= 111.45, "{f:?}");
    assert!(f.mean_copper_loss_w >= 111.0, "{f:?}");
    assert!(f.torque_ripple_pp_percent <= 1e-4);
    assert!(f.min_flux_wb == 0.0 && (f.max_flux_wb - 0.844).abs() < 0.001, "{f:?}");
    // Steep switch-on edges: thousands of volts at full speed on this grid (MODEL.md: about 7400 V),
    // a jump whose sampled slope grows without bound as the grid is refined: the library says so.
    assert_eq!((f.peak_voltage_v, f.peak_voltage_reason), (None, Some(vr_control::profile::JUMP_REASON)), "{f:?}");
    let on_grid = W * p.peak_slope();
    assert!(on_grid > 6000.0 && on_grid < 9000.0, "{on_grid}");
}

#[test]
fn min_voltage_meets_model_md() {
    let m = rs();
    let p = min_voltage(&m, 170.0, W, 360, &SlpOptions::default()).unwrap();
    let f = p.metrics(&m, W);
    let copper = min_copper(&m, 170.0, 360).unwrap().metrics(&m, W);
    assert!(f.peak_voltage_v.expect("bounded") <= 248.4, "{f:?}");
    assert!(f.torque_ripple_pp_percent <= 1e-4);
    // MODEL.md: minimum flux 0.175 Wb, never zero.
    assert!(f.min_flux_wb > 0.15, "never zero: {f:?}");
    assert!(f.max_flux_wb <= 0.85 + 1e-9);
    // MODEL.md: 201.8 W, 1.81 times the copper optimum. The minimum peak is reached by many
    // profiles; the optimizer takes the least lossy one it can find.
    let ratio = f.mean_copper_loss_w / copper.mean_copper_loss_w;
    assert!((1.7..1.9).contains(&ratio), "loss ratio {ratio}");
}

#[test]
fn speed_scheduled_lies_between_the_two() {
    let m = rs();
    let p = speed_scheduled(&m, 170.0, PI, 300.0, 360, &SlpOptions::default()).unwrap();
    let f = p.metrics(&m, PI);
    let copper = min_copper(&m, 170.0, 360).unwrap().metrics(&m, PI);
    let volt = min_voltage(&m, 170.0, PI, 360, &SlpOptions::default()).unwrap().metrics(&m, PI);
    // The bus as the inverter sees it: the back-EMF and the ohmic drop together.
    assert!(f.peak_bus_voltage_v.expect("bounded") <= 300.0, "{f:?}");
    assert!(f.torque_ripple_pp_percent <= 1e-4);
    assert!(f.mean_copper_loss_w >= copper.mean_copper_loss_w - 1e-9);
    assert!(f.mean_copper_loss_w <= volt.mean_copper_loss_w, "{} vs {}", f.mean_copper_loss_w, volt.mean_copper_loss_w);
    // At zero speed the copper optimum is returned; it jumps, so above zero it fits no bus, and the
    // loss rises continuously from it: at 0.02 rad/s within 1e-4 of it, the profile under the bus.
    let still = speed_scheduled(&m, 170.0, 0.0, 300.0, 360, &SlpOptions::default()).unwrap();
    assert!((still.metrics(&m, 0.0).mean_copper_loss_w - copper.mean_copper_loss_w).abs() < 1e-9);
    let slow = speed_scheduled(&m, 170.0, 0.02, 300.0, 360, &SlpOptions::default()).unwrap().metrics(&m, 0.02);
    assert!(slow.peak_bus_voltage_v.expect("bounded") <= 300.0, "{slow:?}");
    assert!((slow.mean_copper_loss_w - copper.mean_copper_loss_w).abs() < 1e-4 * copper.mean_copper_loss_w);
    // Above the top speed: the bus is too low, and the error says what would be needed.
    match speed_scheduled(&m, 170.0, 20.0, 300.0, 360, &SlpOptions::default()) {
        Err(ControlError::BusTooLow { needed_v, .. }) => assert!(needed_v > 300.0),
        other => panic!("expected BusTooLow, got {other:?}"),
    }
}

#[test]
fn speed_scheduled_is_the_minimum_of_a_convex_problem() {
    // In Phi² the feasible set is convex and the loss convex: every blend (linear in Phi²) of the
    // optimum with another profile under the bus is under the bus too, ripple-free, and no less
    // lossy than the optimum.
    let m = rs();
    let (bus, n) = (260.0, 120);
    let best = speed_scheduled(&m, 170.0, W, bus, n, &SlpOptions::default()).unwrap();
    let fb = best.metrics(&m, W);
    assert!(fb.peak_bus_voltage_v.expect("bounded") <= bus && fb.torque_ripple_pp_percent <= 1e-4, "{fb:?}");
    let others = [
        min_voltage(&m, 170.0, W, n, &SlpOptions::default()).unwrap(),
        min_voltage(&m, 170.0, W, n, &SlpOptions { polish_loss: false, ..SlpOptions::default() }).unwrap(),
        speed_scheduled(&m, 170.0, W, 250.0, n, &SlpOptions::default()).unwrap(),
    ];
    // Those under the bus with the ohmic drop (the paper's voltage optimum bounds only the back-EMF).
    let under: Vec<_> =
        others.iter().filter(|o| o.metrics(&m, W).peak_bus_voltage_v.is_some_and(|v| v <= bus)).collect();
    assert!(!under.is_empty());
    for other in under {
        for k in 1..10 {
            let t = k as f64 / 10.0;
            let mut blend = best.clone();
            for (b, o) in blend.flux_wb.iter_mut().zip(&other.flux_wb) {
                *b = ((1.0 - t) * *b * *b + t * o * o).sqrt();
            }
            let f = blend.metrics(&m, W);
            assert!(
                f.peak_bus_voltage_v.expect("bounded") <= bus * (1.0 + 1e-9),
                "blend {t} of {}: {f:?}",
                other.strategy
            );
            assert!(f.torque_ripple_pp_percent <= 1e-6, "{f:?}");
            assert!(f.mean_copper_loss_w >= fb.mean_copper_loss_w * (1.0 - 1e-9), "blend {t}: {f:?} beats {fb:?}");
        }
    }
    // The loss falls as the bus rises, from the voltage optimum to the copper optimum.
    let loss = |v: f64| speed_scheduled(&m, 170.0, W, v, n, &SlpOptions::default()).unwrap().metrics(&m, W);
    let (a, b, c) = (loss(250.0).mean_copper_loss_w, fb.mean_copper_loss_w, loss(400.0).mean_copper_loss_w);
    assert!(a > b && b > c, "{a} {b} {c}");
}

#[test]
fn a_scheduled_family_blends_ripple_free_between_speeds() {
    use vr_control::{FeedforwardStrategy, Interpolation, SpeedBlend};
    let m = rs();
    let n = 120;
    let fam = ScheduledFamily::design(&m, 170.0, &[0.0, 3.0, 6.0, 9.0], 300.0, n, &SlpOptions::default()).unwrap();
    assert_eq!(fam.speeds, vec![0.0, 3.0, 6.0], "9 rad/s is above what 300 V allows");
    let period = m.period();
    let mut flux = [0.0; 3];
    for (blend, speed) in [0.0, 1.0, 2.5, 4.5, 6.0, 8.0]
        .into_iter()
        .flat_map(|w| [(SpeedBlend::Interpolate, w), (SpeedBlend::NextFaster, w)])
    {
        let ff = fam.feedforward(Interpolation::Linear, blend).unwrap();
        for k in 0..n / 3 {
            // On the grid the blend of ripple-free profiles is exactly ripple-free, and at half torque
            // the sqrt(K) scaling (20) still holds.
            for (t, want) in [(170.0, 170.0), (85.0, 85.0)] {
                let x = k as f64 * period / n as f64;
                ff.flux_set_points(t, x, speed, &mut flux);
                let torque: f64 = (0..3)
                    .map(|j| flux[j].powi(2) * m.magnetics().torque_coefficient(x + j as f64 * period / 3.0))
                    .sum();
                assert!((torque - want).abs() <= 1e-9 * want, "speed {speed}, x {x}: {torque}");
            }
        }
        // The peak voltage at its own speed: under the bus with the next faster table; with the
        // blend, under V w / w_a between speeds w_a < w_b (convexity in Phi²).
        if speed <= fam.top_speed {
            let mut profile = fam.profiles[0].clone();
            for (k, f) in profile.flux_wb.iter_mut().enumerate() {
                ff.flux_set_points(170.0, k as f64 * period / n as f64, speed, &mut flux);
                *f = flux[0];
            }
            let v = profile.metrics(&m, speed).peak_bus_voltage_v.expect("bounded");
            let below = fam.speeds.iter().copied().filter(|w| *w <= speed).fold(0.0, f64::max);
            let bound = match blend {
                SpeedBlend::NextFaster => 300.0,
                SpeedBlend::Interpolate if below > 0.0 => 300.0 * speed / below,
                SpeedBlend::Interpolate => f64::INFINITY,
            };
            assert!(v <= bound * (1.0 + 1e-9), "{blend:?} at speed {speed}: {v} V > {bound}");
        }
    }
}

#[test]
fn every_strategy_is_ripple_free_on_other_motors() {
    let lin = vr_linear::example_linear_motor();
    for (motor, torque, speed) in [(four_phase(), 60.0, 1.0), (lin, 150.0, 0.05)] {
        let samples = 24 * motor.n_phases();
        for s in Strategy::ALL {
            let p = design(&motor, s, &DesignPoint { torque, speed, samples, bus_voltage_v: Some(1e4) })
                .unwrap_or_else(|e| panic!("{} {}: {e}", motor.name(), s.cli_name()));
            let f = p.metrics(&motor, speed);
            assert!(f.torque_ripple_pp_percent <= 1e-4, "{} {}: {f:?}", motor.name(), s.cli_name());
            assert!(f.max_flux_wb <= motor.flux_limit_wb() + 1e-9);
        }
    }
}

#[test]
fn min_copper_beats_a_brute_force_search_on_a_coarse_grid() {
    let m = rs();
    let samples = 36;
    let p = min_copper(&m, 170.0, samples).unwrap();
    let k = samples / 3;
    let lim2 = m.flux_limit_wb().powi(2);
    for g in 0..k {
        let idx: Vec<usize> = (0..3).map(|j| g + j * k).collect();
        let x: Vec<f64> = idx.iter().map(|&i| p.position(i)).collect();
        let h: Vec<f64> = x.iter().map(|x| m.magnetics().torque_coefficient(*x)).collect();
        let ours: f64 = idx.iter().zip(&x).map(|(&i, x)| m.magnetics().current(*x, p.flux_wb[i]).powi(2)).sum();
        // Brute force over the torque split between any two phases with positive h.
        let pos: Vec<usize> = (0..3).filter(|&j| h[j] > 0.0).collect();
        let mut best = f64::INFINITY;
        let steps = 4000;
        if pos.len() == 1 {
            let u = 170.0 / h[pos[0]];
            best = m.magnetics().current(x[pos[0]], u.sqrt()).powi(2);
        } else {
            for s in 0..=steps {
                let ua = lim2 * s as f64 / steps as f64;
                let ub = (170.0 - h[pos[0]] * ua) / h[pos[1]];
                if ub < 0.0 || ub > lim2 {
                    continue;
                }
                let c = m.magnetics().current(x[pos[0]], ua.sqrt()).powi(2)
                    + m.magnetics().current(x[pos[1]], ub.sqrt()).powi(2);
                best = best.min(c);
            }
        }
        assert!(ours <= best * (1.0 + 1e-9), "group {g}: {ours} > brute force {best}");
    }
}

#[test]
fn min_voltage_is_no_worse_than_a_perturbed_feasible_profile() {
    // Optimality check by perturbation: feasible neighbours of the optimum (moved, then projected back
    // onto exact torque) never have a lower peak.
    let m = rs();
    let p = min_voltage(&m, 170.0, W, 72, &SlpOptions::default()).unwrap();
    let base = p.peak_slope();
    let mut seed = 1u64;
    for _ in 0..200 {
        let mut q = p.clone();
        for f in q.flux_wb.iter_mut() {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let r = ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5;
            *f = (*f * (1.0 + 0.002 * r)).clamp(0.0, 0.85);
        }
        // Project each group back onto the torque.
        let k = 72 / 3;
        for g in 0..k {
            let t: f64 = (0..3)
                .map(|j| q.phase_flux(g, j).powi(2) * m.magnetics().torque_coefficient(q.position(g + j * k)))
                .sum();
            let s = (170.0 / t).sqrt();
            for j in 0..3 {
                q.flux_wb[g + j * k] *= s;
            }
        }
        if q.flux_wb.iter().any(|f| *f > 0.85) {
            continue;
        }
        assert!(q.peak_slope() >= base * (1.0 - 1e-6), "{} < {}", q.peak_slope(), base);
    }
}

#[test]
fn scaling_law_20_keeps_torque_ripple_free() {
    let m = rs();
    let p = min_voltage(&m, 170.0, W, 180, &SlpOptions::default()).unwrap();
    let table = ProfileTable::new(p.clone()).unwrap();
    for t in [10.0, 85.0, 170.0, -50.0, -170.0] {
        for n in 0..180 {
            let x = n as f64 * m.period() / 180.0;
            let flux: Vec<f64> = (0..3).map(|j| table.flux(m.phase_position(x, j), t).0).collect();
            let torque = m.torque(x, &flux);
            assert!((torque - t).abs() < 1e-6 * 170.0, "T = {t} at sample {n}: {torque}");
        }
    }
    // Above the design torque: saturates and says so.
    let (phi, sat) = table.flux(0.0, 200.0);
    assert!(sat && (phi - p.flux_wb[0]).abs() < 1e-12);
}

#[test]
fn infeasible_torque_names_the_largest_feasible() {
    let m = rs();
    for s in [Strategy::MinCopper, Strategy::MinVoltage] {
        match design(&m, s, &point(250.0, W, 360)) {
            Err(ControlError::InfeasibleTorque { largest_feasible, .. }) => {
                assert!((largest_feasible - 197.1).abs() < 0.2, "{largest_feasible}")
            }
            other => panic!("{}: expected InfeasibleTorque, got {other:?}", s.cli_name()),
        }
    }
    let e = design(&m, Strategy::Classic(ClassicShape::Cubic), &point(250.0, W, 360)).unwrap_err();
    assert!(e.to_string().contains("largest feasible"), "{e}");
}

#[test]
fn bad_design_points_are_refused() {
    let m = rs();
    let cases = [
        (point(170.0, W, 361), "samples"),
        (point(0.0, W, 360), "torque"),
        (point(-5.0, W, 360), "torque"),
        (point(170.0, -1.0, 360), "speed"),
    ];
    for (pt, field) in cases {
        let e = design(&m, Strategy::MinVoltage, &pt).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let e = speed_scheduled(&m, 170.0, PI, 0.0, 360, &SlpOptions::default()).unwrap_err();
    assert!(e.to_string().contains("bus_voltage_v"), "{e}");
    assert!(Strategy::from_cli_name("fastest").is_err());
}

#[test]
fn table_interpolates_between_samples() {
    let m = rs();
    let p: SampledProfile = min_voltage(&m, 170.0, W, 360, &SlpOptions::default()).unwrap();
    for interp in [vr_control::Interpolation::Linear, vr_control::Interpolation::Smooth] {
        let table = ProfileTable::new(p.clone()).unwrap().interpolation(interp);
        // Between samples the torque stays within 0.1 % of the set point.
        for n in 0..360 {
            let x = (n as f64 + 0.5) * m.period() / 360.0;
            let flux: Vec<f64> = (0..3).map(|j| table.flux(m.phase_position(x, j), 170.0).0).collect();
            let t = m.torque(x, &flux);
            assert!((t - 170.0).abs() < 0.17, "{interp:?} at {n}: {t}");
        }
    }
}

#[test]
fn feedforward_phases_agree_with_the_table_phase_by_phase() {
    use vr_control::{FeedforwardStrategy, Interpolation, TableFeedforward};
    let m = rs();
    let p = min_voltage(&m, 170.0, W, 120, &SlpOptions::default()).unwrap();
    for interp in [Interpolation::Linear, Interpolation::Smooth] {
        let table = ProfileTable::new(p.clone()).unwrap().interpolation(interp);
        let ff = TableFeedforward::new("t", table.clone());
        let mut flux = [0.0; 3];
        for k in -500..500 {
            let x = k as f64 * 0.000_731 + 1e-7;
            for torque in [170.0, 60.0, -120.0, 250.0] {
                let sat = ff.flux_set_points(torque, x, 1.0, &mut flux);
                for (j, f) in flux.iter().enumerate() {
                    let (want, want_sat) = table.flux(m.phase_position(x, j), torque);
                    assert!((f - want).abs() <= 1e-12, "{interp:?} x {x} T {torque} phase {j}: {f} vs {want}");
                    assert_eq!(sat, want_sat);
                }
            }
        }
    }
}

/// With the controller's R_1 and resistance 10 % high, a profile designed on the controller's model
/// is not ripple-free on the plant even if the plant's flux follows it exactly: the torque-sharing
/// feedforward itself carries the mismatch (about 6.8 % p-p). An inner loop can only add to that, so
/// robustness beyond it needs adaptation or torque feedback, not a better flux or current loop.
#[test]
fn feedforward_designed_on_a_wrong_model_carries_the_mismatch() {
    let plant = rs();
    let est = Motor::new(MotorParams {
        name: "estimate".into(),
        geometry: *plant.geometry(),
        magnetics: SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.6, 0.9, -0.2], 150.0).unwrap(),
        resistance_ohm: 1.65,
        flux_limit_wb: 0.85,
        mechanics: Mechanics { inertia: 0.05, damping: 0.02 },
    })
    .unwrap();
    let p = min_voltage(&est, 170.0, W, 360, &SlpOptions::default()).unwrap();
    let on_plant = p.metrics(&plant, W);
    let mean = on_plant.mean_torque;
    let ripple = on_plant.torque_ripple_pp_percent * 170.0 / mean;
    assert!((150.0..158.0).contains(&mean), "{mean}");
    assert!((5.5..8.5).contains(&ripple), "{ripple}");
    assert!(p.metrics(&est, W).torque_ripple_pp_percent < 1e-4);
}
