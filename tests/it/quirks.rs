//! Flux maps with the quirks of real FEA exports (`tests/data/quirks/`, written by
//! `examples/make_srm_table.rs quirks`): an end row that disagrees, a noisy current column, an
//! alignment half a degree off the stated one, and flux that barely rises near the top current
//! with noise on it. Every one of the ten loads with its warnings (where the spline between
//! positions is not provably increasing in current, the repair of `slope_repair.rs` says what it
//! changed), the model is monotone, energy-consistent and periodic, it passes through the cleaned
//! table, designs on it match the clean table's, a closed-loop drive runs on it, and the same quirks
//! beyond their limits (and `srm-8-6-decreasing`, a table refused on purpose) are refused naming the
//! row.

use std::path::{Path, PathBuf};

use crate::tabulated::make_srm_table::{
    decreasing_table, quirk_files, quirk_machines, quirk_variants, refused_files, AnalyticSrm, Quirks,
};
use vr_drive::core::file::TableKind;
use vr_drive::core::tabulated::{Alignment, TabulatedModel};
use vr_drive::core::{MagneticModel, Magnetics, Motor};
use vr_drive::tables::{load_motor, parse_table};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/quirks")
}

fn tabulated(m: &Motor<Magnetics>) -> &TabulatedModel {
    m.magnetics().as_tabulated().expect("a flux-map motor")
}

/// Every shipped quirky motor: (file name, variant, machine, motor). Each must load.
fn shipped() -> Vec<(String, &'static str, AnalyticSrm, Motor<Magnetics>)> {
    let mut out = Vec::new();
    for (stem, m, ..) in quirk_machines() {
        for (suffix, _) in quirk_variants() {
            let file = format!("{stem}-{suffix}.ron");
            let motor = load_motor(&dir().join(&file)).unwrap_or_else(|e| panic!("{file}: {e}"));
            out.push((file, suffix, m, motor));
        }
    }
    out
}

/// The quirks' own numbers: no quirk at all.
const CLEAN: Quirks = Quirks {
    shift_deg: 0.0,
    end_row_factor: 1.0,
    first_row_factor: 1.0,
    current_noise: 0.0,
    flux_noise: 0.0,
    flat_top: false,
    seed: 0,
};

