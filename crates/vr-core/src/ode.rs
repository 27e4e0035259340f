//! Integrators for any [`OdeSystem`]: fixed-step RK4 and adaptive Dormand-Prince 5(4).
//!
//! Both keep their stage buffers, so a step allocates nothing. (The `ode_solvers` crate's Dopri5 needs
//! its own nalgebra state types and allocates its output per run; a system written against caller-owned
//! slices integrates here without copies.)

use alloc::vec;
use alloc::vec::Vec;

#[cfg(feature = "std")]
use crate::{CoreError, Result};

/// `dy/dt = f(t, y)`, written into a caller-owned buffer.
pub trait OdeSystem {
    /// Write `f(t, y)` into `dy` (same length as `y`).
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]);
}

impl<S: OdeSystem + ?Sized> OdeSystem for &S {
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) {
        (**self).rhs(t, y, dy)
    }
}

/// Classic fourth-order Runge-Kutta with preallocated stages.
#[derive(Debug, Clone)]
pub struct Rk4 {
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
    tmp: Vec<f64>,
}

impl Rk4 {
    /// Buffers for a state of length `dim`.
    pub fn new(dim: usize) -> Self {
        Rk4 { k1: vec![0.0; dim], k2: vec![0.0; dim], k3: vec![0.0; dim], k4: vec![0.0; dim], tmp: vec![0.0; dim] }
    }

    /// Advance `y` from `t` to `t + h` in one step.
    #[inline]
    pub fn step<S: OdeSystem + ?Sized>(&mut self, sys: &S, t: f64, y: &mut [f64], h: f64) {
        let n = y.len();
        let (k1, k2, k3, k4, tmp) =
            (&mut self.k1[..n], &mut self.k2[..n], &mut self.k3[..n], &mut self.k4[..n], &mut self.tmp[..n]);
        sys.rhs(t, y, k1);
        for i in 0..n {
            tmp[i] = y[i] + 0.5 * h * k1[i];
        }
        sys.rhs(t + 0.5 * h, tmp, k2);
        for i in 0..n {
            tmp[i] = y[i] + 0.5 * h * k2[i];
        }
        sys.rhs(t + 0.5 * h, tmp, k3);
        for i in 0..n {
            tmp[i] = y[i] + h * k3[i];
        }
        sys.rhs(t + h, tmp, k4);
        let h6 = h / 6.0;
        for i in 0..n {
            y[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }

    /// `n` steps of size `h` from `t`; returns the final time.
    pub fn integrate<S: OdeSystem + ?Sized>(&mut self, sys: &S, t: f64, y: &mut [f64], h: f64, n: usize) -> f64 {
        for k in 0..n {
            self.step(sys, t + k as f64 * h, y, h);
        }
        t + n as f64 * h
    }
}

/// Tolerances and limits of [`DormandPrince`].
#[cfg(feature = "std")]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveOptions {
    /// Relative tolerance per component.
    pub rtol: f64,
    /// Absolute tolerance per component.
    pub atol: f64,
    /// First step to try (s); 0 picks one.
    pub h_initial: f64,
    /// Largest step (s); infinite for no limit.
    pub h_max: f64,
    /// Give up below this step (s).
    pub h_min: f64,
    /// Give up after this many accepted and rejected steps.
    pub max_steps: usize,
}

#[cfg(feature = "std")]
impl Default for AdaptiveOptions {
    fn default() -> Self {
        AdaptiveOptions {
            rtol: 1e-8,
            atol: 1e-10,
            h_initial: 0.0,
            h_max: f64::INFINITY,
            h_min: 1e-14,
            max_steps: 10_000_000,
        }
    }
}

/// Counts of an adaptive run.
#[cfg(feature = "std")]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AdaptiveStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Right-hand-side evaluations.
    pub evaluations: usize,
}

#[cfg(feature = "std")]
/// Adaptive Dormand-Prince 5(4) with FSAL, the standard PI-free step-size control
/// (`h_new = h * clamp(0.9 * err^(-1/5), 0.2, 5)`) and the error norm
/// `sqrt(mean((e_i / (atol + rtol * max(|y_i|, |y_new_i|)))²))`.
#[derive(Debug, Clone)]
pub struct DormandPrince {
    k: [Vec<f64>; 7],
    tmp: Vec<f64>,
    err: Vec<f64>,
    /// Options in force.
    pub options: AdaptiveOptions,
    h_next: f64,
}

#[cfg(feature = "std")]
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
#[cfg(feature = "std")]
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0, 0.0],
    [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0.0],
    [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
];
/// Fifth-order weights minus fourth-order weights.
#[cfg(feature = "std")]
const E: [f64; 7] = [
    35.0 / 384.0 - 5179.0 / 57600.0,
    0.0,
    500.0 / 1113.0 - 7571.0 / 16695.0,
    125.0 / 192.0 - 393.0 / 640.0,
    -2187.0 / 6784.0 + 92097.0 / 339200.0,
    11.0 / 84.0 - 187.0 / 2100.0,
    -1.0 / 40.0,
];

#[cfg(feature = "std")]
impl DormandPrince {
    /// Buffers for a state of length `dim`.
    pub fn new(dim: usize, options: AdaptiveOptions) -> Self {
        DormandPrince {
            k: std::array::from_fn(|_| vec![0.0; dim]),
            tmp: vec![0.0; dim],
            err: vec![0.0; dim],
            options,
            h_next: options.h_initial,
        }
    }

