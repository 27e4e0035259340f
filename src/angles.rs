//! The torque-speed envelope of a motor under a bus (`vrd envelope`, docs/CONTRACT.md, "Angle
//! control"): at each speed the largest torque of conventional angle control
//! ([`vr_control::drive::angles::best_angles`], the drive at steady state) beside the largest torque
//! a torque-sharing profile delivers ripple-free under the same bus
//! ([`vr_control::design::speed_scheduled`], the true bus peak `max |w dPhi/dx + r i|`, ohmic drop
//! included), and the base speed.

use serde::Serialize;
use vr_control::design::{speed_scheduled, SlpOptions};
use vr_control::drive::angles::{best_angles, AngleObjective, AngleSearch, AngleTarget, BestAngles, SteadyOptions};
use vr_control::{ControlError, Result};
use vr_core::{Magnetics, Motor};

/// How far the largest torque falls from its low-speed value at the base speed (a fraction).
pub const BASE_DROP: f64 = 0.02;

/// One speed of the envelope.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvelopePoint {
    /// Speed (rad/s or m/s).
    pub speed: f64,
    /// The largest mean torque of angle control (N·m or N).
    pub angle_control_max_torque: f64,
    /// Its turn-on (degrees).
    pub turn_on_deg: f64,
    /// Its turn-off (degrees).
    pub turn_off_deg: f64,
    /// Its chopping current (A); `None`: single pulse (the current never reaches the ceiling).
    pub current_a: Option<f64>,
    /// Its torque ripple (percent p-p of the mean).
    pub angle_control_ripple_pp_percent: f64,
    /// The largest torque a speed-scheduled torque-sharing profile delivers ripple-free under the
    /// bus (N·m or N); 0 where none does.
    pub ripple_free_max_torque: f64,
}

/// The envelope.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Envelope {
    /// One point per speed.
    pub points: Vec<EnvelopePoint>,
    /// The base speed: the speed at which angle control's largest torque has fallen [`BASE_DROP`]
    /// (2 %) below its value at the envelope's lowest speed (below it the current limit sets the
    /// torque, above it the bus), found by bisection between the envelope's speeds; `None` when it
    /// lies outside them (give a lowest speed below base speed).
    pub base_speed: Option<f64>,
}

