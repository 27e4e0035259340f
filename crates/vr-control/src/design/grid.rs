//! The sample grid every strategy designs on, and the torque operations written once over the
//! model's [`Kernel`].
//!
//! `N` samples of one step (a multiple of the phase count `P`), phase `j` at sample `n + j N/P`. The
//! torque constraint (31), (34b) then splits into `N/P` independent groups of `P` samples,
//! `{g, g + N/P, ..., g + (P-1) N/P}`.

use vr_core::{MagneticModel, Motor};

use super::kernel::{kernel_for, Kernel};
use crate::profile::SampledProfile;
use crate::{ControlError, Result};

/// A phase torque capacity at most this fraction of the design torque counts as none
/// ([`Grid::project`]).
const NEGLIGIBLE: f64 = 1e-12;

/// Most samples per tooth period a design takes.
pub const MAX_SAMPLES: usize = 20_000;

/// The sample grid, its torque groups and the model's kernel.
pub(crate) struct Grid<'a> {
    pub n: usize,
    pub p: usize,
    pub k: usize,
    pub period: f64,
    /// Flux cap of every sample (Wb): the flux limit, or less where the current limit comes first.
    pub cap: Vec<f64>,
    /// Torque of a phase at its cap, at every sample (its torque capacity).
    pub capacity: Vec<f64>,
    /// `capacity / cap²`: the torque coefficient `h` of eq. (11b) for the separable model, a
    /// small-flux proxy of it for any other (used to shape starting points only).
    pub h: Vec<f64>,
    /// The flux limit (Wb).
    pub flux_limit: f64,
    kernel: Box<dyn Kernel + 'a>,
}

