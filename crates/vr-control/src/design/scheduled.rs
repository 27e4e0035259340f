//! Speed-scheduled profiles: the "combined approach" the paper leaves for future work.
//!
//! At a speed `w` and bus voltage `V`: minimum copper loss subject to the peak voltage
//! `w |Phi(n+1) - Phi(n-1)| / (2 period / N) <= V` (the optimizers bound twice the forward
//! difference, which implies it), the flux limit and ripple-free torque. In the squared fluxes this
//! is a convex problem (see `convex`): sequential SOCP with clarabel from the minimum-copper profile,
//! whose result is the global minimum for the separable models with non-negative `F`. The
//! minimum-copper profile itself is returned when it already fits under the bus; too high a speed for
//! even the minimum-peak-voltage profile is an error naming the voltage needed.

use core::cell::OnceCell;

use vr_core::{MagneticModel, Motor};

use super::convex::{min_loss_convex, SlopeBudget};
use super::voltage::{min_voltage_descent, min_voltage_with, slp, stopped_short, Peak};
use super::{Grid, SlpOptions};
use crate::profile::{Interpolation, ProfileTable, SampledProfile, ScheduledFeedforward, SpeedBlend};
use crate::{ControlError, Result};

const STRATEGY: &str = "speed-scheduled";

/// The speed-scheduled profile at `speed` under `bus_voltage_v`.
///
/// Candidates, the least lossy one that fits under the bus taken: the minimum-copper profile where
/// it fits; the convex minimum-loss problem from it; the best classic shape that fits (every shape at
/// every overlap and turn-on of a scan) and the minimum-loss problem from it; the minimum-peak-voltage
/// profile and the problem from it. So the result is never lossier than a classic shape that fits,
/// and an error ([`ControlError::BusTooLow`]) only where neither the voltage optimum nor any
/// classic shape fits. [`ScheduledDesigner`] designs one torque at many speeds, the same profiles.
pub fn speed_scheduled<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    samples: usize,
    options: &SlpOptions,
) -> Result<SampledProfile> {
    check_bus(bus_voltage_v)?;
    ScheduledDesigner::new(motor, torque, samples, options)?.design(speed, bus_voltage_v)
}

fn check_bus(bus_voltage_v: f64) -> Result<()> {
    if !(bus_voltage_v.is_finite() && bus_voltage_v > 0.0) {
        return Err(ControlError::out_of_range("bus_voltage_v", bus_voltage_v, "a positive voltage in V"));
    }
    Ok(())
}

/// A profile's bus peak at any speed from its speed-free parts: the central differences
/// `Phi(n+1) - Phi(n-1)` and the ohmic drops `r i(n)`; [`BusTerms::peak`] is [`peak_bus_voltage`]
/// to the bit (the same operations in the same order), without the model's current at each sample.
struct BusTerms {
    difference: Vec<f64>,
    drop_v: Vec<f64>,
    spacing2: f64,
}

impl BusTerms {
    fn of<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &[f64]) -> Self {
        let n = phi.len();
        let r = motor.resistance_ohm();
        BusTerms {
            difference: (0..n).map(|k| phi[(k + 1) % n] - phi[(k + n - 1) % n]).collect(),
            drop_v: (0..n).map(|k| r * motor.magnetics().current(grid.position(k), phi[k])).collect(),
            spacing2: 2.0 * grid.period / n as f64,
        }
    }
    fn peak(&self, speed: f64) -> f64 {
        self.difference.iter().zip(&self.drop_v).map(|(d, v)| (speed * d / self.spacing2 + v).abs()).fold(0.0, f64::max)
    }
}

/// The minimum-copper profile and what every speed asks of it.
struct Copper {
    profile: SampledProfile,
    bus: BusTerms,
}

/// The classic shapes of the scan, each with its shape, overlap and turn-on, its loss and bus terms.
struct Classics {
    meta: Vec<(super::ClassicShape, f64, f64)>,
    flux: Vec<Vec<f64>>,
    loss: Vec<f64>,
    bus: Vec<BusTerms>,
}