    /// Integrate `y` from `t0` to `t1` (> `t0`), adapting the step to the tolerances.
    pub fn integrate<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &S,
        t0: f64,
        y: &mut [f64],
        t1: f64,
    ) -> Result<AdaptiveStats> {
        let n = y.len();
        let o = self.options;
        let mut stats = AdaptiveStats::default();
        let mut t = t0;
        if t1 <= t0 {
            return Ok(stats);
        }
        sys.rhs(t, y, &mut self.k[0][..n]);
        stats.evaluations += 1;
        let mut h = if self.h_next > 0.0 { self.h_next } else { self.initial_step(y, t1 - t0) };
        // Done when the rest is below rounding of the end time.
        let eps = 1e-12 * t1.abs().max(t1 - t0);
        while t1 - t > eps {
            if stats.accepted + stats.rejected >= o.max_steps {
                return Err(CoreError::TooManySteps { max_steps: o.max_steps, t });
            }
            h = h.min(o.h_max);
            // Land exactly on t1 rather than leave a sliver of a step.
            let last = h >= (t1 - t) * (1.0 - 1e-9);
            if last {
                h = t1 - t;
            }
            if h < o.h_min && t1 - t > o.h_min {
                return Err(CoreError::StepSizeUnderflow { t, h });
            }
            for s in 1..7 {
                for i in 0..n {
                    let mut acc = 0.0;
                    for (a, ks) in A[s].iter().zip(&self.k).take(s) {
                        acc += a * ks[i];
                    }
                    self.tmp[i] = y[i] + h * acc;
                }
                let (done, rest) = self.k.split_at_mut(s);
                let _ = done;
                sys.rhs(t + C[s] * h, &self.tmp[..n], &mut rest[0][..n]);
            }
            stats.evaluations += 6;
            // tmp holds the fifth-order solution (stage 7 point, FSAL).
            let mut norm = 0.0;
            for i in 0..n {
                let mut e = 0.0;
                for (w, ks) in E.iter().zip(&self.k) {
                    e += w * ks[i];
                }
                self.err[i] = h * e;
                let sc = o.atol + o.rtol * y[i].abs().max(self.tmp[i].abs());
                norm += (self.err[i] / sc).powi(2);
            }
            let norm = (norm / n as f64).sqrt();
            if !norm.is_finite() {
                return Err(CoreError::NonFinite { t });
            }
            let factor = if norm == 0.0 { 5.0 } else { (0.9 * norm.powf(-0.2)).clamp(0.2, 5.0) };
            if norm <= 1.0 {
                t = if last { t1 } else { t + h };
                y.copy_from_slice(&self.tmp[..n]);
                let (first, rest) = self.k.split_at_mut(1);
                first[0][..n].copy_from_slice(&rest[5][..n]);
                stats.accepted += 1;
                h *= factor;
            } else {
                stats.rejected += 1;
                h *= factor.min(1.0);
            }
        }
        self.h_next = h;
        Ok(stats)
    }

    fn initial_step(&self, y: &[f64], span: f64) -> f64 {
        let o = self.options;
        let mut d0 = 0.0;
        let mut d1 = 0.0;
        for (yi, fi) in y.iter().zip(&self.k[0]) {
            let sc = o.atol + o.rtol * yi.abs();
            d0 += (yi / sc).powi(2);
            d1 += (fi / sc).powi(2);
        }
        let (d0, d1) = ((d0 / y.len() as f64).sqrt(), (d1 / y.len() as f64).sqrt());
        let h = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
        h.min(span).max(o.h_min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Harmonic oscillator: y'' = -y.
    struct Osc;
    impl OdeSystem for Osc {
        fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = y[1];
            dy[1] = -y[0];
        }
    }

    #[test]
    fn rk4_is_fourth_order_on_oscillator() {
        let err = |n: usize| {
            let mut y = [1.0, 0.0];
            Rk4::new(2).integrate(&Osc, 0.0, &mut y, 1.0 / n as f64, n);
            (y[0] - 1f64.cos()).abs()
        };
        let order = (err(20) / err(40)).log2();
        assert!((order - 4.0).abs() < 0.2, "order {order}");
    }

    #[test]
    fn dormand_prince_meets_tolerance() {
        for rtol in [1e-6, 1e-9] {
            let mut y = [1.0, 0.0];
            let mut dp = DormandPrince::new(2, AdaptiveOptions { rtol, atol: rtol * 1e-2, ..Default::default() });
            let stats = dp.integrate(&Osc, 0.0, &mut y, 10.0).unwrap();
            let e = (y[0] - 10f64.cos()).abs().max((y[1] + 10f64.sin()).abs());
            assert!(e < 50.0 * rtol, "rtol {rtol}: error {e}");
            assert!(stats.accepted > 5);
        }
    }

    #[test]
    fn dormand_prince_reports_underflow() {
        struct Blow;
        impl OdeSystem for Blow {
            fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
                dy[0] = y[0] * y[0];
            }
        }
        let mut y = [1.0];
        let r = DormandPrince::new(1, AdaptiveOptions::default()).integrate(&Blow, 0.0, &mut y, 2.0);
        assert!(r.is_err());
    }
}
