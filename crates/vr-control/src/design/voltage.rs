//! Minimum peak voltage, eqs. (29)-(36), by sequential linear programming, coarse to fine.
//!
//! `min E` subject to the slope bound (36) (the periodic difference `D` of (32) in sample units: the
//! optimizers bound `2 |Phi(n+1) - Phi(n)| <= E`, which implies the contract's central difference
//! `|Phi(n+1) - Phi(n-1)| <= E` and keeps odd and even samples from decoupling; `E w / (2 period / N)`
//! is the peak voltage), `0 <= Phi <= Phi_max` (34a) and ripple-free torque (34b). Each LP (clarabel,
//! status checked) is solved inside a box trust region and accepted only if the true peak falls; the
//! region grows after a success and shrinks after a failure; the loop stops when the LP predicts no
//! further descent, or the region is negligible.
//!
//! - On the coarsest grid (about 60-120 samples), from a smooth feasible start, the LP is in the
//!   fluxes with the torque linearized, `Σ_j h (2 Phi_k Phi - Phi_k²) = T~`, and its solution is
//!   projected back onto the exact torque. Among the many profiles with the minimum peak, the one
//!   with the least copper loss is then taken (a convex problem in `Phi²`, see `convex`): this is
//!   what puts the profile in the low-loss family (about 1.8 times the copper optimum on the
//!   RS-1410) rather than wherever the LP's vertices lead.
//! - On each finer grid (four times, or twice, the previous), the coarse optimum is interpolated in
//!   `Phi²` and refined by LPs in `y = Phi²`, where the torque is exact and only the slope is
//!   linearized: two or three LPs suffice.

use vr_core::{MagneticModel, Motor};

use super::convex::{min_loss_convex, SlopeBudget};
use super::lp::Problem;
use super::{mean_loss, peak_difference, Grid};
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
    /// least copper loss (a second stage, convex in `Phi²`: see `convex`).
    pub polish_loss: bool,
}

impl Default for SlpOptions {
    fn default() -> Self {
        SlpOptions { initial_trust: 0.1, min_trust: 1e-7, max_iterations: 200, tolerance: 1e-6, polish_loss: true }
    }
}

/// A smooth feasible start: `Phi² ∝ h - h_min + margin` in every group, scaled to the torque; the
/// minimum-copper profile where that passes the flux limit.
pub(crate) fn feasible_start<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, torque: f64) -> Result<Vec<f64>> {
    let hmax = grid.h.iter().copied().fold(f64::MIN, f64::max);
    let hmin = grid.h.iter().copied().fold(f64::MAX, f64::min);
    let mut phi: Vec<f64> = grid.h.iter().map(|h| (h - hmin + 0.05 * (hmax - hmin)).sqrt()).collect();
    if grid.project_model(motor, &mut phi, torque) && phi.iter().zip(&grid.cap).all(|(f, c)| *f <= *c) {
        return Ok(phi);
    }
    Ok(super::min_copper(motor, torque, grid.n)?.flux_wb)
}

