//! Issue 19: the voltage-limited designs (min-voltage, min-bus-voltage, speed-scheduled) on saturated
//! flux maps, clean and with the quirks of real FEA tables, against an independent baseline: every
//! classic torque-sharing shape at a spread of overlaps and turn-ons, designed by its own code path
//! (`classic`), and the figures recomputed from the profiles' fluxes here.

use vr_drive::control::design::{
    classic, min_bus_voltage, min_voltage, speed_scheduled, ClassicOptions, ClassicShape, SlpOptions,
};
use vr_drive::control::SampledProfile;
use vr_drive::core::{Magnetics, Motor};

const SAMPLES: usize = 120;

fn load(path: &str) -> Motor<Magnetics> {
    vr_drive::tables::load_motor(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path).as_path())
        .unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The flux maps: the shipped 6/4 and 8/6, and quirky 12/8 and 8/6 tables (alignment half a degree
/// off the stated one; a noisy current column).
fn motors() -> Vec<(&'static str, Motor<Magnetics>)> {
    [
        "examples/motors/srm-6-4.ron",
        "examples/motors/srm-8-6.ron",
        "tests/data/quirks/srm-12-8-shifted.ron",
        "tests/data/quirks/srm-8-6-noisy-current.ron",
    ]
    .into_iter()
    .map(|p| (p, load(p)))
    .collect()
}

/// Peak back-EMF per unit speed, `max |Phi(n+1) - Phi(n-1)|` over the period (computed here).
pub(crate) fn central(p: &SampledProfile) -> f64 {
    let f = &p.flux_wb;
    let n = f.len();
    (0..n).map(|k| (f[(k + 1) % n] - f[(k + n - 1) % n]).abs()).fold(0.0, f64::max)
}

/// The bus peak `max |w dPhi/dx + r i|` at `speed` (computed here from the fluxes and the model).
pub(crate) fn bus(motor: &Motor<Magnetics>, p: &SampledProfile, speed: f64) -> f64 {
    use vr_drive::core::MagneticModel;
    let f = &p.flux_wb;
    let n = f.len();
    let dx = p.period / n as f64;
    (0..n)
        .map(|k| {
            let slope = (f[(k + 1) % n] - f[(k + n - 1) % n]) / (2.0 * dx);
            let i = motor.magnetics().current(k as f64 * dx, f[k]);
            (speed * slope + motor.resistance_ohm() * i).abs()
        })
        .fold(0.0, f64::max)
}

/// Every classic shape that carries `torque`, at overlaps from a quarter to the whole phase shift
/// and at the automatic and three other turn-ons.
fn classics(motor: &Motor<Magnetics>, torque: f64) -> Vec<SampledProfile> {
    let period = motor.period();
    let mut out = Vec::new();
    for shape in [ClassicShape::Linear, ClassicShape::Cubic, ClassicShape::Sinusoidal, ClassicShape::Exponential] {
        for overlap_fraction in [0.15, 0.35, 0.5, 0.75, 1.0] {
            for turn_on in [None, Some(0.13 * period), Some(0.41 * period), Some(0.77 * period)] {
                if let Ok(p) = classic(motor, shape, torque, SAMPLES, &ClassicOptions { turn_on, overlap_fraction }) {
                    out.push(p);
                }
            }
        }
    }
    out
}

fn ripple(motor: &Motor<Magnetics>, p: &SampledProfile) -> f64 {
    p.metrics(motor, 1.0).torque_ripple_pp_percent
}

#[test]
fn min_voltage_converges_and_is_no_higher_than_any_classic_shape() {
    for (name, motor) in motors() {
        let top = motor.max_ripple_free_torque();
        for fraction in [0.05, 0.5, 0.9] {
            let t = fraction * top;
            let v = min_voltage(&motor, t, 10.0, SAMPLES, &SlpOptions::default())
                .unwrap_or_else(|e| panic!("{name} at {t}: {e}"));
            assert!(ripple(&motor, &v) < 1e-6, "{name} at {t}: ripple {}", ripple(&motor, &v));
            let e = central(&v);
            for c in classics(&motor, t) {
                assert!(
                    e <= central(&c) * (1.0 + 1e-9),
                    "{name} at {t}: min-voltage {e} above a classic {}",
                    central(&c)
                );
            }
        }
    }
}

#[test]
fn min_bus_voltage_is_no_higher_than_any_classic_shape_or_the_voltage_optimum() {
    for (name, motor) in motors().into_iter().skip(1).take(2) {
        let t = 0.5 * motor.max_ripple_free_torque();
        let w = 40.0;
        let b = min_bus_voltage(&motor, t, w, SAMPLES, &SlpOptions::default()).unwrap();
        let v = min_voltage(&motor, t, w, SAMPLES, &SlpOptions::default()).unwrap();
        assert!(ripple(&motor, &b) < 1e-6);
        let peak = bus(&motor, &b, w);
        assert!(peak <= bus(&motor, &v, w) * (1.0 + 1e-9), "{name}: {peak} vs min-voltage's {}", bus(&motor, &v, w));
        for c in classics(&motor, t) {
            assert!(peak <= bus(&motor, &c, w) * (1.0 + 1e-9), "{name}: {peak} above a classic {}", bus(&motor, &c, w));
        }
        // The paper's figure: the voltage optimum's back-EMF peak is no higher than min-bus-voltage's.
        assert!(central(&v) <= central(&b) * (1.0 + 1e-3), "{name}: {} vs {}", central(&v), central(&b));
    }
}

#[test]
fn speed_scheduled_fits_where_a_classic_shape_fits_and_is_no_lossier() {
    for (name, motor) in motors() {
        let t = 0.5 * motor.max_ripple_free_torque();
        let w = 40.0;
        let cs = classics(&motor, t);
        // A bus a little above the smallest classic bus peak: at least one classic shape fits.
        let Some(smallest) = cs.iter().map(|c| bus(&motor, c, w)).min_by(f64::total_cmp) else { continue };
        let v_bus = 1.02 * smallest;
        let s = speed_scheduled(&motor, t, w, v_bus, SAMPLES, &SlpOptions::default())
            .unwrap_or_else(|e| panic!("{name} at {v_bus} V: {e}"));
        assert!(ripple(&motor, &s) < 1e-6);
        assert!(bus(&motor, &s, w) <= v_bus * (1.0 + 1e-9), "{name}: {} over {v_bus}", bus(&motor, &s, w));
        let loss = s.metrics(&motor, w).mean_copper_loss_w;
        let best = cs
            .iter()
            .filter(|c| bus(&motor, c, w) <= v_bus)
            .map(|c| c.metrics(&motor, w).mean_copper_loss_w)
            .fold(f64::INFINITY, f64::min);
        assert!(loss <= best * (1.0 + 1e-9), "{name}: loss {loss} above the best fitting classic {best}");
    }
}

/// Continuous in speed: the loss of the speed-scheduled profile under a fixed bus changes little
/// between neighbouring speeds and never falls as the speed rises (the bound only tightens).
#[test]
fn speed_scheduled_loss_is_continuous_and_non_decreasing_in_speed() {
    let motor = load("examples/motors/srm-8-6.ron");
    let t = 0.5 * motor.max_ripple_free_torque();
    let losses: Vec<f64> = [30.0, 31.0, 32.0]
        .iter()
        .map(|w| {
            let p = speed_scheduled(&motor, t, *w, 150.0, SAMPLES, &SlpOptions::default()).unwrap();
            p.metrics(&motor, *w).mean_copper_loss_w
        })
        .collect();
    for pair in losses.windows(2) {
        assert!(pair[1] >= pair[0] * (1.0 - 1e-3), "{losses:?}");
        assert!(pair[1] <= pair[0] * 1.05, "{losses:?}");
    }
}

/// A closed loop at the motor's own bus: the shipped 8/6 at 10 % of its rated speed under 24 V (its
/// rated bus is 298 V), the minimum-peak-voltage profiles on its flux map. The bus is tight: the
/// profile needs more than half of it (ohmic drop included). The inner loop runs out of bus only
/// while it builds the flux up from zero, the mean torque is the command, and the torque ripple is
/// that of the loop's own switching.
#[test]
fn a_closed_loop_at_the_motors_own_bus_is_ripple_free_within_its_pwm_ripple() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = root.join("examples/configs/srm-8-6-tight-bus.ron");
    let file = vr_drive::tables::read_drive_file(&path).unwrap();
    let bus = 24.0;
    // What the design needs of the bus at this speed: the profile at the top level, 16 N·m.
    let motor = vr_drive::tables::load_motor(&root.join("examples/motors/srm-8-6.ron")).unwrap();
    let speed = 7.854;
    let profile = vr_drive::control::design::min_voltage(&motor, 16.0, speed, 240, &Default::default()).unwrap();
    let needed = profile.metrics(&motor, speed).peak_bus_voltage_v.expect("bounded");
    assert!(needed > 0.5 * bus && needed < bus, "the profile needs {needed} V of the {bus} V bus");
    let mut drive = vr_drive::tables::build_drive(&path, file).unwrap();
    let (s, _) = drive.run(None).unwrap();
    // Only the first periods, which build the flux up from zero, may use the whole bus.
    assert!(s.saturated_percent < 0.5, "the loop ran out of bus: {s:?}");
    assert!((s.torque_mean - 10.0).abs() < 5e-4 * 10.0, "mean torque {}", s.torque_mean);
    assert!(
        s.torque_ripple_pp <= 1.1 * s.torque_ripple_expected_pp,
        "ripple {} N·m p-p against the loop's own switching {} N·m p-p",
        s.torque_ripple_pp,
        s.torque_ripple_expected_pp
    );
    assert!(s.energy_residual_percent.abs() < 1e-4, "{s:?}");
}

