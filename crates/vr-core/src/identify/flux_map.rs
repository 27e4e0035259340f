//! A flux map straight from the flux experiment, for a motor that is not separable (saturation
//! changes the torque's shape with current).
//!
//! Each blocked position's flux curve (flux by eq. (37)) is a measured `Phi(i)` over the whole
//! excitation cycle. It is folded by odd symmetry (`(i, Phi) -> (|i|, sign(i) Phi)`, the symmetry that
//! eq. (37)'s constant already assumes) and read at common current levels `0 < i_1 < ... < i_N = i_top`
//! by a local quadratic regression (tricube weights, half-width one level spacing), which averages the
//! sensor noise of the many samples near each level. `i_top` is the smallest of the positions' largest
//! measured currents, so every position's row is inside its own data. The table then becomes a
//! [`TabulatedModel`] (the same preparation as a flux-map file) and is checked against the torque
//! experiment: the model's torque, the co-energy derivative of the identified flux, never saw a torque
//! sample.

use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec::Vec;

use nalgebra::{Matrix3, Vector3};

use super::{bad, current_error, flux_curves, torque_errors, FluxCurve, FluxRow, TorqueRow};
use crate::tabulated::{Alignment, TableData, TableRow, TabulatedModel};
use crate::{CoreError, Result};

/// Options of [`identify_flux_map`].
#[derive(Debug, Clone, PartialEq)]
pub struct FluxMapOptions {
    /// Tooth period (rad or m).
    pub period: f64,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// Current levels of the table above 0 A (default 20).
    pub current_levels: usize,
    /// The table's top current (A); `None`: the smallest of the positions' largest measured currents,
    /// rounded down to three significant digits.
    pub top_current_a: Option<f64>,
}

impl FluxMapOptions {
    /// 20 current levels up to the largest current measured at every position.
    pub fn new(period: f64, resistance_ohm: f64) -> Self {
        FluxMapOptions { period, resistance_ohm, current_levels: 20, top_current_a: None }
    }
}

/// The result of [`identify_flux_map`].
#[derive(Debug, Clone, PartialEq)]
pub struct FluxMapIdentification {
    /// The model.
    pub model: TabulatedModel,
    /// The identified table (position as measured, current, flux), to write out as a flux-map CSV.
    pub table: TableData,
    /// The flux curves, one per position.
    pub curves: Vec<FluxCurve>,
    /// The table's top current (A): the model is data up to here.
    pub top_current_a: f64,
    /// Torque error (contract definition) over the torque samples within `top_current_a`.
    pub torque_error_percent: f64,
    /// The same by current level.
    pub torque_error_by_current: Vec<(f64, f64)>,
    /// Torque samples compared, and left out because their current is above `top_current_a`.
    pub torque_points: (usize, usize),
    /// Current error (contract definition) over the flux samples within `top_current_a`.
    pub current_error_percent: f64,
    /// Largest |flux| in the table (Wb).
    pub max_flux_wb: f64,
    /// What the user should know (torque samples left out, a sparse level).
    pub warnings: Vec<String>,
}

/// Samples within a level's window needed for its regression.
const MIN_SAMPLES: usize = 8;

