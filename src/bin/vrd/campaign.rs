//! `vrd campaign`: the virtual test bench, locked-rotor campaigns from any motor model.

use std::path::Path;

use anyhow::{Context, Result};
use vr_drive::core::identify::{campaign_with_progress, CampaignOptions, FluxRow, TorqueRow};
use vr_drive::core::{MagneticModel, MotionKind, Motor, PhaseGeometry};

/// Make both experiments and write them in the format of the shared campaigns.
pub fn run<M: MagneticModel>(
    motor: &Motor<M>,
    out: &Path,
    o: &CampaignOptions,
) -> Result<(Vec<FluxRow>, Vec<TorqueRow>)> {
    // A bar on a terminal (stderr), for campaigns of more than a few seconds.
    let bar = crate::progress_bar(1000, "of the flux experiment");
    let mut tick = |f: f64| {
        if let Some(b) = &bar {
            b.set_position((f * 1000.0) as u64);
        }
    };
    let result = campaign_with_progress(motor.magnetics(), motor.period(), motor.resistance_ohm(), o, &mut tick);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let (flux, torque) = result?;
    if let Some(limit) = motor.current_limit_a() {
        let peak =
            flux.iter().map(|r| r.current_a.abs()).chain(torque.iter().map(|r| r.current_a.abs())).fold(0.0, f64::max);
        // The recorded current carries the sensor's noise and offset.
        if peak > limit * 1.001 + 5.0 * o.current_noise_a + o.current_offset_a.abs() {
            eprintln!(
                "warning: the campaign reaches {peak:.3} A, above the motor's current limit {limit:.3} A: there the \
                 model is outside its data (lower --voltage, use --peak-current, or lower --currents)"
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let (pos, tq) = match motor.geometry().kind() {
        MotionKind::Rotating => ("position_rad", "torque_nm"),
        MotionKind::Linear => ("position_m", "force_n"),
    };
    let path = out.join("flux_experiment.csv");
    let mut w = crate::output::csv_writer();
    let out_path = &path;
    w.write_record([pos, "time_s", "voltage_v", "current_a"])?;
    for r in &flux {
        w.write_record([
            format!("{}", r.position),
            format!("{:.7}", r.time_s),
            format!("{:.5}", r.voltage_v),
            format!("{:.6}", r.current_a),
        ])?;
    }
    crate::output::finish_csv(w, out_path)?;
    let path = out.join("torque_experiment.csv");
    let mut w = crate::output::csv_writer();
    let out_path = &path;
    w.write_record([pos, "current_a", tq])?;
    for r in &torque {
        w.write_record([format!("{}", r.position), format!("{:.6}", r.current_a), format!("{:.6}", r.torque)])?;
    }
    crate::output::finish_csv(w, out_path)?;
    Ok((flux, torque))
}
