//! Angle control at steady state, on the drive itself: the figures of one point (angles, current,
//! speed, bus) over a whole tooth period after the start-up has died out, and the search for the best
//! angles at a torque and speed.

use std::time::Instant;

use serde::Serialize;
pub use vr_core::IronLoss;
use vr_core::{MagneticModel, Motor};

use super::{ceiling_current, AngleFeedforward, Angles};
use crate::drive::loops::{Bridge, Chopping, HysteresisCurrent, Inverter};
use crate::drive::sim::Load;
use crate::drive::DriveBuilder;
use crate::{ControlError, Result};

/// Losses beside the copper's: iron (optional) and the converter's.
///
/// Converter: each phase of the asymmetric half bridge conducts through two switches at `+V`, a
/// switch and a diode when freewheeling (`0`), two diodes at `-V`; each device drops a constant
/// voltage while it carries the phase current, and each change of state costs
/// `switching_energy_j_per_a` times the current switched. The drops are small beside the bus and
/// are counted as losses only, not fed back into the simulated phase voltages.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Losses {
    /// Iron loss law ([`IronLoss`], the motor file's `iron_loss`), if the motor has one.
    pub iron: Option<IronLoss>,
    /// Forward drop of a switch (V).
    pub switch_drop_v: f64,
    /// Forward drop of a diode (V).
    pub diode_drop_v: f64,
    /// Switching energy per transition per ampere switched (J/A).
    pub switching_energy_j_per_a: f64,
}

/// How a steady-state point is simulated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteadyOptions {
    /// Bus voltage (V).
    pub bus_voltage_v: f64,
    /// Hard or soft chopping.
    pub chopping: Chopping,
    /// Half-width of the hysteresis band (A); `None`: 2 % of the current limit (without one, of the
    /// least current that reaches the flux limit, the aligned position's).
    pub band_a: Option<f64>,
    /// Sample rate of the loop (Hz), one RK4 step per sample; `None`: 2000 samples per tooth period
    /// at the speed, within 20 kHz to 1 MHz.
    pub sample_rate_hz: Option<f64>,
    /// Losses beside the copper's.
    pub losses: Losses,
    /// Most tooth periods simulated (the start-up included).
    pub max_periods: usize,
    /// Steady when two successive tooth periods' mean torques agree to this fraction.
    pub tolerance: f64,
}

impl SteadyOptions {
    /// Hard chopping on `bus_voltage_v`, the default band and rate, no losses beside the copper's, at
    /// most 10 periods, 0.2 %.
    pub fn new(bus_voltage_v: f64) -> Self {
        SteadyOptions {
            bus_voltage_v,
            chopping: Chopping::Hard,
            band_a: None,
            sample_rate_hz: None,
            losses: Losses::default(),
            max_periods: 10,
            tolerance: 2e-3,
        }
    }
    /// The band on `motor` (A).
    pub fn band<M: MagneticModel>(&self, motor: &Motor<M>) -> f64 {
        self.band_a.unwrap_or_else(|| {
            // 2 % of the current limit, or of the least current that reaches the flux limit.
            let typical = motor.current_limit_a().unwrap_or_else(|| {
                let n = 72;
                (0..n)
                    .map(|k| {
                        motor.magnetics().current(k as f64 * motor.period() / n as f64, motor.flux_limit_wb()).abs()
                    })
                    .fold(f64::INFINITY, f64::min)
            });
            0.02 * typical
        })
    }
    /// The loop's rate at `speed` (Hz).
    pub fn rate<M: MagneticModel>(&self, motor: &Motor<M>, speed: f64) -> f64 {
        self.sample_rate_hz.unwrap_or_else(|| (2000.0 * speed.abs() / motor.period()).clamp(2e4, 1e6))
    }
}