/// The minimum-peak-voltage profile at torque `torque`; `speed` only scales the reported voltage.
pub fn min_voltage<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    samples: usize,
    options: &SlpOptions,
) -> Result<SampledProfile> {
    let grid = Grid::new(motor, torque, speed, samples)?;
    let lim = motor.flux_limit_wb();
    grid.check_feasible(STRATEGY, torque, lim)?;
    // Coarse to fine: start from the (loss-polished) optimum on a grid a quarter (or half) as fine,
    // with a small trust region; only the coarsest grid starts from scratch.
    let quarter = (samples / 4 / grid.p) * grid.p;
    let coarse = if quarter >= COARSEST { quarter } else { (samples / 2 / grid.p) * grid.p };
    let (mut phi, mut trust, squared) =
        match (coarse >= COARSEST).then(|| coarse_start(motor, &grid, torque, speed, coarse, options)) {
            Some(Ok(Some(f))) => (f, 0.01 * lim, true),
            Some(Err(e)) => return Err(e),
            _ => (feasible_start(motor, &grid, torque)?, options.initial_trust * lim, false),
        };
    // A general model's torque is far closer to linear in Phi² than in Phi (and its flux
    // derivative vanishes at zero flux): its LPs are in Phi² on every grid.
    let coarsest = !squared;
    let squared = squared || grid.general();
    let mut best = peak_difference(&phi);
    let n = grid.n;
    let mut converged = false;
    let mut last_predicted = f64::NAN;
    for _ in 0..options.max_iterations {
        if trust < options.min_trust * lim {
            converged = true; // no step, however small, improves the peak
            break;
        }
        let lin = grid.linearize(motor, &phi);
        let lp = if squared {
            build_lp_squared(&grid, &lin, &phi, torque, lim, trust)
        } else {
            build_lp(&grid, &lin, &phi, torque, lim, trust)
        };
        let x = match lp.solve() {
            Ok(x) => x,
            // A general model's linearized LP can be badly scaled far from its optimum: a smaller
            // region, not an error.
            Err(_) if grid.general() && trust > 1e3 * options.min_trust * lim => {
                trust *= 0.25;
                continue;
            }
            Err(reason) => return Err(ControlError::Solver { strategy: STRATEGY.into(), reason }),
        };
        let predicted = best - x[n];
        last_predicted = predicted / best;
        if predicted <= options.tolerance * best {
            converged = true; // the linear model sees no further descent
            break;
        }
        let mut cand: Vec<f64> = if squared {
            x[..n].iter().zip(&grid.cap).map(|(v, c)| v.clamp(0.0, c * c).sqrt()).collect()
        } else {
            x[..n].iter().zip(&grid.cap).map(|(v, c)| v.clamp(0.0, *c)).collect()
        };
        if !grid.project_model(motor, &mut cand, torque) {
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
    if !converged {
        return Err(ControlError::Solver {
            strategy: STRATEGY.into(),
            reason: format!(
                "sequential LP did not converge in {} LPs on {n} samples (the last LP still predicted {:.2e} \
                 of the peak; tolerance {:.1e}): raise max_iterations or the tolerance",
                options.max_iterations, last_predicted, options.tolerance
            ),
        });
    }
    if options.polish_loss {
        // The minimum peak is reached by many profiles: keep the one with the least copper loss, on
        // every grid (the finer grids' LPs would otherwise drift to any vertex at the same peak, and
        // the loss would jump about with the torque).
        let slack = if coarsest { POLISH_SLACK } else { POLISH_SLACK_FINE };
        // A solver failure in the polish leaves the minimum-peak profile as it is.
        if let Ok(Some(p)) = min_loss_convex(
            motor,
            &grid,
            &phi,
            torque,
            &SlopeBudget::uniform(grid.n, best * (1.0 + slack)),
            POLISH_ITERATIONS,
            STRATEGY,
        ) {
            // The solver meets its cones to about 1e-6 of the slope: a little over the slack is its rounding.
            if peak_difference(&p) <= best * (1.0 + 2.0 * slack)
                && mean_loss(motor, &grid, &p) < mean_loss(motor, &grid, &phi)
            {
                phi = p;
            }
        }
    }
    Ok(grid.profile(STRATEGY, torque, speed, phi))
}

/// The coarsest grid of the coarse-to-fine solution (samples).
const COARSEST: usize = 60;

/// Relative slack on the minimum peak within which the loss is polished (coarsest grid, and finer).
const POLISH_SLACK: f64 = 1e-4;
const POLISH_SLACK_FINE: f64 = 1e-5;
/// QP iterations of the polish.
const POLISH_ITERATIONS: usize = 50;

/// The optimum on `coarse` samples, loss-polished, interpolated onto `grid` (`Phi²` linear in
/// position, periodic) and projected onto the exact torque; `None` if the projection fails.
fn coarse_start<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    coarse: usize,
    options: &SlpOptions,
) -> Result<Option<Vec<f64>>> {
    let c = min_voltage(motor, torque, speed, coarse, &SlpOptions { polish_loss: true, ..*options })?.flux_wb;
    let mut f: Vec<f64> = (0..grid.n)
        .map(|k| {
            let u = k as f64 * coarse as f64 / grid.n as f64;
            let a = u.floor() as usize % coarse;
            let t = u - u.floor();
            let (ya, yb) = (c[a] * c[a], c[(a + 1) % coarse] * c[(a + 1) % coarse]);
            (ya + t * (yb - ya)).sqrt()
        })
        .collect();
    Ok(grid.project_model(motor, &mut f, torque).then_some(f))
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

/// The LP about `phi`: variables `[Phi_0..Phi_{N-1}, E]`, the torque (34b) linearized (for a
/// general model through `lin`, [`Grid::linearize`]).
pub(crate) fn build_lp(grid: &Grid, lin: &[(f64, f64)], phi: &[f64], torque: f64, lim: f64, trust: f64) -> Problem {
    let n = grid.n;
    let mut lp = Problem::new(n + 1);
    // Linearized torque, one row per group (34b): the model's own torque for a general model.
    for g in 0..grid.k {
        let mut row = Vec::with_capacity(grid.p);
        let mut rhs = torque;
        for i in grid.group(g) {
            if grid.general() {
                let (t, dt) = lin[i];
                row.push((i, dt));
                rhs -= t - dt * phi[i];
            } else {
                row.push((i, 2.0 * grid.h[i] * phi[i]));
                rhs += grid.h[i] * phi[i] * phi[i];
            }
        }
        lp.eq(row, rhs);
    }
    // Slope rows (36): ±2 (Phi(n+1) - Phi(n)) <= E.
    for k in 0..n {
        let a = (k + 1) % n;
        lp.le(vec![(a, 2.0), (k, -2.0), (n, -1.0)], 0.0);
        lp.le(vec![(a, -2.0), (k, 2.0), (n, -1.0)], 0.0);
    }
    // Box (34a) within the trust region (the flux cap: the flux or the current limit).
    for (k, f) in phi.iter().enumerate() {
        let lim = grid.cap[k].min(lim);
        lp.le(vec![(k, 1.0)], (f + trust).min(lim));
        lp.le(vec![(k, -1.0)], -(f - trust).max(0.0));
    }
    lp.q[n] = 1.0;
    lp
}

/// The LP about `phi` in the squared fluxes `y = Phi²`: variables `[y_0..y_{N-1}, E]`. The torque
/// (34b) is exact there (linear in `y`); the slopes (36) are linearized,
/// `Phi ≈ Phi_k + (y - Phi_k²) / (2 Phi_k)`; the trust region is `|Phi_k| * trust` wide in `y`-units
/// times two, the same width in flux to first order.
pub(crate) fn build_lp_squared(
    grid: &Grid,
    lin: &[(f64, f64)],
    phi: &[f64],
    torque: f64,
    lim: f64,
    trust: f64,
) -> Problem {
    let n = grid.n;
    let mut lp = Problem::new(n + 1);
    for g in 0..grid.k {
        if grid.general() {
            let (row, rhs) = squared_torque_row(grid, lin, phi, g, torque);
            lp.eq(row, rhs);
        } else {
            lp.eq(grid.group(g).map(|i| (i, grid.h[i])).collect(), torque);
        }
    }
    // d Phi / d y at the iterate, and the constant part of the linearized flux.
    let floor = 1e-3 * lim;
    let slope: Vec<f64> = phi.iter().map(|f| 0.5 / f.max(floor)).collect();
    let offset: Vec<f64> = phi.iter().zip(&slope).map(|(f, d)| f - d * f * f).collect();
    for k in 0..n {
        let a = (k + 1) % n;
        let c = 2.0 * (offset[a] - offset[k]);
        lp.le(vec![(a, 2.0 * slope[a]), (k, -2.0 * slope[k]), (n, -1.0)], -c);
        lp.le(vec![(a, -2.0 * slope[a]), (k, 2.0 * slope[k]), (n, -1.0)], c);
    }
    for (k, f) in phi.iter().enumerate() {
        let lim = grid.cap[k].min(lim);
        let y = f * f;
        let width = 2.0 * f.max(floor) * trust;
        lp.le(vec![(k, 1.0)], (y + width).min(lim * lim));
        lp.le(vec![(k, -1.0)], -(y - width).max(0.0));
    }
    lp.q[n] = 1.0;
    lp
}

/// The torque of group `g` linearized in `y = Phi²` about `phi` (general models, `lin` from
/// [`Grid::linearize`]): `T_i ≈ t_i + g_i (y_i - Phi_i²)`, `g_i = dt_i / (2 Phi_i)` (the small-flux
/// proxy `h_i` near zero).
pub(crate) fn squared_torque_row(
    grid: &Grid,
    lin: &[(f64, f64)],
    phi: &[f64],
    g: usize,
    torque: f64,
) -> (Vec<(usize, f64)>, f64) {
    let mut row = Vec::with_capacity(grid.p);
    let mut rhs = torque;
    for i in grid.group(g) {
        let (t, dt) = lin[i];
        let f = phi[i];
        let slope = if f > 1e-3 * grid.cap[i] { dt / (2.0 * f) } else { grid.h[i] };
        row.push((i, slope));
        rhs -= t - slope * f * f;
    }
    (row, rhs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both LPs of the optimizer, solved by clarabel (interior point) and by microlp (simplex), at
    /// a start far from the optimum and at one near it: the same optimal value.
    #[test]
    fn lps_agree_with_a_simplex_solver() {
        let motor = vr_rs1410::rs1410();
        let grid = Grid::new(&motor, 170.0, 2.0 * std::f64::consts::PI, 60).unwrap();
        let lim = motor.flux_limit_wb();
        let start = feasible_start(&motor, &grid, 170.0).unwrap();
        let near = min_voltage(&motor, 170.0, 1.0, 60, &SlpOptions::default()).unwrap().flux_wb;
        for (lp, what) in [
            (build_lp(&grid, &[], &start, 170.0, lim, 0.1 * lim), "flux LP at the start"),
            (build_lp(&grid, &[], &near, 170.0, lim, 0.01 * lim), "flux LP near the optimum"),
            (build_lp_squared(&grid, &[], &near, 170.0, lim, 0.01 * lim), "squared-flux LP near the optimum"),
        ] {
            let ipm = lp.objective(&lp.solve().unwrap());
            let simplex = lp.solve_microlp().unwrap();
            assert!((ipm - simplex).abs() <= 1e-6 * simplex.abs(), "{what}: clarabel {ipm} vs microlp {simplex}");
        }
    }

    #[test]
    fn an_slp_that_does_not_converge_says_so() {
        let motor = vr_rs1410::rs1410();
        let o = SlpOptions { max_iterations: 2, ..SlpOptions::default() };
        let e = min_voltage(&motor, 170.0, 1.0, 60, &o).unwrap_err().to_string();
        assert!(e.contains("did not converge in 2 LPs on 60 samples"), "{e}");
    }
}
