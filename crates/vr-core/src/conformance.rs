//! A conformance kit any [`MagneticModel`] runs on itself: [`check_motor`] on a built [`Motor`] (its
//! period and flux limit), or [`check`] on a bare model.
//!
//! ```
//! use vr_core::{conformance, Geometry, Mechanics, Motor, MotorParams, SeparableModel};
//! let m = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap();
//! let motor = Motor::new(MotorParams {
//!     name: "rs1410".into(),
//!     geometry: Geometry::rotating(150, 3).unwrap(),
//!     magnetics: m,
//!     resistance_ohm: 1.5,
//!     flux_limit_wb: 0.85,
//!     mechanics: Mechanics { inertia: 0.05, damping: 0.02 },
//! })
//! .unwrap();
//! let report = conformance::check_motor(&motor, &Default::default()).unwrap();
//! assert!(report.torque_energy_error < 1e-5);
//! ```

use alloc::string::String;

use crate::magnetics::MagneticModel;
use crate::motor::Motor;

/// Grid sizes and tolerances. Each error is relative to its local scale: the larger of the two
/// values compared, and at least [`LOCAL_SCALE_FLOOR`] times the largest magnitude on the grid (so
/// that rounding where both vanish, at alignment, is not a failure).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConformanceOptions {
    /// Positions over one step.
    pub positions: usize,
    /// Fluxes in `(0, limit]`, mirrored to negative flux.
    pub fluxes: usize,
    /// Tolerance of the derivative checks (relative).
    pub derivative_tolerance: f64,
    /// Tolerance of the periodicity check (relative).
    pub periodicity_tolerance: f64,
}

impl Default for ConformanceOptions {
    fn default() -> Self {
        ConformanceOptions { positions: 48, fluxes: 24, derivative_tolerance: 1e-5, periodicity_tolerance: 1e-9 }
    }
}

/// The smallest local scale, as a fraction of the largest magnitude of the quantity on the grid.
pub const LOCAL_SCALE_FLOOR: f64 = 1e-3;

/// The largest relative error each check found, each relative to its local scale
/// (see [`ConformanceOptions`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ConformanceReport {
    /// `|T + ∂W/∂x|` (central differences at constant flux).
    pub torque_energy_error: f64,
    /// `|∂i/∂Phi - finite difference of i|`.
    pub dcurrent_error: f64,
    /// `|∂W/∂Phi - i|`.
    pub energy_current_error: f64,
    /// `|f(x + period) - f(x)|` over current and torque.
    pub periodicity_error: f64,
    /// Smallest `∂i/∂Phi` seen (A/Wb); positive for a monotone model.
    pub min_dcurrent_dflux: f64,
}

/// Which check failed and where, with both values compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", describe(self))]
pub struct ConformanceFailure {
    /// Name of the check.
    pub check: &'static str,
    /// Phase-local position.
    pub position: f64,
    /// Flux linkage (Wb).
    pub flux_wb: f64,
    /// What the model gives (e.g. its torque `T`).
    pub value: f64,
    /// What it is compared with (e.g. `-dW/dx` at constant flux).
    pub reference: f64,
    /// Name of `value`.
    pub value_name: &'static str,
    /// Name of `reference`.
    pub reference_name: &'static str,
    /// Relative error found.
    pub error: f64,
    /// Tolerance.
    pub tolerance: f64,
    /// What the failure likely means (empty, or starting with "; ").
    pub note: String,
    /// What was measured before the failure.
    pub report: ConformanceReport,
}

fn describe(f: &ConformanceFailure) -> String {
    let head = alloc::format!("conformance check '{}' failed at x = {}, Phi = {} Wb", f.check, f.position, f.flux_wb);
    if f.tolerance == 0.0 {
        // Monotonicity: no relative error, the two values say it.
        alloc::format!(
            "{head}: {} = {:.6e}, {} = {:.6e}{}",
            f.value_name,
            f.value,
            f.reference_name,
            f.reference,
            f.note
        )
    } else {
        alloc::format!(
            "{head}: {} = {:.6e} but {} = {:.6e}, relative error {:.3e} > {:.1e} (relative to the larger of the two){}",
            f.value_name,
            f.value,
            f.reference_name,
            f.reference,
            f.error,
            f.tolerance,
            f.note
        )
    }
}

// The failure carries both values, their names and the report: a cold path of a test tool, where a
// large error costs nothing.
#[allow(clippy::result_large_err)]
/// Run every check on the model of `motor`, over its tooth period and up to its flux limit.
pub fn check_motor<M: MagneticModel>(
    motor: &Motor<M>,
    options: &ConformanceOptions,
) -> Result<ConformanceReport, ConformanceFailure> {
    check(motor.magnetics(), motor.period(), motor.flux_limit_wb(), options)
}

