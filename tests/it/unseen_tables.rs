//! Issue 19, items 1 and 6, on tables unlike the shipped ones (`examples/make_srm_table.rs unseen`,
//! written here into a scratch directory): a 4-phase 16/12, a 5-phase 10/8 from a Maxwell export
//! (no end row, no 0 A row, the odd negative half), a 2-phase 4/2 whose least inductance is not half
//! a period from alignment, a 6/4 on 11 x 8 nodes, mild and strong saturation, half a period from
//! alignment, a sweep that starts unaligned (`aligned_at: 22.5`), one that starts at -7.5° (`Auto`),
//! and a 181 x 41 table. On each: the voltage-limited designs converge (no note, or one that states
//! the remaining gap) and are no worse than every classic shape of an independent scan (other
//! overlaps and turn-ons than the designs' own), the figures recomputed here from the fluxes.

use std::path::PathBuf;
use std::sync::OnceLock;

use crate::tabulated::make_srm_table::{unseen_files, unseen_machines};
use crate::voltage_limited::{bus, central};
use vr_drive::control::design::{
    classic, min_bus_voltage, min_voltage, speed_scheduled, ClassicOptions, ClassicShape, SlpOptions,
};
use vr_drive::control::{ControlError, SampledProfile};
use vr_drive::core::{MagneticModel, Magnetics, Motor};

const SAMPLES: usize = 120;

/// The scratch directory with every unseen table and motor file, written once per test run.
fn dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("vr-unseen-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for (name, text) in unseen_files() {
            std::fs::write(d.join(name), text).unwrap();
        }
        d
    })
}

fn load(stem: &str) -> Motor<Magnetics> {
    vr_drive::tables::load_motor(&dir().join(format!("{stem}.ron"))).unwrap_or_else(|e| panic!("{stem}: {e}"))
}

/// Mean copper loss `r Σ_j i_j² ` over the samples, from the model's currents.
fn loss(motor: &Motor<Magnetics>, p: &SampledProfile) -> f64 {
    let n = p.flux_wb.len();
    let dx = p.period / n as f64;
    let s: f64 = p.flux_wb.iter().enumerate().map(|(k, f)| motor.magnetics().current(k as f64 * dx, *f).powi(2)).sum();
    motor.resistance_ohm() * motor.n_phases() as f64 * s / n as f64
}

/// Torque ripple (% p-p) of the model's own torque summed over the phases at each sample.
fn ripple(motor: &Motor<Magnetics>, p: &SampledProfile) -> f64 {
    let (n, ph) = (p.flux_wb.len(), motor.n_phases());
    let dx = p.period / n as f64;
    let t: Vec<f64> = (0..n)
        .map(|k| {
            (0..ph).map(|j| (k + j * n / ph) % n).map(|m| motor.magnetics().torque(m as f64 * dx, p.flux_wb[m])).sum()
        })
        .collect();
    let (lo, hi) = t.iter().fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    100.0 * (hi - lo) / p.design_torque
}

