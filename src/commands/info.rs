//! `vrd info` (a motor's derived figures, [`MotorInfo`]) and `vrd check` (what a file is, and its
//! main figures).

use std::path::Path;

use serde::Serialize;
use vr_control::drive::Drive;
use vr_core::{MagneticModel, Magnetics, MotionKind, Motor, PhaseGeometry};

/// Derived figures of a motor (the JSON of `vrd info`, less its `inputs`), all from the model itself
/// (CONTRACT.md, `vrd info`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotorInfo {
    /// The motor's name.
    pub name: String,
    /// Rotating or linear.
    pub kind: MotionKind,
    /// `separable`, `flux map` or `other`.
    pub model: &'static str,
    /// Phases.
    pub phases: usize,
    /// Spatial frequency `k` of the teeth (1/rad or 1/m).
    pub spatial_frequency: f64,
    /// One step `2 pi / k` (rad or m).
    pub period: f64,
    /// The shift between neighbouring phases (rad or m).
    pub phase_shift: f64,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// Flux limit (Wb).
    pub flux_limit_wb: f64,
    /// The current limit designs and drives respect (A); `null` when there is none.
    pub current_limit_a: Option<f64>,
    /// The largest current of the data (A), for a flux map.
    pub table_current_a: Option<f64>,
    /// Phase-local position of the largest small-current inductance (0 for a model aligned as the
    /// contract says).
    pub aligned_position: f64,
    /// The small-signal inductance there (H).
    pub aligned_inductance_h: f64,
    /// The small-signal inductance half a step away (H).
    pub unaligned_inductance_h: f64,
    /// Largest torque of one phase within the flux and current limits (N·m or N).
    pub peak_torque: f64,
    /// Where (rad or m).
    pub peak_torque_position: f64,
    /// `max_x T / Phi²` in the small-flux limit (the separable model's `h`).
    pub peak_torque_coefficient: f64,
    /// Largest torque every position reaches without ripple within the flux and current limits.
    pub max_ripple_free_torque: f64,
    /// Flux-map grid (positions x currents) after folding and mirroring.
    pub table_grid: Option<[usize; 2]>,
    /// The model's torque against the FEA tool's own (`torque_file`).
    pub torque_check: Option<vr_core::tabulated::TorqueCheck>,
    /// What loading the motor noticed.
    pub warnings: Vec<String>,
    /// `rad` or `m`.
    pub position_unit: &'static str,
    /// `N·m` or `N`.
    pub torque_unit: &'static str,
}

/// Inductance `Phi / i` at the smallest non-zero current of the data (tabulated), or the small-flux
/// limit `1 / (∂i/∂Phi)` at zero flux (any other model): CONTRACT.md, "Peak torque".
fn small_signal_inductance(m: &Motor<Magnetics>, x: f64) -> f64 {
    match m.magnetics() {
        Magnetics::Tabulated(t) => {
            let i1 = t.table_currents()[1];
            t.flux_at_current(x, i1) / i1
        }
        other => 1.0 / other.dcurrent_dflux(x, 0.0),
    }
}

/// `vrd info`'s figures of a motor.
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

/// The JSON object of `vrd info --json`: `info`'s fields, and `inputs` (the motor file `path`).
pub fn info_json(info: &MotorInfo, path: &Path) -> serde_json::Value {
    let mut v = serde_json::to_value(info).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("inputs".into(), serde_json::json!({"motor": path.display().to_string()}));
    }
    v
}

/// Whether the text of a RON file is a drive file (else a motor file), as `vrd check` decides:
/// whichever of the two shapes it parses as (comments, `/* */` blocks and `#![enable(...)]`
/// attributes allowed); when neither, the one it names first (`Drive(` or `Motor(`), so that the
/// error is the one of what it meant to be.
pub fn is_drive_text(text: &str) -> bool {
    match (vr_control::drive::parse_drive_file(text), vr_core::file::parse_motor_file(text)) {
        (Ok(_), _) => true,
        (Err(_), Ok(_)) => false,
        _ => match (text.find("Drive("), text.find("Motor(")) {
            (Some(d), Some(m)) => d < m,
            (d, _) => d.is_some(),
        },
    }
}

