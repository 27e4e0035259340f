//! Operating maps: at each torque and speed, whether a strategy delivers the torque ripple-free under
//! the bus voltage and the flux limit, with its loss, peak voltage and peak current. Points run in
//! parallel (rayon).

use rayon::prelude::*;
use serde::Serialize;
use vr_control::design::{DesignPoint, Strategy};
use vr_core::{Magnetics, Motor};

use crate::figures::design_with_figures;

/// One point of a map.
#[derive(Debug, Clone, Serialize)]
#[allow(missing_docs)]
pub struct MapPoint {
    pub strategy: String,
    pub torque: f64,
    pub speed: f64,
    pub feasible: bool,
    pub reason: String,
    pub mean_copper_loss_w: f64,
    /// The back-EMF peak `w max |dPhi/dx|` (the paper's figure); `None` (JSON `null`, an empty CSV
    /// field) when the profile jumps or the design failed.
    pub peak_voltage_v: Option<f64>,
    /// The inverter's peak: back-EMF and ohmic drop, `max |w dPhi/dx + r i|`; `None` as above.
    pub peak_bus_voltage_v: Option<f64>,
    /// Why the peaks are `None` for a profile that was designed (it jumps); as `vrd profile --json`.
    pub peak_voltage_reason: Option<String>,
    pub peak_current_a: f64,
    pub closed_loop_ripple_pp_percent: Option<f64>,
    pub closed_loop_switching_hz: Option<f64>,
}

/// Most points along one axis of a range.
pub const MAX_RANGE_POINTS: usize = 1000;

/// `A:B:N`: N values from A to B (N >= 1, A <= B).
pub fn parse_range(name: &str, s: &str) -> Result<Vec<f64>, String> {
    let parts: Vec<&str> = s.split(':').collect();
    if parts.len() != 3 {
        return Err(format!("--{name} {s}: expected A:B:N"));
    }
    let a: f64 = parts[0].trim().parse().map_err(|_| format!("--{name} {s}: '{}' is not a number", parts[0]))?;
    let b: f64 = parts[1].trim().parse().map_err(|_| format!("--{name} {s}: '{}' is not a number", parts[1]))?;
    let n: usize =
        parts[2].trim().parse().map_err(|_| format!("--{name} {s}: N = '{}' is not a whole number", parts[2]))?;
    if n < 1 {
        return Err(format!("--{name} {s}: N must be at least 1"));
    }
    if n > MAX_RANGE_POINTS {
        return Err(format!("--{name} {s}: N = {n}: at most {MAX_RANGE_POINTS} points (a map is read by eye)"));
    }
    if !(a.is_finite() && b.is_finite()) || a > b {
        return Err(format!("--{name} {s}: A must be at most B"));
    }
    if n == 1 && a != b {
        return Err(format!("--{name} {s}: one point needs A = B"));
    }
    Ok((0..n).map(|k| if n == 1 { a } else { a + (b - a) * k as f64 / (n - 1) as f64 }).collect())
}

/// One point: design the strategy at `torque` and `speed`, check it against the bus. Its figures
/// are those of `vrd profile --json` at the same point ([`crate::figures`]).
pub fn point_of(motor: &Motor<Magnetics>, s: Strategy, torque: f64, speed: f64, bus: f64, samples: usize) -> MapPoint {
    let mut p = MapPoint {
        strategy: s.cli_name().into(),
        torque,
        speed,
        feasible: false,
        reason: String::new(),
        mean_copper_loss_w: f64::NAN,
        peak_voltage_v: None,
        peak_bus_voltage_v: None,
        peak_voltage_reason: None,
        peak_current_a: f64::NAN,
        closed_loop_ripple_pp_percent: None,
        closed_loop_switching_hz: None,
    };
    if torque <= 0.0 {
        p.reason = "torque must be positive".into();
        return p;
    }
    let point = DesignPoint { torque, speed, samples, bus_voltage_v: Some(bus) };
    match design_with_figures(motor, s, &point, Some(speed)) {
        Ok((_, f)) => {
            p.mean_copper_loss_w = f.mean_copper_loss_w;
            p.peak_current_a = f.peak_current_a;
            p.peak_voltage_v = f.peak_voltage_v;
            p.peak_bus_voltage_v = f.peak_bus_voltage_v;
            match f.peak_bus_voltage_v {
                // A profile with a jump or an infinite slope has no peak voltage at any speed above zero.
                None => p.reason = "unbounded peak voltage: the profile jumps (a grid artifact)".into(),
                Some(v) if v <= bus * (1.0 + 1e-9) => p.feasible = true,
                Some(v) => p.reason = format!("needs {v:.1} V (ohmic drop included)"),
            }
            p.peak_voltage_reason = f.peak_voltage_reason;
        }
        Err(e) => p.reason = e.to_string(),
    }
    p
}

/// Every point of `strategies x torques x speeds`, in parallel; `each` is called after each point
/// (a progress bar, say).
pub fn compute(
    motor: &Motor<Magnetics>,
    strategies: &[Strategy],
    torques: &[f64],
    speeds: &[f64],
    bus_voltage_v: f64,
    samples: usize,
    each: &(dyn Fn(&mut MapPoint) + Sync),
) -> Vec<MapPoint> {
    let mut jobs: Vec<(Strategy, f64, f64)> = Vec::new();
    for s in strategies {
        for t in torques {
            for w in speeds {
                jobs.push((*s, *t, *w));
            }
        }
    }
    jobs.par_iter()
        .map(|&(s, t, w)| {
            let mut p = point_of(motor, s, t, w, bus_voltage_v, samples);
            each(&mut p);
            p
        })
        .collect()
}
