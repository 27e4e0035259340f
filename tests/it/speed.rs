//! The default integration (`Integration::Segments`: one step per constant-voltage segment) against
//! the reference, the same drive forced to `Rk4` at 1 µs (issue 22): mean torque within 0.01 % and
//! torque ripple within 0.05 points, on the paper's drive, the best loop and the 8/6 flux-map drive,
//! with far fewer integration steps.

use std::path::Path;

use vr_drive::control::drive::{Integration, Load, SimSummary};

fn run(file: &str, integration: Integration, speed: Option<f64>, duration_s: f64) -> SimSummary {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
    let mut f = vr_drive::tables::read_drive_file(&path).unwrap();
    f.integration = integration;
    f.step_s = 1e-6;
    f.duration_s = duration_s;
    if let Some(w) = speed {
        f.load = Load::ConstantSpeed { speed: w };
    }
    let mut d = vr_drive::tables::build_drive(&path, f).unwrap();
    d.run(None).unwrap().0
}

fn matches_reference(file: &str, speed: Option<f64>, duration_s: f64) {
    let fast = run(file, Integration::Segments, speed, duration_s);
    let reference = run(file, Integration::Rk4, speed, duration_s);
    let mean_err = 100.0 * (fast.torque_mean - reference.torque_mean).abs() / reference.torque_mean.abs();
    let ripple_err = (fast.torque_ripple_pp_percent - reference.torque_ripple_pp_percent).abs();
    eprintln!(
        "{file} at {speed:?}: mean {:.6} vs {:.6} ({mean_err:.2e} %), ripple {:.4} vs {:.4} % ({ripple_err:.2e} points), \
         steps {} vs {}, energy residual {:.2e} vs {:.2e} %",
        fast.torque_mean,
        reference.torque_mean,
        fast.torque_ripple_pp_percent,
        reference.torque_ripple_pp_percent,
        fast.steps,
        reference.steps,
        fast.energy_residual_percent,
        reference.energy_residual_percent
    );
    assert!(mean_err < 0.01, "{file}: mean torque {mean_err:e} % off the reference");
    assert!(ripple_err < 0.05, "{file}: ripple {ripple_err:e} points off the reference");
    assert!(fast.steps * 5 < reference.steps, "{file}: {} steps against {}", fast.steps, reference.steps);
    assert!(fast.energy_residual_percent < 0.1, "{file}: energy residual {} %", fast.energy_residual_percent);
    assert!((fast.copper_loss_w - reference.copper_loss_w).abs() < 1e-3 * reference.copper_loss_w);
    assert!((fast.peak_current_a - reference.peak_current_a).abs() < 1e-3 * reference.peak_current_a);
}

#[test]
fn segments_match_rk4_at_1us_on_the_paper_drive() {
    matches_reference("examples/configs/rs1410-sliding-mode.ron", None, 0.05);
}

#[test]
fn segments_match_rk4_at_1us_on_the_best_loop() {
    matches_reference("examples/configs/rs1410-best.ron", None, 0.05);
}

#[test]
fn segments_match_rk4_at_1us_on_the_flux_map_drive() {
    matches_reference("examples/configs/srm-8-6-deadbeat.ron", None, 0.05);
}

#[test]
fn segments_match_rk4_at_1us_on_a_free_rotor() {
    // The velocity step on a free load (inertia and Coulomb friction): the whole state, speed and
    // position too, in one step per segment, against RK4 at 1 µs.
    let fast = run("examples/configs/rs1410-velocity-step.ron", Integration::Segments, None, 0.1);
    let reference = run("examples/configs/rs1410-velocity-step.ron", Integration::Rk4, None, 0.1);
    eprintln!(
        "free rotor: mean speed {:.9} vs {:.9}, final speed error {:.3e} vs {:.3e}, mean torque {:.6} vs {:.6}, \
         energy residual {:.2e} vs {:.2e} %, steps {} vs {}",
        fast.speed_mean,
        reference.speed_mean,
        fast.final_speed_error,
        reference.final_speed_error,
        fast.torque_mean,
        reference.torque_mean,
        fast.energy_residual_percent,
        reference.energy_residual_percent,
        fast.steps,
        reference.steps
    );
    assert!((fast.speed_mean - reference.speed_mean).abs() < 1e-4 * reference.speed_mean.abs());
    assert!((fast.torque_mean - reference.torque_mean).abs() < 1e-4 * reference.torque_mean.abs());
    assert!((fast.final_speed_error - reference.final_speed_error).abs() < 1e-4);
    assert!(fast.energy_residual_percent < 1e-3, "{}", fast.energy_residual_percent);
    assert!(fast.steps * 5 < reference.steps);
}