/// The figures of angle control at one point, over the last simulated tooth period.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SteadyState {
    /// The angles and the current asked for.
    pub angles: Angles,
    /// True when the current never reached the set point less the band: single pulse in effect.
    pub single_pulse: bool,
    /// Hysteresis band assumed (A).
    pub band_a: f64,
    /// Hard or soft.
    pub chopping: Chopping,
    /// Loop rate (Hz).
    pub sample_rate_hz: f64,
    /// Speed (rad/s or m/s).
    pub speed: f64,
    /// Mean torque (N·m or N).
    pub torque_mean: f64,
    /// `100 (max T - min T) / |mean T|` over the period.
    pub torque_ripple_pp_percent: f64,
    /// Each phase's RMS current over the period, the largest over the phases (A).
    pub rms_current_a: f64,
    /// Largest phase current (A).
    pub peak_current_a: f64,
    /// `r Σ_j mean i_j²` (W).
    pub copper_loss_w: f64,
    /// Iron loss ([`IronLoss`]; 0 without coefficients) (W).
    pub iron_loss_w: f64,
    /// Converter loss ([`Losses`]) (W).
    pub converter_loss_w: f64,
    /// `T w` (W): positive motoring, negative generating.
    pub mechanical_power_w: f64,
    /// Motoring: `T w / (T w + losses)`; generating: `(|T w| - losses) / |T w|`.
    pub efficiency: f64,
    /// The drive's energy audit over the whole run (percent).
    pub energy_residual_percent: f64,
    /// Tooth periods simulated.
    pub periods: usize,
    /// False when the mean torque still changed by more than the tolerance at the last period.
    pub converged: bool,
    /// The drive's warnings.
    pub warnings: Vec<String>,
}