#[test]
fn shipped_quirk_tables_are_the_generators() {
    for (name, text) in quirk_files().into_iter().chain(refused_files()) {
        let shipped = std::fs::read_to_string(dir().join(&name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(shipped == text, "{name} differs from `cargo run --example make_srm_table -- quirks`");
    }
}

#[test]
fn each_quirk_loads_with_its_warning() {
    let end = "dropped the repeated end point";
    let noisy = "the currents differ between positions by up to";
    let shifted = "aligned_at is 0 but the table's alignment";
    let flat = "made the flux increasing in current";
    let repaired = "the spline interpolant between positions is not provably increasing in current";
    for (file, suffix, _, motor) in shipped() {
        let w = tabulated(&motor).warnings().join("\n");
        let want: &[&str] = match suffix {
            "end-row" => &[end],
            "noisy-current" => &[noisy],
            "shifted" => &[shifted],
            "flat-noisy" => &[flat, repaired],
            "quirky" => &[end, noisy, shifted, flat, repaired],
            _ => unreachable!(),
        };
        for s in [end, noisy, shifted, flat, repaired] {
            // Noise also makes the end row differ a little from the first: noted, either way.
            if s == end && matches!(suffix, "noisy-current" | "flat-noisy") {
                continue;
            }
            assert_eq!(w.contains(s), want.contains(&s), "{file}: `{s}` in\n{w}");
        }
        // The shift is found to the tenth of a degree: 0.5°.
        if want.contains(&shifted) {
            let at = w.split("is at ").nth(1).and_then(|r| r.split(' ').next()).unwrap_or("");
            let deg: f64 = at.parse().unwrap_or_else(|_| panic!("{file}: {w}"));
            assert!((deg - 0.5).abs() < 0.1, "{file}: found alignment {deg}°");
        }
        // The slope repair says where and how much: the flux between the nodes moved by well under
        // the noise (0.2 %), the torque by under 2 % of its largest, at a stated position and current.
        if want.contains(&repaired) {
            let note = tabulated(&motor).warnings().iter().find(|x| x.contains(repaired)).cloned().unwrap_or_default();
            let pct = |after: &str| -> f64 {
                let head = note.split(after).next().unwrap_or("");
                head.rsplit('(').next().and_then(|v| v.trim_end_matches(" % ").trim().parse().ok()).unwrap_or(f64::NAN)
            };
            let (flux_pct, torque_pct) = (pct("% of the largest flux"), pct("% of the largest torque"));
            assert!(flux_pct < 0.2 && torque_pct < 2.0, "{file}: flux {flux_pct} %, torque {torque_pct} %: {note}");
            assert!(note.contains("line ") && note.contains("at position "), "{file}: {note}");
        }
    }
}

/// The co-energy `∫_0^i Phi dι` of the model's own curve at `x`, by 3-point Gauss-Legendre per
/// tabulated current step (exact for its cubic pieces; linear above the table).
fn coenergy(t: &TabulatedModel, x: f64, i: f64) -> f64 {
    let g = [(-(0.6f64).sqrt(), 5.0 / 9.0), (0.0, 8.0 / 9.0), ((0.6f64).sqrt(), 5.0 / 9.0)];
    let mut edges: Vec<f64> = t.table_currents().iter().copied().filter(|c| *c < i).collect();
    edges.push(i);
    edges
        .windows(2)
        .map(|w| {
            let (m, h) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
            g.iter().map(|(u, wt)| wt * h * t.flux_at_current(x, m + h * u)).sum::<f64>()
        })
        .sum()
}

#[test]
fn quirky_models_are_monotone_and_energy_consistent() {
    for (file, _, m, motor) in shipped() {
        let t = tabulated(&motor);
        let i_max = m.i_max;
        let peak = (0..90).map(|k| t.torque_at_current(k as f64 * m.period() / 90.0, i_max).abs()).fold(0.0, f64::max);
        for k in 0..61 {
            let x = (k as f64 + 0.29) * m.period() / 61.0;
            // Monotone in current, finely between the nodes.
            let mut last = 0.0;
            for q in 1..=400 {
                let phi = t.flux_at_current(x, i_max * q as f64 / 400.0);
                assert!(phi > last, "{file}: flux not increasing at x {x}, {} A", i_max * q as f64 / 400.0);
                last = phi;
            }
            // Torque is the position derivative of the co-energy of the table's own curves.
            for q in [0.23, 0.61, 0.87, 0.97] {
                let i = q * i_max;
                let d = 1e-5;
                let fd = (coenergy(t, x + d, i) - coenergy(t, x - d, i)) / (2.0 * d);
                let phi = t.flux_at_current(x, i);
                let torque = t.torque(x, phi);
                assert!((torque - fd).abs() < 1e-5 * peak, "{file}: x {x}, {i} A: torque {torque} vs {fd}");
                let w = t.energy(x, phi);
                let w_exact = phi * i - coenergy(t, x, i);
                assert!((w - w_exact).abs() < 1e-9 * (1.0 + w.abs()), "{file}: energy {w} vs {w_exact}");
                // Periodic, flux and torque.
                let p = m.period();
                assert!((t.flux_at_current(x + p, i) - phi).abs() < 1e-12, "{file}: flux not periodic at x {x}");
                assert!((t.torque_at_current(x - p, i) - torque).abs() < 1e-9 * peak, "{file}: torque not periodic");
            }
        }
        // The torque continuous across every node position (the repair scales a node's slopes for
        // every cell it touches: C1 patches), at currents over the repaired top of the table.
        let (nx, _) = t.grid_size();
        for a in 0..nx {
            let x = t.node_position(a);
            for q in [0.7, 0.85, 0.93, 0.99] {
                let i = q * i_max;
                let (lo, hi) = (t.torque_at_current(x - 1e-9, i), t.torque_at_current(x + 1e-9, i));
                assert!((lo - hi).abs() < 1e-6 * peak, "{file}: torque jumps at node {a}, {i} A: {lo} vs {hi}");
            }
        }
    }
}

/// The co-energy's differential `dW' = Phi di + T dx` is exact, so its integral around any closed
/// loop of the `(x, i)` plane is zero: here rectangles over the top of the table (where the slope
/// repair acts) and over the whole current range, each leg integrated by 3-point Gauss-Legendre
/// between the table's own nodes (exact for the model's polynomial pieces), from the model's flux
/// and torque at current alone.
#[test]
fn a_closed_loop_of_work_is_zero_on_every_quirky_table() {
    let g = [(-(0.6f64).sqrt(), 5.0 / 9.0), (0.0, 8.0 / 9.0), ((0.6f64).sqrt(), 5.0 / 9.0)];
    let leg = |f: &dyn Fn(f64) -> f64, from: f64, to: f64, breaks: &[f64]| -> f64 {
        let (lo, hi) = (from.min(to), from.max(to));
        let mut edges = vec![lo];
        edges.extend(breaks.iter().copied().filter(|b| *b > lo && *b < hi));
        edges.push(hi);
        let sum: f64 = edges
            .windows(2)
            .map(|w| {
                let (c, h) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
                g.iter().map(|(u, wt)| wt * h * f(c + h * u)).sum::<f64>()
            })
            .sum();
        if to >= from {
            sum
        } else {
            -sum
        }
    };
    for (file, _, m, motor) in shipped() {
        let t = tabulated(&motor);
        let (nx, _) = t.grid_size();
        let p = m.period();
        let mut xs: Vec<f64> =
            (-(nx as i64)..2 * nx as i64).map(|a| t.node_position(0) + a as f64 * p / nx as f64).collect();
        xs.sort_by(f64::total_cmp);
        let is = t.table_currents().to_vec();
        for (x0, x1, i0, i1) in [
            (0.11 * p, 0.47 * p, 0.62 * m.i_max, 0.995 * m.i_max),
            (0.53 * p, 0.91 * p, 0.8 * m.i_max, 0.97 * m.i_max),
            (-0.2 * p, 0.3 * p, 0.05 * m.i_max, 0.99 * m.i_max),
        ] {
            let flux = |x: f64| move |i: f64| t.flux_at_current(x, i);
            let torque = |i: f64| move |x: f64| t.torque_at_current(x, i);
            // (x0, i0) -> (x1, i0) -> (x1, i1) -> (x0, i1) -> (x0, i0).
            let parts = [
                leg(&torque(i0), x0, x1, &xs),
                leg(&flux(x1), i0, i1, &is),
                leg(&torque(i1), x1, x0, &xs),
                leg(&flux(x0), i1, i0, &is),
            ];
            let total: f64 = parts.iter().sum();
            let scale: f64 = parts.iter().map(|v| v.abs()).sum();
            assert!(
                total.abs() < 1e-9 * scale,
                "{file}: loop {x0}..{x1}, {i0}..{i1} A: {total} J of {scale} ({parts:?})"
            );
        }
    }
}

/// The largest correction a load states, in Wb (0 when it made none).
fn stated_correction(t: &TabulatedModel) -> f64 {
    t.warnings()
        .iter()
        .find_map(|w| w.split("the largest correction is ").nth(1))
        .and_then(|r| r.split(' ').next())
        .map(|v| v.parse().expect("a number"))
        .unwrap_or(0.0)
}

#[test]
fn the_model_passes_through_the_cleaned_table() {
    for (file, _, m, motor) in shipped() {
        let t = tabulated(&motor);
        let csv = file.replace(".ron", "-fluxmap.csv");
        let text = std::fs::read_to_string(dir().join(&csv)).unwrap();
        let table = parse_table(&text, &csv, TableKind::Flux).unwrap();
        let allowed = stated_correction(t);
        assert!(allowed < 0.01 * t.peak_table_flux(), "{file}: correction {allowed} Wb");
        let mut worst = 0.0f64;
        for r in &table.rows {
            // The dropped end point is one period after the first position.
            if r.position > m.period() - 1e-9 {
                continue;
            }
            let d = (t.flux_at_current(r.position, r.current_a) - r.value).abs();
            worst = worst.max(d - allowed);
        }
        // Beyond the stated correction, only the regrouping's re-interpolation (a row's flux moved
        // along its own curve by a fraction of an ampere and back).
        assert!(worst < 1e-4 * t.peak_table_flux(), "{file}: {worst:.3e} Wb beyond the stated {allowed:.3e} Wb");
    }
}

/// A clean motor file of machine `m` (the same flux function, no quirks) in a scratch directory.
fn clean_motor(stem: &str, m: &AnalyticSrm, nx: usize, ni: usize, r: f64, flat_top: bool) -> Motor<Magnetics> {
    let scratch = std::env::temp_dir().join(format!("vr-quirks-{}-{stem}-{flat_top}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let q = Quirks { flat_top, ..CLEAN };
    std::fs::write(scratch.join("clean.csv"), m.quirky_table(nx, ni, &q)).unwrap();
    std::fs::write(scratch.join("clean.ron"), m.motor_file("clean", "clean.csv", r, flat_top)).unwrap();
    let motor = load_motor(&scratch.join("clean.ron")).unwrap();
    let _ = std::fs::remove_dir_all(&scratch);
    assert!(tabulated(&motor).warnings().is_empty(), "{:?}", tabulated(&motor).warnings());
    motor
}

#[test]
fn the_max_ripple_free_torque_is_the_clean_tables() {
    for (stem, m, nx, ni, r) in quirk_machines() {
        for (suffix, q) in quirk_variants() {
            let motor = load_motor(&dir().join(format!("{stem}-{suffix}.ron"))).unwrap();
            let clean = clean_motor(stem, &m, nx, ni, r, q.flat_top);
            let (a, b) = (motor.max_ripple_free_torque(), clean.max_ripple_free_torque());
            // A minimum over positions of the torque at the limits: 0.2 % flux noise at 1° steps
            // is about 4 % of it on the 12/8 (the spline's own figure: the slope repair moves it by
            // under 0.1 %), so noisy tables get 6 %.
            let tol = if q.flux_noise > 0.0 { 0.06 } else { 0.03 };
            assert!(b > 0.0 && ((a - b) / b).abs() < tol, "{stem}-{suffix}: {a} N·m against the clean {b} N·m");
        }
    }
}

fn refusal(m: &AnalyticSrm, text: &str) -> String {
    match parse_table(text, "bad.csv", TableKind::Flux) {
        Err(e) => e.to_string(),
        Ok(t) => match TabulatedModel::from_table(&t, m.period(), Alignment::At(0.0), None) {
            Err(e) => e.to_string(),
            Ok(model) => panic!("loaded, with warnings {:?}", model.warnings()),
        },
    }
}

/// The line `bad.csv:N` names, and the text of that line.
fn named_line<'a>(e: &str, text: &'a str) -> (usize, &'a str) {
    let n: usize =
        e.split("bad.csv:").nth(1).and_then(|r| r.split(':').next()).and_then(|v| v.parse().ok()).unwrap_or(0);
    assert!(n > 1, "no data line named: {e}");
    (n, text.lines().nth(n - 1).unwrap_or(""))
}

#[test]
fn quirks_beyond_their_limits_are_refused_naming_the_row() {
    for (stem, m, nx, ni, _) in quirk_machines() {
        // An end row 8 % off: not a repeat.
        let text = m.quirky_table(nx, ni, &Quirks { end_row_factor: 1.08, ..CLEAN });
        let e = refusal(&m, &text);
        assert!(e.contains("one period after the first") && e.contains("at most 5 %"), "{stem}: {e}");
        let (_, line) = named_line(&e, &text);
        let deg: f64 = line.split(',').next().unwrap().parse().unwrap();
        assert!((deg - 360.0 / m.teeth as f64).abs() < 1e-9, "{stem}: {e} names {line}");
        // Currents 3 % noisy: the groups of neighbouring currents touch.
        let text = m.quirky_table(nx, ni, &Quirks { current_noise: 0.03, seed: 5, ..CLEAN });
        let e = refusal(&m, &text);
        assert!(e.contains("cannot be grouped unambiguously") && e.contains("line "), "{stem}: {e}");
        named_line(&e, &text);
        // Flux 3 % noisy where it barely rises: the repair would change it by more than 1 %.
        let text = m.quirky_table(nx, ni, &Quirks { flux_noise: 0.03, flat_top: true, seed: 5, ..CLEAN });
        let e = refusal(&m, &text);
        assert!(e.contains("flux not increasing in current") && e.contains("more than the 1 %"), "{stem}: {e}");
        let (_, line) = named_line(&e, &text);
        let flux: f64 = line.split(',').nth(2).unwrap().parse().unwrap();
        assert!(e.contains(&format!("{flux} Wb")), "{stem}: {e} does not quote the row's flux {flux}");
    }
}

#[test]
fn the_row_to_trust_is_kept_and_a_half_table_is_not_an_end_row() {
    let (stem, m, nx, ni, _) = quirk_machines()[0];
    let load = |text: &str| {
        let t = parse_table(text, "t.csv", TableKind::Flux).unwrap();
        TabulatedModel::from_table(&t, m.period(), Alignment::At(0.0), None).unwrap()
    };
    let clean = load(&m.quirky_table(nx, ni, &CLEAN));
    // The end row off: the first position kept; the first row off: the end point kept instead.
    for (q, kept) in [
        (Quirks { end_row_factor: 1.04, ..CLEAN }, "the first position agrees better"),
        (Quirks { first_row_factor: 1.04, ..CLEAN }, "in favour of the repeated end point"),
    ] {
        let t = load(&m.quirky_table(nx, ni, &q));
        assert!(t.warnings().iter().any(|w| w.contains(kept)), "{stem}: {:?}", t.warnings());
        for b in 0..ni {
            assert!((t.node_flux(0, b) - clean.node_flux(0, b)).abs() < 1e-12, "{stem}: node (0, {b})");
        }
    }
    // A half-period table from alignment whose unaligned end row is 4 % off: data, mirrored, kept.
    let half_deg = 180.0 / m.teeth as f64;
    let mut text = String::from("Position [deg],Current [A],FluxLinkage [Wb]\n");
    let steps = nx / 2;
    for a in 0..=steps {
        let deg = half_deg * a as f64 / steps as f64;
        let factor = if a == steps { 1.04 } else { 1.0 };
        for b in 0..ni {
            let i = m.i_max * b as f64 / (ni - 1) as f64;
            text.push_str(&format!("{deg:.6},{i:.6},{:.12}\n", factor * m.flux(deg.to_radians(), i)));
        }
    }
    let t = load(&text);
    let w = t.warnings().join("\n");
    assert!(w.contains("mirrored") && !w.contains("dropped"), "{w}");
    let x = half_deg.to_radians();
    assert!((t.flux_at_current(x, m.i_max) - 1.04 * m.flux(x, m.i_max)).abs() < 1e-9);
}

/// Between two torque levels a leveled feedforward blends through the profile midway in torque: on
/// the shipped 8/6 flux map and on the table with the noisy current column, a plain sum of the
/// model's phase torques at its fluxes (at positions off the design grid, and at commands off the
/// points where the table measures its own error) meets the command within 0.3 % of the levels'
/// own error off their grid (a blend linear in `Phi²` misses it by 1.6 % on the 8/6), adds less
/// than 2 % p-p to the ripple the levels' tables have there, and the blend is as continuous as
/// the levels' own profiles (no step more than 1.5 times theirs where the noisy table's torque
/// bends with the flux: the voltage it needs stays theirs).
#[test]
fn the_leveled_blend_meets_the_command_between_levels_on_clean_and_noisy_maps() {
    use vr_drive::control::design::{DesignPoint, Strategy};
    use vr_drive::control::profile::{Interpolation, LeveledFeedforward};
    use vr_drive::control::FeedforwardStrategy;
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors/srm-8-6.ron");
    for path in [shipped, dir().join("srm-8-6-noisy-current.ron")] {
        let motor = load_motor(&path).unwrap();
        let point = DesignPoint { torque: 16.0, speed: 7.854, samples: 120, bus_voltage_v: None };
        let ff =
            LeveledFeedforward::design(&motor, Strategy::MinVoltage, &point, 8, Interpolation::Linear, None).unwrap();
        let (period, p) = (motor.period(), motor.n_phases());
        let fine = 480;
        // Torques (mean, p-p) and the largest flux step between neighbouring fine positions.
        let run = |command: f64| {
            let mut flux = vec![0.0; p];
            let mut prev = vec![0.0; p];
            ff.flux_set_points(command, -period / fine as f64, 0.0, &mut prev);
            let (mut sum, mut mx, mut mn, mut step) = (0.0, f64::MIN, f64::MAX, 0.0f64);
            for k in 0..fine {
                let x = (k as f64 + 0.37) * period / fine as f64;
                ff.flux_set_points(command, x, 0.0, &mut flux);
                let t = motor.torque(x, &flux);
                (sum, mx, mn) = (sum + t, mx.max(t), mn.min(t));
                step = step.max(flux.iter().zip(&prev).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max));
                prev.clone_from(&flux);
            }
            (sum / fine as f64, mx - mn, step)
        };
        let levels = ff.levels().to_vec();
        for pair in levels.windows(2) {
            let (mean_a, pp_a, step_a) = run(pair[0]);
            let (mean_b, pp_b, step_b) = run(pair[1]);
            // The levels' own mean error off their grid (their tables interpolated between samples).
            let off = ((mean_a - pair[0]) / pair[0]).abs().max(((mean_b - pair[1]) / pair[1]).abs());
            for w in [0.3, 0.7] {
                let command = pair[0] + w * (pair[1] - pair[0]);
                let (mean, pp, step) = run(command);
                let name = path.display();
                assert!(
                    (mean - command).abs() < (off + 3e-3) * command,
                    "{name}: mean {mean} at {command} (levels {off})"
                );
                let own = (pp_a / pair[0]).max(pp_b / pair[1]) * command;
                assert!(pp < own + 2e-2 * command, "{name}: {pp} N·m p-p at {command} (levels {own})");
                assert!(step < 1.5 * step_a.max(step_b), "{name}: flux step {step} at {command} ({step_a}, {step_b})");
            }
        }
    }
}

/// Designs on every quirky table against the clean table of the same machine (the same flux
/// function without the quirks; flat at the top where the quirky one is), at half the clean
/// table's max ripple-free torque: min-copper's loss within 1 % (3 % with flux noise), min-voltage's
/// peak back-EMF (recomputed here from the profile's fluxes) within 6 % (7 %), and speed-scheduled's
/// loss under a bus that binds within 2 % (5 %) of the clean table's; every profile carries its
/// torque to 1e-6. What moves the figures is the table's noise, not the slope repair: on
/// `srm-12-8-quirky` the designs on the unrepaired spline (measured once with the repair switched
/// off; the spline is refused at load) agree with the repaired model's to 1e-5 (min-copper's loss
/// to the last digit), and 0.2 % flux noise at 1° steps is torque noise of a few percent.
#[test]
fn designs_on_quirky_tables_match_the_clean_tables() {
    use vr_drive::control::design::{design, DesignPoint, Strategy};
    let samples = 60;
    let central = |f: &[f64]| {
        let n = f.len();
        (0..n).map(|k| (f[(k + 1) % n] - f[(k + n - 1) % n]).abs()).fold(0.0, f64::max)
    };
    let figures = |motor: &Motor<Magnetics>, point: &DesignPoint| -> [f64; 3] {
        let mut out = [0.0; 3];
        for (k, s) in [Strategy::MinCopper, Strategy::MinVoltage, Strategy::SpeedScheduled].into_iter().enumerate() {
            let p = design(motor, s, point).unwrap_or_else(|e| panic!("{}: {e}", s.cli_name()));
            let m = p.metrics(motor, point.speed);
            assert!((m.mean_torque - point.torque).abs() < 1e-6 * point.torque, "{}: {}", s.cli_name(), m.mean_torque);
            out[k] = if s == Strategy::MinVoltage { central(&p.flux_wb) } else { m.mean_copper_loss_w };
        }
        out
    };
    for (stem, m, nx, ni, r) in quirk_machines() {
        for flat_top in [false, true] {
            let clean = clean_motor(stem, &m, nx, ni, r, flat_top);
            let torque = 0.5 * clean.max_ripple_free_torque();
            let speed = 30.0;
            // A bus a fifth above min-voltage's back-EMF on the clean table, plus the ohmic drop.
            let probe = DesignPoint { torque, speed, samples, bus_voltage_v: None };
            let mv = design(&clean, Strategy::MinVoltage, &probe).unwrap();
            let bus = 1.2 * speed * central(&mv.flux_wb) / (m.period() / samples as f64) / 2.0
                + clean.resistance_ohm() * m.i_max;
            let point = DesignPoint { bus_voltage_v: Some(bus), ..probe };
            let want = figures(&clean, &point);
            for (suffix, q) in quirk_variants().into_iter().filter(|(_, q)| q.flat_top == flat_top) {
                let motor = load_motor(&dir().join(format!("{stem}-{suffix}.ron"))).unwrap();
                let got = figures(&motor, &point);
                let off: Vec<f64> = got.iter().zip(&want).map(|(g, w)| 100.0 * (g - w) / w).collect();
                eprintln!("{stem}-{suffix} at {torque:.3} N·m, {bus:.1} V: {got:?} against {want:?}: {off:.2?} %");
                // min-copper loss, min-voltage peak, speed-scheduled loss (percent). Min-voltage on a
                // flux map is a local descent (certified within a few percent of the global
                // minimum, `vrd profile --certify`), so its peak moves by more than the model does.
                let tol = if q.flux_noise > 0.0 { [3.0, 7.0, 5.0] } else { [1.0, 6.0, 2.0] };
                for k in 0..3 {
                    assert!(off[k].abs() < tol[k], "{stem}-{suffix}: figure {k} {off:?} % off the clean table's");
                }
            }
        }
    }
}

/// A closed-loop drive on the quirky 8/6 (`tests/data/quirks/srm-8-6-quirky-deadbeat.ron`: deadbeat
/// flux control, min-voltage profiles designed on the repaired model, 300 V bus), run by `vrd
/// simulate`: it holds the command, its energy balances, and its integration keeps to the steps of
/// a clean table's (the step bound follows the model's slope in current, which the repair keeps
/// away from zero).
#[test]
fn a_deadbeat_drive_runs_on_the_quirky_table() {
    let (ok, out, err) = crate::cli::vrd(&["simulate", "tests/data/quirks/srm-8-6-quirky-deadbeat.ron", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    assert!((f("torque_mean") - 9.0).abs() < 0.02 * 9.0, "{out}");
    assert!(f("torque_ripple_pp_percent") < 8.0, "{out}");
    assert!(f("energy_residual_percent") < 1e-4, "{out}");
    // 0.05 s of 20 kHz PWM on 4 phases: at most 9 steps a period (2 P + 1) were the table clean.
    assert!(f("steps") < 4.0 * 9.0 * 1000.0, "{out}");
}

#[test]
fn the_table_refused_on_purpose_names_its_row() {
    let (text, line) = decreasing_table();
    let row = text.lines().nth(line - 1).unwrap();
    let flux = row.split(',').nth(2).unwrap().parse::<f64>().unwrap();
    let e = load_motor(&dir().join("srm-8-6-decreasing.ron")).map(|_| ()).unwrap_err().to_string();
    assert!(e.contains(&format!("srm-8-6-decreasing-fluxmap.csv:{line}:")), "{e}");
    assert!(e.contains("flux not increasing in current") && e.contains(&format!("{flux} Wb at 18 A")), "{e}");
    assert!(e.contains("more than the 1 %"), "{e}");
    let (ok, out, err) = crate::cli::vrd(&["info", "tests/data/quirks/srm-8-6-decreasing.ron"]);
    assert!(!ok && out.is_empty() && err.contains(&format!("fluxmap.csv:{line}:")), "{out}{err}");
}

/// Where the spline already passes the proof the model is the spline's: the shipped clean flux maps
/// load with no repair note (their figures are unchanged by the repair; the closing note of issue 19
/// gives the `vrd info` and `vrd profile` comparison).
#[test]
fn clean_tables_are_not_repaired() {
    for f in ["examples/motors/srm-8-6.ron", "examples/motors/srm-6-4.ron"] {
        let motor = load_motor(&Path::new(env!("CARGO_MANIFEST_DIR")).join(f)).unwrap();
        assert!(tabulated(&motor).warnings().is_empty(), "{f}: {:?}", tabulated(&motor).warnings());
    }
}

/// A sweep over `periods` whole tooth periods of `m` in `steps` positions a period (the end point
/// included), degrees as given by `deg_of(a)` for the `a`-th position, 0-`i_max` A in `ni` rows.
fn sweep_table(
    m: &AnalyticSrm,
    rows: usize,
    ni: usize,
    deg_of: impl Fn(usize) -> f64,
    x_of: impl Fn(f64) -> f64,
) -> String {
    let mut text = String::from("Position [deg],Current [A],FluxLinkage [Wb]\n");
    for a in 0..rows {
        let deg = deg_of(a);
        for b in 0..ni {
            let i = m.i_max * b as f64 / (ni - 1) as f64;
            text.push_str(&format!("{deg:.6},{i:.6},{:.12}\n", m.flux(x_of(deg), i)));
        }
    }
    text
}

/// FEA sweeps over a whole phase cycle cover several tooth periods: a table over two periods of
/// the 8/6 (and one over three, without the end point) loads as the one-period table, node for
/// node, saying what it kept; and a table written in electrical degrees (0-360 for one period of a
/// 6-tooth rotor, labelled `deg`), which does not repeat every mechanical period, is refused naming
/// electrical degrees as the likely cause, not only "neither one tooth period nor half of one".
#[test]
fn a_sweep_over_several_periods_loads_and_electrical_degrees_are_named() {
    let (stem, m, nx, ni, _) = quirk_machines()[0];
    let load = |text: &str| {
        let t = parse_table(text, "t.csv", TableKind::Flux).unwrap();
        TabulatedModel::from_table(&t, m.period(), Alignment::At(0.0), None)
    };
    let period_deg = 360.0 / m.teeth as f64;
    let step = period_deg / nx as f64;
    let one = load(&sweep_table(&m, nx + 1, ni, |a| a as f64 * step, f64::to_radians)).unwrap();
    for (rows, what) in [(2 * nx + 1, "two periods, end point"), (3 * nx, "three periods, no end point")] {
        let t = load(&sweep_table(&m, rows, ni, |a| a as f64 * step, f64::to_radians))
            .unwrap_or_else(|e| panic!("{stem}, {what}: {e}"));
        let w = t.warnings().join("\n");
        assert!(w.contains("tooth periods: kept the first"), "{stem}, {what}: {w}");
        for a in 0..nx {
            for b in 0..ni {
                assert_eq!(t.node_flux(a, b), one.node_flux(a, b), "{stem}, {what}: node ({a}, {b})");
            }
        }
        // The model itself, off the nodes: the analytic machine's flux at a third of a step.
        let x = (7.0 + 1.0 / 3.0) * step;
        let (got, want) = (t.flux_at_current(x.to_radians(), 0.5 * m.i_max), m.flux(x.to_radians(), 0.5 * m.i_max));
        assert!((got - want).abs() < 2e-3 * want, "{stem}, {what}: {got} Wb against {want} Wb");
    }
    // Electrical degrees: 0-360 is one period of the machine.
    let e = match load(&sweep_table(&m, 25, ni, |a| 15.0 * a as f64, |deg| (deg / m.teeth as f64).to_radians())) {
        Err(e) => e.to_string(),
        Ok(t) => panic!("{stem}: an electrical-degree table loaded, with {:?}", t.warnings()),
    };
    assert!(e.contains("does not repeat every period") && e.contains("electrical degrees"), "{stem}: {e}");
    // Half a period in electrical degrees (0-180): 3 of the 6-tooth rotor's periods, the same cause.
    let e = match load(&sweep_table(&m, 13, ni, |a| 15.0 * a as f64, |deg| (deg / m.teeth as f64).to_radians())) {
        Err(e) => e.to_string(),
        Ok(t) => panic!("{stem}: a half period in electrical degrees loaded, with {:?}", t.warnings()),
    };
    assert!(e.contains("electrical degrees"), "{stem}: {e}");
    // Two periods that differ by more than a repeated end point may: refused, naming the node.
    let text = sweep_table(
        &m,
        2 * nx + 1,
        ni,
        |a| a as f64 * step,
        |deg| {
            let x = deg.to_radians();
            x * if deg > period_deg + 1e-9 { 1.3 } else { 1.0 }
        },
    );
    let e = match load(&text) {
        Err(e) => e.to_string(),
        Ok(t) => panic!("{stem}: two periods that differ loaded, with {:?}", t.warnings()),
    };
    assert!(e.contains("does not repeat every period") && !e.contains("electrical"), "{stem}: {e}");
}