#[test]
fn a_torque_command_beyond_any_motor_torque_is_refused_by_name() {
    use vr_drive::control::drive::TorqueCommand;
    // Issue 22: -1e77 ran and printed "inf %"; it is refused, naming the field and the bound.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/rs1410-best.ron");
    let mut f = vr_drive::tables::read_drive_file(&path).unwrap();
    f.torque_command = TorqueCommand::Constant(-1e77);
    let e = vr_drive::tables::build_drive(&path, f).err().expect("refused").to_string();
    assert!(e.contains("torque_command.Constant") && e.contains("within"), "{e}");
    assert!(!e.contains("inf") && !e.contains("NaN"), "{e}");
    // A command above the design torque is still a command (the feedforward clamps it, and says so).
    let mut d = vr_drive::tables::load_drive(&path).unwrap();
    d.duration_s = 0.004;
    let mut r = d.start(None).unwrap();
    assert!(r.set_torque_command(TorqueCommand::Step { before: 0.0, after: 1e30, at_s: 0.0 }).is_err());
    r.set_torque_command(TorqueCommand::Constant(250.0)).unwrap();
    r.advance(0.004).unwrap();
    let s = r.summary();
    assert!(s.clamped_percent > 50.0, "{s:?}");
    for w in &s.warnings {
        assert!(!w.contains("inf") && !w.contains("NaN"), "{w}");
    }
}

/// The summary's `rms_current_a` (each phase's RMS current over the statistics window, the largest
/// over the phases) against the trace's own currents summed by the trapezoidal rule here, on the
/// best loop at 1 µs; and the default integration gives the same figure.
#[test]
fn the_rms_current_is_that_of_the_traces_currents() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/rs1410-best.ron");
    let mut f = vr_drive::tables::read_drive_file(&path).unwrap();
    f.integration = Integration::Rk4;
    f.step_s = 1e-6;
    f.duration_s = 0.02;
    let mut d = vr_drive::tables::build_drive(&path, f).unwrap();
    let t_stats = {
        let r = d.start(None).unwrap();
        (r.planned_periods() / 4) as f64 * r.period_s()
    };
    let (s, trace) = d.run(Some(1)).unwrap();
    let trace = trace.unwrap();
    let t: Vec<f64> = trace.column("time_s").unwrap().collect();
    let rms = (0..3)
        .map(|j| {
            let i: Vec<f64> = trace.column(&format!("current_{j}")).unwrap().collect();
            let (mut sum, mut span) = (0.0, 0.0);
            for k in 1..t.len() {
                if t[k - 1] >= t_stats - 1e-12 {
                    let h = t[k] - t[k - 1];
                    sum += 0.5 * h * (i[k - 1] * i[k - 1] + i[k] * i[k]);
                    span += h;
                }
            }
            (sum / span).sqrt()
        })
        .fold(0.0, f64::max);
    assert!(rms > 1.0, "{rms}");
    assert!((s.rms_current_a - rms).abs() < 2e-3 * rms, "summary {} A against the trace's {rms} A", s.rms_current_a);
    let fast = run("examples/configs/rs1410-best.ron", Integration::Segments, None, 0.02);
    assert!((fast.rms_current_a - s.rms_current_a).abs() < 1e-4 * rms, "{} vs {}", fast.rms_current_a, s.rms_current_a);
}
