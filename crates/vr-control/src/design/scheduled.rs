//! Speed-scheduled profiles: the "combined approach" the paper leaves for future work.
//!
//! At a speed `w` and bus voltage `V`: minimum copper loss subject to the peak voltage
//! `w |Phi(n+1) - Phi(n-1)| / (2 period / N) <= V`, the flux limit and ripple-free torque. Solved by
//! sequential QP (Gauss-Newton model of the loss, `i ≈ i_k + i'_k ΔPhi`, clarabel) in a trust
//! region, starting from the minimum-copper profile when it already fits under the bus, otherwise
//! from the minimum-peak-voltage profile. Too high a speed for even that profile is an error.

use vr_core::{Motor, TorqueCoefficient};

use super::voltage::{build_lp, next_trust, QpTerms};
use super::{mean_loss, peak_difference, Grid, SlpOptions};
use crate::profile::SampledProfile;
use crate::{ControlError, Result};

const STRATEGY: &str = "speed-scheduled";

/// The speed-scheduled profile at `speed` under `bus_voltage_v`.
pub fn speed_scheduled<M: TorqueCoefficient>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    samples: usize,
    options: &SlpOptions,
) -> Result<SampledProfile> {
    if !(bus_voltage_v.is_finite() && bus_voltage_v > 0.0) {
        return Err(ControlError::out_of_range("bus_voltage_v", bus_voltage_v, "a positive voltage in V"));
    }
    let grid = Grid::new(motor, torque, speed, samples)?;
    let spacing2 = 2.0 * grid.period / grid.n as f64;
    let copper = super::min_copper(motor, torque, samples)?;
    if speed * copper.peak_slope() <= bus_voltage_v {
        return Ok(SampledProfile { strategy: STRATEGY.into(), design_speed: speed, ..copper });
    }
    let voltage = super::min_voltage(motor, torque, speed, samples, options)?;
    let needed = speed * voltage.peak_slope();
    if needed > bus_voltage_v {
        return Err(ControlError::BusTooLow { bus_voltage_v, speed, needed_v: needed });
    }
    let phi = min_loss_under_slope(motor, &grid, voltage.flux_wb, torque, bus_voltage_v * spacing2 / speed, options)?;
    Ok(grid.profile(STRATEGY, torque, speed, phi))
}

/// Minimum mean copper loss from the feasible `start`, subject to exact torque, the flux limit and
/// `|Phi(n+1) - Phi(n-1)| <= bus_difference`, by sequential QP in a trust region.
pub(crate) fn min_loss_under_slope<M: TorqueCoefficient>(
    motor: &Motor<M>,
    grid: &Grid,
    start: Vec<f64>,
    torque: f64,
    bus_difference: f64,
    options: &SlpOptions,
) -> Result<Vec<f64>> {
    let lim = motor.flux_limit_wb();
    let fits = |phi: &[f64]| peak_difference(phi) <= bus_difference;
    let mut phi = start;
    let mut best = mean_loss(motor, grid, &phi);
    let mut trust = options.initial_trust * lim;
    // The margin never takes the bound below the start's own slope, so the first QP is feasible.
    let headroom = 1.0 - peak_difference(&phi) / bus_difference;
    let mut margin_cap = (0.5 * headroom).clamp(0.0, 0.05);
    let r = motor.resistance_ohm();
    for _ in 0..options.max_iterations {
        if trust < options.min_trust * lim {
            break;
        }
        // Gauss-Newton: loss ≈ r Σ (i + i' ΔPhi)², so P = 2 r i'², q = 2 r (i i' - i'² Phi_k).
        let mut p_diag = Vec::with_capacity(grid.n);
        let mut q = Vec::with_capacity(grid.n);
        for (n, f) in phi.iter().enumerate() {
            let x = grid.position(n);
            let i = motor.magnetics().current(x, *f);
            let d = motor.magnetics().dcurrent_dflux(x, *f);
            p_diag.push(2.0 * r * d * d);
            q.push(2.0 * r * (i * d - d * d * f));
        }
        // A margin for the projection back onto the exact torque, which moves the fluxes by about the
        // square of the step. It only shrinks, so the bound only rises and the present iterate stays
        // feasible.
        let margin = (10.0 * (trust / lim).powi(2)).max(1e-7).min(margin_cap);
        margin_cap = margin;
        let terms = QpTerms { p_diag, q, max_difference: bus_difference * (1.0 - margin) };
        let qp = build_lp(grid, &phi, torque, lim, trust, Some(&terms));
        let x = qp.solve().map_err(|reason| ControlError::Solver { strategy: STRATEGY.into(), reason })?;
        // Reduction of the mean loss the Gauss-Newton model predicts at the QP solution.
        let model_change: f64 = (0..grid.n)
            .map(|k| {
                let d = x[k] - phi[k];
                0.5 * terms.p_diag[k] * d * d + (terms.q[k] + terms.p_diag[k] * phi[k]) * d
            })
            .sum();
        let predicted = -model_change * grid.p as f64 / grid.n as f64;
        if predicted <= options.tolerance * best {
            if margin > 1e-6 {
                // Converged under the margin: smaller steps let the bound come closer to the bus.
                trust *= 0.25;
                continue;
            }
            break;
        }
        let mut cand: Vec<f64> = x.iter().map(|v| v.clamp(0.0, lim)).collect();
        if !grid.project(&mut cand, torque, lim) || !fits(&cand) {
            trust *= 0.25;
            continue;
        }
        let loss = mean_loss(motor, grid, &cand);
        let ratio = (best - loss) / predicted;
        if ratio > 0.0 {
            phi = cand;
            best = loss;
        }
        trust = next_trust(trust, ratio, lim);
    }
    Ok(phi)
}

