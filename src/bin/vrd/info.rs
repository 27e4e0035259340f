//! `vrd check` and `vrd info`.

use std::path::Path;

use anyhow::Result;
pub use vr_drive::commands::info::motor_info;
use vr_drive::commands::info::{drive_check_json, info_json, is_drive_text, MotorInfo};
use vr_drive::core::PhaseGeometry;

use crate::load_motor;

pub fn print_info(i: &MotorInfo) {
    let (pu, tu) = (i.position_unit, i.torque_unit);
    println!("{}", i.name);
    println!(
        "  kind                      {:?}, {} phases, k = {:.4} 1/{pu}, {} model",
        i.kind, i.phases, i.spatial_frequency, i.model
    );
    if pu == "rad" {
        println!("  step                      {:.6} rad ({:.4}°)", i.period, i.period.to_degrees());
        println!("  phase shift               {:.6} rad ({:.4}°)", i.phase_shift, i.phase_shift.to_degrees());
    } else {
        println!("  step                      {:.6} m", i.period);
        println!("  phase shift               {:.6} m", i.phase_shift);
    }
    println!("  resistance                {} Ω", i.resistance_ohm);
    println!("  flux limit                {} Wb", i.flux_limit_wb);
    match i.current_limit_a {
        Some(c) => println!("  current limit             {c} A"),
        None => println!("  current limit             none"),
    }
    if let Some([a, b]) = i.table_grid {
        println!(
            "  flux map                  {a} positions x {b} currents, up to {} A",
            i.table_current_a.unwrap_or(0.0)
        );
    }
    println!("  alignment found at        {:.6} {pu}", i.aligned_position);
    let small = if i.table_grid.is_some() { "smallest tabulated current" } else { "small flux" };
    println!("  aligned inductance        {:.4} H ({small})", i.aligned_inductance_h);
    println!("  unaligned inductance      {:.4} H ({small})", i.unaligned_inductance_h);
    println!(
        "  peak torque               {:.3} {tu} at {:.6} {pu} (one phase, within the limits)",
        i.peak_torque, i.peak_torque_position
    );
    println!("  peak torque coefficient   {:.2} {tu}/Wb² (small flux)", i.peak_torque_coefficient);
    println!(
        "  max ripple-free torque    {:.3} {tu} (positive-torque phases, the model's own torque, within the limits)",
        i.max_ripple_free_torque
    );
    if let Some(c) = &i.torque_check {
        println!(
            "  torque vs the tool's      RMS {:.2} %, max {:.2} % of its peak over {} points{}",
            c.rms_percent,
            c.max_percent,
            c.points,
            if c.sign_flipped { " (the tool's sign is opposite)" } else { "" }
        );
    }
}

pub fn info(path: &Path, json: bool) -> Result<()> {
    let m = load_motor(path)?;
    let i = motor_info(&m);
    if json {
        println!("{}", info_json(&i, path));
    } else {
        print_info(&i);
    }
    Ok(())
}

pub fn check(path: &Path, json: bool) -> Result<()> {
    let text = crate::read_text(path)?;
    // What the file is: whichever of the two shapes it parses as; when neither, the one it names.
    if is_drive_text(&text) {
        let file = crate::simulate::load_drive_file(path)?;
        let d = crate::simulate::build(path, file)?;
        let adaptive = d.adaptation.as_ref().map_or(String::new(), |a| format!(", adaptive (every {} s)", a.window_s));
        if json {
            let j = drive_check_json(&d, path);
            println!("{j}");
            return Ok(());
        }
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
    if json {
        let j = serde_json::json!({
            "file": path.display().to_string(),
            "kind": "motor",
            "name": m.name(),
            "geometry": format!("{:?}", m.geometry().kind()),
            "phases": m.n_phases(),
            "period": m.period(),
            "flux_limit_wb": m.flux_limit_wb(),
            "current_limit_a": m.current_limit_a(),
            "warnings": m.warnings(),
        });
        println!("{j}");
        return Ok(());
    }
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