impl<'a> Grid<'a> {
    pub fn new<M: MagneticModel>(motor: &'a Motor<M>, torque: f64, speed: f64, samples: usize) -> Result<Self> {
        let p = motor.n_phases();
        if samples > MAX_SAMPLES {
            return Err(ControlError::out_of_range(
                "samples",
                samples,
                format!("at most {MAX_SAMPLES} (finer grids change no figure; the optimizers' time grows with it)"),
            ));
        }
        if samples < p || samples % p != 0 {
            return Err(ControlError::out_of_range(
                "samples",
                samples,
                format!("a positive multiple of the phase count ({p})"),
            ));
        }
        if !(torque.is_finite() && torque > 0.0) {
            return Err(ControlError::out_of_range("torque", torque, "a positive finite design torque"));
        }
        if !(speed.is_finite() && speed >= 0.0) {
            return Err(ControlError::out_of_range("speed", speed, "a non-negative finite speed"));
        }
        let period = motor.period();
        let positions: Vec<f64> = (0..samples).map(|n| n as f64 * period / samples as f64).collect();
        let (kernel, cap, capacity) = kernel_for(motor, &positions);
        let h = capacity.iter().zip(&cap).map(|(t, c)| t / (c * c).max(1e-300)).collect();
        Ok(Grid { n: samples, p, k: samples / p, period, cap, capacity, h, flux_limit: motor.flux_limit_wb(), kernel })
    }
    /// True when the torque is linear in `Phi²` (the separable model): the problems in `Phi²` are
    /// then convex.
    pub fn linear_in_flux_squared(&self) -> bool {
        self.kernel.linear_in_flux_squared()
    }
    /// Sample indices of group `g`.
    #[inline]
    pub fn group(&self, g: usize) -> impl Iterator<Item = usize> + '_ {
        (0..self.p).map(move |j| g + j * self.k)
    }
    pub fn position(&self, n: usize) -> f64 {
        n as f64 * self.period / self.n as f64
    }
    /// Phase torque at sample `n` with flux `phi` (clamped to `[0, cap]`).
    #[inline]
    pub fn torque(&self, n: usize, phi: f64) -> f64 {
        self.kernel.torque(n, phi.clamp(0.0, self.cap[n]))
    }
    /// The flux at sample `n` that gives the torque share `tau`.
    #[inline]
    pub fn flux_for(&self, n: usize, tau: f64) -> f64 {
        self.kernel.flux_for(n, tau, self.cap[n], self.capacity[n])
    }
    /// The flux at sample `n` that gives the torque share `tau`, reached from the flux `from`
    /// (torque `at`) by the least move ([`Kernel::flux_near`]).
    #[inline]
    pub fn flux_near(&self, n: usize, tau: f64, from: f64, at: f64) -> f64 {
        self.kernel.flux_near(n, tau, self.cap[n], self.capacity[n], from, at)
    }
    /// Torque of group `g` with fluxes `phi`.
    pub fn group_torque(&self, phi: &[f64], g: usize) -> f64 {
        self.group(g).map(|i| self.torque(i, phi[i])).sum()
    }
    /// The largest torque with only positive-torque phases at their caps, on this grid.
    pub fn largest_feasible(&self) -> f64 {
        (0..self.k).map(|g| self.group(g).map(|i| self.capacity[i].max(0.0)).sum::<f64>()).fold(f64::INFINITY, f64::min)
    }
    /// Refuse a torque above the largest ripple-free one on this grid (positive-torque phases at
    /// their caps), naming the largest feasible one.
    pub fn check_feasible(&self, strategy: &str, torque: f64) -> Result<()> {
        let largest = self.largest_feasible();
        if torque > largest {
            let reason = if self.linear_in_flux_squared() {
                "positive-torque phases at the flux limit"
            } else {
                "positive-torque phases at their flux or current limit, the model's own torque"
            };
            return Err(ControlError::InfeasibleTorque {
                strategy: strategy.into(),
                requested: torque,
                largest_feasible: largest,
                reason: reason.into(),
            });
        }
        Ok(())
    }

    /// [`Grid::project`] of a profile given in `y = Phi²` (negative entries read as zero), written
    /// back in `Phi²`: what the loss polishes' line searches move along.
    pub fn project_squared(&self, y: &mut [f64], torque: f64) -> bool {
        let mut phi: Vec<f64> = y.iter().map(|v| v.max(0.0).sqrt()).collect();
        let ok = self.project(&mut phi, torque);
        for (yk, f) in y.iter_mut().zip(&phi) {
            *yk = f * f;
        }
        ok
    }

    /// Make every group deliver exactly `torque`: the torques of the phases that can give more (a
    /// positive torque, at most the positive capacity) are scaled together, those reaching their
    /// capacity held there, the others taking the rest, and their fluxes follow exactly. The other phases
    /// (negative torque, past alignment where the torque changes sign with the flux, or above the
    /// torque at the cap where a table's torque is not monotone in the flux) keep their
    /// flux, unless the first cannot make up for them even at their capacity: then those are held at
    /// capacity and the others' fluxes are scaled down together until the group's torque is exact (a
    /// bisection on the factor, where the torque is monotone in it: the separable model), or reduced
    /// to a half, a quarter, none (any other model, whose torque may change sign with the flux near
    /// alignment). False if a group cannot.
    pub fn project(&self, phi: &mut [f64], torque: f64) -> bool {
        let mut ok = true;
        let mut t = Vec::with_capacity(self.p);
        let mut others = Vec::with_capacity(self.p);
        let mut from = Vec::with_capacity(self.p);
        for g in 0..self.k {
            t.clear();
            others.clear();
            from.clear();
            let mut fixed = 0.0;
            for i in self.group(g) {
                phi[i] = phi[i].clamp(0.0, self.cap[i]);
                let v = self.torque(i, phi[i]);
                // Only a torque the inverse reaches can be scaled: positive, and not above the
                // torque at the cap (a noisy table's torque may peak below its cap near alignment).
                // A phase that can give no torque worth the name (at the aligned or unaligned
                // position a table's torque is zero to rounding at every flux, its capacity 1e-21)
                // keeps its flux: scaling its share would send it to its cap, a jump.
                if v > 0.0 && self.capacity[i] > NEGLIGIBLE * torque.abs() && v <= self.capacity[i] {
                    t.push((i, v));
                    from.push((phi[i], v));
                } else {
                    others.push((i, phi[i]));
                    fixed += v;
                }
            }
            let room: f64 = t.iter().map(|(i, _)| self.capacity[*i]).sum();
            if room >= torque - fixed {
                self.share_out(&mut t, torque - fixed);
                for ((i, v), (f, a)) in t.iter().zip(&from) {
                    phi[*i] = self.flux_near(*i, *v, *f, *a);
                }
            } else if self.linear_in_flux_squared() {
                // The others' torque at a fraction `b` of their flux (monotone for this model).
                let at = |b: f64| -> f64 { others.iter().map(|(i, f)| self.torque(*i, b * f)).sum() };
                let need = torque - room;
                if at(0.0) < need {
                    ok = false;
                    continue;
                }
                let (mut lo, mut hi) = (0.0, 1.0); // at(lo) >= need > at(hi)
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if at(mid) >= need {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                for (i, f) in &others {
                    phi[*i] = lo * f;
                }
                let fixed = at(lo);
                for (i, v) in t.iter_mut() {
                    *v = self.capacity[*i];
                }
                self.share_out(&mut t, torque - fixed);
                for ((i, v), (f, a)) in t.iter().zip(&from) {
                    phi[*i] = self.flux_near(*i, *v, *f, *a);
                }
            } else {
                // Even at capacity the first cannot make up for the others: reduce the others' flux
                // (a half, a quarter, none of it) until they can.
                let mut fixed = 0.0;
                for reduce in [0.5, 0.25, 0.0] {
                    fixed = others.iter().map(|(i, f)| self.torque(*i, reduce * f)).sum();
                    if room >= torque - fixed {
                        for (i, f) in &others {
                            phi[*i] = reduce * f;
                        }
                        break;
                    }
                }
                self.share_out(&mut t, torque - fixed);
                for ((i, v), (f, a)) in t.iter().zip(&from) {
                    phi[*i] = self.flux_near(*i, *v, *f, *a);
                }
            }
            let sum = self.group_torque(phi, g);
            ok &= (sum - torque).abs() <= 1e-9 * torque.abs();
        }
        ok
    }
    /// [`Grid::project`] after the least flux move: in every group, Newton steps on the torque
    /// along each phase's own torque slope (`dPhi_i ∝ dT_i/dPhi`, the least-squares move that
    /// meets the linearized torque row), each phase's flux kept in `[0, cap]`. A profile that is
    /// already smooth and nearly exact (an interpolated coarser optimum) stays smooth: the torque's
    /// error is spread over the phases by how much each can change it, where `project` scales
    /// whole shares. Groups the steps do not make exact are left to `project`.
    pub fn project_least_move(&self, phi: &mut [f64], torque: f64) -> bool {
        for g in 0..self.k {
            for _ in 0..8 {
                let err = torque - self.group_torque(phi, g);
                if err.abs() <= 1e-12 * torque.abs() {
                    break;
                }
                let slopes: Vec<(usize, f64)> = self
                    .group(g)
                    .map(|i| (i, self.kernel.dtorque(i, phi[i].clamp(0.0, self.cap[i]))))
                    .filter(|(i, s)| {
                        s.is_finite() && (*s > 0.0 || phi[*i] > 0.0) && (*s < 0.0 || phi[*i] < self.cap[*i])
                    })
                    .collect();
                let norm: f64 = slopes.iter().map(|(_, s)| s * s).sum();
                if !(norm > 0.0 && norm.is_finite()) {
                    break;
                }
                for (i, s) in slopes {
                    phi[i] = (phi[i] + err * s / norm).clamp(0.0, self.cap[i]);
                }
            }
        }
        self.project(phi, torque)
    }
    /// Scale the torques `t` (each at most its sample's capacity) to sum to `want`: those reaching
    /// their capacity held there, the others scaled together.
    fn share_out(&self, t: &mut [(usize, f64)], want: f64) {
        for _ in 0..=self.p {
            let held: f64 = t.iter().filter(|(i, v)| *v >= self.capacity[*i]).map(|(_, v)| v).sum();
            let free: f64 = t.iter().filter(|(i, v)| *v < self.capacity[*i]).map(|(_, v)| v).sum();
            let s = (want - held) / free;
            if !(s.is_finite() && s > 0.0) {
                return;
            }
            let mut clamped = false;
            for (i, v) in t.iter_mut() {
                if *v < self.capacity[*i] {
                    *v *= s;
                    if *v > self.capacity[*i] {
                        *v = self.capacity[*i];
                        clamped = true;
                    }
                }
            }
            if !clamped {
                return;
            }
        }
    }
    /// Per sample, the torque and its flux derivative at `phi`.
    pub fn linearize(&self, phi: &[f64]) -> Vec<(f64, f64)> {
        (0..self.n).map(|i| (self.torque(i, phi[i]), self.kernel.dtorque(i, phi[i].clamp(0.0, self.cap[i])))).collect()
    }
    /// The torque of group `g` linearized in `y = Phi²` about `phi`: `T_i ≈ t_i + s_i (y_i - Phi_i²)`,
    /// `s_i = dT/dPhi / (2 Phi)` (the small-flux coefficient `h_i` near zero; exactly `h` for the
    /// separable model). The row and its right-hand side for `Σ_i T_i = torque`.
    pub fn torque_row_squared(
        &self,
        lin: &[(f64, f64)],
        phi: &[f64],
        g: usize,
        torque: f64,
    ) -> (Vec<(usize, f64)>, f64) {
        let mut row = Vec::with_capacity(self.p);
        let mut rhs = torque;
        for i in self.group(g) {
            let (t, dt) = lin[i];
            let f = phi[i];
            let slope = if self.linear_in_flux_squared() {
                self.h[i]
            } else if f > 1e-3 * self.cap[i] {
                dt / (2.0 * f)
            } else {
                self.h[i]
            };
            row.push((i, slope));
            rhs -= t - slope * f * f;
        }
        (row, rhs)
    }
    pub fn profile(&self, strategy: &str, torque: f64, speed: f64, flux: Vec<f64>) -> SampledProfile {
        SampledProfile {
            strategy: strategy.into(),
            period: self.period,
            n_phases: self.p,
            design_torque: torque,
            design_speed: speed,
            flux_wb: flux,
            notes: Vec::new(),
        }
    }
}