/// Run every check on `model` over one step `period` and fluxes up to `flux_limit_wb`.
#[allow(clippy::result_large_err)]
pub fn check<M: MagneticModel + ?Sized>(
    model: &M,
    period: f64,
    flux_limit_wb: f64,
    options: &ConformanceOptions,
) -> Result<ConformanceReport, ConformanceFailure> {
    let mut rep = ConformanceReport { min_dcurrent_dflux: f64::INFINITY, ..Default::default() };
    // Scales: the largest torque, current, slope seen on the grid.
    let (mut t_scale, mut i_scale, mut s_scale) = (0.0f64, 0.0f64, 0.0f64);
    let grid = |a: usize, b: usize| {
        let x = period * (a as f64 + 0.37) / options.positions as f64;
        let phi = flux_limit_wb * (b as f64 + 1.0) / options.fluxes as f64 * if b % 2 == 0 { 1.0 } else { -1.0 };
        (x, phi)
    };
    for a in 0..options.positions {
        for b in 0..options.fluxes {
            let (x, phi) = grid(a, b);
            t_scale = t_scale.max(model.torque(x, phi).abs());
            i_scale = i_scale.max(model.current(x, phi).abs());
            s_scale = s_scale.max(model.dcurrent_dflux(x, phi).abs());
        }
    }
    let (t_scale, i_scale, s_scale) = (t_scale.max(1e-300), i_scale.max(1e-300), s_scale.max(1e-300));
    // Monotone first (the other checks mean little without it): slope positive and current
    // increasing on a fine flux grid over [-limit, limit].
    for a in 0..options.positions {
        let x = period * a as f64 / options.positions as f64;
        let nf = 8 * options.fluxes;
        let mut prev = f64::NEG_INFINITY;
        for b in 0..=2 * nf {
            let phi = flux_limit_wb * (b as f64 / nf as f64 - 1.0);
            let slope = model.dcurrent_dflux(x, phi);
            let i = model.current(x, phi);
            rep.min_dcurrent_dflux = rep.min_dcurrent_dflux.min(slope);
            if !(slope > 0.0 && i > prev) {
                let negative = if phi < 0.0 {
                    "; negative flux is evaluated too (a phase being demagnetized passes below zero): the current \
                     must be odd in flux, i(x, -Phi) = -i(x, Phi), not 0 A"
                } else {
                    ""
                };
                let (value_name, reference_name, value, reference) = if slope > 0.0 {
                    ("current", "the current at the flux before (it must be larger)", i, prev)
                } else {
                    ("dcurrent_dflux", "the bound it must exceed", slope, 0.0)
                };
                return Err(ConformanceFailure {
                    check: "current strictly increasing in flux",
                    position: x,
                    flux_wb: phi,
                    value,
                    reference,
                    value_name,
                    reference_name,
                    error: slope,
                    tolerance: 0.0,
                    note: negative.into(),
                    report: rep,
                });
            }
            prev = i;
        }
    }
    let dx = period * 1e-5;
    let dphi = flux_limit_wb * 1e-5;
    let tol = options.derivative_tolerance;
    // |a - b| relative to the larger of the two, at least LOCAL_SCALE_FLOOR of the grid's scale.
    let rel = |a: f64, b: f64, scale: f64| (a - b).abs() / a.abs().max(b.abs()).max(LOCAL_SCALE_FLOOR * scale);
    // The worst point of each check: (error, x, phi, value, reference, names).
    type Worst = (f64, f64, f64, f64, f64, (&'static str, &'static str));
    let mut worst: [Worst; 4] = [(0.0, 0.0, 0.0, 0.0, 0.0, ("", "")); 4];
    let mut keep = |k: usize, e: f64, x: f64, phi: f64, v: (f64, f64), names| {
        if !(e <= worst[k].0) {
            worst[k] = (e, x, phi, v.0, v.1, names);
        }
    };
    for a in 0..options.positions {
        for b in 0..options.fluxes {
            let (x, phi) = grid(a, b);
            let t = model.torque(x, phi);
            let minus_dw_dx = -(model.energy(x + dx, phi) - model.energy(x - dx, phi)) / (2.0 * dx);
            keep(0, rel(t, minus_dw_dx, t_scale), x, phi, (t, minus_dw_dx), ("T", "-dW/dx"));
            let di = (model.current(x, phi + dphi) - model.current(x, phi - dphi)) / (2.0 * dphi);
            let slope = model.dcurrent_dflux(x, phi);
            keep(1, rel(slope, di, s_scale), x, phi, (slope, di), ("dcurrent_dflux", "di/dPhi (central difference)"));
            let dw = (model.energy(x, phi + dphi) - model.energy(x, phi - dphi)) / (2.0 * dphi);
            let i = model.current(x, phi);
            keep(2, rel(dw, i, i_scale), x, phi, (dw, i), ("dW/dPhi", "current"));
            let (i1, t1) = (model.current(x + period, phi), model.torque(x + period, phi));
            let (ei, et) = (rel(i1, i, i_scale), rel(t1, t, t_scale));
            if ei >= et {
                keep(3, ei, x, phi, (i1, i), ("current(x + period)", "current(x)"));
            } else {
                keep(3, et, x, phi, (t1, t), ("torque(x + period)", "torque(x)"));
            }
        }
    }
    rep.torque_energy_error = worst[0].0;
    rep.dcurrent_error = worst[1].0;
    rep.energy_current_error = worst[2].0;
    rep.periodicity_error = worst[3].0;
    let checks = [
        ("torque = -dW/dx at constant flux", tol),
        ("dcurrent_dflux = di/dPhi", tol),
        ("dW/dPhi = current", tol),
        ("periodic over one step", options.periodicity_tolerance),
    ];
    for (k, (check, tolerance)) in checks.into_iter().enumerate() {
        let (error, x, phi, value, reference, names) = worst[k];
        if !(error <= tolerance) {
            let note = match k {
                0 if value * reference < 0.0 => {
                    "; the signs are opposite: eq. (6) wants T = -dW/dx (a torque toward alignment at x = 0)".into()
                }
                3 => alloc::format!("; period = {period}: is it the geometry's tooth period 2π/teeth?"),
                _ => String::new(),
            };
            return Err(ConformanceFailure {
                check,
                position: x,
                flux_wb: phi,
                value,
                reference,
                value_name: names.0,
                reference_name: names.1,
                error,
                tolerance,
                note,
                report: rep,
            });
        }
    }
    Ok(rep)
}
