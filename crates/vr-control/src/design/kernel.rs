//! What differs between magnetic models, for the designs: one kernel per model behind one trait.
//!
//! Every strategy works with a phase's torque at each sample of the grid, `T_n(Phi)`, its flux
//! derivative, and its inverse (the flux that gives a torque share). For the paper's separable
//! model that is `T = Phi² h(x)` (eq. 11b), exact and linear in `Phi²`: [`SeparableKernel`]. For
//! any other [`MagneticModel`] (flux maps, saturating models, a user's own) it is the model's own
//! torque, inverted by a safeguarded Newton iteration: [`GeneralKernel`]. A phase's torque is
//! increasing in its flux wherever it is positive (the current falls towards alignment at constant
//! flux), so a torque share in `[0, capacity]` has exactly one flux in `[0, cap]`.
//!
//! The strategies (`copper`, `classic`, `voltage`, `convex`, `scheduled`) are written once over
//! [`Kernel`]; nothing else in them asks which model it is.

use vr_core::{MagneticModel, Motor, TorqueCoefficient};

/// A phase's torque at the samples of a design grid.
pub(crate) trait Kernel {
    /// Torque of a phase at sample `n` carrying flux `phi` (N·m or N).
    fn torque(&self, n: usize, phi: f64) -> f64;
    /// `dT/dPhi` at sample `n`.
    fn dtorque(&self, n: usize, phi: f64) -> f64;
    /// The flux in `[0, cap]` at which the phase at sample `n` gives torque `tau`; 0 for `tau <= 0`,
    /// the cap for `tau` at or above the capacity.
    fn flux_for(&self, n: usize, tau: f64, cap: f64, capacity: f64) -> f64;
    /// The flux in `[0, cap]` at which the phase at sample `n` gives torque `tau`, found from the
    /// phase's present flux `from` (torque `at`): on the side of `from` where the torque moves
    /// towards `tau` (`[from, cap]` to give more, `[0, from]` to give less), and from `from`. Where
    /// a table's torque is not monotone in the flux (near the unaligned and aligned positions,
    /// from noise in the table), several fluxes give the same torque; this is the one the phase
    /// reaches by moving its flux the least way, so that a projected profile stays continuous.
    fn flux_near(&self, n: usize, tau: f64, cap: f64, capacity: f64, from: f64, at: f64) -> f64 {
        let _ = (from, at);
        self.flux_for(n, tau, cap, capacity)
    }
    /// True when the torque is exactly `Phi² h(x)`: linear in `Phi²`, so that the designs' problems
    /// in `Phi²` are convex and their solutions global.
    fn linear_in_flux_squared(&self) -> bool;
}

/// The paper's separable model, `T = Phi² h(x)` with `h = -1/2 dR/dx` (eq. 11b) at every sample.
pub(crate) struct SeparableKernel {
    pub h: Vec<f64>,
}

impl Kernel for SeparableKernel {
    #[inline]
    fn torque(&self, n: usize, phi: f64) -> f64 {
        self.h[n] * phi * phi
    }
    #[inline]
    fn dtorque(&self, n: usize, phi: f64) -> f64 {
        2.0 * self.h[n] * phi
    }
    fn flux_for(&self, n: usize, tau: f64, cap: f64, _capacity: f64) -> f64 {
        let h = self.h[n];
        if !(tau > 0.0 && h > 0.0) {
            return 0.0;
        }
        (tau / h).sqrt().min(cap)
    }
    fn linear_in_flux_squared(&self) -> bool {
        true
    }
}

/// Any other model: its own torque `T(x, Phi)` at the grid's positions.
pub(crate) struct GeneralKernel<'a, M: MagneticModel> {
    pub motor: &'a Motor<M>,
    pub x: Vec<f64>,
    /// Flux step of the torque's central difference (Wb).
    pub d: f64,
}

