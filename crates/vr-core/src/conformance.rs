//! A conformance kit any [`MagneticModel`] runs on itself.
//!
//! ```
//! use vr_core::{conformance, SeparableModel};
//! let m = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap();
//! let report = conformance::check(&m, 2.0 * std::f64::consts::PI / 150.0, 0.85, &Default::default()).unwrap();
//! assert!(report.torque_energy_error < 1e-5);
//! ```

use crate::magnetics::MagneticModel;

/// Grid sizes and tolerances. Errors are relative to the largest magnitude seen on the grid.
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

/// The largest relative error each check found.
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

/// Which check failed and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("conformance check '{check}' failed at x = {position}, Phi = {flux_wb} Wb: relative error {error:.3e} > {tolerance:.1e}")]
pub struct ConformanceFailure {
    /// Name of the check.
    pub check: &'static str,
    /// Phase-local position.
    pub position: f64,
    /// Flux linkage (Wb).
    pub flux_wb: f64,
    /// Relative error found.
    pub error: f64,
    /// Tolerance.
    pub tolerance: f64,
    /// What was measured before the failure.
    pub report: ConformanceReport,
}

/// Run every check on `model` over one step `period` and fluxes up to `flux_limit_wb`.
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
    let dx = period * 1e-5;
    let dphi = flux_limit_wb * 1e-5;
    let tol = options.derivative_tolerance;
    for a in 0..options.positions {
        for b in 0..options.fluxes {
            let (x, phi) = grid(a, b);
            let fail = |check, error, tolerance, rep| ConformanceFailure {
                check,
                position: x,
                flux_wb: phi,
                error,
                tolerance,
                report: rep,
            };
            let dw_dx = (model.energy(x + dx, phi) - model.energy(x - dx, phi)) / (2.0 * dx);
            let e = (model.torque(x, phi) + dw_dx).abs() / t_scale;
            rep.torque_energy_error = rep.torque_energy_error.max(e);
            if !(e <= tol) {
                return Err(fail("torque = -dW/dx at constant flux", e, tol, rep));
            }
            let di = (model.current(x, phi + dphi) - model.current(x, phi - dphi)) / (2.0 * dphi);
            let slope = model.dcurrent_dflux(x, phi);
            let e = (slope - di).abs() / s_scale;
            rep.dcurrent_error = rep.dcurrent_error.max(e);
            if !(e <= tol) {
                return Err(fail("dcurrent_dflux = di/dPhi", e, tol, rep));
            }
            let dw = (model.energy(x, phi + dphi) - model.energy(x, phi - dphi)) / (2.0 * dphi);
            let e = (dw - model.current(x, phi)).abs() / i_scale;
            rep.energy_current_error = rep.energy_current_error.max(e);
            if !(e <= tol) {
                return Err(fail("dW/dPhi = current", e, tol, rep));
            }
            let e = ((model.current(x + period, phi) - model.current(x, phi)).abs() / i_scale)
                .max((model.torque(x + period, phi) - model.torque(x, phi)).abs() / t_scale);
            rep.periodicity_error = rep.periodicity_error.max(e);
            if !(e <= options.periodicity_tolerance) {
                return Err(fail("periodic over one step", e, options.periodicity_tolerance, rep));
            }
        }
        // Monotone: slope positive and current increasing on a fine flux grid over [-limit, limit].
        let x = period * a as f64 / options.positions as f64;
        let nf = 8 * options.fluxes;
        let mut prev = f64::NEG_INFINITY;
        for b in 0..=2 * nf {
            let phi = flux_limit_wb * (b as f64 / nf as f64 - 1.0);
            let slope = model.dcurrent_dflux(x, phi);
            let i = model.current(x, phi);
            rep.min_dcurrent_dflux = rep.min_dcurrent_dflux.min(slope);
            if !(slope > 0.0 && i > prev) {
                return Err(ConformanceFailure {
                    check: "current strictly increasing in flux",
                    position: x,
                    flux_wb: phi,
                    error: slope,
                    tolerance: 0.0,
                    report: rep,
                });
            }
            prev = i;
        }
    }
    Ok(rep)
}
