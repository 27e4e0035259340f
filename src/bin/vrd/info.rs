//! `vrd check` and `vrd info`.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;
use vr_drive::core::{MagneticModel, Magnetics, Motor, PhaseGeometry};

use crate::load_motor;

/// Derived figures of a motor (the JSON of `vrd info`).
#[derive(Serialize)]
pub struct MotorInfo {
    pub name: String,
    pub kind: vr_drive::core::MotionKind,
    pub phases: usize,
    pub spatial_frequency: f64,
    pub period: f64,
    pub phase_shift: f64,
    pub resistance_ohm: f64,
    pub flux_limit_wb: f64,
    pub aligned_inductance_h: f64,
    pub unaligned_inductance_h: f64,
    pub peak_torque_coefficient: f64,
    pub max_ripple_free_torque: f64,
    pub position_unit: &'static str,
    pub torque_unit: &'static str,
}

pub fn motor_info(m: &Motor<Magnetics>) -> MotorInfo {
    let g = m.geometry();
    MotorInfo {
        name: m.name().to_string(),
        kind: g.kind(),
        phases: m.n_phases(),
        spatial_frequency: g.spatial_frequency(),
        period: m.period(),
        phase_shift: g.phase_shift(),
        resistance_ohm: m.resistance_ohm(),
        flux_limit_wb: m.flux_limit_wb(),
        aligned_inductance_h: 1.0 / m.magnetics().dcurrent_dflux(0.0, 0.0),
        unaligned_inductance_h: 1.0 / m.magnetics().dcurrent_dflux(0.5 * m.period(), 0.0),
        peak_torque_coefficient: m.peak_torque_coefficient(),
        max_ripple_free_torque: m.max_ripple_free_torque(),
        position_unit: g.kind().position_unit(),
        torque_unit: g.kind().torque_unit(),
    }
}

pub fn print_info(i: &MotorInfo) {
    let (pu, tu) = (i.position_unit, i.torque_unit);
    println!("{}", i.name);
    println!("  kind                      {:?}, {} phases, k = {:.4} 1/{pu}", i.kind, i.phases, i.spatial_frequency);
    if pu == "rad" {
        println!("  step                      {:.6} rad ({:.4}°)", i.period, i.period.to_degrees());
        println!("  phase shift               {:.6} rad ({:.4}°)", i.phase_shift, i.phase_shift.to_degrees());
    } else {
        println!("  step                      {:.6} m", i.period);
        println!("  phase shift               {:.6} m", i.phase_shift);
    }
    println!("  resistance                {} Ω", i.resistance_ohm);
    println!("  flux limit                {} Wb", i.flux_limit_wb);
    println!("  aligned inductance        {:.4} H (small flux)", i.aligned_inductance_h);
    println!("  unaligned inductance      {:.4} H (small flux)", i.unaligned_inductance_h);
    println!("  peak torque coefficient   {:.2} {tu}/Wb²", i.peak_torque_coefficient);
    println!(
        "  max ripple-free torque    {:.1} {tu} (positive-torque phases at the flux limit)",
        i.max_ripple_free_torque
    );
}

pub fn info(path: &Path, json: bool) -> Result<()> {
    let m = load_motor(path)?;
    let i = motor_info(&m);
    if json {
        println!("{}", serde_json::to_string(&i)?);
    } else {
        print_info(&i);
    }
    Ok(())
}

pub fn check(path: &Path) -> Result<()> {
    let text = crate::read_text(path)?;
    let is_drive = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with("//"))
        .is_some_and(|l| l.starts_with("Drive"));
    if is_drive {
        let file = crate::simulate::load_drive_file(path)?;
        let d = crate::simulate::build(path, file)?;
        let adaptive = d.adaptation.as_ref().map_or(String::new(), |a| format!(", adaptive (every {} s)", a.window_s));
        println!(
            "{}: ok, drive: {} + {} on \"{}\", bus {} V, {} s{adaptive}",
            path.display(),
            d.feedforward.name(),
            d.inner.name(),
            d.plant.name(),
            d.inverter.bus_voltage_v,
            d.duration_s
        );
        return Ok(());
    }
    let m = load_motor(path)?;
    println!(
        "{}: ok, motor \"{}\" ({:?}, {} phases, {} teeth period {:.6} {})",
        path.display(),
        m.name(),
        m.geometry().kind(),
        m.n_phases(),
        match m.geometry() {
            vr_drive::core::Geometry::Rotating { teeth, .. } => teeth.to_string(),
            vr_drive::core::Geometry::Linear { .. } => "linear".into(),
        },
        m.period(),
        m.geometry().kind().position_unit()
    );
    Ok(())
}
