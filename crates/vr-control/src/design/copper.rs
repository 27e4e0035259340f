//! Minimum copper loss, eqs. (21)-(25), generalized to any number of phases.
//!
//! At each group of samples only the phases with positive torque capacity share the torque (a
//! phase with `h <= 0` would cost copper and oppose the torque). In the torque shares `τ_j` (for the
//! separable model `τ_j = h_j Phi_j²`) the constraint `Σ τ_j = T~` is linear; the loss `Σ i_j²` is not
//! convex in them (it is linear in `Phi²` where the iron is linear), so the sharing problem can have
//! several local minima. One phase alone: eq. (21).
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
/// At each group `min Σ i_j²` subject to `Σ_j T_j(x_j, Phi_j) = T` with the model's own torque
/// (`Phi² h` for the separable model: eqs. (21)-(25)), each phase within its flux cap, solved over
/// the per-phase torque shares `τ_j` (the constraint is linear in them): pairwise exchanges, each a
/// global 1-D search, repeated until no exchange lowers the loss; the fluxes follow exactly.
pub fn min_copper<M: MagneticModel>(motor: &Motor<M>, torque: f64, samples: usize) -> Result<SampledProfile> {
    let grid = Grid::new(motor, torque, 0.0, samples)?;
    grid.check_feasible(STRATEGY, torque)?;
    let m = motor.magnetics();
    let mut phi = vec![0.0; grid.n];
    let mut idx = Vec::with_capacity(grid.p);
    let mut tau = Vec::with_capacity(grid.p);
    for g in 0..grid.k {
        idx.clear();
        idx.extend(grid.group(g).filter(|&i| grid.capacity[i] > 0.0));
        // Feasible start: torque shared in proportion to each phase's capacity.
        let total: f64 = idx.iter().map(|&i| grid.capacity[i]).sum();
        tau.clear();
        tau.extend(idx.iter().map(|&i| grid.capacity[i] * torque / total));
        let cost = |i: usize, t: f64| -> f64 {
            let c = m.current(grid.position(i), grid.flux_for(i, t));
            c * c
        };
        if idx.len() >= 2 {
            for _sweep in 0..20 {
                let mut improved = false;
                for a in 0..idx.len() {
                    for b in a + 1..idx.len() {
                        let (ia, ib) = (idx[a], idx[b]);
                        let both = tau[a] + tau[b];
                        let lo = (both - grid.capacity[ib]).max(0.0);
                        let hi = both.min(grid.capacity[ia]);
                        let f = |ta: f64| cost(ia, ta) + cost(ib, (both - ta).clamp(0.0, grid.capacity[ib]));
                        let before = f(tau[a]);
                        let best = minimize_1d(&f, lo, hi);
                        if f(best) < before - 1e-13 * before.abs().max(1e-12) {
                            tau[a] = best;
                            tau[b] = (both - best).clamp(0.0, grid.capacity[ib]);
                            improved = true;
                        }
                    }
                }
                if !improved {
                    break;
                }
            }
        }
        for (&i, &t) in idx.iter().zip(&tau) {
            phi[i] = grid.flux_for(i, t);
        }
    }
    // Exact torque in every group (removes the rounding of the searches).
    grid.project(&mut phi, torque);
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