/// Angle control at `angles` and constant `speed` (positive) on `motor`, in the drive (the same
/// feedforward, hysteresis loop, asymmetric half bridge and plant as `vrd simulate`), until two
/// tooth periods agree; the figures of the last.
pub fn steady_state<M>(motor: &Motor<M>, angles: Angles, speed: f64, o: &SteadyOptions) -> Result<SteadyState>
where
    M: MagneticModel + Clone + Send + Sync + 'static,
{
    if !(speed.is_finite() && speed > 0.0) {
        return Err(ControlError::out_of_range(
            "speed",
            speed,
            "a positive speed (angle control is defined turning forward)",
        ));
    }
    if let Some(iron) = &o.losses.iron {
        iron.check()?;
    }
    let band = o.band(motor);
    let rate = o.rate(motor, speed);
    let n = ((motor.period() / speed) * rate).round().max(20.0) as usize;
    let periods_max = o.max_periods.max(2);
    let ff = AngleFeedforward::fixed(motor.clone(), angles, band)?;
    let ceiling = ceiling_current(motor, band);
    let mut drive = DriveBuilder::new(motor.clone())
        .feedforward(Box::new(ff))
        .inner_loop(Box::new(HysteresisCurrent::new(rate, band).with_chopping(o.chopping)))
        .inverter(Inverter { bus_voltage_v: o.bus_voltage_v, bridge: Bridge::AsymmetricHalfBridge })
        .load(Load::ConstantSpeed { speed })
        .step_s(1.0 / rate)
        .duration_s((periods_max * n) as f64 / rate)
        .build()?;
    let p = motor.n_phases();
    let mut run = drive.start(None)?;
    let (mut torque, mut current, mut flux, mut volt) =
        (vec![0.0; n], vec![0.0; n * p], vec![0.0; n * p], vec![0.0; n * p]);
    let mut prev = f64::NAN;
    let mut k = 0;
    let mut converged = false;
    while k < periods_max {
        for s in 0..n {
            run.step_period()?;
            let st = run.state();
            torque[s] = st.torque;
            current[s * p..(s + 1) * p].copy_from_slice(st.current_a);
            flux[s * p..(s + 1) * p].copy_from_slice(st.flux_wb);
            volt[s * p..(s + 1) * p].copy_from_slice(st.voltage_v);
        }
        k += 1;
        let mean = torque.iter().sum::<f64>() / n as f64;
        if k >= 2 && (mean - prev).abs() <= o.tolerance * mean.abs().max(prev.abs()) + 1e-12 {
            converged = true;
            break;
        }
        prev = mean;
    }
    let summary = run.summary();
    let dt = 1.0 / rate;
    let span = n as f64 * dt;
    let mean = torque.iter().sum::<f64>() / n as f64;
    let (tmax, tmin) = torque.iter().fold((f64::MIN, f64::MAX), |(a, b), t| (a.max(*t), b.min(*t)));
    let r = motor.resistance_ohm();
    let mut rms: f64 = 0.0;
    let mut cu = 0.0;
    let mut fe = 0.0;
    let mut conv = 0.0;
    let mut peak: f64 = 0.0;
    let l = o.losses;
    let bus = o.bus_voltage_v;
    for j in 0..p {
        let i2 = (0..n).map(|s| current[s * p + j].powi(2)).sum::<f64>() / n as f64;
        rms = rms.max(i2.sqrt());
        cu += r * i2;
        peak = (0..n).fold(peak, |m, s| m.max(current[s * p + j].abs()));
        if let Some(iron) = l.iron {
            let (fmax, fmin) =
                (0..n).map(|s| flux[s * p + j]).fold((f64::MIN, f64::MAX), |(a, b), f| (a.max(f), b.min(f)));
            let hyst = iron.hysteresis_j_per_wb_beta * (fmax - fmin).max(0.0).powf(iron.beta) / span;
            let eddy = iron.eddy_w_per_v2
                * (0..n).map(|s| (flux[((s + 1) % n) * p + j] - flux[s * p + j]).powi(2)).sum::<f64>()
                / (dt * span);
            fe += hyst + eddy;
        }
        // The converter: the state of each sample from the voltage applied over it.
        let state = |v: f64| {
            if v > 0.5 * bus {
                1
            } else if v < -0.5 * bus {
                -1
            } else {
                0
            }
        };
        let mut e = 0.0;
        for s in 0..n {
            let i = current[s * p + j].abs();
            let v = volt[s * p + j];
            let drop = match state(v) {
                1 => 2.0 * l.switch_drop_v,
                -1 => 2.0 * l.diode_drop_v,
                _ => l.switch_drop_v + l.diode_drop_v,
            };
            if i > 0.0 {
                e += drop * i * dt;
                let before = volt[((s + n - 1) % n) * p + j];
                if state(before) != state(v) {
                    e += l.switching_energy_j_per_a * i;
                }
            }
        }
        conv += e / span;
    }
    let pm = mean * speed;
    let losses = cu + fe + conv;
    let efficiency = if pm > 0.0 {
        pm / (pm + losses)
    } else if pm < 0.0 {
        (-pm - losses) / -pm
    } else {
        0.0
    };
    let single_pulse = match angles.current_a {
        Some(i) => peak < i - band,
        None => peak < ceiling,
    };
    Ok(SteadyState {
        angles,
        single_pulse,
        band_a: band,
        chopping: o.chopping,
        sample_rate_hz: rate,
        speed,
        torque_mean: mean,
        torque_ripple_pp_percent: if mean != 0.0 { 100.0 * (tmax - tmin) / mean.abs() } else { f64::NAN },
        rms_current_a: rms,
        peak_current_a: peak,
        copper_loss_w: cu,
        iron_loss_w: fe,
        converter_loss_w: conv,
        mechanical_power_w: pm,
        efficiency,
        energy_residual_percent: summary.energy_residual_percent,
        periods: k,
        converged,
        warnings: summary.warnings,
    })
}

/// What `vrd angles` looks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AngleTarget {
    /// This mean torque (negative: generating).
    Torque(f64),
    /// The largest motoring torque, or with `generating` the largest braking torque.
    MaxTorque {
        /// Generating (angles after alignment).
        generating: bool,
    },
}

/// What is best among the angles that deliver the target torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum AngleObjective {
    /// The least RMS phase current.
    TorquePerAmp,
    /// The least total loss (copper, iron, converter).
    Efficiency,
    /// The least torque ripple.
    Ripple,
}

