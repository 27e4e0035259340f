//! Design on the model's own torque, for any [`MagneticModel`] (flux maps, saturating models): the
//! torque of a phase is `T(x, Phi)`, not `Phi² h(x)`.
//!
//! At each phase-local position a phase may carry flux up to its cap (the flux limit, or less where
//! the current limit is reached first, [`Motor::flux_cap`]); its torque capacity is the torque there.
//! The phase torque is increasing in flux wherever it is positive (the current falls towards
//! alignment at constant flux), so a torque share `τ` in `[0, capacity]` has one flux, found by a
//! safeguarded Newton iteration ([`PhaseTorque::flux_for`]). Every strategy then shapes or optimizes
//! the per-phase torques, and the fluxes follow exactly: ripple-free in the model to the tolerance of
//! the inversion.

use alloc::vec::Vec;

use vr_core::{MagneticModel, Motor};

use super::copper::minimize_1d;
use super::Grid;

/// One phase at one position: its flux cap, its torque capacity, and the inverse of its torque.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PhaseTorque {
    pub x: f64,
    pub cap: f64,
    pub capacity: f64,
}

impl PhaseTorque {
    pub fn new<M: MagneticModel>(motor: &Motor<M>, x: f64) -> Self {
        let cap = motor.flux_cap(x);
        PhaseTorque { x, cap, capacity: motor.magnetics().torque(x, cap) }
    }
    /// The flux in `[0, cap]` at which the phase gives torque `tau` (`0 <= tau <= capacity`).
    pub fn flux_for<M: MagneticModel>(&self, motor: &Motor<M>, tau: f64) -> f64 {
        let m = motor.magnetics();
        if !(tau > 0.0) || !(self.capacity > 0.0) {
            return 0.0;
        }
        if tau >= self.capacity {
            return self.cap;
        }
        let (mut lo, mut hi) = (0.0, self.cap);
        // Start from the square-root law between 0 and the cap.
        let mut phi = self.cap * (tau / self.capacity).sqrt();
        for _ in 0..100 {
            let t = m.torque(self.x, phi) - tau;
            if t > 0.0 {
                hi = phi;
            } else {
                lo = phi;
            }
            if t.abs() <= 1e-13 * self.capacity || hi - lo <= 1e-15 * self.cap {
                return phi;
            }
            let d = 1e-7 * self.cap;
            let slope = (m.torque(self.x, phi + d) - m.torque(self.x, phi - d)) / (2.0 * d);
            let mut next = phi - t / slope;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            phi = next;
        }
        phi
    }
}

/// The phases of every sample of the grid.
pub(crate) fn phases<M: MagneticModel>(motor: &Motor<M>, grid: &Grid) -> Vec<PhaseTorque> {
    (0..grid.n).map(|n| PhaseTorque::new(motor, grid.position(n))).collect()
}

/// The largest torque every group reaches with positive-torque phases at their caps.
pub(crate) fn largest_feasible(grid: &Grid) -> f64 {
    let ph = &grid.phases;
    (0..grid.k).map(|g| grid.group(g).map(|i| ph[i].capacity.max(0.0)).sum::<f64>()).fold(f64::INFINITY, f64::min)
}

