//! The classic torque-sharing functions (Xue, Cheng and Ho, IEEE TPE 2009) as baselines.
//!
//! Each phase's share `f(x)` of the torque rises from 0 to 1 over the overlap `ov` from its turn-on
//! position, stays at 1 for one phase shift less the overlap, and falls back over the overlap while the
//! next phase rises, so that the shares always add up to one. The flux follows from
//! `T_j = Phi_j² h(x_j)`: `Phi = sqrt(f T~ / h)`; for any other model, by inverting the model's own
//! phase torque `T(x, Phi) = f T~`. Shapes of the rise `f(u)`, `u ∈ [0, 1]`: linear
//! `u`; cubic `3u² - 2u³`; sinusoidal `(1 - cos πu)/2`; exponential `(1 - e^{-5u²}) / (1 - e^{-5})`
//! (normalized to reach 1). The fall is `1 - f`.

use vr_core::{MagneticModel, Motor};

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
    let on = match options.turn_on {
        Some(v) if v.is_finite() => v,
        Some(v) => return Err(ControlError::out_of_range("turn_on", v, "a finite position")),
        None => best_turn_on(motor, grid.period, grid.p, options.overlap_fraction),
    };
    match shaped(&grid, shape, options.overlap_fraction, on, torque, None) {
        Ok(phi) => Ok(grid.profile(name, torque, 0.0, phi)),
        Err((largest, x)) => Err(ControlError::InfeasibleTorque {
            strategy: name.into(),
            requested: torque,
            largest_feasible: largest.max(0.0),
            reason: if largest > 0.0 {
                format!("a conducting phase reaches its flux or current limit at x = {x:.6}")
            } else {
                format!("the conduction window reaches x = {x:.6} where the phase gives no positive torque")
            },
        }),
    }
}

/// Share of the torque of a phase at phase-local position `x`: rises over the overlap `ov` from
/// `on`, 1 for one phase shift less the overlap, falls over the overlap.
fn share(shape: ClassicShape, period: f64, shift: f64, ov: f64, on: f64, x: f64) -> f64 {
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
}

/// The turn-on whose conduction window `[on, on + shift + ov]` has the largest smallest torque
/// capacity (the phase's torque at its flux cap).
fn best_turn_on<M: MagneticModel>(motor: &Motor<M>, period: f64, phases: usize, overlap_fraction: f64) -> f64 {
    let shift = period / phases as f64;
    let ov = overlap_fraction * shift;
    let cands = 720;
    (0..cands)
        .map(|c| c as f64 * period / cands as f64)
        .map(|on| {
            let worst = (0..=64)
                .map(|k| {
                    let x = on + (shift + ov) * k as f64 / 64.0;
                    motor.magnetics().torque(x, motor.flux_cap(x))
                })
                .fold(f64::INFINITY, f64::min);
            (on, worst)
        })
        .fold((0.0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a })
        .0
}

/// The fluxes of a classic shape on `grid`: each sample's torque share inverted through the
/// model's own torque (a whole share from `full`, the flux of the whole torque at every sample,
/// when given: the same inversion, made once for many shapes). `Err((largest feasible torque,
/// where))` when a conducting phase cannot carry its share.
fn shaped(
    grid: &Grid,
    shape: ClassicShape,
    overlap_fraction: f64,
    on: f64,
    torque: f64,
    full: Option<&[f64]>,
) -> core::result::Result<Vec<f64>, (f64, f64)> {
    let shift = grid.period / grid.p as f64;
    let ov = overlap_fraction * shift;
    let mut largest = f64::INFINITY;
    let mut worst_x = 0.0;
    let mut shares = vec![0.0; grid.n];
    for (n, s) in shares.iter_mut().enumerate() {
        let x = grid.position(n);
        *s = share(shape, grid.period, shift, ov, on, x);
        if *s <= 1e-9 {
            // The very edge of the conduction window: no torque asked.
            *s = 0.0;
            continue;
        }
        let l = grid.capacity[n].max(0.0) / *s;
        if l < largest {
            largest = l;
            worst_x = x;
        }
    }
    if torque > largest {
        return Err((largest, worst_x));
    }
    let flux = |n: usize, s: f64| match full {
        Some(full) if s == 1.0 => full[n],
        _ => grid.flux_for(n, s * torque),
    };
    Ok(shares.iter().enumerate().map(|(n, s)| if *s > 0.0 { flux(n, *s) } else { 0.0 }).collect())
}