impl<M: MagneticModel> Kernel for GeneralKernel<'_, M> {
    #[inline]
    fn torque(&self, n: usize, phi: f64) -> f64 {
        self.motor.magnetics().torque(self.x[n], phi)
    }
    fn dtorque(&self, n: usize, phi: f64) -> f64 {
        let m = self.motor.magnetics();
        let (a, b) = ((phi - self.d).max(0.0), phi + self.d);
        (m.torque(self.x[n], b) - m.torque(self.x[n], a)) / (b - a)
    }
    fn flux_for(&self, n: usize, tau: f64, cap: f64, capacity: f64) -> f64 {
        if !(tau > 0.0) || !(capacity > 0.0) {
            return 0.0;
        }
        if tau >= capacity {
            return cap;
        }
        // Start from the square-root law between 0 and the cap.
        self.invert(n, tau, 0.0, cap, cap * (tau / capacity).sqrt(), capacity)
    }
    fn flux_near(&self, n: usize, tau: f64, cap: f64, capacity: f64, from: f64, at: f64) -> f64 {
        if !(tau > 0.0) || !(capacity > 0.0) {
            return 0.0;
        }
        if tau >= capacity {
            return cap;
        }
        let from = from.clamp(0.0, cap);
        // Walk from `from` the way the local slope says the torque moves towards `tau`, in steps
        // that double, to the first crossing; bracket it and invert there. T(0) = 0 < tau <= T(cap)
        // = capacity, so walking to an end that does not cross leaves the other way, which does.
        let slope = self.dtorque(n, from);
        let up = if slope != 0.0 { (tau > at) == (slope > 0.0) } else { tau > at };
        let mut step = ((tau - at).abs() / slope.abs().max(1e-12)).clamp(1e-9 * cap, cap);
        let (mut a, mut ta) = (from, at);
        for _ in 0..64 {
            let b = if up { (a + step).min(cap) } else { (a - step).max(0.0) };
            let tb = self.torque(n, b);
            if (ta - tau) * (tb - tau) <= 0.0 {
                let (below, above) = if ta <= tb { (a, b) } else { (b, a) };
                return self.invert_bracket(n, tau, below, above, a, capacity);
            }
            if b == cap || b == 0.0 {
                break;
            }
            (a, ta) = (b, tb);
            step *= 2.0;
        }
        // The walk reached an end without crossing: the side from `from` that holds a root.
        if at <= tau {
            self.invert(n, tau, from, cap, from, capacity)
        } else {
            self.invert(n, tau, 0.0, from, from, capacity)
        }
    }
    fn linear_in_flux_squared(&self) -> bool {
        false
    }
}

impl<M: MagneticModel> GeneralKernel<'_, M> {
    /// The flux between `below` (torque at most `tau`) and `above` (at least `tau`), in either
    /// order of flux, with torque `tau`.
    fn invert_bracket(&self, n: usize, tau: f64, below: f64, above: f64, phi: f64, scale: f64) -> f64 {
        if below <= above {
            return self.invert(n, tau, below, above, phi, scale);
        }
        // Torque falling with the flux across the bracket: bisect on the sign.
        let (mut a, mut b) = (above, below); // a < b, T(a) >= tau >= T(b)
        for _ in 0..100 {
            let m = 0.5 * (a + b);
            if b - a <= 1e-15 * b.max(1e-300) {
                break;
            }
            if self.torque(n, m) >= tau {
                a = m;
            } else {
                b = m;
            }
        }
        0.5 * (a + b)
    }
    /// The flux in `[lo, hi]` (`T(lo) <= tau <= T(hi)`) with torque `tau`, by Newton from `phi`
    /// safeguarded by bisection; `scale` is the torque the tolerance is relative to.
    fn invert(&self, n: usize, tau: f64, mut lo: f64, mut hi: f64, phi: f64, scale: f64) -> f64 {
        let (m, x) = (self.motor.magnetics(), self.x[n]);
        // The bracket's upper end sets the flux tolerance and the difference step.
        let top = hi.max(1e-300);
        let mut phi = if phi >= lo && phi <= hi { phi } else { 0.5 * (lo + hi) };
        for _ in 0..100 {
            let t = m.torque(x, phi) - tau;
            if t > 0.0 {
                hi = phi;
            } else {
                lo = phi;
            }
            if t.abs() <= 1e-13 * scale || hi - lo <= 1e-15 * top {
                return phi;
            }
            let d = 1e-7 * top;
            let slope = (m.torque(x, phi + d) - m.torque(x, phi - d)) / (2.0 * d);
            let mut next = phi - t / slope;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            phi = next;
        }
        phi
    }
}

/// The kernel of `motor` at `positions`, with each sample's flux cap and torque capacity.
pub(crate) fn kernel_for<'a, M: MagneticModel>(
    motor: &'a Motor<M>,
    positions: &[f64],
) -> (Box<dyn Kernel + 'a>, Vec<f64>, Vec<f64>) {
    match super::separable_torque(motor) {
        Some(sep) => {
            let h: Vec<f64> = positions.iter().map(|x| sep.torque_coefficient(*x)).collect();
            let lim = motor.flux_limit_wb();
            let cap = vec![lim; positions.len()];
            let capacity = h.iter().map(|h| h * lim * lim).collect();
            (Box::new(SeparableKernel { h }), cap, capacity)
        }
        None => {
            let cap: Vec<f64> = positions.iter().map(|x| motor.flux_cap(*x)).collect();
            let capacity =
                positions.iter().zip(&cap).map(|(x, c)| motor.magnetics().torque(*x, *c)).collect::<Vec<_>>();
            let k = GeneralKernel { motor, x: positions.to_vec(), d: 1e-6 * motor.flux_limit_wb() };
            (Box::new(k), cap, capacity)
        }
    }
}