/// How hard the search looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngleSearch {
    /// Coarse grid points along each angle before the local search.
    pub coarse: usize,
    /// Most evaluations (angle pairs) of the local (Nelder-Mead) search.
    pub max_local: usize,
    /// The local search stops when the simplex is smaller than this (degrees).
    pub tolerance_deg: f64,
    /// The current is solved to this fraction of the target torque.
    pub torque_tolerance: f64,
}

impl Default for AngleSearch {
    /// A 6 x 6 grid, then at most 60 Nelder-Mead evaluations to 0.05°; torque to 0.2 %.
    fn default() -> Self {
        AngleSearch { coarse: 6, max_local: 60, tolerance_deg: 0.05, torque_tolerance: 2e-3 }
    }
}

/// One evaluated pair of angles.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnglePoint {
    /// The figures at the current found.
    pub state: SteadyState,
    /// The target is met (for a torque target: within the tolerance).
    pub feasible: bool,
    /// The objective (smaller is better; infeasible points are worse than every feasible one).
    pub score: f64,
}

/// The result of [`best_angles`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BestAngles {
    /// The best point.
    pub best: AnglePoint,
    /// Angle pairs evaluated.
    pub evaluations: usize,
    /// Steady-state simulations run.
    pub simulations: usize,
    /// Wall time (s).
    pub seconds: f64,
}

/// The search space of the angles on `motor` (degrees): `(on_lo, on_hi, off_lo, off_hi)`.
fn bounds<M: MagneticModel>(motor: &Motor<M>, generating: bool) -> (f64, f64, f64, f64) {
    let pd = motor.period() * super::degrees_per_unit(motor);
    if generating {
        (-0.35 * pd, 0.6 * pd, 0.0, 0.85 * pd)
    } else {
        (-0.85 * pd, -0.02 * pd, -0.6 * pd, 0.15 * pd)
    }
}

struct Search<'a, M> {
    motor: &'a Motor<M>,
    speed: f64,
    target: AngleTarget,
    objective: AngleObjective,
    o: &'a SteadyOptions,
    s: AngleSearch,
    ceiling: f64,
    period_deg: f64,
    sims: usize,
    evals: usize,
    last_current: Option<f64>,
    first_error: Option<ControlError>,
}

impl<M: MagneticModel + Clone + Send + Sync + 'static> Search<'_, M> {
    fn sim(&mut self, on: f64, off: f64, i: f64) -> Option<SteadyState> {
        self.sims += 1;
        match steady_state(
            self.motor,
            Angles { turn_on_deg: on, turn_off_deg: off, current_a: Some(i) },
            self.speed,
            self.o,
        ) {
            Ok(s) => Some(s),
            Err(e) => {
                self.first_error.get_or_insert(e);
                None
            }
        }
    }

    fn score(&self, st: &SteadyState) -> f64 {
        match (self.target, self.objective) {
            (AngleTarget::MaxTorque { .. }, _) => -st.torque_mean.abs(),
            (_, AngleObjective::TorquePerAmp) => st.rms_current_a,
            (_, AngleObjective::Efficiency) => st.copper_loss_w + st.iron_loss_w + st.converter_loss_w,
            (_, AngleObjective::Ripple) => st.torque_ripple_pp_percent,
        }
    }

