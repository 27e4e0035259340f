//! Conventional angle control: chopping, single pulse and generating on the flux maps and on the
//! RS-1410, each against an independent plain time-stepping loop of one phase written here with the
//! table's own current and torque; `best_angles` against a fine grid search; bad input refused.

use std::path::Path;

use vr_drive::control::drive::angles::{
    best_angles, ceiling_current, grid_search, steady_state, AngleObjective, AngleSearch, AngleTarget, Losses,
    SteadyOptions, SteadyState,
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
    /// Mean current of the phase (A).
    mean_current_a: f64,
    /// `Phi_max - Phi_min` over the period (Wb).
    flux_pp_wb: f64,
    /// `(1/T) ∫ (dPhi/dt)² dt` from the sampled flux (V²).
    mean_emf_squared: f64,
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
    let (mut tsum, mut i2sum, mut ipk, mut isum) = (0.0, 0.0, 0.0f64, 0.0);
    let (mut fmax, mut fmin, mut e2, mut last) = (f64::MIN, f64::MAX, 0.0, f64::NAN);
    let sub = 8;
    let h = dt / sub as f64;
    for k in 0..3 * n {
        let t = k as f64 * dt;
        let x = speed * t;
        let i = mag.current(x, phi);
        if k >= 2 * n {
            tsum += mag.torque(x, phi);
            i2sum += i * i;
            isum += i;
            ipk = ipk.max(i.abs());
            fmax = fmax.max(phi);
            fmin = fmin.min(phi);
            if last.is_finite() {
                e2 += (phi - last) * (phi - last) / (dt * dt);
            }
            last = phi;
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
        mean_current_a: isum / n as f64,
        flux_pp_wb: fmax - fmin,
        mean_emf_squared: e2 / n as f64,
    }
}

/// The drive's steady state at a point and the plain loop's, compared; both returned.
fn against_plain_loop(rel: &str, a: Angles, speed: f64, chopping: Chopping) -> (SteadyState, OnePhase) {
    against_plain_loop_with(rel, a, speed, chopping, Losses::default())
}

fn against_plain_loop_with(
    rel: &str,
    a: Angles,
    speed: f64,
    chopping: Chopping,
    losses: Losses,
) -> (SteadyState, OnePhase) {
    let m = motor(rel);
    let mut o = SteadyOptions::new(300.0);
    o.chopping = chopping;
    o.losses = losses;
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
fn iron_and_converter_losses_match_their_definitions_on_the_plain_loops_waveform() {
    // The motor file's optional iron-loss law, read and checked.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/motors");
    let text = std::fs::read_to_string(dir.join("srm-8-6.ron")).unwrap().replace(
        "mechanics:",
        "iron_loss: Some(IronLoss(hysteresis_j_per_wb_beta: 3.0, beta: 1.8, eddy_w_per_v2: 2e-4)),\n    mechanics:",
    );
    let m = vr_drive::tables::motor_from_text(&text, &dir).unwrap();
    let iron = m.iron_loss().unwrap();
    let bad = vr_drive::tables::motor_from_text(&text.replace("beta: 1.8", "beta: 7.0"), &dir).unwrap_err().to_string();
    assert!(bad.contains("iron_loss.beta"), "{bad}");
    let a = Angles { turn_on_deg: -28.0, turn_off_deg: -5.0, current_a: Some(10.0) };
    let losses = Losses { iron: Some(iron), switch_drop_v: 1.0, diode_drop_v: 1.0, switching_energy_j_per_a: 0.0 };
    let (s, q) = against_plain_loop_with(SRM86, a, 100.0, Chopping::Hard, losses);
    let p = m.n_phases() as f64;
    let f = 100.0 / m.period();
    let want_fe = p
        * (iron.hysteresis_j_per_wb_beta * f * q.flux_pp_wb.powf(iron.beta) + iron.eddy_w_per_v2 * q.mean_emf_squared);
    eprintln!("iron: drive {:.4} W, from the plain loop's flux {want_fe:.4} W", s.iron_loss_w);
    assert!((s.iron_loss_w - want_fe).abs() < 0.03 * want_fe, "{} vs {want_fe}", s.iron_loss_w);
    // Every state drops 2 V while the phase carries current: 2 V times the mean current, per phase.
    let want_conv = p * 2.0 * q.mean_current_a;
    eprintln!("converter: drive {:.4} W, 2 V x mean current {want_conv:.4} W", s.converter_loss_w);
    assert!((s.converter_loss_w - want_conv).abs() < 0.02 * want_conv);
    assert!(s.efficiency < 1.0 && s.efficiency > 0.5);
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

/// A cheaper simulation for the searches: 1500 samples per tooth period.
fn coarse(m: &Motor<Magnetics>, speed: f64) -> SteadyOptions {
    let mut o = SteadyOptions::new(300.0);
    o.sample_rate_hz = Some(1500.0 * speed / m.period());
    o
}

#[test]
fn best_angles_within_two_percent_of_a_fine_grid() {
    let m = motor(SRM86);
    let speed = 150.0;
    let o = coarse(&m, speed);
    // The largest torque: every grid point is one simulation.
    let target = AngleTarget::MaxTorque { generating: false };
    let best = best_angles(&m, speed, target, AngleObjective::TorquePerAmp, &o, AngleSearch::default()).unwrap();
    let grid = grid_search(&m, speed, target, AngleObjective::TorquePerAmp, &o, 24).unwrap();
    let (b, g) = (best.best.state.torque_mean, grid.best.state.torque_mean);
    eprintln!("max torque: search {b:.4} ({} sims), grid 24x24 {g:.4} ({} sims)", best.simulations, grid.simulations);
    assert!(b >= 0.98 * g, "search {b} grid {g}");
    assert!(best.simulations < grid.simulations / 2);
    // A torque at the least RMS current: each point solves its current.
    let target = AngleTarget::Torque(8.0);
    let best = best_angles(&m, speed, target, AngleObjective::TorquePerAmp, &o, AngleSearch::default()).unwrap();
    let grid = grid_search(&m, speed, target, AngleObjective::TorquePerAmp, &o, 12).unwrap();
    let (b, g) = (best.best.state.rms_current_a, grid.best.state.rms_current_a);
    eprintln!(
        "8 N·m rms current: search {b:.4} A ({} sims), grid 12x12 {g:.4} A ({} sims)",
        best.simulations, grid.simulations
    );
    assert!((best.best.state.torque_mean - 8.0).abs() < 0.01 * 8.0, "{:?}", best.best.state);
    assert!(b <= 1.02 * g, "search {b} grid {g}");
    // Generating: a negative torque finds angles after alignment.
    let gen =
        best_angles(&m, speed, AngleTarget::Torque(-5.0), AngleObjective::TorquePerAmp, &o, AngleSearch::default())
            .unwrap();
    assert!((gen.best.state.torque_mean + 5.0).abs() < 0.05, "{:?}", gen.best.state);
    assert!(gen.best.state.angles.turn_on_deg > -10.0, "{:?}", gen.best.state.angles);
    assert!(gen.best.state.energy_residual_percent < 0.05);
}

#[test]
fn an_unreachable_torque_is_refused_with_the_largest_reachable() {
    let m = motor(SRM86);
    let speed = 400.0;
    let o = coarse(&m, speed);
    let e = best_angles(&m, speed, AngleTarget::Torque(80.0), AngleObjective::TorquePerAmp, &o, AngleSearch::default())
        .unwrap_err();
    let msg = e.to_string();
    match e {
        vr_drive::control::ControlError::InfeasibleTorque { largest_feasible, .. } => {
            assert!(largest_feasible > 5.0 && largest_feasible < 80.0, "{msg}")
        }
        _ => panic!("{msg}"),
    }
}

#[test]
fn the_envelopes_angle_control_curve_is_never_below_the_ripple_free_one() {
    for (rel, speeds) in [(SRM86, [60.0, 250.0, 500.0]), (RS1410, [1.0, 4.0, 8.0])] {
        let m = motor(rel);
        let mut o = SteadyOptions::new(300.0);
        o.sample_rate_hz = None;
        let env = vr_drive::angles::envelope(&m, &speeds, &o, 60).unwrap();
        for p in &env.points {
            eprintln!(
                "{rel} at {}: angle control {:.3}, ripple-free {:.3}",
                p.speed, p.angle_control_max_torque, p.ripple_free_max_torque
            );
            assert!(p.angle_control_max_torque >= p.ripple_free_max_torque, "{p:?}");
            assert!(p.ripple_free_max_torque > 0.0 || p.speed > speeds[0], "{p:?}");
        }
        // Both fall with speed at the top.
        let (first, last) = (&env.points[0], &env.points[env.points.len() - 1]);
        assert!(last.angle_control_max_torque < first.angle_control_max_torque);
        assert!(env.base_speed.is_some_and(|w| w > speeds[0] && w < speeds[2]), "{:?}", env.base_speed);
    }
}

#[test]
fn bad_angles_are_refused_naming_them() {
    use vr_drive::control::drive::angles::AngleFeedforward;
    let m = motor(SRM86);
    let err = |a: Angles| AngleFeedforward::fixed(m.clone(), a, 0.2).unwrap_err().to_string();
    let e = err(Angles { turn_on_deg: -5.0, turn_off_deg: -28.0, current_a: Some(5.0) });
    assert!(e.contains("turn_off_deg = -28") && e.contains("no phase ever conducts"), "{e}");
    let e = err(Angles { turn_on_deg: -40.0, turn_off_deg: 25.0, current_a: Some(5.0) });
    assert!(e.contains("turn_off_deg = 25") && e.contains("overlaps itself"), "{e}");
    let e = err(Angles { turn_on_deg: -28.0, turn_off_deg: -5.0, current_a: Some(25.0) });
    assert!(e.contains("current_a = 25") && e.contains("current limit 20 A"), "{e}");
    let e = err(Angles { turn_on_deg: f64::NAN, turn_off_deg: -5.0, current_a: Some(5.0) });
    assert!(e.contains("turn_on_deg"), "{e}");
}

/// The drive file of the shipped example, with `edit` applied to its text.
fn drive_text(edit: impl Fn(&str) -> String) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/srm-8-6-angles.ron");
    edit(&std::fs::read_to_string(path).unwrap())
}

fn run_text(text: &str) -> vr_drive::control::Result<vr_drive::control::drive::SimSummary> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs");
    let file = vr_drive::control::drive::parse_drive_file(text)?;
    let mut d = file.into_drive(vr_drive::tables::motor_resolver(&dir))?;
    d.duration_s = 0.02;
    d.run(None).map(|(s, _)| s)
}

#[test]
fn angle_drive_files_run_and_refuse_bad_input() {
    // The shipped file: chopping, energy balanced, the torque the steady state finds.
    let s = run_text(&drive_text(|t| t.to_string())).unwrap();
    assert!(s.energy_residual_percent < 0.05, "{s:?}");
    assert!((s.torque_mean - 9.1).abs() < 0.3, "{s:?}");
    assert!(s.warnings.is_empty(), "{:?}", s.warnings);
    // Bad angles in the file name the field.
    let e = run_text(&drive_text(|t| t.replace("turn_off_deg: -5.0", "turn_off_deg: -30.0"))).unwrap_err().to_string();
    assert!(e.contains("feedforward.Angles.turn_off_deg"), "{e}");
    let e = run_text(&drive_text(|t| t.replace("Some(10.0)", "Some(30.0)"))).unwrap_err().to_string();
    assert!(e.contains("current limit 20 A"), "{e}");
    // Soft chopping while generating: a warning; and when the back-EMF drives the current past
    // the table, the run stops with an error naming it.
    let gen = |t: &str| {
        t.replace("turn_on_deg: -28.0, turn_off_deg: -5.0", "turn_on_deg: 2.0, turn_off_deg: 26.0")
            .replace("chopping: Hard", "chopping: Soft")
    };
    let s = run_text(&drive_text(|t| gen(t).replace("Some(10.0)", "Some(4.0)")));
    match s {
        Ok(s) => assert!(s.warnings.iter().any(|w| w.contains("soft chopping while generating")), "{:?}", s.warnings),
        Err(e) => assert!(e.to_string().contains("ran past the flux map's largest current"), "{e}"),
    }
    let e = run_text(&drive_text(|t| gen(t).replace("Some(10.0)", "Some(19.0)").replace("100.0", "300.0")))
        .unwrap_err()
        .to_string();
    assert!(e.contains("ran past the flux map's largest current 20 A"), "{e}");
    // Hard chopping holds the same generating point.
    let s = run_text(&drive_text(|t| {
        t.replace("turn_on_deg: -28.0, turn_off_deg: -5.0", "turn_on_deg: 2.0, turn_off_deg: 26.0")
            .replace("Some(10.0)", "Some(15.0)")
    }))
    .unwrap();
    assert!(s.torque_mean < 0.0 && s.energy_residual_percent < 0.05, "{s:?}");
}

#[test]
fn an_angle_table_follows_the_torque_command() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs");
    let text = std::fs::read_to_string(dir.join("srm-8-6-angle-table.ron")).unwrap();
    let mut last = 0.0;
    for cmd in [4.0, 6.0, 8.0] {
        let s = run_text(&text.replace("Constant(6.0)", &format!("Constant({cmd})"))).unwrap();
        eprintln!("command {cmd}: torque {:.3}", s.torque_mean);
        // The table's nodes are the search's answers (within 3 % of theirs at the nodes); between
        // them the angles and current are bilinear, and the torque within 8 % of the command.
        let tol = if cmd == 6.0 { 0.08 } else { 0.03 };
        assert!((s.torque_mean - cmd).abs() < tol * cmd, "{cmd}: {s:?}");
        assert!(s.torque_mean > last);
        last = s.torque_mean;
        assert!(s.energy_residual_percent < 0.05);
    }
    // A command beyond the table is clamped and reported.
    let s = run_text(&text.replace("Constant(6.0)", "Constant(12.0)")).unwrap();
    assert!(s.clamped_percent > 99.0, "{s:?}");
}