/// The largest ripple-free torque of a speed-scheduled profile at `speed` under `bus` (N·m or N),
/// by bisection on the design's feasibility to `rel` of the motor's static ripple-free limit.
pub fn ripple_free_max_torque(motor: &Motor<Magnetics>, speed: f64, bus: f64, samples: usize, rel: f64) -> f64 {
    let top = motor.max_ripple_free_torque();
    let o = SlpOptions::default();
    let ok = |t: f64| speed_scheduled(motor, t, speed, bus, samples, &o).is_ok();
    if ok(top * (1.0 - 1e-6)) {
        return top * (1.0 - 1e-6);
    }
    let (mut lo, mut hi) = (0.0, top);
    while hi - lo > rel * top {
        let mid = 0.5 * (lo + hi);
        if ok(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

fn max_torque(motor: &Motor<Magnetics>, speed: f64, o: &SteadyOptions) -> Result<BestAngles> {
    best_angles(
        motor,
        speed,
        AngleTarget::MaxTorque { generating: false },
        AngleObjective::TorquePerAmp,
        o,
        AngleSearch::default(),
    )
}

/// The envelope at `speeds` (positive, increasing) under `o`'s bus; the ripple-free designs on
/// `samples` samples per step.
pub fn envelope(motor: &Motor<Magnetics>, speeds: &[f64], o: &SteadyOptions, samples: usize) -> Result<Envelope> {
    if speeds.is_empty()
        || speeds.iter().any(|w| !(w.is_finite() && *w > 0.0))
        || speeds.windows(2).any(|w| w[1] <= w[0])
    {
        return Err(ControlError::out_of_range(
            "speed",
            format!("{speeds:?}"),
            "increasing positive speeds (angle control turns forward)",
        ));
    }
    let mut points = Vec::with_capacity(speeds.len());
    for &w in speeds {
        let b = max_torque(motor, w, o)?;
        let s = &b.best.state;
        points.push(EnvelopePoint {
            speed: w,
            angle_control_max_torque: s.torque_mean,
            turn_on_deg: s.angles.turn_on_deg,
            turn_off_deg: s.angles.turn_off_deg,
            current_a: s.angles.current_a,
            angle_control_ripple_pp_percent: s.torque_ripple_pp_percent,
            ripple_free_max_torque: ripple_free_max_torque(motor, w, o.bus_voltage_v, samples, 5e-3),
        });
    }
    // The base speed: where the largest torque has fallen BASE_DROP below the lowest speed's, by
    // bisection between the two speeds of the envelope around it.
    let t0 = points[0].angle_control_max_torque;
    let below = |t: f64| t < (1.0 - BASE_DROP) * t0;
    let base_speed = match points.iter().position(|p| below(p.angle_control_max_torque)) {
        Some(0) | None => None,
        Some(k) => {
            let (mut lo, mut hi) = (speeds[k - 1], speeds[k]);
            for _ in 0..5 {
                let mid = 0.5 * (lo + hi);
                if below(max_torque(motor, mid, o)?.best.state.torque_mean) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            Some(0.5 * (lo + hi))
        }
    };
    Ok(Envelope { points, base_speed })
}

/// One point of an angle-control efficiency map (`vrd map --angle-control`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AngleMapPoint {
    /// Torque (N·m or N).
    pub torque: f64,
    /// Speed (rad/s or m/s).
    pub speed: f64,
    /// Angle control reaches the torque here.
    pub feasible: bool,
    /// Why not, when it does not.
    pub reason: String,
    /// The most efficient angles' turn-on (degrees).
    pub turn_on_deg: f64,
    /// Their turn-off (degrees).
    pub turn_off_deg: f64,
    /// Their chopping current (A); `None`: single pulse.
    pub current_a: Option<f64>,
    /// Efficiency (motoring `T w / (T w + losses)`).
    pub efficiency: f64,
    /// Copper + iron + converter loss (W).
    pub loss_w: f64,
    /// Copper loss (W).
    pub copper_loss_w: f64,
    /// Iron loss (W).
    pub iron_loss_w: f64,
    /// Converter loss (W).
    pub converter_loss_w: f64,
    /// Torque ripple (percent p-p of the mean).
    pub torque_ripple_pp_percent: f64,
    /// The copper loss of the speed-scheduled torque-sharing profile at the same point, where one
    /// delivers the torque ripple-free under the bus (W); `None` where none does.
    pub torque_sharing_loss_w: Option<f64>,
}

/// The angle-control map over `torques x speeds` (positive), in parallel: at each point the most
/// efficient angles ([`AngleObjective::Efficiency`], a lighter search: a 5 x 5 grid and 30 local
/// steps), and beside it the speed-scheduled profile's loss where it works.
pub fn angle_map(
    motor: &Motor<Magnetics>,
    torques: &[f64],
    speeds: &[f64],
    o: &SteadyOptions,
    samples: usize,
    each: &(dyn Fn() + Sync),
) -> Vec<AngleMapPoint> {
    use rayon::prelude::*;
    let jobs: Vec<(f64, f64)> = torques.iter().flat_map(|t| speeds.iter().map(move |w| (*t, *w))).collect();
    let search = AngleSearch { coarse: 5, max_local: 30, ..AngleSearch::default() };
    jobs.par_iter()
        .map(|&(t, w)| {
            let mut p = AngleMapPoint {
                torque: t,
                speed: w,
                feasible: false,
                reason: String::new(),
                turn_on_deg: f64::NAN,
                turn_off_deg: f64::NAN,
                current_a: None,
                efficiency: f64::NAN,
                loss_w: f64::NAN,
                copper_loss_w: f64::NAN,
                iron_loss_w: f64::NAN,
                converter_loss_w: f64::NAN,
                torque_ripple_pp_percent: f64::NAN,
                torque_sharing_loss_w: None,
            };
            if !(t > 0.0 && w > 0.0) {
                p.reason = "angle control maps motoring: positive torques and speeds".into();
                each();
                return p;
            }
            match best_angles(motor, w, AngleTarget::Torque(t), AngleObjective::Efficiency, o, search) {
                Ok(b) => {
                    let s = &b.best.state;
                    p.feasible = true;
                    p.turn_on_deg = s.angles.turn_on_deg;
                    p.turn_off_deg = s.angles.turn_off_deg;
                    p.current_a = s.angles.current_a;
                    p.efficiency = s.efficiency;
                    p.copper_loss_w = s.copper_loss_w;
                    p.iron_loss_w = s.iron_loss_w;
                    p.converter_loss_w = s.converter_loss_w;
                    p.loss_w = s.copper_loss_w + s.iron_loss_w + s.converter_loss_w;
                    p.torque_ripple_pp_percent = s.torque_ripple_pp_percent;
                }
                Err(e) => p.reason = e.to_string(),
            }
            let ts = crate::map::point_of(
                motor,
                vr_control::design::Strategy::SpeedScheduled,
                t,
                w,
                o.bus_voltage_v,
                samples,
            );
            if ts.feasible {
                p.torque_sharing_loss_w = Some(ts.mean_copper_loss_w);
            }
            each();
            p
        })
        .collect()
}