/// Speed-scheduled profiles at one torque and many speeds ([`ScheduledDesigner::design`]), each
/// exactly what [`speed_scheduled`] designs at that speed (bit for bit: `tests/it/map.rs`), with
/// the work that does not depend on the speed or the bus done once, when first needed:
///
/// - the minimum-copper profile (eqs. 21-25 take no speed) and its jump check (a design at twice
///   and four times the samples, asked at every speed above zero);
/// - the classic scan (about 900 shapes, which take no speed), each shape's copper loss and its
///   currents' ohmic drop: at a speed only its bus peak `max |w dPhi/dx + r i|` is evaluated, from
///   those parts;
/// - the minimum-peak-voltage profile (eqs. 29-36 minimize `max |dPhi/dx|`, which the speed only
///   scales), asked where nothing else fits.
///
/// What remains at each speed is its convex minimum-loss problems: their slope budget `(V - r i) /
/// w` mixes the speed and the ohmic drop, so no speed's optimum maps onto another's.
pub struct ScheduledDesigner<'a, M: MagneticModel> {
    motor: &'a Motor<M>,
    grid: Grid<'a>,
    torque: f64,
    samples: usize,
    options: SlpOptions,
    copper: OnceCell<Result<Copper>>,
    copper_jumps: OnceCell<Result<bool>>,
    classics: OnceCell<Classics>,
    voltage: OnceCell<Result<(SampledProfile, BusTerms)>>,
}

impl<'a, M: MagneticModel> ScheduledDesigner<'a, M> {
    /// A designer of `torque` on `samples` samples; the errors of the torque and the samples are
    /// [`speed_scheduled`]'s (the others come at [`ScheduledDesigner::design`]).
    pub fn new(motor: &'a Motor<M>, torque: f64, samples: usize, options: &SlpOptions) -> Result<Self> {
        let grid = Grid::new(motor, torque, 0.0, samples)?;
        // Min-copper's own first check on the same grid, named for this strategy (it used to come
        // from the copper design, naming min-copper).
        grid.check_feasible(STRATEGY, torque)?;
        Ok(ScheduledDesigner {
            motor,
            grid,
            torque,
            samples,
            options: *options,
            copper: OnceCell::new(),
            copper_jumps: OnceCell::new(),
            classics: OnceCell::new(),
            voltage: OnceCell::new(),
        })
    }

    fn copper(&self) -> Result<&Copper> {
        let made = self.copper.get_or_init(|| {
            let profile = super::min_copper(self.motor, self.torque, self.samples)?;
            let bus = BusTerms::of(self.motor, &self.grid, &profile.flux_wb);
            Ok(Copper { profile, bus })
        });
        made.as_ref().map_err(Clone::clone)
    }

    /// Whether the copper optimum jumps (its peak slope grows with the samples): it then fits at no
    /// speed above zero, whatever the grid says. Speed-free: min-copper takes no speed.
    fn copper_jumps(&self, copper: &SampledProfile) -> Result<bool> {
        let made = self.copper_jumps.get_or_init(|| {
            let point =
                super::DesignPoint { torque: self.torque, speed: 0.0, samples: self.samples, bus_voltage_v: None };
            super::has_jump(self.motor, super::Strategy::MinCopper, &point, copper)
        });
        made.clone()
    }

    fn classics(&self) -> &Classics {
        self.classics.get_or_init(|| {
            let (meta, flux): (Vec<_>, Vec<_>) = super::classic::scan(self.motor, &self.grid, self.torque)
                .into_iter()
                .map(|c| ((c.shape, c.overlap_fraction, c.turn_on), c.flux))
                .unzip();
            let loss = flux.iter().map(|p| super::mean_loss(self.motor, &self.grid, p)).collect();
            let bus = flux.iter().map(|p| BusTerms::of(self.motor, &self.grid, p)).collect();
            Classics { meta, flux, loss, bus }
        })
    }

    /// The minimum-peak-voltage profile (checked against the classic scan), labelled with speed zero.
    fn voltage(&self) -> Result<&(SampledProfile, BusTerms)> {
        let made = self.voltage.get_or_init(|| {
            let classics = &self.classics().flux;
            let v = min_voltage_with(self.motor, &self.grid, self.torque, 0.0, &self.options, classics)?;
            let bus = BusTerms::of(self.motor, &self.grid, &v.flux_wb);
            Ok((v, bus))
        });
        made.as_ref().map_err(Clone::clone)
    }