/// The flux of the whole `torque` at every sample of `grid` where a phase can carry it (`NaN`
/// elsewhere): what [`shape_on`] and the scan take for a share of one.
pub(crate) fn whole_shares(grid: &Grid, torque: f64) -> Vec<f64> {
    (0..grid.n).map(|n| if torque <= grid.capacity[n] { grid.flux_for(n, torque) } else { f64::NAN }).collect()
}

/// Every classic shape at every overlap and turn-on of a scan (the overlaps 0.1 to 1 of the phase
/// shift, 24 turn-ons per step and each overlap's best turn-on), where it carries `torque`: the
/// baselines the voltage-limited designs start from and are checked against.
pub(crate) fn candidates<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, torque: f64) -> Vec<Vec<f64>> {
    scan(motor, grid, torque).into_iter().map(|c| c.flux).collect()
}

/// One classic shape of the scan: its shape, overlap (fraction of the phase shift), turn-on and fluxes.
pub(crate) struct Candidate {
    pub shape: ClassicShape,
    pub overlap_fraction: f64,
    pub turn_on: f64,
    pub flux: Vec<f64>,
}

/// The fluxes on `grid` of `shape` at `overlap_fraction` (in `(0, 1]`) and turn-on `turn_on`
/// carrying `torque`, as [`classic`] makes them on a grid of the same samples (`full` is
/// [`whole_shares`] of `torque`); `None` where a conducting phase cannot carry its share.
pub(crate) fn shape_on(
    grid: &Grid,
    shape: ClassicShape,
    overlap_fraction: f64,
    turn_on: f64,
    torque: f64,
    full: &[f64],
) -> Option<Vec<f64>> {
    shaped(grid, shape, overlap_fraction, turn_on, torque, Some(full)).ok()
}

/// What the best classic shape of a scan is best at ([`best_classic`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClassicObjective {
    /// The least back-EMF peak `w max |dPhi/dx|` (what min-voltage minimizes).
    BackEmf,
    /// The least bus peak `max |w dPhi/dx + r i|` (what min-bus-voltage minimizes).
    BusPeak,
    /// The least copper loss among the shapes whose bus peak fits under this bus (V) (what
    /// speed-scheduled minimizes).
    LossUnderBus(f64),
}

/// The best classic shape of the scan the voltage-limited designs are checked against (every
/// shape at the overlaps 0.1 to 1 of the phase shift and 25 turn-ons each) at `torque` and `speed`
/// on `samples` samples, by `objective`; `None` when no shape carries the torque (or, for
/// [`ClassicObjective::LossUnderBus`], fits under the bus). Its note names the shape's overlap and
/// turn-on; [`classic`] with the shape and options returned gives the same profile.
pub fn best_classic<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    samples: usize,
    objective: ClassicObjective,
) -> Result<Option<(SampledProfile, ClassicShape, ClassicOptions)>> {
    let grid = Grid::new(motor, torque, speed, samples)?;
    let all = scan(motor, &grid, torque);
    let bus = |p: &[f64]| super::scheduled::peak_bus_voltage(motor, &grid, speed, p);
    let loss = |p: &[f64]| super::mean_loss(motor, &grid, p);
    let cost = |c: &Candidate| -> f64 {
        match objective {
            ClassicObjective::BackEmf => super::voltage::central_difference(&c.flux),
            ClassicObjective::BusPeak => bus(&c.flux),
            ClassicObjective::LossUnderBus(v) if bus(&c.flux) <= v => loss(&c.flux),
            ClassicObjective::LossUnderBus(_) => f64::INFINITY,
        }
    };
    let mut ranked: Vec<(f64, Candidate)> =
        all.into_iter().map(|c| (cost(&c), c)).filter(|(v, _)| v.is_finite()).collect();
    // Stable: the first of equals, as before.
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    // A shape whose share leaves zero with a non-zero slope where the phase gives torque (linear
    // ramps, the exponential's fall) has a square-root edge: its grid peak is finite, often the
    // least of the scan, but it grows with the samples, and the figures call it unbounded (the
    // same check: the shape on twice, then four times the samples). Above speed zero the best is
    // the best shape whose peak is bounded.
    let refined = RefinedGrids::new(motor, torque, samples);
    let mut best = None;
    for (_, c) in ranked {
        if speed == 0.0 || !refined.jumps(&grid, &c)? {
            best = Some(c);
            break;
        }
    }
    Ok(best.map(|c| {
        let name = super::Strategy::Classic(c.shape).cli_name();
        let mut p = grid.profile(name, torque, speed, c.flux);
        p.notes.push(format!(
            "the best classic shape of the scan: {name} at an overlap of {} of the phase shift, turn-on {:.6}",
            c.overlap_fraction, c.turn_on
        ));
        (p, c.shape, ClassicOptions { turn_on: Some(c.turn_on), overlap_fraction: c.overlap_fraction })
    }))
}

