//! Minimum copper loss, eqs. (21)-(25), generalized to any number of phases.
//!
//! At each group of samples only the phases with positive torque coefficient share the torque (a
//! phase with `h <= 0` would cost copper and oppose the torque). With `u_j = Phi_j²` the constraint
//! `Σ h_j u_j = T~` is linear; the loss `Σ i_j(√u_j)²` is not convex (it is linear in `u` where the
//! iron is linear), so the sharing problem can have several local minima. One phase alone: eq. (21).
//! Two or more: pairwise exchanges, each a global 1-D search (a grid bracket, then golden-section
//! refinement), repeated until no exchange lowers the loss: for two phases that is eq. (25) solved
//! globally.

use vr_core::{MagneticModel, Motor};

use super::Grid;
use crate::profile::SampledProfile;
use crate::Result;

const STRATEGY: &str = "min-copper";
const GRID_POINTS: usize = 48;

/// The minimum-copper-loss profile at torque `torque` on `samples` samples per step.
///
/// For a model other than the separable one, at each group `min Σ i_j²` subject to
/// `Σ_j T_j(x_j, Phi_j) = T` with the model's own torque, within the flux and current limits
/// (`general`).
pub fn min_copper<M: MagneticModel>(motor: &Motor<M>, torque: f64, samples: usize) -> Result<SampledProfile> {
    let grid = Grid::new(motor, torque, 0.0, samples)?;
    let lim = motor.flux_limit_wb();
    grid.check_feasible(STRATEGY, torque, lim)?;
    if grid.general() {
        let phi = super::general::min_copper(motor, &grid, torque);
        return Ok(grid.profile(STRATEGY, torque, 0.0, phi));
    }
    let umax = lim * lim;
    let mut phi = vec![0.0; grid.n];
    let mut idx = Vec::with_capacity(grid.p);
    let mut u = Vec::with_capacity(grid.p);
    for g in 0..grid.k {
        idx.clear();
        idx.extend(grid.group(g).filter(|&i| grid.h[i] > 0.0));
        // Feasible start: torque shared in proportion to each phase's capacity.
        let cap: f64 = idx.iter().map(|&i| grid.h[i] * umax).sum();
        u.clear();
        u.extend(idx.iter().map(|_| umax * torque / cap));
        if idx.len() >= 2 {
            let cost = |a: usize, ua: f64| -> f64 {
                let phi = ua.max(0.0).sqrt();
                let i = motor.magnetics().current(grid.position(idx[a]), phi);
                i * i
            };
            for _sweep in 0..20 {
                let mut improved = false;
                for a in 0..idx.len() {
                    for b in a + 1..idx.len() {
                        let (ha, hb) = (grid.h[idx[a]], grid.h[idx[b]]);
                        let tau = ha * u[a] + hb * u[b];
                        let lo = ((tau - hb * umax) / ha).max(0.0);
                        let hi = (tau / ha).min(umax);
                        let f = |ua: f64| cost(a, ua) + cost(b, ((tau - ha * ua) / hb).clamp(0.0, umax));
                        let before = f(u[a]);
                        let best = minimize_1d(&f, lo, hi);
                        if f(best) < before - 1e-15 * before.abs().max(1.0) {
                            u[a] = best;
                            u[b] = ((tau - ha * best) / hb).clamp(0.0, umax);
                            improved = true;
                        }
                    }
                }
                if !improved {
                    break;
                }
            }
        }
        for (&i, &ui) in idx.iter().zip(&u) {
            phi[i] = ui.max(0.0).sqrt();
        }
    }
    // Exact torque in every group (removes the rounding of the searches).
    grid.project(&mut phi, torque, lim);
    Ok(grid.profile(STRATEGY, torque, 0.0, phi))
}

/// Global minimum of `f` on `[lo, hi]`: the best of a uniform grid, then golden-section search in
/// the two cells around it.
pub(crate) fn minimize_1d(f: &impl Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
    if !(hi > lo) {
        return lo;
    }
    let step = (hi - lo) / GRID_POINTS as f64;
    let (mut best, mut fbest) = (lo, f(lo));
    for k in 1..=GRID_POINTS {
        let x = if k == GRID_POINTS { hi } else { lo + k as f64 * step };
        let fx = f(x);
        if fx < fbest {
            best = x;
            fbest = fx;
        }
    }
    let (mut a, mut b) = ((best - step).max(lo), (best + step).min(hi));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..80 {
        if (b - a) <= 1e-13 * (hi - lo).max(1e-300) {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    let mid = 0.5 * (a + b);
    if f(mid) < fbest {
        mid
    } else {
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_finds_the_global_minimum_of_a_two_well_function() {
        // Two wells; the deeper one at 0.8.
        let f = |x: f64| ((x - 0.2).powi(2) + 0.01).min((x - 0.8).powi(2));
        let x = minimize_1d(&f, 0.0, 1.0);
        assert!((x - 0.8).abs() < 1e-6, "{x}");
        // Minimum at the boundary.
        let x = minimize_1d(&|x: f64| x, 0.3, 1.0);
        assert!((x - 0.3).abs() < 1e-12);
    }
}
