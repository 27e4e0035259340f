//! The classic torque-sharing functions (Xue, Cheng and Ho, IEEE TPE 2009) as baselines.
//!
//! Each phase's share `f(x)` of the torque rises from 0 to 1 over the overlap `ov` from its turn-on
//! position, stays at 1 for one phase shift less the overlap, and falls back over the overlap while the
//! next phase rises, so that the shares always add up to one. The flux follows from
//! `T_j = Phi_j² h(x_j)`: `Phi = sqrt(f T~ / h)`; for any other model, by inverting the model's own
//! phase torque `T(x, Phi) = f T~`. Shapes of the rise `f(u)`, `u ∈ [0, 1]`: linear
//! `u`; cubic `3u² - 2u³`; sinusoidal `(1 - cos πu)/2`; exponential `(1 - e^{-5u²}) / (1 - e^{-5})`
//! (normalized to reach 1). The fall is `1 - f`.

use vr_core::{MagneticModel, Motor, TorqueCoefficient};

use super::Grid;
use crate::profile::SampledProfile;
use crate::{ControlError, Result};

/// Shape of the rise and fall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
pub enum ClassicShape {
    /// Linear ramps.
    Linear,
    /// Cubic ramps.
    Cubic,
    /// Half-cosine ramps.
    Sinusoidal,
    /// Exponential ramps.
    Exponential,
}

impl ClassicShape {
    /// The rise `f(u)` on `[0, 1]`.
    pub fn rise(self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        match self {
            ClassicShape::Linear => u,
            ClassicShape::Cubic => u * u * (3.0 - 2.0 * u),
            ClassicShape::Sinusoidal => 0.5 * (1.0 - (std::f64::consts::PI * u).cos()),
            ClassicShape::Exponential => (1.0 - (-5.0 * u * u).exp()) / (1.0 - (-5.0f64).exp()),
        }
    }
}

/// Turn-on and overlap of a classic shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassicOptions {
    /// Phase-local position where the rise starts (rad or m); `None` picks the one whose conduction
    /// window has the largest smallest torque coefficient.
    pub turn_on: Option<f64>,
    /// Overlap as a fraction of the phase shift, in `(0, 1]`.
    pub overlap_fraction: f64,
}

impl Default for ClassicOptions {
    fn default() -> Self {
        ClassicOptions { turn_on: None, overlap_fraction: 0.5 }
    }
}

/// A classic torque-sharing profile.
pub fn classic<M: MagneticModel>(
    motor: &Motor<M>,
    shape: ClassicShape,
    torque: f64,
    samples: usize,
    options: &ClassicOptions,
) -> Result<SampledProfile> {
    let name = super::Strategy::Classic(shape).cli_name();
    let grid = Grid::new(motor, torque, 0.0, samples)?;
    if !(options.overlap_fraction > 0.0 && options.overlap_fraction <= 1.0) {
        return Err(ControlError::out_of_range("overlap_fraction", options.overlap_fraction, "a fraction in (0, 1]"));
    }
    let period = grid.period;
    let shift = period / grid.p as f64;
    let ov = options.overlap_fraction * shift;
    let share = |x: f64, on: f64| -> f64 {
        let t = (x - on).rem_euclid(period);
        if t < ov {
            shape.rise(t / ov)
        } else if t <= shift {
            1.0
        } else if t < shift + ov {
            1.0 - shape.rise((t - shift) / ov)
        } else {
            0.0
        }
    };
    let on = match options.turn_on {
        Some(v) if v.is_finite() => v,
        Some(v) => return Err(ControlError::out_of_range("turn_on", v, "a finite position")),
        None => {
            // The window [on, on + shift + ov] with the largest smallest h.
            let cands = 720;
            (0..cands)
                .map(|c| c as f64 * period / cands as f64)
                .map(|on| {
                    let worst = (0..=64)
                        .map(|k| {
                            let x = on + (shift + ov) * k as f64 / 64.0;
                            match super::separable_torque(motor) {
                                Some(sep) => sep.torque_coefficient(x),
                                None => motor.magnetics().torque(x, motor.flux_cap(x)),
                            }
                        })
                        .fold(f64::INFINITY, f64::min);
                    (on, worst)
                })
                .fold((0.0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a })
                .0
        }
    };
    if grid.general() {
        // Shape the per-phase torque, then invert the model's own torque.
        return match super::general::classic_fluxes(motor, &grid, torque, |x| share(x, on)) {
            Ok(phi) => Ok(grid.profile(name, torque, 0.0, phi)),
            Err((largest, x)) => Err(ControlError::InfeasibleTorque {
                strategy: name.into(),
                requested: torque,
                largest_feasible: largest.max(0.0),
                reason: format!("a conducting phase reaches its flux or current limit at x = {x:.6}"),
            }),
        };
    }
    let lim = motor.flux_limit_wb();
    let mut phi = vec![0.0; grid.n];
    let mut largest = f64::INFINITY;
    for (n, f) in phi.iter_mut().enumerate() {
        let x = grid.position(n);
        let s = share(x, on);
        if s <= 0.0 {
            continue;
        }
        let h = grid.h[n];
        if !(h > 0.0) {
            return Err(ControlError::InfeasibleTorque {
                strategy: name.into(),
                requested: torque,
                largest_feasible: 0.0,
                reason: format!("the conduction window reaches x = {x:.6} where the phase gives no positive torque"),
            });
        }
        largest = largest.min(lim * lim * h / s);
        *f = (s * torque / h).sqrt();
    }
    if torque > largest {
        return Err(ControlError::InfeasibleTorque {
            strategy: name.into(),
            requested: torque,
            largest_feasible: largest,
            reason: "a conducting phase reaches the flux limit".into(),
        });
    }
    Ok(grid.profile(name, torque, 0.0, phi))
}