/// A finer grid and the flux of the whole torque at each of its samples ([`whole_shares`]).
type Refined<'a> = (Grid<'a>, Vec<f64>);

/// The grids of twice and four times the samples (made when first needed) on which a shape of
/// the scan is made again to see whether its peak slope grows ([`super::has_jump`]'s test).
struct RefinedGrids<'a, M: MagneticModel> {
    motor: &'a Motor<M>,
    torque: f64,
    samples: usize,
    grids: core::cell::OnceCell<Result<Vec<Refined<'a>>>>,
}

impl<'a, M: MagneticModel> RefinedGrids<'a, M> {
    fn new(motor: &'a Motor<M>, torque: f64, samples: usize) -> Self {
        RefinedGrids { motor, torque, samples, grids: core::cell::OnceCell::new() }
    }

    /// Whether `c` (on `grid`) has a jump or a square-root edge: its peak slope grows by 20 % or
    /// more at both refinements, as [`super::jumps`] says of the same shape made by [`classic`] on
    /// twice and four times the samples (the fluxes are the same: [`shape_on`]).
    fn jumps(&self, grid: &Grid, c: &Candidate) -> Result<bool> {
        let grids = self
            .grids
            .get_or_init(|| {
                let make = |k: usize| -> Result<Refined<'a>> {
                    let g = Grid::new(self.motor, self.torque, 0.0, k * self.samples)?;
                    let full = whole_shares(&g, self.torque);
                    Ok((g, full))
                };
                // Past the largest grid, the first refinement decides (as `has_jump` does).
                [2, 4].into_iter().filter(|k| k * self.samples <= super::MAX_SAMPLES).map(make).collect()
            })
            .as_ref()
            .map_err(Clone::clone)?;
        let slope = |g: &Grid, phi: &[f64]| super::voltage::central_difference(phi) * g.n as f64 / (2.0 * g.period);
        let mut last = slope(grid, &c.flux);
        for (g, full) in grids {
            let Some(phi) = shape_on(g, c.shape, c.overlap_fraction, c.turn_on, self.torque, full) else {
                // It does not carry the torque on the finer grid: not a shape to report.
                return Ok(true);
            };
            let s = slope(g, &phi);
            if !super::slope_grows(last, s) {
                return Ok(false);
            }
            last = s;
        }
        Ok(true)
    }
}

/// The scan of [`candidates`], each with its shape, overlap and turn-on.
pub(crate) fn scan<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, torque: f64) -> Vec<Candidate> {
    const OVERLAPS: [f64; 9] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0];
    const TURN_ONS: usize = 24;
    let mut out = Vec::new();
    let full = whole_shares(grid, torque);
    for ov in OVERLAPS {
        let ons = (0..TURN_ONS).map(|c| c as f64 * grid.period / TURN_ONS as f64).chain([best_turn_on(
            motor,
            grid.period,
            grid.p,
            ov,
        )]);
        for on in ons {
            for shape in
                [ClassicShape::Linear, ClassicShape::Cubic, ClassicShape::Sinusoidal, ClassicShape::Exponential]
            {
                if let Ok(flux) = shaped(grid, shape, ov, on, torque, Some(&full)) {
                    out.push(Candidate { shape, overlap_fraction: ov, turn_on: on, flux });
                }
            }
        }
    }
    out
}
