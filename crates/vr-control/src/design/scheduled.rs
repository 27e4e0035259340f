//! Speed-scheduled profiles: the "combined approach" the paper leaves for future work.
//!
//! At a speed `w` and bus voltage `V`: minimum copper loss subject to the peak voltage
//! `w |Phi(n+1) - Phi(n-1)| / (2 period / N) <= V` (the optimizers bound twice the forward
//! difference, which implies it), the flux limit and ripple-free torque. In the squared fluxes this
//! is a convex problem (see `convex`): sequential SOCP with clarabel from the minimum-copper profile,
//! whose result is the global minimum for the separable models with non-negative `F`. The
//! minimum-copper profile itself is returned when it already fits under the bus; too high a speed for
//! even the minimum-peak-voltage profile is an error naming the voltage needed.

use vr_core::{MagneticModel, Motor};

use super::convex::min_loss_convex;
use super::{Grid, SlpOptions};
use crate::profile::{Interpolation, ProfileTable, SampledProfile, ScheduledFeedforward, SpeedBlend};
use crate::{ControlError, Result};

const STRATEGY: &str = "speed-scheduled";

/// The speed-scheduled profile at `speed` under `bus_voltage_v`.
pub fn speed_scheduled<M: MagneticModel>(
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
    let difference = bus_voltage_v * spacing2 / speed;
    // The solver meets its cones to about 1e-6 of the slope (less when it ends `AlmostSolved`): aim
    // that much below the bus, and further below if the result still passes it.
    for margin in [1e-5, 1e-4, 1e-3] {
        let aim = difference * (1.0 - margin);
        let solved = min_loss_convex(motor, &grid, &copper.flux_wb, torque, aim, options.max_iterations, STRATEGY)?;
        match solved {
            Some(phi) if super::peak_difference(&phi) <= difference => {
                return Ok(grid.profile(STRATEGY, torque, speed, phi));
            }
            Some(_) => continue,
            None => break,
        }
    }
    // No profile under the bus (or the solver could not tell): the voltage optimum says how much
    // is needed, and is the answer itself if it fits after all.
    let voltage = super::min_voltage(motor, torque, speed, samples, options)?;
    let needed = speed * voltage.peak_slope();
    if needed > bus_voltage_v {
        return Err(ControlError::BusTooLow { bus_voltage_v, speed, needed_v: needed });
    }
    // A general model's linearization about the minimum-copper profile can miss the feasible set;
    // about the voltage optimum (feasible, under the bus) it cannot.
    if grid.general() {
        for margin in [1e-5, 1e-4, 1e-3] {
            let aim = difference * (1.0 - margin);
            let solved =
                min_loss_convex(motor, &grid, &voltage.flux_wb, torque, aim, options.max_iterations, STRATEGY)?;
            if let Some(phi) = solved.filter(|phi| super::peak_difference(phi) <= difference) {
                let p = grid.profile(STRATEGY, torque, speed, phi);
                if super::mean_loss(motor, &grid, &p.flux_wb) <= super::mean_loss(motor, &grid, &voltage.flux_wb) {
                    return Ok(p);
                }
            }
        }
    }
    let note = format!(
        "fallback: the minimum-loss problem under the {bus_voltage_v} V bus found no solution, so this is the \
         minimum-peak-voltage profile ({needed:.1} V), not the least lossy one under the bus"
    );
    Ok(SampledProfile { strategy: STRATEGY.into(), notes: vec![note], ..voltage })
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
    pub fn design<M: MagneticModel>(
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

    /// The family as a drive's feedforward: one table per speed, blended as `blend` says.
    pub fn feedforward(&self, interpolation: Interpolation, blend: SpeedBlend) -> Result<ScheduledFeedforward> {
        let tables = self
            .profiles
            .iter()
            .map(|p| ProfileTable::new(p.clone()).map(|t| t.interpolation(interpolation)))
            .collect::<Result<Vec<_>>>()?;
        Ok(ScheduledFeedforward::new(STRATEGY, self.speeds.clone(), tables)?.blend(blend))
    }

    /// The blended profile at `speed`.
    pub fn profile_at(&self, speed: f64) -> SampledProfile {
        let first = &self.profiles[0];
        let flux_wb = (0..first.samples()).map(|n| self.flux_at(speed, n)).collect();
        SampledProfile { strategy: STRATEGY.into(), design_speed: speed, flux_wb, ..first.clone() }
    }
}