    /// The speed-scheduled profile at `speed` under `bus_voltage_v`: [`speed_scheduled`]'s, its
    /// errors included.
    pub fn design(&self, speed: f64, bus_voltage_v: f64) -> Result<SampledProfile> {
        check_bus(bus_voltage_v)?;
        if !(speed.is_finite() && speed >= 0.0) {
            return Err(ControlError::out_of_range("speed", speed, "a non-negative finite speed"));
        }
        let (motor, grid, torque, options) = (self.motor, &self.grid, self.torque, &self.options);
        let copper = self.copper()?;
        let bus_peak = |p: &[f64]| peak_bus_voltage(motor, grid, speed, p);
        // The copper optimum is the answer where it fits under the bus (it is the least lossy
        // profile of all, the bus aside); if it jumps it fits at no speed above zero.
        // (The jump check, three copper designs, only where the copper optimum fits on the grid.)
        if copper.bus.peak(speed) <= bus_voltage_v && !(speed != 0.0 && self.copper_jumps(&copper.profile)?) {
            return Ok(SampledProfile { strategy: STRATEGY.into(), design_speed: speed, ..copper.profile.clone() });
        }
        let loss = |p: &[f64]| super::mean_loss(motor, grid, p);
        let mut best: Option<Vec<f64>> = None;
        let consider = |p: Vec<f64>, best: &mut Option<Vec<f64>>| {
            if bus_peak(&p) <= bus_voltage_v && !matches!(best, Some(b) if loss(b) <= loss(&p)) {
                *best = Some(p);
            }
        };
        let from_copper = &copper.profile.flux_wb;
        // On a model whose torque is not linear in `Phi²` the minimum-loss problem is the scaled
        // one of `under_bus` (the same problem; the raw units cost a flux map many more
        // interior-point iterations).
        // (Where the copper optimum fits on the grid it jumps, and the scaled step from it can end
        // on it: the unscaled problem there, as before.)
        let copper_on_grid = copper.bus.peak(speed) <= bus_voltage_v;
        let fit = |start: &[f64]| -> Result<Option<Vec<f64>>> {
            if grid.linear_in_flux_squared() || copper_on_grid {
                fit_under_bus(motor, grid, start, torque, speed, bus_voltage_v, options)
            } else {
                Ok(super::under_bus::fit_from(motor, grid, start, torque, speed, bus_voltage_v, &FIT_MARGINS, 8))
            }
        };
        if let Some(phi) = fit(from_copper)? {
            consider(phi, &mut best);
        }
        // The classic shapes that fit: the least lossy one (the first of equals), and the
        // minimum-loss problem from it.
        let classics = self.classics();
        let classic = (0..classics.flux.len())
            .filter(|&k| classics.bus[k].peak(speed) <= bus_voltage_v)
            .min_by(|&a, &b| classics.loss[a].total_cmp(&classics.loss[b]));
        if let Some(k) = classic {
            let c = &classics.flux[k];
            if !matches!(&best, Some(b) if loss(b) <= classics.loss[k]) {
                if let Some(phi) = fit(c)? {
                    consider(phi, &mut best);
                }
                consider(c.clone(), &mut best);
            }
        }
        if !grid.linear_in_flux_squared() {
            return self.design_general(copper, best, speed, bus_voltage_v);
        }
        if let Some(phi) = best {
            return Ok(grid.profile(STRATEGY, torque, speed, phi));
        }
        // Nothing under the bus yet: the voltage optimum says how much is needed, and is the answer
        // itself (or the start of one) if it fits after all.
        let (voltage, voltage_bus) = self.voltage()?;
        let needed = voltage_bus.peak(speed);
        if needed > bus_voltage_v {
            return Err(ControlError::BusTooLow { bus_voltage_v, speed, needed_v: needed });
        }
        let mut best = None;
        if let Some(phi) = fit_under_bus(motor, grid, &voltage.flux_wb, torque, speed, bus_voltage_v, options)? {
            consider(phi, &mut best);
        }
        match best {
            Some(phi) if loss(&phi) <= loss(&voltage.flux_wb) => Ok(grid.profile(STRATEGY, torque, speed, phi)),
            _ => {
                let note = format!(
                    "the minimum-loss problem under the {bus_voltage_v} V bus found no better solution, so this is \
                     the minimum-peak-voltage profile ({needed:.1} V with the ohmic drop), not the least lossy one \
                     under the bus"
                );
                let mut notes = voltage.notes.clone();
                notes.push(note);
                Ok(SampledProfile { strategy: STRATEGY.into(), notes, design_speed: speed, ..voltage.clone() })
            }
        }
    }
}

