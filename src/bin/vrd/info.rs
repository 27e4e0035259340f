//! `vrd check` and `vrd info`.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;
use vr_drive::core::{MagneticModel, Magnetics, Motor, PhaseGeometry};

use crate::load_motor;

/// Derived figures of a motor (the JSON of `vrd info`), all from the model itself.
#[derive(Serialize)]
pub struct MotorInfo {
    pub name: String,
    pub kind: vr_drive::core::MotionKind,
    pub model: &'static str,
    pub phases: usize,
    pub spatial_frequency: f64,
    pub period: f64,
    pub phase_shift: f64,
    pub resistance_ohm: f64,
    pub flux_limit_wb: f64,
    /// The current limit designs and drives respect (A); `null` when there is none.
    pub current_limit_a: Option<f64>,
    /// The largest current of the data (A), for a flux map.
    pub table_current_a: Option<f64>,
    /// Phase-local position of the largest small-current inductance (0 for a model aligned as the
    /// contract says).
    pub aligned_position: f64,
    pub aligned_inductance_h: f64,
    pub unaligned_inductance_h: f64,
    /// Largest torque of one phase within the flux and current limits, and where.
    pub peak_torque: f64,
    pub peak_torque_position: f64,
    /// `max_x T / Phi²` in the small-flux limit (the separable model's `h`).
    pub peak_torque_coefficient: f64,
    /// Largest torque every position reaches without ripple within the flux and current limits.
    pub max_ripple_free_torque: f64,
    /// Flux-map grid (positions x currents) after folding and mirroring.
    pub table_grid: Option<[usize; 2]>,
    /// The model's torque against the FEA tool's own (`torque_file`).
    pub torque_check: Option<vr_drive::core::tabulated::TorqueCheck>,
    pub warnings: Vec<String>,
    pub position_unit: &'static str,
    pub torque_unit: &'static str,
}

/// Inductance `Phi / i` at the smallest non-zero current of the data (tabulated), or the small-flux
/// limit `1 / (∂i/∂Phi)` at zero flux (any other model).
fn small_signal_inductance(m: &Motor<Magnetics>, x: f64) -> f64 {
    match m.magnetics() {
        Magnetics::Tabulated(t) => {
            let i1 = t.table_currents()[1];
            t.flux_at_current(x, i1) / i1
        }
        other => 1.0 / other.dcurrent_dflux(x, 0.0),
    }
}

pub fn motor_info(m: &Motor<Magnetics>) -> MotorInfo {
    let g = m.geometry();
    let period = m.period();
    // Alignment: the phase of the first harmonic of the small-current inductance over one period
    // (its maximum; exact for a motor symmetric about alignment, and well defined where the
    // inductance is flat at its top, as in most machines).
    let n = 720;
    let (mut sc, mut ss) = (0.0, 0.0);
    for k in 0..n {
        let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let l = small_signal_inductance(m, th / g.spatial_frequency());
        sc += l * th.cos();
        ss += l * th.sin();
    }
    let aligned = ss.atan2(sc) / g.spatial_frequency();
    let (peak_torque, peak_torque_position) = m.peak_torque();
    let (table_grid, torque_check, table_current_a) = match m.magnetics() {
        Magnetics::Tabulated(t) => {
            let (a, b) = t.grid_size();
            (Some([a, b]), t.torque_check().copied(), t.current_limit_a())
        }
        _ => (None, None, None),
    };
    MotorInfo {
        name: m.name().to_string(),
        kind: g.kind(),
        model: match m.magnetics() {
            Magnetics::Separable(_) => "separable",
            Magnetics::Tabulated(_) => "flux map",
            _ => "other",
        },
        phases: m.n_phases(),
        spatial_frequency: g.spatial_frequency(),
        period,
        phase_shift: g.phase_shift(),
        resistance_ohm: m.resistance_ohm(),
        flux_limit_wb: m.flux_limit_wb(),
        current_limit_a: m.current_limit_a(),
        table_current_a,
        aligned_position: aligned,
        aligned_inductance_h: small_signal_inductance(m, aligned),
        unaligned_inductance_h: small_signal_inductance(m, aligned + 0.5 * period),
        peak_torque,
        peak_torque_position,
        peak_torque_coefficient: m.peak_torque_coefficient(),
        max_ripple_free_torque: m.max_ripple_free_torque(),
        table_grid,
        torque_check,
        warnings: m.warnings().to_vec(),
        position_unit: g.kind().position_unit(),
        torque_unit: g.kind().torque_unit(),
    }
}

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
        let mut v = serde_json::to_value(&i)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("inputs".into(), serde_json::json!({"motor": path.display().to_string()}));
        }
        println!("{v}");
    } else {
        print_info(&i);
    }
    Ok(())
}

pub fn check(path: &Path, json: bool) -> Result<()> {
    let text = crate::read_text(path)?;
    // What the file is: whichever of the two shapes it parses as (comments, `/* */` blocks and
    // `#![enable(...)]` attributes allowed, as `simulate` allows them); when neither, the one it names.
    let is_drive =
        match (vr_drive::control::drive::parse_drive_file(&text), vr_drive::core::file::parse_motor_file(&text)) {
            (Ok(_), _) => true,
            (Err(_), Ok(_)) => false,
            _ => match (text.find("Drive("), text.find("Motor(")) {
                (Some(d), Some(m)) => d < m,
                (d, _) => d.is_some(),
            },
        };
    if is_drive {
        let file = crate::simulate::load_drive_file(path)?;
        let d = crate::simulate::build(path, file)?;
        let adaptive = d.adaptation.as_ref().map_or(String::new(), |a| format!(", adaptive (every {} s)", a.window_s));
        if json {
            let j = serde_json::json!({
                "file": path.display().to_string(),
                "kind": "drive",
                "feedforward": d.feedforward.name(),
                "inner_loop": d.inner.name(),
                "motor": d.plant.name(),
                "bus_voltage_v": d.inverter.bus_voltage_v,
                "duration_s": d.duration_s,
                "step_s": d.step_s,
                "planned_steps": d.planned_steps(),
                "adaptation_window_s": d.adaptation.as_ref().map(|a| a.window_s),
            });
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