/// The certified lower bound (`min_voltage_lower_bound`) on the saturated 8/6 flux map, on the
/// table with the noisy current column and on the one with alignment half a degree off, at 50 % and
/// 90 % of the largest ripple-free torque: at or below the peak of every profile it bounds
/// (min-voltage's, and every classic shape's of the scan, all recomputed here from the fluxes), and
/// tight: min-voltage is certified within 20 % of the global minimum (the closing note gives the
/// figures).
#[test]
fn the_certified_lower_bound_is_below_every_profile_and_tight_on_flux_maps() {
    use vr_drive::control::design::min_voltage_lower_bound;
    let speed = 7.854;
    for path in [
        "examples/motors/srm-8-6.ron",
        "tests/data/quirks/srm-8-6-noisy-current.ron",
        "tests/data/quirks/srm-8-6-shifted.ron",
    ] {
        let motor = load(path);
        let volts = |p: &SampledProfile| speed * central(p) / (2.0 * p.period / p.samples() as f64);
        for fraction in [0.5, 0.9] {
            let torque = fraction * motor.max_ripple_free_torque();
            let bound = min_voltage_lower_bound(&motor, torque, speed, SAMPLES).unwrap();
            let design = min_voltage(&motor, torque, speed, SAMPLES, &SlpOptions::default()).unwrap();
            let peak = volts(&design);
            eprintln!("{path} at {torque:.3}: bound {bound:.4} V, min-voltage {peak:.4} V");
            assert!(bound > 0.0 && bound <= peak, "{path} at {torque}: bound {bound} V above min-voltage's {peak} V");
            assert!(peak <= 1.2 * bound, "{path} at {torque}: bound {bound} V, min-voltage {peak} V: not tight");
            for c in classics(&motor, torque) {
                assert!(
                    bound <= volts(&c),
                    "{path} at {torque}: bound {bound} V above a classic shape's {} V",
                    volts(&c)
                );
            }
        }
    }
}