/// The JSON object of `vrd check --json` for a drive file at `path`, built as `drive`: its parts,
/// bus, length, step and planned steps, and what loading its motor noticed (`motor_warnings`: a flux
/// map's repairs, as `vrd info` prints them).
pub fn drive_check_json(drive: &Drive<Magnetics>, path: &Path) -> serde_json::Value {
    serde_json::json!({
        "file": path.display().to_string(),
        "kind": "drive",
        "feedforward": drive.feedforward.name(),
        "inner_loop": drive.inner.name(),
        "motor": drive.plant.name(),
        "bus_voltage_v": drive.inverter.bus_voltage_v,
        "duration_s": drive.duration_s,
        "step_s": drive.step_s,
        "planned_steps": drive.planned_steps(),
        "adaptation_window_s": drive.adaptation.as_ref().map(|a| a.window_s),
        "motor_warnings": drive.plant.warnings(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> &'static Path {
        Path::new(env!("CARGO_MANIFEST_DIR"))
    }

    /// On the separable RS-1410: alignment where a brute-force search over a step finds the
    /// largest small-flux inductance `dPhi/di` (a central difference of the model's own current),
    /// half a step on where it finds the smallest, and the inductances equal to that difference.
    #[test]
    fn separable_alignment_and_inductances_agree_with_a_brute_force_search() {
        let m = crate::tables::load_motor(&root().join("crates/vr-rs1410/rs1410.ron")).unwrap();
        let i = motor_info(&m);
        let h = 1e-6 * m.flux_limit_wb();
        let l = |x: f64| 2.0 * h / (m.magnetics().current(x, h) - m.magnetics().current(x, -h));
        let n = 2000;
        let xs: Vec<f64> = (0..n).map(|k| i.period * (k as f64 / n as f64 - 0.5)).collect();
        let best = xs.iter().copied().max_by(|a, b| l(*a).total_cmp(&l(*b))).unwrap();
        let worst = xs.iter().copied().min_by(|a, b| l(*a).total_cmp(&l(*b))).unwrap();
        let unaligned = i.aligned_position + 0.5 * i.period;
        assert!((i.aligned_position - best).abs() <= i.period / n as f64, "{} vs {best}", i.aligned_position);
        let r = (unaligned - worst).rem_euclid(i.period);
        assert!(r.min(i.period - r) <= i.period / n as f64, "{unaligned} vs {worst}");
        assert!((i.aligned_inductance_h / l(i.aligned_position) - 1.0).abs() < 1e-6, "{}", i.aligned_inductance_h);
        assert!((i.unaligned_inductance_h / l(unaligned) - 1.0).abs() < 1e-6, "{}", i.unaligned_inductance_h);
        assert_eq!((i.model, i.phases, i.table_grid), ("separable", 3, None));
        let j = info_json(&i, Path::new("rs1410.ron"));
        assert_eq!(
            (&j["inputs"]["motor"], &j["aligned_inductance_h"]),
            (&"rs1410.ron".into(), &i.aligned_inductance_h.into())
        );
    }

    /// On the saturating 8/6 flux map: the inductances are the data's own `Phi / i` at its smallest
    /// current (1 A) at 0° and 30° (aligned and unaligned, the CSV read here line by line), the
    /// alignment at 0 (the file's `aligned_at`), the grid and current the table's.
    #[test]
    fn flux_map_inductances_are_the_tables_at_its_smallest_current() {
        let m = crate::tables::load_motor(&root().join("examples/motors/srm-8-6.ron")).unwrap();
        let i = motor_info(&m);
        let csv = std::fs::read_to_string(root().join("examples/motors/srm-8-6-fluxmap.csv")).unwrap();
        let rows: Vec<Vec<f64>> =
            csv.lines().skip(1).map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
        let flux = |deg: f64, amp: f64| rows.iter().find(|r| r[0] == deg && r[1] == amp).map(|r| r[2]).unwrap();
        assert!(i.aligned_position.abs() < 1e-9 * i.period, "{}", i.aligned_position);
        assert!((i.period.to_degrees() - 60.0).abs() < 1e-9);
        assert!((i.aligned_inductance_h - flux(0.0, 1.0)).abs() < 1e-9, "{}", i.aligned_inductance_h);
        assert!((i.unaligned_inductance_h - flux(30.0, 1.0)).abs() < 1e-9, "{}", i.unaligned_inductance_h);
        let top = rows.iter().map(|r| r[1]).fold(0.0, f64::max);
        assert_eq!((i.model, i.phases, i.table_current_a), ("flux map", 4, Some(top)));
    }

    #[test]
    fn a_file_is_a_drive_or_a_motor_by_its_shape_else_by_the_name_it_gives() {
        let text = |f: &str| std::fs::read_to_string(root().join(f)).unwrap();
        assert!(is_drive_text(&text("examples/configs/rs1410-best.ron")));
        assert!(!is_drive_text(&text("examples/motors/srm-8-6.ron")));
        assert!(is_drive_text("// a broken drive\nDrive(motor: Motor(name: 3))"));
        assert!(!is_drive_text("Motor(name: 3)"));
        assert!(!is_drive_text("neither"));
    }
}