impl<M: MagneticModel> ScheduledDesigner<'_, M> {
    /// [`ScheduledDesigner::design`] on a model whose torque is not linear in `Phi²` (a flux map):
    /// from the least lossy of what `found` (the minimum-loss problems' best), the classic scan and
    /// its refinement about its best shapes (`under_bus::refined_classic`) give under the bus (the
    /// minimum-peak-voltage profile where none fits), the feasible trust-region descent of
    /// `under_bus`, every iterate under the bus.
    fn design_general(
        &self,
        copper: &Copper,
        found: Option<Vec<f64>>,
        speed: f64,
        bus_voltage_v: f64,
    ) -> Result<SampledProfile> {
        let (motor, grid, torque) = (self.motor, &self.grid, self.torque);
        let classics = self.classics();
        let fitting = (0..classics.flux.len())
            .filter(|&k| classics.bus[k].peak(speed) <= bus_voltage_v)
            .min_by(|&a, &b| classics.loss[a].total_cmp(&classics.loss[b]));
        // The scan refined about each family's best shapes: it may fit where none of the scan
        // does, or with less loss.
        let scanned: Vec<super::under_bus::Scanned> = (0..classics.flux.len())
            .map(|k| super::under_bus::Scanned {
                shape: classics.meta[k].0,
                overlap_fraction: classics.meta[k].1,
                turn_on: classics.meta[k].2,
                flux: &classics.flux[k],
                loss: classics.loss[k],
                bus: classics.bus[k].peak(speed),
            })
            .collect();
        let refined =
            super::under_bus::refined_classic(motor, grid, torque, speed, bus_voltage_v, &scanned).map(|(phi, _)| phi);
        let loss = |p: &[f64]| super::mean_loss(motor, grid, p);
        let start = [found, fitting.map(|k| classics.flux[k].clone()), refined]
            .into_iter()
            .flatten()
            .min_by(|a, b| loss(a).total_cmp(&loss(b)));
        let (start, notes) = match start {
            Some(c) => (c, Vec::new()),
            None => {
                let (voltage, voltage_bus) = self.voltage()?;
                let needed = voltage_bus.peak(speed);
                if needed > bus_voltage_v {
                    return Err(ControlError::BusTooLow { bus_voltage_v, speed, needed_v: needed });
                }
                (voltage.flux_wb.clone(), voltage.notes.clone())
            }
        };
        // No blend toward a copper optimum that fits on the grid here: it was not the answer, so it
        // jumps (unbounded back-EMF between the samples), and the blends nearest it share the jump.
        let blend_to = (copper.bus.peak(speed) > bus_voltage_v).then_some(copper.profile.flux_wb.as_slice());
        let phi = super::under_bus::least_loss_from(motor, grid, blend_to, &start, torque, speed, bus_voltage_v);
        let notes = if phi == start { notes } else { Vec::new() };
        Ok(SampledProfile { notes, ..grid.profile(STRATEGY, torque, speed, phi) })
    }
}

/// The least lossy profile under the bus from `start`, the ohmic drop included: the drop `r i` of
/// the iterate sets each step's budget; re-solved with the currents of every solution so far (the
/// largest for rises, the smallest for falls) until the profile itself fits. The solver meets its
/// cones to about 1e-6 of the slope (less when it ends `AlmostSolved`): aim that much below the
/// bus, and further if needed. `None` when no solution under the bus was found.
fn fit_under_bus<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    options: &SlpOptions,
) -> Result<Option<Vec<f64>>> {
    fit_under_bus_with(motor, grid, start, torque, speed, bus_voltage_v, options, &FIT_MARGINS, 8, false)
}