/// A family of speed-scheduled profiles over speeds, interpolated by a drive: `Phi²` is interpolated
/// linearly in speed, so every blend of two ripple-free profiles is ripple-free too (the torque is
/// linear in `Phi²`).
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledFamily {
    /// Speeds (increasing), rad/s or m/s.
    pub speeds: Vec<f64>,
    /// One profile per speed.
    pub profiles: Vec<SampledProfile>,
    /// Speeds above this are beyond what the bus allows ripple-free (the last profile is used).
    pub top_speed: f64,
}

impl ScheduledFamily {
    /// Design the family at `speeds` (increasing, non-negative); speeds where even the voltage optimum
    /// needs more than the bus end the family there (`top_speed` tells where).
    pub fn design<M: TorqueCoefficient>(
        motor: &Motor<M>,
        torque: f64,
        speeds: &[f64],
        bus_voltage_v: f64,
        samples: usize,
        options: &SlpOptions,
    ) -> Result<Self> {
        if speeds.is_empty() || speeds.windows(2).any(|w| !(w[1] > w[0])) {
            return Err(ControlError::out_of_range("speeds", format!("{speeds:?}"), "a non-empty increasing list"));
        }
        let mut profiles = Vec::new();
        let mut used = Vec::new();
        for &w in speeds {
            match speed_scheduled(motor, torque, w, bus_voltage_v, samples, options) {
                Ok(p) => {
                    profiles.push(p);
                    used.push(w);
                }
                Err(ControlError::BusTooLow { .. }) if !profiles.is_empty() => break,
                Err(e) => return Err(e),
            }
        }
        let top_speed = *used.last().unwrap_or(&0.0);
        Ok(ScheduledFamily { speeds: used, profiles, top_speed })
    }

    /// `Phi²` blend at `speed` of the sample `n`.
    pub fn flux_at(&self, speed: f64, n: usize) -> f64 {
        let s = speed.abs();
        let k = self.speeds.partition_point(|w| *w <= s);
        if k == 0 {
            return self.profiles[0].flux_wb[n];
        }
        if k >= self.speeds.len() {
            return self.profiles[self.speeds.len() - 1].flux_wb[n];
        }
        let (w0, w1) = (self.speeds[k - 1], self.speeds[k]);
        let t = (s - w0) / (w1 - w0);
        let (a, b) = (self.profiles[k - 1].flux_wb[n].powi(2), self.profiles[k].flux_wb[n].powi(2));
        (a + t * (b - a)).sqrt()
    }

    /// The blended profile at `speed`.
    pub fn profile_at(&self, speed: f64) -> SampledProfile {
        let first = &self.profiles[0];
        let flux_wb = (0..first.samples()).map(|n| self.flux_at(speed, n)).collect();
        SampledProfile { strategy: STRATEGY.into(), design_speed: speed, flux_wb, ..first.clone() }
    }
}
