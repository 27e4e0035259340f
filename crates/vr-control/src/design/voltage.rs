//! Minimum peak voltage, eqs. (29)-(36), by sequential linear programming.
//!
//! `min E` subject to `|Phi(n+1) - Phi(n-1)| <= E` (36) (the periodic central difference `D` of (32)
//! in sample units, so `E w / (2 period / N)` is the peak voltage), `0 <= Phi <= Phi_max` (34a) and
//! the torque (34b) linearized about the present iterate: `Σ_j h (2 Phi_k Phi - Phi_k²) = T~`. Each LP
//! (clarabel, status checked) is solved inside a box trust region; its solution is projected back onto
//! the exact torque constraint, and accepted only if the true peak falls. The region grows after a
//! success and shrinks after a failure; the loop stops when the region or the progress is negligible.

use vr_core::{Motor, TorqueCoefficient};

use super::lp::Problem;
use super::{peak_difference, Grid};
use crate::profile::SampledProfile;
use crate::{ControlError, Result};

const STRATEGY: &str = "min-voltage";

/// Iteration controls of the sequential LP/QP optimizers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlpOptions {
    /// First trust-region half-width, as a fraction of the flux limit.
    pub initial_trust: f64,
    /// Stop when the trust region is below this fraction of the flux limit.
    pub min_trust: f64,
    /// Stop after this many LP/QP solves.
    pub max_iterations: usize,
    /// Stop when the local model predicts an improvement below this (relative).
    pub tolerance: f64,
    /// Minimum peak voltage only: among the profiles with the minimum peak, take the one with the
    /// least copper loss (a second, sequential-QP stage; local, so it helps little on the RS-1410).
    pub polish_loss: bool,
}

impl Default for SlpOptions {
    fn default() -> Self {
        SlpOptions { initial_trust: 0.1, min_trust: 1e-7, max_iterations: 200, tolerance: 1e-6, polish_loss: false }
    }
}

/// A smooth feasible start: `Phi² ∝ h - h_min + margin` in every group, scaled to the torque; the
/// minimum-copper profile where that passes the flux limit.
pub(crate) fn feasible_start<M: TorqueCoefficient>(motor: &Motor<M>, grid: &Grid, torque: f64) -> Result<Vec<f64>> {
    let lim = motor.flux_limit_wb();
    let hmax = grid.h.iter().copied().fold(f64::MIN, f64::max);
    let hmin = grid.h.iter().copied().fold(f64::MAX, f64::min);
    let mut phi: Vec<f64> = grid.h.iter().map(|h| (h - hmin + 0.05 * (hmax - hmin)).sqrt()).collect();
    if grid.project(&mut phi, torque, lim) && phi.iter().all(|f| *f <= lim) {
        return Ok(phi);
    }
    Ok(super::min_copper(motor, torque, grid.n)?.flux_wb)
}

/// The minimum-peak-voltage profile at torque `torque`; `speed` only scales the reported voltage.
pub fn min_voltage<M: TorqueCoefficient>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    samples: usize,
    options: &SlpOptions,
) -> Result<SampledProfile> {
    let grid = Grid::new(motor, torque, speed, samples)?;
    let lim = motor.flux_limit_wb();
    grid.check_feasible(STRATEGY, torque, lim)?;
    // Coarse to fine: above 720 samples, start from the optimum on half the grid, interpolated and
    // projected onto the exact torque, with a small trust region (the fine problem then needs few LPs).
    let coarse = samples / 2;
    let (mut phi, mut trust) = if samples > 720 && coarse % grid.p == 0 {
        let c = min_voltage(motor, torque, speed, coarse, options)?.flux_wb;
        let mut f: Vec<f64> = (0..samples)
            .map(|k| {
                let (a, b) = ((k / 2) % coarse, (k / 2 + 1) % coarse);
                if k % 2 == 0 {
                    c[a]
                } else {
                    (0.5 * (c[a] * c[a] + c[b] * c[b])).sqrt()
                }
            })
            .collect();
        if grid.project(&mut f, torque, lim) {
            (f, 0.01 * lim)
        } else {
            (feasible_start(motor, &grid, torque)?, options.initial_trust * lim)
        }
    } else {
        (feasible_start(motor, &grid, torque)?, options.initial_trust * lim)
    };
    let mut best = peak_difference(&phi);
    let n = grid.n;
    for _ in 0..options.max_iterations {
        if trust < options.min_trust * lim {
            break;
        }
        let lp = build_lp(&grid, &phi, torque, lim, trust, None);
        let x = lp.solve().map_err(|reason| ControlError::Solver { strategy: STRATEGY.into(), reason })?;
        let predicted = best - x[n];
        if predicted <= options.tolerance * best {
            break; // the linear model sees no further descent: converged
        }
        let mut cand: Vec<f64> = x[..n].iter().map(|v| v.clamp(0.0, lim)).collect();
        if !grid.project(&mut cand, torque, lim) {
            trust *= 0.25;
            continue;
        }
        let e = peak_difference(&cand);
        let ratio = (best - e) / predicted;
        if ratio > 0.0 {
            phi = cand;
            best = e;
        }
        trust = next_trust(trust, ratio, lim);
    }
    if options.polish_loss {
        // The minimum peak is reached by many profiles: keep the one with the least copper loss.
        phi = super::scheduled::min_loss_under_slope(motor, &grid, phi, torque, best * (1.0 + 1e-6), options)?;
    }
    Ok(grid.profile(STRATEGY, torque, speed, phi))
}