    /// The point at these angles: for a torque target the current that delivers it (or the
    /// ceiling's, infeasible, when even that falls short).
    fn at(&mut self, on: f64, off: f64) -> Option<AnglePoint> {
        let dwell = off - on;
        if !(dwell >= 0.03 * self.period_deg && dwell <= 0.9 * self.period_deg) {
            return None;
        }
        self.evals += 1;
        // The ceiling current, or where that runs past the flux map (generating: the back-EMF drives
        // the current up after turn-off), the largest of a few lower ones that does not.
        let mut top = None;
        let mut top_current = self.ceiling;
        for f in [1.0, 0.8, 0.6, 0.4] {
            top_current = f * self.ceiling;
            top = self.sim(on, off, top_current);
            if top.is_some() {
                break;
            }
        }
        let top = top?;
        let goal = match self.target {
            AngleTarget::MaxTorque { generating } => {
                let right_sign = (top.torque_mean < 0.0) == generating;
                let score = if right_sign { self.score(&top) } else { 1e12 };
                return Some(AnglePoint { feasible: right_sign, score, state: top });
            }
            AngleTarget::Torque(t) => t,
        };
        let sign = goal.signum();
        let want = goal.abs();
        let g = |st: &SteadyState| sign * st.torque_mean;
        let tol = self.s.torque_tolerance * want;
        if g(&top) < want - tol {
            // Infeasible: worse than every feasible point, the less so the closer.
            return Some(AnglePoint { feasible: false, score: 1e12 + (want - g(&top)), state: top });
        }
        // g(0) = 0 and g(ceiling) >= want: Illinois regula falsi on g(I) - want, from a guess.
        let (mut lo, mut glo) = (0.0, 0.0);
        let (mut hi, mut ghi) = (top_current, g(&top));
        let mut best = top;
        if (ghi - want).abs() <= tol {
            let score = self.score(&best);
            return Some(AnglePoint { feasible: true, score, state: best });
        }
        let mut guess =
            self.last_current.filter(|i| *i > 0.0 && *i < top_current).unwrap_or(top_current * (want / ghi).powf(0.67));
        let mut side = 0i32;
        for _ in 0..12 {
            let st = self.sim(on, off, guess)?;
            let gv = g(&st) - want;
            if gv.abs() < (g(&best) - want).abs() {
                best = st.clone();
            }
            if gv.abs() <= tol {
                self.last_current = Some(guess);
                let score = self.score(&st);
                return Some(AnglePoint { feasible: true, score, state: st });
            }
            if gv < 0.0 {
                lo = guess;
                glo = gv + want;
                if side == -1 {
                    ghi = want + 0.5 * (ghi - want);
                }
                side = -1;
            } else {
                hi = guess;
                ghi = gv + want;
                if side == 1 {
                    glo = want - 0.5 * (want - glo);
                }
                side = 1;
            }
            guess = lo + (want - glo) * (hi - lo) / (ghi - glo);
            if !(guess > lo && guess < hi) || hi - lo < 1e-6 * top_current {
                guess = 0.5 * (lo + hi);
            }
        }
        let ok = (g(&best) - want).abs() <= 2.0 * tol;
        let score = if ok { self.score(&best) } else { 1e12 + (g(&best) - want).abs() };
        Some(AnglePoint { feasible: ok, score, state: best })
    }
}

fn better(a: &Option<AnglePoint>, b: &AnglePoint) -> bool {
    match a {
        None => true,
        Some(a) => b.score < a.score,
    }
}

/// Every pair of angles of an `n` x `n` grid over the search space, each at the current that meets
/// the target: the best one (the reference [`best_angles`] is measured against).
pub fn grid_search<M>(
    motor: &Motor<M>,
    speed: f64,
    target: AngleTarget,
    objective: AngleObjective,
    o: &SteadyOptions,
    n: usize,
) -> Result<BestAngles>
where
    M: MagneticModel + Clone + Send + Sync + 'static,
{
    let wall = Instant::now();
    let mut s = search(motor, speed, target, objective, o, AngleSearch::default())?;
    let generating = generating(target);
    let (a, b, c, d) = bounds(motor, generating);
    let n = n.max(2);
    let mut best: Option<AnglePoint> = None;
    for k in 0..n {
        for l in 0..n {
            let on = a + (b - a) * k as f64 / (n - 1) as f64;
            let off = c + (d - c) * l as f64 / (n - 1) as f64;
            if let Some(pt) = s.at(on, off) {
                if better(&best, &pt) {
                    best = Some(pt);
                }
            }
        }
    }
    finish(motor, speed, target, objective, o, s, best, wall)
}

fn generating(target: AngleTarget) -> bool {
    match target {
        AngleTarget::Torque(t) => t < 0.0,
        AngleTarget::MaxTorque { generating } => generating,
    }
}