/// Every classic shape that carries `torque` at overlaps and turn-ons the designs' own scan does
/// not use (and the automatic turn-on).
fn classics(motor: &Motor<Magnetics>, torque: f64) -> Vec<SampledProfile> {
    let period = motor.period();
    let mut out = Vec::new();
    for shape in [ClassicShape::Linear, ClassicShape::Cubic, ClassicShape::Sinusoidal, ClassicShape::Exponential] {
        for overlap_fraction in [0.15, 0.25, 0.35, 0.45, 0.65, 0.8, 0.95] {
            let ons = (0..14).map(|c| Some((c as f64 + 0.37) * period / 14.0)).chain([None]);
            for turn_on in ons {
                if let Ok(p) = classic(motor, shape, torque, SAMPLES, &ClassicOptions { turn_on, overlap_fraction }) {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// A design's notes: none, or each one stating the gap left (a number with its unit or a
/// percentage), never a bare "did not converge".
fn converged(what: &str, p: &SampledProfile) {
    for note in &p.notes {
        assert!(!note.contains("raise max_iterations"), "{what}: {note}");
        assert!(note.contains('%') || note.contains("predicting"), "{what}: a note without its gap: {note}");
    }
}

#[test]
fn every_unseen_table_loads_as_its_machine() {
    for (stem, m, layout, _, _) in unseen_machines() {
        let motor = load(stem);
        let t = motor.magnetics().as_tabulated().expect("a flux map");
        let warnings = t.warnings().join("\n");
        assert_eq!(warnings.contains("mirrored"), layout.half, "{stem}: {warnings}");
        assert_eq!(warnings.contains("no 0 A row"), !layout.zero_row, "{stem}: {warnings}");
        assert_eq!(warnings.contains("folded the negative-current half"), layout.negative, "{stem}: {warnings}");
        assert!(motor.max_ripple_free_torque() > 0.0, "{stem}");
        // The model's flux between the nodes against the machine's own (the interpolation error of
        // the node spacing: 2 % of the top flux on the 11 x 8 table, 0.5 % on the others).
        let top = m.flux(0.0, m.srm.i_max);
        let tol = if layout.steps <= 10 { 0.02 } else { 0.005 } * top;
        for k in 0..23 {
            let x = (k as f64 + 0.41) * motor.period() / 23.0;
            for q in [0.13, 0.52, 0.91] {
                let i = q * m.srm.i_max;
                let (model, exact) = (t.flux_at_current(x, i), m.flux(x, i));
                assert!((model - exact).abs() < tol, "{stem}: x {x}, {i} A: {model} Wb against {exact} Wb");
            }
        }
    }
}

#[test]
fn min_voltage_on_unseen_tables_converges_and_is_no_higher_than_any_classic_shape() {
    for (stem, ..) in unseen_machines() {
        let motor = load(stem);
        let t = 0.5 * motor.max_ripple_free_torque();
        let v = min_voltage(&motor, t, 10.0, SAMPLES, &SlpOptions::default()).unwrap_or_else(|e| panic!("{stem}: {e}"));
        converged(stem, &v);
        assert!(ripple(&motor, &v) < 1e-6, "{stem}: ripple {}", ripple(&motor, &v));
        let e = central(&v);
        for c in classics(&motor, t) {
            assert!(e <= central(&c) * (1.0 + 1e-9), "{stem}: min-voltage {e} above a classic {}", central(&c));
        }
    }
}

/// Min-bus-voltage at half the largest ripple-free torque and the speed where min-voltage's
/// back-EMF is 100 V: no higher a bus peak than any classic shape or min-voltage.
#[test]
fn min_bus_voltage_on_unseen_tables_is_no_higher_than_any_classic_shape() {
    for stem in ["srm-16-12", "srm-10-8", "srm-4-2", "srm-6-4-coarse", "srm-8-6-strong"] {
        let motor = load(stem);
        let t = 0.5 * motor.max_ripple_free_torque();
        let v = min_voltage(&motor, t, 1.0, SAMPLES, &SlpOptions::default()).unwrap();
        let w = 100.0 / v.metrics(&motor, 1.0).peak_voltage_v.unwrap();
        let b =
            min_bus_voltage(&motor, t, w, SAMPLES, &SlpOptions::default()).unwrap_or_else(|e| panic!("{stem}: {e}"));
        converged(stem, &b);
        assert!(ripple(&motor, &b) < 1e-6, "{stem}");
        let peak = bus(&motor, &b, w);
        assert!(peak <= bus(&motor, &v, w) * (1.0 + 1e-9), "{stem}: {peak} V vs min-voltage's {}", bus(&motor, &v, w));
        for c in classics(&motor, t) {
            assert!(
                peak <= bus(&motor, &c, w) * (1.0 + 1e-9),
                "{stem}: {peak} V above a classic {}",
                bus(&motor, &c, w)
            );
        }
    }
}

/// Min-bus-voltage on the shipped 8/6 and the quirky 8/6 (end rows that disagree, alignment off)
/// at half the largest ripple-free torque and two speeds: it converges (no note), and its bus peak
/// is no higher than an independent check finds below it: every classic shape of
/// [`finer_classics`] (none of them the design's own starts), and speed-scheduled, which under a bus
/// 0.5 % below that peak must find nothing that fits (the least bus under which its feasibility
/// problem has a solution is what min-bus-voltage claims to find), while under 2 % above it it does.
#[test]
fn min_bus_voltage_on_shipped_and_quirky_tables_converges_and_nothing_fits_below_it() {
    for path in ["examples/motors/srm-8-6.ron", "tests/data/quirks/srm-8-6-quirky.ron"] {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
        let motor = vr_drive::tables::load_motor(&file).unwrap_or_else(|e| panic!("{path}: {e}"));
        let t = 0.5 * motor.max_ripple_free_torque();
        let cs = finer_classics(&motor, t);
        for w in [78.54, 157.08] {
            let what = format!("{path} at {t:.3} N·m, {w} rad/s");
            let b = min_bus_voltage(&motor, t, w, SAMPLES, &SlpOptions::default())
                .unwrap_or_else(|e| panic!("{what}: {e}"));
            assert!(b.notes.is_empty(), "{what}: {:?}", b.notes);
            assert!(ripple(&motor, &b) < 1e-6, "{what}");
            let peak = bus(&motor, &b, w);
            for c in &cs {
                assert!(
                    peak <= bus(&motor, c, w) * (1.0 + 1e-9),
                    "{what}: {peak} V above a classic {}",
                    bus(&motor, c, w)
                );
            }
            // Not a check that cannot fail: a little above the peak, speed-scheduled does fit.
            let above = 1.02 * peak;
            let s = speed_scheduled(&motor, t, w, above, SAMPLES, &SlpOptions::default())
                .unwrap_or_else(|e| panic!("{what}: under {above} V: {e}"));
            assert!(bus(&motor, &s, w) <= above * (1.0 + 1e-9), "{what}");
            let below = 0.995 * peak;
            match speed_scheduled(&motor, t, w, below, SAMPLES, &SlpOptions::default()) {
                Ok(s) => panic!(
                    "{what}: speed-scheduled fits {} V under {below} V, below min-bus's {peak} V",
                    bus(&motor, &s, w)
                ),
                Err(ControlError::BusTooLow { .. }) => {}
                Err(e) => panic!("{what}: {e}"),
            }
        }
    }
}

/// Where 40 bus LPs stop short (the quirky 8/6 at 90 % of its largest ripple-free torque, 78.54
/// rad/s, 120 samples: "stopped after 40 LPs with the last LP still predicting 8.28e-6 of the
/// peak" before session 13), the sequential QP after them converges: no note, the torque
/// ripple-free, and the bus peak within 0.2 % of the least an independent search reaches:
/// speed-scheduled (a minimum-loss problem under the bus, another method) fits nothing under a bus
/// 0.2 % below it, and fits under 2 % above it (so the check can fail).
#[test]
fn min_bus_voltage_converges_where_the_bus_lps_stopped_short() {
    let path = "tests/data/quirks/srm-8-6-quirky.ron";
    let motor = load_path(path);
    converges_and_nothing_fits_below(path, &motor, 0.9 * motor.max_ripple_free_torque(), 78.54);
}

/// Where the sequential QP after the bus LPs stopped short too (the noisy-current 8/6 at 11.5 N·m,
/// 157.08 rad/s, 120 samples: "stopped after 60 QPs with the last QP still predicting 4.61e-5 of
/// the peak" at 219.40 V before session 14: the steps projected onto the exact torque lost what the
/// QP gained, until the second-order correction), it converges (218.52 V), and the same check as
/// above holds: no note, ripple-free, speed-scheduled fits nothing under a bus 0.2 % below its peak
/// and fits under 2 % above it.
#[test]
fn min_bus_voltage_converges_where_the_bus_qps_stopped_short() {
    let path = "tests/data/quirks/srm-8-6-noisy-current.ron";
    converges_and_nothing_fits_below(path, &load_path(path), 11.5, 157.08);
}

fn load_path(path: &str) -> Motor<Magnetics> {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    vr_drive::tables::load_motor(&file).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Min-bus-voltage at `t` N·m and `w` rad/s on 120 samples has no note and no ripple, and
/// speed-scheduled (a minimum-loss problem under the bus, another method) fits nothing under a bus
/// 0.2 % below its bus peak and fits under one 2 % above it (so the check can fail).
fn converges_and_nothing_fits_below(path: &str, motor: &Motor<Magnetics>, t: f64, w: f64) {
    let what = format!("{path} at {t:.3} N·m, {w} rad/s");
    let b = min_bus_voltage(motor, t, w, SAMPLES, &SlpOptions::default()).unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(b.notes.is_empty(), "{what}: {:?}", b.notes);
    assert!(ripple(motor, &b) < 1e-6, "{what}");
    let peak = bus(motor, &b, w);
    let above = 1.02 * peak;
    let s = speed_scheduled(motor, t, w, above, SAMPLES, &SlpOptions::default())
        .unwrap_or_else(|e| panic!("{what}: under {above} V: {e}"));
    assert!(bus(motor, &s, w) <= above * (1.0 + 1e-9), "{what}");
    let below = 0.998 * peak;
    match speed_scheduled(motor, t, w, below, SAMPLES, &SlpOptions::default()) {
        Ok(s) => {
            panic!("{what}: speed-scheduled fits {} V under {below} V, below min-bus's {peak} V", bus(motor, &s, w))
        }
        Err(ControlError::BusTooLow { .. }) => {}
        Err(e) => panic!("{what}: {e}"),
    }
}

/// Every classic shape that carries `torque` on a scan finer than the designs' own (which takes
/// the overlaps 0.1 to 1 of the phase shift in steps of about 0.1 and 25 turn-ons per period, then
/// refines about each family's best by a pattern search): 20 overlaps 0.06 to 0.99 and 30 turn-ons
/// per period, none of them the designs' own, each shape made by `classic` at its overlap and
/// turn-on.
fn finer_classics(motor: &Motor<Magnetics>, torque: f64) -> Vec<SampledProfile> {
    let period = motor.period();
    let mut out = Vec::new();
    for shape in [ClassicShape::Linear, ClassicShape::Cubic, ClassicShape::Sinusoidal, ClassicShape::Exponential] {
        for k in 0..20 {
            let overlap_fraction = 0.06 + 0.93 * k as f64 / 19.0;
            for c in 0..30 {
                let turn_on = Some((c as f64 + 0.29) * period / 30.0);
                if let Ok(p) = classic(motor, shape, torque, SAMPLES, &ClassicOptions { turn_on, overlap_fraction }) {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// Speed-scheduled at a tenth and at half the largest ripple-free torque, under a bus just above the
/// smallest classic bus peak of [`finer_classics`] and under one twice that: it fits, and it is no
/// lossier than the least lossy shape of that scan that fits, within the solvers' 1e-6 (at a tenth
/// of the torque on the mild 8/6 under the tighter bus a shape of a scan like it was 4.3 % less
/// lossy, before the design searched every family's shapes about the scan's best; at a tenth of the
/// torque on the 16/12 the design fell back to a classic shape 2.2 times the loss of the profile
/// that fits, before its descent kept every iterate under the bus).
#[test]
fn speed_scheduled_on_unseen_tables_fits_and_is_no_lossier_than_any_fitting_classic_shape() {
    unseen_no_lossier_than_a_finer_scan(0.1);
}

/// The same at half the torque.
#[test]
fn speed_scheduled_at_half_the_torque_on_unseen_tables_is_no_lossier_than_any_fitting_classic_shape() {
    unseen_no_lossier_than_a_finer_scan(0.5);
}

fn unseen_no_lossier_than_a_finer_scan(fraction: f64) {
    for (stem, ..) in unseen_machines() {
        if stem == "srm-8-6-fine" {
            continue; // its machine is the shipped 8/6's, tested below
        }
        no_lossier_than_a_finer_scan(stem, &load(stem), fraction);
    }
}

/// The same on the shipped flux maps and the quirky tables (noise, shifted alignment, end rows).
#[test]
fn speed_scheduled_on_shipped_and_quirky_tables_is_no_lossier_than_any_fitting_classic_shape() {
    for path in [
        "examples/motors/srm-6-4.ron",
        "examples/motors/srm-8-6.ron",
        "tests/data/quirks/srm-8-6-quirky.ron",
        "tests/data/quirks/srm-12-8-quirky.ron",
        "tests/data/quirks/srm-8-6-noisy-current.ron",
    ] {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
        let motor = vr_drive::tables::load_motor(&file).unwrap_or_else(|e| panic!("{path}: {e}"));
        for fraction in [0.1, 0.5] {
            no_lossier_than_a_finer_scan(path, &motor, fraction);
        }
    }
}

/// [`speed_scheduled_on_unseen_tables_fits_and_is_no_lossier_than_any_fitting_classic_shape`] at
/// one torque.
fn no_lossier_than_a_finer_scan(name: &str, motor: &Motor<Magnetics>, fraction: f64) {
    let t = fraction * motor.max_ripple_free_torque();
    let cs = finer_classics(motor, t);
    assert!(!cs.is_empty(), "{name} at {t}: no classic shape of the scan carries it");
    let w = 100.0 / (central(&cs[0]) / (2.0 * motor.period() / SAMPLES as f64));
    let buses: Vec<f64> = cs.iter().map(|c| bus(motor, c, w)).collect();
    let losses: Vec<f64> = cs.iter().map(|c| loss(motor, c)).collect();
    let smallest = buses.iter().copied().fold(f64::INFINITY, f64::min);
    for v_bus in [1.02 * smallest, 2.0 * smallest] {
        let what = format!("{name} at {t:.3} N·m, {w:.2} rad/s, {v_bus:.1} V");
        let s = speed_scheduled(motor, t, w, v_bus, SAMPLES, &SlpOptions::default())
            .unwrap_or_else(|e| panic!("{what}: {e}"));
        converged(&what, &s);
        assert!(ripple(motor, &s) < 1e-6, "{what}");
        assert!(bus(motor, &s, w) <= v_bus * (1.0 + 1e-9), "{what}: {} V", bus(motor, &s, w));
        let best = (0..cs.len()).filter(|&k| buses[k] <= v_bus).map(|k| losses[k]).fold(f64::INFINITY, f64::min);
        let l = loss(motor, &s);
        eprintln!("{what}: loss {l} W, best fitting classic {best} W ({:+.3} %)", 100.0 * (l / best - 1.0));
        assert!(l <= best * (1.0 + 1e-6), "{what}: loss {l} W above a fitting classic's {best} W");
    }
}

/// Continuous in speed and in the bus: on the 16/12 at a tenth of its torque (where, on 360 samples
/// at 235 rad/s, the loss used to jump from 9.9 W under a 1500 V bus to 141 W under 1000 V), the loss under a fixed bus never
/// falls as the speed rises and changes little between neighbouring speeds, and under a falling bus
/// at one speed it never falls and moves by little between neighbouring buses.
#[test]
fn speed_scheduled_on_the_16_12_is_continuous_in_speed_and_bus() {
    let motor = load("srm-16-12");
    let t = 0.1 * motor.max_ripple_free_torque();
    let design = |w: f64, v: f64| {
        let p = speed_scheduled(&motor, t, w, v, SAMPLES, &SlpOptions::default()).unwrap();
        assert!(bus(&motor, &p, w) <= v * (1.0 + 1e-9));
        loss(&motor, &p)
    };
    let by_speed: Vec<f64> = [200.0, 206.0, 212.0].iter().map(|w| design(*w, 1000.0)).collect();
    let by_bus: Vec<f64> = [1500.0, 1250.0, 1000.0].iter().map(|v| design(235.0, *v)).collect();
    for losses in [&by_speed, &by_bus] {
        for pair in losses.windows(2) {
            assert!(pair[1] >= pair[0] * (1.0 - 2e-3), "{losses:?}");
            assert!(pair[1] <= pair[0] * 1.05, "{losses:?}");
        }
    }
}