/// Trust-region update from the ratio of actual to predicted improvement.
pub(crate) fn next_trust(trust: f64, ratio: f64, lim: f64) -> f64 {
    if ratio > 0.75 {
        (trust * 2.0).min(lim)
    } else if ratio > 0.25 {
        trust
    } else {
        trust * 0.25
    }
}

/// The LP about `phi`: variables `[Phi_0..Phi_{N-1}, E]`; with `loss` a diagonal QP instead, see
/// the speed-scheduled strategy.
pub(crate) fn build_lp(grid: &Grid, phi: &[f64], torque: f64, lim: f64, trust: f64, qp: Option<&QpTerms>) -> Problem {
    let n = grid.n;
    let with_e = qp.is_none();
    let mut lp = Problem::new(if with_e { n + 1 } else { n });
    // Linearized torque, one row per group (34b).
    for g in 0..grid.k {
        let mut row = Vec::with_capacity(grid.p);
        let mut rhs = torque;
        for i in grid.group(g) {
            row.push((i, 2.0 * grid.h[i] * phi[i]));
            rhs += grid.h[i] * phi[i] * phi[i];
        }
        lp.eq(row, rhs);
    }
    // Slope rows (36): ±(Phi(n+1) - Phi(n-1)) <= E, or <= a fixed bound.
    for k in 0..n {
        let (a, b) = ((k + 1) % n, (k + n - 1) % n);
        match qp {
            None => {
                lp.le(vec![(a, 1.0), (b, -1.0), (n, -1.0)], 0.0);
                lp.le(vec![(a, -1.0), (b, 1.0), (n, -1.0)], 0.0);
                lp.le(vec![(a, 2.0), (k, -2.0), (n, -1.0)], 0.0);
                lp.le(vec![(a, -2.0), (k, 2.0), (n, -1.0)], 0.0);
            }
            Some(t) => {
                lp.le(vec![(a, 1.0), (b, -1.0)], t.max_difference);
                lp.le(vec![(a, -1.0), (b, 1.0)], t.max_difference);
                lp.le(vec![(a, 2.0), (k, -2.0)], t.max_difference);
                lp.le(vec![(a, -2.0), (k, 2.0)], t.max_difference);
            }
        }
    }
    // Box (34a) within the trust region.
    for (k, f) in phi.iter().enumerate() {
        lp.le(vec![(k, 1.0)], (f + trust).min(lim));
        lp.le(vec![(k, -1.0)], -(f - trust).max(0.0));
    }
    match qp {
        None => lp.q[n] = 1.0,
        Some(t) => {
            lp.p_diag = t.p_diag.clone();
            lp.q = t.q.clone();
        }
    }
    lp
}

/// The quadratic model of the speed-scheduled strategy.
pub(crate) struct QpTerms {
    pub p_diag: Vec<f64>,
    pub q: Vec<f64>,
    pub max_difference: f64,
}