fn search<'a, M: MagneticModel>(
    motor: &'a Motor<M>,
    speed: f64,
    target: AngleTarget,
    objective: AngleObjective,
    o: &'a SteadyOptions,
    s: AngleSearch,
) -> Result<Search<'a, M>> {
    if let AngleTarget::Torque(t) = target {
        if !(t.is_finite() && t != 0.0) {
            return Err(ControlError::out_of_range("torque", t, "a finite non-zero torque (negative: generating)"));
        }
    }
    if !(o.bus_voltage_v.is_finite() && o.bus_voltage_v > 0.0) {
        return Err(ControlError::out_of_range("bus_voltage_v", o.bus_voltage_v, "a positive voltage"));
    }
    let band = o.band(motor);
    Ok(Search {
        motor,
        speed,
        target,
        objective,
        o,
        s,
        ceiling: ceiling_current(motor, band),
        period_deg: motor.period() * super::degrees_per_unit(motor),
        sims: 0,
        evals: 0,
        last_current: None,
        first_error: None,
    })
}

#[allow(clippy::too_many_arguments)]
fn finish<M: MagneticModel + Clone + Send + Sync + 'static>(
    motor: &Motor<M>,
    speed: f64,
    target: AngleTarget,
    objective: AngleObjective,
    o: &SteadyOptions,
    s: Search<'_, M>,
    best: Option<AnglePoint>,
    wall: Instant,
) -> Result<BestAngles> {
    let (evaluations, simulations) = (s.evals, s.sims);
    match best {
        Some(mut b) if b.feasible => {
            if b.state.single_pulse {
                b.state.angles.current_a = None;
            }
            Ok(BestAngles { best: b, evaluations, simulations, seconds: wall.elapsed().as_secs_f64() })
        }
        _ => {
            if let (None, Some(e)) = (&best, s.first_error) {
                return Err(e);
            }
            let requested = match target {
                AngleTarget::Torque(t) => t,
                AngleTarget::MaxTorque { .. } => 0.0,
            };
            let largest = match target {
                AngleTarget::Torque(_) => best_angles(
                    motor,
                    speed,
                    AngleTarget::MaxTorque { generating: generating(target) },
                    objective,
                    o,
                    AngleSearch::default(),
                )
                .map(|b| b.best.state.torque_mean)
                .unwrap_or(0.0),
                AngleTarget::MaxTorque { .. } => 0.0,
            };
            Err(ControlError::InfeasibleTorque {
                strategy: "angle control".into(),
                requested,
                largest_feasible: largest,
                reason: format!(
                    "no turn-on, turn-off and current within the {:.4} A ceiling reaches it at speed {speed} under a \
                     {} V bus",
                    s.ceiling, o.bus_voltage_v
                ),
            })
        }
    }
}