/// An independent check of the bound on tiny grids, two samples a phase: there each torque group
/// is its own cycle of slope links (`k` to `k + 2`), so the global minimum of the central
/// difference is found by brute force. For a trial slope `c`, a dynamic programme over a fine grid
/// of fluxes (every sample's `[0, cap]` in 400 steps, the first sample's flux fixed in turn, the
/// links exact) finds the largest torque any profile on that grid gives; where that reaches the
/// design torque, a profile with exactly the design torque lies on the segment from zero flux (the
/// set is convex and the torque continuous), so the smallest such `c` is a true profile's peak. The
/// bound is never above it, and within 10 % of it (plus the flux grid's resolution).
#[test]
fn the_certified_lower_bound_is_below_a_brute_force_global_minimum_on_tiny_grids() {
    use vr_drive::control::design::min_voltage_lower_bound;
    use vr_drive::core::MagneticModel;
    const STEPS: usize = 400;
    for path in
        ["examples/motors/srm-8-6.ron", "tests/data/quirks/srm-8-6-noisy-current.ron", "examples/motors/srm-6-4.ron"]
    {
        let motor = load(path);
        let (p, m) = (motor.n_phases(), motor.magnetics());
        let n = 2 * p;
        let dx = motor.period() / n as f64;
        let x: Vec<f64> = (0..n).map(|k| k as f64 * dx).collect();
        let cap: Vec<f64> = x.iter().map(|x| motor.flux_cap(*x)).collect();
        let cycle = |g: usize| (0..p).map(move |j| g + 2 * j);
        let largest = (0..2)
            .map(|g| cycle(g).map(|k| m.torque(x[k], cap[k]).max(0.0)).sum::<f64>())
            .fold(f64::INFINITY, f64::min);
        for fraction in [0.5, 0.9] {
            let torque = fraction * largest;
            let bound = min_voltage_lower_bound(&motor, torque, 1.0, n).unwrap() * 2.0 * dx;
            let mut brute = 0.0f64;
            for g in 0..2 {
                let ks: Vec<usize> = cycle(g).collect();
                let flux = |j: usize, i: usize| cap[ks[j]] * i as f64 / STEPS as f64;
                let t: Vec<Vec<f64>> =
                    (0..p).map(|j| (0..=STEPS).map(|i| m.torque(x[ks[j]], flux(j, i))).collect()).collect();
                let reaches = |c: f64| -> bool {
                    (0..=STEPS).any(|first| {
                        let mut best = vec![f64::NEG_INFINITY; STEPS + 1];
                        best[first] = t[0][first];
                        for (j, tj) in t.iter().enumerate().skip(1) {
                            // The best sum up to the previous sample within `c` of each flux: a
                            // sliding-window maximum over the previous sample's grid.
                            let mut next = vec![f64::NEG_INFINITY; STEPS + 1];
                            let mut window = std::collections::VecDeque::new();
                            let (mut lo, mut hi) = (0usize, 0usize);
                            for (i, slot) in next.iter_mut().enumerate() {
                                let f = flux(j, i);
                                while hi <= STEPS && flux(j - 1, hi) <= f + c {
                                    while window.back().is_some_and(|&b: &usize| best[b] <= best[hi]) {
                                        window.pop_back();
                                    }
                                    window.push_back(hi);
                                    hi += 1;
                                }
                                while lo < hi && flux(j - 1, lo) < f - c {
                                    lo += 1;
                                }
                                while window.front().is_some_and(|&b| b < lo) {
                                    window.pop_front();
                                }
                                let closes = j < p - 1 || (f - flux(0, first)).abs() <= c;
                                if let (Some(&b), true) = (window.front(), closes) {
                                    *slot = best[b] + tj[i];
                                }
                            }
                            best = next;
                        }
                        best.iter().any(|v| *v >= torque)
                    })
                };
                let (mut lo, mut hi) = (0.0, cap.iter().copied().fold(0.0, f64::max));
                assert!(reaches(hi), "{path}: no profile at {torque}");
                for _ in 0..40 {
                    let c = 0.5 * (lo + hi);
                    if reaches(c) {
                        hi = c;
                    } else {
                        lo = c;
                    }
                }
                brute = brute.max(hi);
            }
            let resolution = 2.0 * cap.iter().copied().fold(0.0, f64::max) / STEPS as f64;
            eprintln!("{path} at {torque:.3} on {n} samples: bound {bound:.5} Wb, brute force {brute:.5} Wb");
            assert!(bound <= brute * (1.0 + 1e-9), "{path} at {torque}: bound {bound} above the brute force {brute}");
            assert!(brute <= 1.1 * bound + resolution, "{path} at {torque}: bound {bound}, brute force {brute}");
        }
    }
}