/// The margins below the bus [`fit_under_bus`] aims at in turn.
const FIT_MARGINS: [f64; 3] = [1e-5, 1e-4, 1e-3];

/// [`fit_under_bus`] with the margins below the bus to try and the rounds of currents per margin;
/// `scaled`: each round's problem solved by [`super::under_bus::min_loss_scaled`] (the same problem,
/// its QPs of order one) instead of [`min_loss_convex`] (raw units).
#[allow(clippy::too_many_arguments)]
fn fit_under_bus_with<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    options: &SlpOptions,
    margins: &[f64],
    rounds: usize,
    scaled: bool,
) -> Result<Option<Vec<f64>>> {
    for &margin in margins {
        let mut hi = currents(motor, grid, start);
        let mut lo = hi.clone();
        let mut from = start.to_vec();
        for _ in 0..rounds {
            let Some(budget) = budget(motor, grid, speed, bus_voltage_v * (1.0 - margin), &hi, &lo) else {
                break;
            };
            let aim = bus_voltage_v * (1.0 - margin);
            let solved = if scaled {
                super::under_bus::min_loss_scaled(
                    motor,
                    grid,
                    &from,
                    torque,
                    speed,
                    aim,
                    (&hi, &lo),
                    options.max_iterations,
                )
            } else {
                min_loss_convex(motor, grid, &from, torque, &budget, options.max_iterations, STRATEGY)?
            };
            let Some(phi) = solved else { break };
            if peak_bus_voltage(motor, grid, speed, &phi) <= bus_voltage_v {
                return Ok(Some(phi));
            }
            for (n, i) in currents(motor, grid, &phi).into_iter().enumerate() {
                hi[n] = hi[n].max(i);
                lo[n] = lo[n].min(i);
            }
            from = phi;
        }
    }
    Ok(None)
}

/// The smallest true bus peak `max |w dPhi/dx + r i|` at `speed`, and the least lossy profile there
/// ([`crate::design::Strategy::MinBusVoltage`]): a sequential LP on the bus peak itself, from the
/// best of the paper's voltage optimum and every classic shape of the scan, then the least lossy
/// profile within 0.1 % of that peak (the speed-scheduled problem there). Never above any of those
/// starts' bus peak.
pub fn min_bus_voltage<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    samples: usize,
    options: &SlpOptions,
) -> Result<SampledProfile> {
    const NAME: &str = "min-bus-voltage";
    let grid = Grid::new(motor, torque, speed, samples)?;
    let classics = super::classic::candidates(motor, &grid, torque);
    // Min-voltage is only a start here (the bus LPs reshape it): its descent alone, without the
    // second start, the bisection and the loss polish, which the bus LPs would undo.
    let voltage = min_voltage_descent(motor, &grid, torque, speed, options)?;
    let bus_peak = |p: &[f64]| peak_bus_voltage(motor, &grid, speed, p);
    let start = classics
        .iter()
        .chain([&voltage])
        .min_by(|a, b| bus_peak(a).total_cmp(&bus_peak(b)))
        .unwrap_or(&voltage)
        .clone();
    let lim = grid.flux_limit;
    // The bus LP's rows are linearized in both the slope and the ohmic drop: its steps are short
    // and the last of 200 gain about 1 % of the peak on the 8/6 flux map (13.94 V after 40, 13.80 V
    // after 200). Where 40 of them stop short, or 6 in a row crawl (`voltage::descent`'s `crawl`),
    // the sequential QP in the fluxes (`bus_sqp`: the slopes exact, the Lagrangian's curvature, a
    // second-order correction) goes on from their result, and the note below says
    // what is left if it stops short too.
    let bus_options = SlpOptions { max_iterations: options.max_iterations.min(BUS_ITERATIONS), ..*options };
    let mut run = slp(motor, &grid, start.clone(), torque, Peak::Bus { speed }, &bus_options, 0.01 * lim);
    if run.short.is_some() {
        let sqp_options = SlpOptions { max_iterations: options.max_iterations.min(SQP_ITERATIONS), ..*options };
        let more = super::bus_sqp::sqp(motor, &grid, run.phi.clone(), torque, speed, &sqp_options, 0.01 * lim);
        // The QP goes on from the LPs' result and ends no higher in the peak it descends (both ends
        // of every step); the contract's central-difference peak may still end a little higher, so
        // the lower of the two profiles by that peak is kept, and the note is the QP's: where it
        // converged, the descent did.
        let short = more.short;
        let phi = if bus_peak(&more.phi) <= bus_peak(&run.phi) { more.phi } else { run.phi };
        run = super::voltage::Slp { phi, short };
    }
    let mut phi = if bus_peak(&run.phi) <= bus_peak(&start) { run.phi } else { start };
    let mut notes = Vec::new();
    if let Some(why) = run.short {
        notes.push(stopped_short(NAME, samples, &why));
    }
    // The least lossy profile at (nearly) that peak.
    let peak = bus_peak(&phi);
    let polish = SlpOptions { max_iterations: options.max_iterations.min(POLISH_ITERATIONS), ..*options };
    // One margin, three rounds of currents: a polish that does not fit at once is not worth more.
    let polished =
        fit_under_bus_with(motor, &grid, &phi, torque, speed, peak * (1.0 + 1e-3), &polish, &[1e-4], 3, true)?;
    if let Some(p) = polished {
        if super::mean_loss(motor, &grid, &p) < super::mean_loss(motor, &grid, &phi) {
            phi = p;
        }
    }
    Ok(SampledProfile { notes, ..grid.profile(NAME, torque, speed, phi) })
}

