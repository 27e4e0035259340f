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
/// tight: min-voltage is certified within 6 % of the global minimum (1.9-4.9 % measured; 20 % was
/// allowed before the bound tightened each sample's flux box).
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
            assert!(peak <= 1.06 * bound, "{path} at {torque}: bound {bound} V, min-voltage {peak} V: not tight");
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
/// bound is never above it, and within 2 % of it (plus the flux grid's resolution) at 50 % and 90 % of
/// the grid's largest ripple-free torque, within 30 % at 10 % (the noisy table's is 25 % off).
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
        for fraction in [0.1, 0.5, 0.9] {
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
            // 0.2-0.6 % apart at 50 and 90 %; 1.2 % (shipped) and 25 % (noisy) at 10 %.
            let tight = if fraction < 0.2 { 1.3 } else { 1.02 };
            assert!(brute <= tight * bound + resolution, "{path} at {torque}: bound {bound}, brute force {brute}");
        }
    }
}

/// Min-voltage's own objective, the largest step `2 max_k |Phi(k+1) - Phi(k)|` (which bounds the
/// central difference), against an independent brute-force search on 8 samples (two a phase) of
/// the 4-phase flux maps, at 10 %, 50 % and 90 % of that grid's largest ripple-free torque.
///
/// On 8 samples the even samples form one torque group and the odd ones the other, and each step
/// links an even sample to an odd one. So, with the even fluxes fixed, each odd sample `k` may take
/// any flux in the interval within `E/2` of both neighbours (and within `[0, cap]`), independently
/// of the others; the odd group's torque is continuous on that product of intervals, which is
/// connected, so it takes exactly the design torque somewhere in it if and only if the design torque
/// lies between the sums of the per-sample least and largest torques over the intervals. The search
/// enumerates three even fluxes on a grid (the fourth solved for the exact torque by bisection, on
/// each branch), tests that condition (the least and largest from the torque at the interval's ends
/// and at a fine grid inside it, an inner estimate of the true range, so every `E` it accepts has a
/// true profile), bisects on `E`, then refines the best configuration by a pattern search, and does
/// the same with the roles of the two groups swapped. Every `E` it finds is the peak of a true
/// ripple-free profile: min-voltage's may be no more than 0.1 % above it.
#[test]
fn min_voltage_is_no_higher_than_a_brute_force_search_on_eight_samples() {
    use vr_drive::core::MagneticModel;
    const GRID: usize = 16;
    const FINE: usize = 200;
    for path in ["examples/motors/srm-8-6.ron", "tests/data/quirks/srm-8-6-noisy-current.ron"] {
        let motor = load(path);
        let m = motor.magnetics();
        let n = 8;
        let dx = motor.period() / n as f64;
        let x: Vec<f64> = (0..n).map(|k| k as f64 * dx).collect();
        let cap: Vec<f64> = x.iter().map(|x| motor.flux_cap(*x)).collect();
        let tq = |k: usize, f: f64| m.torque(x[k], f.clamp(0.0, cap[k]));
        // Per sample, the torque at a fine grid of fluxes in [0, cap].
        let fine: Vec<Vec<f64>> =
            (0..n).map(|k| (0..=FINE).map(|i| tq(k, cap[k] * i as f64 / FINE as f64)).collect()).collect();
        let largest = (0..2)
            .map(|g| (0..4).map(|j| tq(g + 2 * j, cap[g + 2 * j]).max(0.0)).sum::<f64>())
            .fold(f64::INFINITY, f64::min);
        for fraction in [0.1, 0.5, 0.9] {
            let torque = fraction * largest;
            // The fluxes of sample `k` with torque `want`: every crossing of the fine grid, bisected.
            let solve = |k: usize, want: f64| -> Vec<f64> {
                let mut out = Vec::new();
                for i in 0..FINE {
                    let (a, b) = (fine[k][i] - want, fine[k][i + 1] - want);
                    if a == 0.0 {
                        out.push(cap[k] * i as f64 / FINE as f64);
                    } else if a * b < 0.0 {
                        let (mut lo, mut hi) = (cap[k] * i as f64 / FINE as f64, cap[k] * (i + 1) as f64 / FINE as f64);
                        for _ in 0..60 {
                            let mid = 0.5 * (lo + hi);
                            if (tq(k, mid) - want) * a > 0.0 {
                                lo = mid;
                            } else {
                                hi = mid;
                            }
                        }
                        out.push(0.5 * (lo + hi));
                    }
                }
                if fine[k][FINE] == want {
                    out.push(cap[k]);
                }
                out
            };
            // The other group's least and largest torque (inner estimates) with `fixed` set.
            let fits = |fixed: &[(usize, f64)], other: &[usize], e: f64| -> bool {
                let (mut least, mut most) = (0.0, 0.0);
                for &k in other {
                    let (a, b) = (
                        fixed.iter().find(|p| p.0 == (k + n - 1) % n).unwrap().1,
                        fixed.iter().find(|p| p.0 == (k + 1) % n).unwrap().1,
                    );
                    let lo = (a.max(b) - 0.5 * e).max(0.0);
                    let hi = (a.min(b) + 0.5 * e).min(cap[k]);
                    if lo > hi {
                        return false;
                    }
                    let (ta, tb) = (tq(k, lo), tq(k, hi));
                    let (mut l, mut h) = (ta.min(tb), ta.max(tb));
                    let first = (lo / cap[k] * FINE as f64).ceil() as usize;
                    let last = ((hi / cap[k] * FINE as f64).floor() as usize).min(FINE);
                    for t in fine[k].iter().take(last + 1).skip(first) {
                        l = l.min(*t);
                        h = h.max(*t);
                    }
                    least += l;
                    most += h;
                }
                least <= torque && torque <= most
            };
            // The smallest E at which the fixed group's fluxes `f` (three given, the last solved)
            // leave the other group room for the torque, or infinity.
            let best_for = |group: &[usize], other: &[usize], f3: [f64; 3], e_hi: f64| -> f64 {
                let rest = torque - (0..3).map(|j| tq(group[j], f3[j])).sum::<f64>();
                let mut best = f64::INFINITY;
                for last in solve(group[3], rest) {
                    let fixed: Vec<(usize, f64)> =
                        (0..3).map(|j| (group[j], f3[j])).chain([(group[3], last)]).collect();
                    let top = e_hi.min(best);
                    if !fits(&fixed, other, top) {
                        continue;
                    }
                    let (mut lo, mut hi) = (0.0, top);
                    for _ in 0..40 {
                        let mid = 0.5 * (lo + hi);
                        if fits(&fixed, other, mid) {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    best = best.min(hi);
                }
                best
            };
            let e_max = 2.0 * cap.iter().copied().fold(0.0, f64::max);
            let mut brute = f64::INFINITY;
            for (group, other) in [([0, 2, 4, 6], [1, 3, 5, 7]), ([1, 3, 5, 7], [0, 2, 4, 6])] {
                let at = |j: usize, i: usize| cap[group[j]] * i as f64 / GRID as f64;
                let mut best = (f64::INFINITY, [0.0; 3]);
                for a in 0..=GRID {
                    for b in 0..=GRID {
                        for c in 0..=GRID {
                            let f3 = [at(0, a), at(1, b), at(2, c)];
                            let e = best_for(&group, &other, f3, e_max.min(best.0));
                            if e < best.0 {
                                best = (e, f3);
                            }
                        }
                    }
                }
                // Pattern search about the best configuration.
                let mut step = cap.iter().copied().fold(0.0, f64::max) / GRID as f64;
                while step > 1e-7 && best.0.is_finite() {
                    let mut moved = false;
                    for j in 0..3 {
                        for s in [-step, step] {
                            let mut f3 = best.1;
                            f3[j] = (f3[j] + s).clamp(0.0, cap[group[j]]);
                            let e = best_for(&group, &other, f3, best.0);
                            if e < best.0 {
                                best = (e, f3);
                                moved = true;
                            }
                        }
                    }
                    if !moved {
                        step *= 0.5;
                    }
                }
                brute = brute.min(best.0);
            }
            let v = min_voltage(&motor, torque, 1.0, n, &SlpOptions::default())
                .unwrap_or_else(|e| panic!("{path} at {torque}: {e}"));
            assert!(ripple(&motor, &v) < 1e-6, "{path} at {torque}: ripple {}", ripple(&motor, &v));
            let f = &v.flux_wb;
            let step = (0..n).map(|k| 2.0 * (f[(k + 1) % n] - f[k]).abs()).fold(0.0, f64::max);
            eprintln!("{path} at {torque:.3} on {n} samples: min-voltage {step:.6} Wb, brute force {brute:.6} Wb");
            assert!(brute.is_finite(), "{path} at {torque}: the search found no profile");
            assert!(
                step <= brute * (1.0 + 1e-3),
                "{path} at {torque}: min-voltage {step} above the brute force {brute}"
            );
        }
    }
}

/// The table with its end row 4 % off is the shipped 8/6 with that row repaired: at 10 % of the
/// largest ripple-free torque on 360 samples, min-voltage finds the same peak on both, within
/// 0.1 %. (A sample at the aligned position, whose torque is zero to rounding at every flux, once
/// had its flux sent to the cap by the projection onto the torque, a jump that made every longer
/// step fail: 74.12 V against 61.18 V at 78.54 rad/s.)
#[test]
fn min_voltage_on_the_end_row_table_matches_the_shipped_table_at_a_small_torque() {
    let shipped = load("examples/motors/srm-8-6.ron");
    let end_row = load("tests/data/quirks/srm-8-6-end-row.ron");
    let torque = 0.1 * shipped.max_ripple_free_torque();
    let peak = |m: &Motor<Magnetics>| {
        let p = min_voltage(m, torque, 1.0, 360, &SlpOptions::default()).unwrap();
        assert!(ripple(m, &p) < 1e-6);
        central(&p)
    };
    let (a, b) = (peak(&shipped), peak(&end_row));
    assert!((a - b).abs() <= 1e-3 * a, "shipped {a}, end row {b}");
}

/// At 10 % of the largest ripple-free torque, where the design has several local minima on a noisy
/// table and the bound was loosest (17 % on the shipped 8/6, 65-92 % on the noisy-current table
/// before the bound tightened each sample's flux box): on the shipped 8/6 and the noisy-current
/// 8/6, min-voltage's back-EMF peak (recomputed here from its fluxes)
/// - is no higher than any shape of the independent classic scan above,
/// - is no higher than the back-EMF peak of the min-bus-voltage profile at the same point (to 0.1 %:
///   min-voltage bounds twice every step, `2 |Phi(k+1) - Phi(k)|`, which is at least the central
///   difference reported, and min-bus-voltage reshapes it),
/// - and is certified by the lower bound: within 2.5 % of the global minimum on the shipped table
///   (1.8 % measured) and 25 % on the noisy one (17 % measured; its torque is noisy from sample to
///   sample, which the relaxation follows less well).
#[test]
fn min_voltage_at_a_small_torque_is_certified_and_no_higher_than_min_bus_voltage_or_any_classic_shape() {
    use vr_drive::control::design::min_voltage_lower_bound;
    let speed = 78.54;
    for (path, tight) in [("examples/motors/srm-8-6.ron", 1.025), ("tests/data/quirks/srm-8-6-noisy-current.ron", 1.25)]
    {
        let motor = load(path);
        let torque = 0.1 * motor.max_ripple_free_torque();
        let volts = |p: &SampledProfile| speed * central(p) / (2.0 * p.period / p.samples() as f64);
        let v = min_voltage(&motor, torque, speed, SAMPLES, &SlpOptions::default()).unwrap();
        assert!(ripple(&motor, &v) < 1e-6, "{path}: ripple {}", ripple(&motor, &v));
        let peak = volts(&v);
        for c in classics(&motor, torque) {
            assert!(peak <= volts(&c) * (1.0 + 1e-9), "{path}: min-voltage {peak} V above a classic {} V", volts(&c));
        }
        let b = min_bus_voltage(&motor, torque, speed, SAMPLES, &SlpOptions::default()).unwrap();
        assert!(ripple(&motor, &b) < 1e-6);
        let emf = volts(&b);
        assert!(peak <= emf * (1.0 + 1e-3), "{path}: min-voltage {peak} V, min-bus-voltage's back-EMF {emf} V");
        let bound = min_voltage_lower_bound(&motor, torque, speed, SAMPLES).unwrap();
        eprintln!("{path} at {torque:.4}: bound {bound:.4} V, min-voltage {peak:.4} V, min-bus-voltage {emf:.4} V");
        assert!(bound <= peak, "{path}: bound {bound} V above min-voltage's {peak} V");
        assert!(peak <= tight * bound, "{path}: bound {bound} V, min-voltage {peak} V: not within {tight}");
    }
}

/// The best classic shape that `profile --compare` reports (and the designs are checked against)
/// has a bounded peak: made again by `classic` on twice and four times the samples, its peak slope
/// does not go on growing (a square-root edge, `sqrt(f T / h)` where a share leaves zero with a
/// non-zero slope, grows by 1.41 at every refinement; on the shipped 8/6 at half torque the scan's
/// least grid peak was such an exponential, printed "unbounded"), and its figures carry numbers.
/// Cubic and sinusoidal shares leave zero with zero slope, so their peaks are bounded: the best is
/// no higher than the least of the test's own cubic and sinusoidal shapes at the scan's overlaps
/// and turn-ons.
#[test]
fn the_best_classic_shape_has_a_bounded_peak() {
    use vr_drive::control::design::{best_classic, ClassicObjective, DesignPoint};
    let slope = |p: &SampledProfile| central(p) * p.flux_wb.len() as f64 / (2.0 * p.period);
    for path in ["examples/motors/srm-8-6.ron", "tests/data/quirks/srm-12-8-quirky.ron"] {
        let motor = load(path);
        let t = 0.5 * motor.max_ripple_free_torque();
        let w = 78.54;
        // The test's own bounded shapes at the scan's overlaps and turn-ons (24 a period).
        let mut least_bounded: f64 = f64::INFINITY;
        for shape in [ClassicShape::Cubic, ClassicShape::Sinusoidal] {
            for overlap_fraction in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0] {
                for k in 0..24 {
                    let turn_on = Some(k as f64 * motor.period() / 24.0);
                    if let Ok(p) = classic(&motor, shape, t, SAMPLES, &ClassicOptions { turn_on, overlap_fraction }) {
                        least_bounded = least_bounded.min(central(&p));
                    }
                }
            }
        }
        assert!(least_bounded.is_finite(), "{path}: no cubic or sinusoidal shape carries {t}");
        for objective in [ClassicObjective::BackEmf, ClassicObjective::BusPeak] {
            let (p, shape, options) = best_classic(&motor, t, w, SAMPLES, objective)
                .unwrap_or_else(|e| panic!("{path}: {e}"))
                .unwrap_or_else(|| panic!("{path}: no classic shape carries {t}"));
            let fine = classic(&motor, shape, t, 2 * SAMPLES, &options).unwrap();
            let finer = classic(&motor, shape, t, 4 * SAMPLES, &options).unwrap();
            let (s0, s1, s2) = (slope(&p), slope(&fine), slope(&finer));
            assert!(
                s1 <= 1.2 * s0 || s2 <= 1.2 * s1,
                "{path} {objective:?}: {shape:?} at {options:?}: peak slope {s0} -> {s1} -> {s2} V s/rad"
            );
            if objective == ClassicObjective::BackEmf {
                assert!(
                    central(&p) <= least_bounded * (1.0 + 1e-9),
                    "{path}: best {} above a bounded shape's {least_bounded}",
                    central(&p)
                );
            }
            let point = DesignPoint { torque: t, speed: w, samples: SAMPLES, bus_voltage_v: None };
            let (_, figures) =
                vr_drive::figures::best_classic_with_figures(&motor, &point, objective, Some(w)).unwrap().unwrap();
            assert!(
                figures.peak_voltage_v.is_some_and(f64::is_finite)
                    && figures.peak_bus_voltage_v.is_some_and(f64::is_finite),
                "{path} {objective:?}: the best classic shape reported unbounded"
            );
        }
    }
}

/// Speed-scheduled near the end of the bus (120 samples; session 13 ran it on 360, 10-19 s under
/// load, where the stall below showed: on 120 it did not, and the next test is the one that fails
/// on the old code at 120): the profile designed at a higher speed
/// that fits under the same bus at a lower one (checked here from its fluxes and the model's
/// currents) bounds the lower speed's loss. On the 12/8 with its alignment half a degree off, at a
/// tenth of its largest ripple-free torque under 300 V (the bus ends near 269 rad/s), the design at
/// 242 rad/s lost 30.09 W on 360 samples where the one at 263.5 rad/s, which fits at 242, loses 7.76 W: its
/// trust-region descent stalled where the iterate sat at the bus (each step's rows took the
/// currents as fixed, so a step raised the ohmic drop over the bus, and the region shrank).
#[test]
fn speed_scheduled_near_the_end_of_the_bus_is_no_lossier_than_a_faster_design_that_fits() {
    let motor = load("tests/data/quirks/srm-12-8-shifted.ron");
    let t = 0.1 * motor.max_ripple_free_torque();
    let (v_bus, slow, fast) = (300.0, 241.97, 263.48);
    let design = |w: f64| {
        speed_scheduled(&motor, t, w, v_bus, SAMPLES, &SlpOptions::default())
            .unwrap_or_else(|e| panic!("{w} rad/s: {e}"))
    };
    let (p_slow, p_fast) = (design(slow), design(fast));
    let loss = |p: &SampledProfile| p.metrics(&motor, 1.0).mean_copper_loss_w;
    for (p, w) in [(&p_slow, slow), (&p_fast, fast)] {
        assert!(ripple(&motor, p) < 1e-6, "{w} rad/s: ripple {}", ripple(&motor, p));
        assert!(bus(&motor, p, w) <= v_bus * (1.0 + 1e-9), "{w} rad/s: bus peak {}", bus(&motor, p, w));
    }
    let fits = bus(&motor, &p_fast, slow);
    assert!(fits <= v_bus, "the {fast} rad/s design needs {fits} V at {slow} rad/s: no bound here");
    assert!(
        loss(&p_slow) <= loss(&p_fast) * (1.0 + 1e-3),
        "{slow} rad/s: {} W, above the {} W of the {fast} rad/s design that fits there",
        loss(&p_slow),
        loss(&p_fast)
    );
}

/// Continuity near the end of the bus, where session 13's sweep found speed-scheduled's loss
/// dropping as the speed rose: the shipped 8/6 at a thousandth of its largest ripple-free torque
/// under 300 V (the bus ends near 3230 rad/s), at 0.9 and 0.98 of that end, 120 samples. The old
/// design lost 0.717 W at 2908.1 rad/s, the one at 3166.6 rad/s 0.442 W (now 0.0993 and 0.1556 W):
/// its convex steps, scaled by the flux limit rather than by these fluxes (a few hundredths of
/// it), ended `InsufficientProgress`, and the projection onto the exact torque took its steps over
/// the bus. The bound is independent of the design's own figures: the faster profile is checked
/// to fit at the lower speed by this file's own bus sum, and both losses are `profile` metrics.
#[test]
fn speed_scheduled_is_continuous_near_the_end_of_the_bus_at_a_small_torque() {
    let motor = load("examples/motors/srm-8-6.ron");
    let t = 1e-3 * motor.max_ripple_free_torque();
    let (v_bus, slow, fast) = (300.0, 2908.1, 3166.6);
    let design = |w: f64| {
        speed_scheduled(&motor, t, w, v_bus, SAMPLES, &SlpOptions::default())
            .unwrap_or_else(|e| panic!("{w} rad/s: {e}"))
    };
    let (p_slow, p_fast) = (design(slow), design(fast));
    for (p, w) in [(&p_slow, slow), (&p_fast, fast)] {
        assert!(p.notes.is_empty(), "{w} rad/s: {:?}", p.notes);
        assert!(ripple(&motor, p) < 1e-6, "{w} rad/s: ripple {}", ripple(&motor, p));
        assert!(bus(&motor, p, w) <= v_bus * (1.0 + 1e-9), "{w} rad/s: bus peak {}", bus(&motor, p, w));
    }
    let fits = bus(&motor, &p_fast, slow);
    assert!(fits <= v_bus, "the {fast} rad/s design needs {fits} V at {slow} rad/s: no bound here");
    let (slow_loss, fast_loss) =
        (p_slow.metrics(&motor, slow).mean_copper_loss_w, p_fast.metrics(&motor, slow).mean_copper_loss_w);
    assert!(
        slow_loss <= fast_loss * (1.0 + 1e-3),
        "{slow} rad/s: {slow_loss} W, above the {fast_loss} W of the {fast} rad/s design, which fits there"
    );
}