/// The best turn-on, turn-off and current for `target` at `speed` under the options' bus and the
/// motor's current limit: a coarse grid over the angles, then Nelder-Mead from its best point; at
/// each pair of angles the current that meets a torque target is solved for (regula falsi). A torque
/// no angles reach is refused with the largest reachable.
pub fn best_angles<M>(
    motor: &Motor<M>,
    speed: f64,
    target: AngleTarget,
    objective: AngleObjective,
    o: &SteadyOptions,
    search_options: AngleSearch,
) -> Result<BestAngles>
where
    M: MagneticModel + Clone + Send + Sync + 'static,
{
    let wall = Instant::now();
    let mut s = search(motor, speed, target, objective, o, search_options)?;
    let (a, b, c, d) = bounds(motor, generating(target));
    let n = search_options.coarse.max(2);
    let mut best: Option<(f64, f64, AnglePoint)> = None;
    for k in 0..n {
        for l in 0..n {
            let on = a + (b - a) * k as f64 / (n - 1) as f64;
            let off = c + (d - c) * l as f64 / (n - 1) as f64;
            if let Some(pt) = s.at(on, off) {
                if best.as_ref().map_or(true, |(_, _, b)| pt.score < b.score) {
                    best = Some((on, off, pt));
                }
            }
        }
    }
    let Some((on0, off0, p0)) = best else {
        return finish(motor, speed, target, objective, o, s, None, wall);
    };
    // Nelder-Mead in (on, off) from the best grid point, inside the box.
    let clampv = |v: [f64; 2]| [v[0].clamp(a, b), v[1].clamp(c, d)];
    let step = [0.5 * (b - a) / (n - 1) as f64, 0.5 * (d - c) / (n - 1) as f64];
    let mut simplex: Vec<([f64; 2], AnglePoint)> = vec![([on0, off0], p0)];
    let eval = |s: &mut Search<'_, M>, v: [f64; 2]| -> ([f64; 2], Option<AnglePoint>) {
        let v = clampv(v);
        (v, s.at(v[0], v[1]))
    };
    let start_evals = s.evals;
    for dv in [[step[0], 0.0], [0.0, step[1]]] {
        for sign in [1.0, -1.0] {
            let v = [on0 + sign * dv[0], off0 + sign * dv[1]];
            let (v, pt) = eval(&mut s, v);
            if let Some(pt) = pt {
                simplex.push((v, pt));
                break;
            }
        }
    }
    let worst_score = 1e30;
    while simplex.len() < 3 {
        // No valid neighbour: a degenerate simplex that the search will shrink.
        let v = simplex[0].0;
        let pt = simplex[0].1.clone();
        simplex.push((v, AnglePoint { score: worst_score, ..pt }));
    }
    while s.evals - start_evals < search_options.max_local {
        simplex.sort_by(|x, y| x.1.score.total_cmp(&y.1.score));
        let size = simplex
            .iter()
            .map(|(v, _)| (v[0] - simplex[0].0[0]).abs().max((v[1] - simplex[0].0[1]).abs()))
            .fold(0.0, f64::max);
        if size < search_options.tolerance_deg {
            break;
        }
        let cen = [0.5 * (simplex[0].0[0] + simplex[1].0[0]), 0.5 * (simplex[0].0[1] + simplex[1].0[1])];
        let w = simplex[2].0;
        let score_of = |pt: &Option<AnglePoint>| pt.as_ref().map_or(worst_score, |p| p.score);
        let refl = [2.0 * cen[0] - w[0], 2.0 * cen[1] - w[1]];
        let (vr, pr) = eval(&mut s, refl);
        let fr = score_of(&pr);
        if let (true, Some(pr)) = (fr < simplex[0].1.score, pr.clone()) {
            let (ve, pe) = eval(&mut s, [3.0 * cen[0] - 2.0 * w[0], 3.0 * cen[1] - 2.0 * w[1]]);
            simplex[2] = match pe {
                Some(pe) if pe.score < fr => (ve, pe),
                _ => (vr, pr),
            };
            continue;
        }
        if let (true, Some(pr)) = (fr < simplex[1].1.score, pr) {
            simplex[2] = (vr, pr);
            continue;
        }
        let (vc, pc) = eval(&mut s, [0.5 * (cen[0] + w[0]), 0.5 * (cen[1] + w[1])]);
        if let Some(pc) = pc.filter(|p| p.score < simplex[2].1.score) {
            simplex[2] = (vc, pc);
            continue;
        }
        // Shrink towards the best.
        let b0 = simplex[0].0;
        for vertex in simplex.iter_mut().skip(1) {
            let v = [0.5 * (b0[0] + vertex.0[0]), 0.5 * (b0[1] + vertex.0[1])];
            let (v, pt) = eval(&mut s, v);
            let pt = pt.unwrap_or_else(|| AnglePoint { score: worst_score, ..vertex.1.clone() });
            *vertex = (v, pt);
        }
    }
    simplex.sort_by(|x, y| x.1.score.total_cmp(&y.1.score));
    let best = simplex.into_iter().next().map(|(_, p)| p);
    finish(motor, speed, target, objective, o, s, best, wall)
}