/// Minimum copper loss at every group: `min Σ i_j²` subject to `Σ_j T_j(x_j, Phi_j) = T`, each
/// phase within its cap. Per-phase torque shares by pairwise exchanges (a global 1-D search each),
/// repeated until no exchange lowers the loss; the fluxes follow exactly.
pub(crate) fn min_copper<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, torque: f64) -> Vec<f64> {
    let (m, ph) = (motor.magnetics(), &grid.phases);
    let mut phi = alloc::vec![0.0; grid.n];
    let mut idx = Vec::with_capacity(grid.p);
    let mut tau = Vec::with_capacity(grid.p);
    for g in 0..grid.k {
        idx.clear();
        idx.extend(grid.group(g).filter(|&i| ph[i].capacity > 0.0));
        let cap: f64 = idx.iter().map(|&i| ph[i].capacity).sum();
        tau.clear();
        tau.extend(idx.iter().map(|&i| ph[i].capacity * torque / cap));
        let cost = |i: usize, t: f64| -> f64 {
            let f = ph[i].flux_for(motor, t);
            let c = m.current(ph[i].x, f);
            c * c
        };
        if idx.len() >= 2 {
            for _sweep in 0..20 {
                let mut improved = false;
                for a in 0..idx.len() {
                    for b in a + 1..idx.len() {
                        let (ia, ib) = (idx[a], idx[b]);
                        let total = tau[a] + tau[b];
                        let lo = (total - ph[ib].capacity).max(0.0);
                        let hi = total.min(ph[ia].capacity);
                        let f = |ta: f64| cost(ia, ta) + cost(ib, (total - ta).clamp(0.0, ph[ib].capacity));
                        let before = f(tau[a]);
                        let best = minimize_1d(&f, lo, hi);
                        if f(best) < before - 1e-13 * before.abs().max(1e-12) {
                            tau[a] = best;
                            tau[b] = (total - best).clamp(0.0, ph[ib].capacity);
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
            phi[i] = ph[i].flux_for(motor, t);
        }
    }
    phi
}

/// Make every group deliver exactly `torque` by scaling its phases' torques (phases at their caps
/// hold, the others take the rest); false if a group cannot.
pub(crate) fn project<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &mut [f64], torque: f64) -> bool {
    let (m, ph) = (motor.magnetics(), &grid.phases);
    let mut ok = true;
    for g in 0..grid.k {
        let mut t: Vec<(usize, f64)> =
            grid.group(g).map(|i| (i, m.torque(ph[i].x, phi[i].clamp(0.0, ph[i].cap)).max(0.0))).collect();
        for _ in 0..=grid.p {
            let held: f64 = t.iter().filter(|(i, v)| *v >= ph[*i].capacity).map(|(_, v)| v).sum();
            let free: f64 = t.iter().filter(|(i, v)| *v < ph[*i].capacity).map(|(_, v)| v).sum();
            let s = (torque - held) / free;
            if !(s.is_finite() && s > 0.0) {
                break;
            }
            let mut clamped = false;
            for (i, v) in t.iter_mut() {
                if *v < ph[*i].capacity {
                    *v *= s;
                    if *v > ph[*i].capacity {
                        *v = ph[*i].capacity;
                        clamped = true;
                    }
                }
            }
            if !clamped {
                break;
            }
        }
        let mut sum = 0.0;
        for (i, v) in &t {
            phi[*i] = if *v > 0.0 { ph[*i].flux_for(motor, *v) } else { 0.0 };
            sum += m.torque(ph[*i].x, phi[*i]);
        }
        if !((sum - torque).abs() <= 1e-9 * torque.abs()) {
            ok = false;
        }
    }
    ok
}

/// Per sample, the torque `t` and its flux derivative `dt` at `phi` (a central difference).
pub(crate) fn linearize<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &[f64]) -> Vec<(f64, f64)> {
    let m = motor.magnetics();
    let d = 1e-6 * motor.flux_limit_wb();
    (0..grid.n)
        .map(|n| {
            let x = grid.position(n);
            let f = phi[n];
            let t = m.torque(x, f);
            let dt = (m.torque(x, f + d) - m.torque(x, (f - d).max(0.0))) / (f + d - (f - d).max(0.0));
            (t, dt)
        })
        .collect()
}

/// The torque shares of a classic shape `share(x)` (summing to one over the phases), inverted to
/// fluxes; the error names the largest feasible torque.
pub(crate) fn classic_fluxes<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    share: impl Fn(f64) -> f64,
) -> core::result::Result<Vec<f64>, (f64, f64)> {
    let mut largest = f64::INFINITY;
    let mut worst_x = 0.0;
    let mut phi = alloc::vec![0.0; grid.n];
    for (n, f) in phi.iter_mut().enumerate() {
        let x = grid.position(n);
        let s = share(x);
        if s <= 1e-9 {
            // The very edge of the conduction window: no torque asked.
            continue;
        }
        let p = PhaseTorque::new(motor, x);
        let l = p.capacity.max(0.0) / s;
        if l < largest {
            largest = l;
            worst_x = x;
        }
        *f = p.flux_for(motor, s * torque);
    }
    if torque > largest {
        return Err((largest, worst_x));
    }
    Ok(phi)
}