#[test]
fn vrd_angles_and_envelope_on_the_command_line() {
    let (ok, out, err) =
        crate::cli::vrd(&["angles", SRM86, "--speed", "200", "--bus-voltage", "300", "--torque", "-4", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for k in [
        "turn_on_deg",
        "turn_off_deg",
        "current_a",
        "band_a",
        "chopping",
        "torque_mean",
        "torque_ripple_pp_percent",
        "rms_current_a",
        "peak_current_a",
        "copper_loss_w",
        "iron_loss_w",
        "converter_loss_w",
        "efficiency",
        "inputs",
    ] {
        assert!(v.get(k).is_some(), "{k} missing: {out}");
    }
    assert!((v["torque_mean"].as_f64().unwrap() + 4.0).abs() < 0.05, "{out}");
    let (ok, _, err) = crate::cli::vrd(&["angles", SRM86, "--speed", "300", "--bus-voltage", "300", "--torque", "500"]);
    assert!(!ok && err.contains("largest feasible"), "{err}");
    let (ok, out, err) =
        crate::cli::vrd(&["profile", RS1410, "--torque", "-100", "--strategy", "min-copper", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!((v["torque_mean"].as_f64().unwrap() + 100.0).abs() < 1e-6 * 100.0, "{out}");
}

#[test]
fn vrd_map_angle_control_draws_an_efficiency_map_beside_the_profiles_loss() {
    let dir = std::env::temp_dir().join(format!("vrd-angle-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("eff.svg");
    let (ok, out, err) = crate::cli::vrd(&[
        "map",
        SRM86,
        "--torque",
        "4:8:2",
        "--speed",
        "150:150:1",
        "--bus-voltage",
        "300",
        "--angle-control",
        "--json",
        "--plot",
        svg.to_str().unwrap(),
        "--samples",
        "60",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let points = v["points"].as_array().unwrap();
    assert_eq!(points.len(), 2);
    for p in points {
        assert_eq!(p["feasible"], true, "{p}");
        let e = p["efficiency"].as_f64().unwrap();
        assert!(e > 0.5 && e < 1.0, "{p}");
        // Below the ripple-free limit at this speed the profile works too: its loss is beside.
        assert!(p["torque_sharing_loss_w"].as_f64().is_some_and(|l| l > 0.0), "{p}");
    }
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("efficiency (%)") && text.contains("speed (rad/s)"), "colour bar and units");
    let _ = std::fs::remove_dir_all(&dir);
}