/// Most LPs of min-bus-voltage's descent, QPs of the sequential QP after it, and QPs per round of
/// its loss polish.
const BUS_ITERATIONS: usize = 40;
const SQP_ITERATIONS: usize = 60;
const POLISH_ITERATIONS: usize = 10;

/// Phase current at each sample of a profile (A).
fn currents<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &[f64]) -> Vec<f64> {
    phi.iter().enumerate().map(|(n, f)| motor.magnetics().current(grid.position(n), *f)).collect()
}

/// The inverter's peak, `max_n |w (Phi(n+1) - Phi(n-1)) / (2 spacing) + r i(n)|` (V).
pub(crate) fn peak_bus_voltage<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, speed: f64, phi: &[f64]) -> f64 {
    let n = phi.len();
    let spacing2 = 2.0 * grid.period / n as f64;
    let r = motor.resistance_ohm();
    (0..n)
        .map(|k| {
            let d = phi[(k + 1) % n] - phi[(k + n - 1) % n];
            (speed * d / spacing2 + r * motor.magnetics().current(grid.position(k), phi[k])).abs()
        })
        .fold(0.0, f64::max)
}

/// Each step's rise and fall under the bus `v`, the ohmic drop of currents `hi` (rises) and `lo`
/// (falls); `None` when the drop alone uses the bus up somewhere.
fn budget<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    speed: f64,
    v: f64,
    hi: &[f64],
    lo: &[f64],
) -> Option<SlopeBudget> {
    let n = hi.len();
    let spacing = grid.period / n as f64;
    let r = motor.resistance_ohm();
    let w = speed.abs().max(1e-300);
    let mut b = SlopeBudget { up: vec![0.0; n], down: vec![0.0; n] };
    for k in 0..n {
        let (i_hi, i_lo) = (hi[k].max(hi[(k + 1) % n]), lo[k].min(lo[(k + 1) % n]));
        b.up[k] = (v - r * i_hi) * spacing / w;
        b.down[k] = (v + r * i_lo) * spacing / w;
        if !(b.up[k] > 0.0 && b.down[k] > 0.0) {
            return None;
        }
    }
    Some(b)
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
        check_bus(bus_voltage_v)?;
        let designer = ScheduledDesigner::new(motor, torque, samples, options)?;
        for &w in speeds {
            match designer.design(w, bus_voltage_v) {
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