/// Identify a flux map from the flux experiment; `torque_rows` (may be empty) check it.
pub fn identify_flux_map(
    flux_rows: &[FluxRow],
    torque_rows: &[TorqueRow],
    o: &FluxMapOptions,
) -> Result<FluxMapIdentification> {
    if !(o.period.is_finite() && o.period > 0.0) {
        return Err(bad("period", o.period, "a positive tooth period"));
    }
    if !(2..=1000).contains(&o.current_levels) {
        return Err(bad("current levels", o.current_levels, "2 to 1000 levels above 0 A"));
    }
    let curves = flux_curves(flux_rows, o.resistance_ohm)?;
    if curves.len() < 3 {
        return Err(bad("flux experiment", format!("{} positions", curves.len()), "at least 3 blocked positions"));
    }
    // Folded samples per position, sorted by current.
    let folded: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|c| {
            let mut p: Vec<(f64, f64)> = c
                .current_corrected_a
                .iter()
                .zip(&c.flux_wb)
                .map(|(i, f)| if *i < 0.0 { (-i, -f) } else { (*i, *f) })
                .collect();
            p.sort_by(|a, b| a.0.total_cmp(&b.0));
            p
        })
        .collect();
    let measured_top = folded.iter().map(|p| p.last().map_or(0.0, |q| q.0)).fold(f64::INFINITY, f64::min);
    let top = match o.top_current_a {
        Some(t) if t.is_finite() && t > 0.0 && t <= measured_top => t,
        Some(t) => {
            return Err(bad(
                "top current",
                t,
                &format!("a positive current up to {measured_top:.4} A, the largest measured at every position"),
            ))
        }
        // Round numbers for the levels: rounded down to three significant digits.
        None if measured_top > 0.0 => {
            let unit = 10f64.powf(measured_top.log10().floor() - 2.0);
            (measured_top / unit).floor() * unit
        }
        None => return Err(bad("flux experiment", "no current", "a current that is not zero")),
    };
    let n = o.current_levels;
    let spacing = top / n as f64;
    let levels: Vec<f64> = (1..=n).map(|k| spacing * k as f64).collect();
    let mut rows = Vec::with_capacity(curves.len() * (n + 1));
    let mut max_flux = 0.0f64;
    for (c, pts) in curves.iter().zip(&folded) {
        // Zero flux at zero current: the odd symmetry eq. (37)'s constant assumes.
        rows.push(TableRow { position: c.position, current_a: 0.0, value: 0.0, line: 0 });
        let mut last = 0.0;
        for &level in &levels {
            let phi = local_quadratic(pts, level, spacing).ok_or_else(|| {
                bad(
                    &format!("flux experiment at position {}", c.position),
                    format!("fewer than {MIN_SAMPLES} samples within {spacing:.4} A of {level:.4} A"),
                    "more samples per current level: fewer levels (current_levels) or a longer record",
                )
            })?;
            if !(phi > last) {
                return Err(CoreError::Inconsistent {
                    field: "flux experiment".into(),
                    reason: format!(
                        "at position {} the identified flux does not increase from {last:.6} Wb to {phi:.6} Wb at \
                         {level:.4} A: the record is too noisy for {n} current levels; use fewer",
                        c.position
                    ),
                });
            }
            last = phi;
            max_flux = max_flux.max(phi);
            rows.push(TableRow { position: c.position, current_a: level, value: phi, line: 0 });
        }
    }
    let table =
        TableData { source: "the identified flux map".to_string(), rows, position_scale: 1.0, notes: Vec::new() };
    let model = TabulatedModel::from_table(&table, o.period, Alignment::At(0.0), None)?;
    let within: Vec<TorqueRow> =
        torque_rows.iter().copied().filter(|r| r.current_a.abs() <= top * (1.0 + 1e-9)).collect();
    let mut warnings = Vec::new();
    let left_out = torque_rows.len() - within.len();
    if left_out > 0 {
        warnings.push(format!(
            "{left_out} of {} torque samples are above the flux experiment's top current {top:.3} A and were not \
             compared (the model has no data there); excite the flux experiment to a larger current",
            torque_rows.len()
        ));
    }
    let (torque_error_percent, torque_error_by_current) =
        if within.is_empty() { (f64::NAN, Vec::new()) } else { torque_errors(&model, &within) };
    // Current error over the samples inside the table.
    let inside: Vec<FluxCurve> = curves
        .iter()
        .map(|c| {
            let keep: Vec<usize> = (0..c.current_a.len()).filter(|&k| c.current_corrected_a[k].abs() <= top).collect();
            let pick = |v: &[f64]| keep.iter().map(|&k| v[k]).collect::<Vec<f64>>();
            FluxCurve {
                time_s: pick(&c.time_s),
                voltage_v: pick(&c.voltage_v),
                current_a: pick(&c.current_a),
                current_corrected_a: pick(&c.current_corrected_a),
                flux_wb: pick(&c.flux_wb),
                ..c.clone()
            }
        })
        .collect();
    let current_error_percent = current_error(&model, &inside);
    Ok(FluxMapIdentification {
        model,
        table,
        curves,
        top_current_a: top,
        torque_error_percent,
        torque_error_by_current,
        torque_points: (within.len(), left_out),
        current_error_percent,
        max_flux_wb: max_flux,
        warnings,
    })
}

/// Flux at current `c` by a quadratic fit of the sorted samples `pts` within `h` of `c`, tricube
/// weights; `None` when too few samples.
fn local_quadratic(pts: &[(f64, f64)], c: f64, h: f64) -> Option<f64> {
    let lo = pts.partition_point(|p| p.0 < c - h);
    let hi = pts.partition_point(|p| p.0 <= c + h);
    if hi - lo < MIN_SAMPLES {
        return None;
    }
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for &(i, f) in &pts[lo..hi] {
        let u = (i - c) / h;
        let w = (1.0 - u.abs().powi(3)).max(0.0).powi(3);
        let v = Vector3::new(1.0, u, u * u);
        a += w * v * v.transpose();
        b += w * f * v;
    }
    let x = a.cholesky()?.solve(&b);
    x[0].is_finite().then_some(x[0])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::{campaign, CampaignOptions};
    use crate::magnetics::MagneticModel;
    use crate::separable::SeparableModel;

    #[test]
    fn a_separable_motor_is_recovered_as_a_flux_map() {
        // The RS-1410: the identified table's flux at each level against the true model's.
        let m = SeparableModel::new(alloc::vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, alloc::vec![-6.0, 0.9, -0.2], 150.0)
            .unwrap();
        let period = 2.0 * core::f64::consts::PI / 150.0;
        let (f, t) = campaign(&m, period, 1.5, &CampaignOptions::default()).unwrap();
        let id = identify_flux_map(&f, &t, &FluxMapOptions::new(period, 1.5)).unwrap();
        let mut worst = 0.0f64;
        for r in &id.table.rows {
            worst = worst.max((r.value - m.flux_at_current(r.position, r.current_a)).abs());
        }
        assert!(worst < 2e-3 * id.max_flux_wb, "worst flux error {worst}");
        assert!(id.torque_error_percent < 3.0, "torque error {}", id.torque_error_percent);
    }
}
