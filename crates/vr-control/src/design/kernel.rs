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
        let (m, x) = (self.motor.magnetics(), self.x[n]);
        if !(tau > 0.0) || !(capacity > 0.0) {
            return 0.0;
        }
        if tau >= capacity {
            return cap;
        }
        let (mut lo, mut hi) = (0.0, cap);
        // Start from the square-root law between 0 and the cap.
        let mut phi = cap * (tau / capacity).sqrt();
        for _ in 0..100 {
            let t = m.torque(x, phi) - tau;
            if t > 0.0 {
                hi = phi;
            } else {
                lo = phi;
            }
            if t.abs() <= 1e-13 * capacity || hi - lo <= 1e-15 * cap {
                return phi;
            }
            let d = 1e-7 * cap;
            let slope = (m.torque(x, phi + d) - m.torque(x, phi - d)) / (2.0 * d);
            let mut next = phi - t / slope;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            phi = next;
        }
        phi
    }
    fn linear_in_flux_squared(&self) -> bool {
        false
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
