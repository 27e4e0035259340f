//! Minimum peak voltage, eqs. (29)-(36), by sequential linear programming, coarse to fine.
//!
//! `min E` subject to the slope bound (36) (the periodic difference `D` of (32) in sample units: the
//! optimizers bound `2 |Phi(n+1) - Phi(n)| <= E`, which implies the contract's central difference
//! `|Phi(n+1) - Phi(n-1)| <= E` and keeps odd and even samples from decoupling; `E w / (2 period / N)`
//! is the peak voltage), `0 <= Phi <= Phi_max` (34a) and ripple-free torque (34b). Each LP (clarabel,
//! status checked) is solved inside a box trust region and accepted only if the true peak falls; the
//! region grows after a success and shrinks after a failure; the loop stops when the LP predicts no
//! further descent, or the region is negligible.
//!
//! - On the coarsest grid (about 60-120 samples), from a smooth feasible start, the LP is in the
//!   fluxes with the torque linearized, `Σ_j h (2 Phi_k Phi - Phi_k²) = T~`, and its solution is
//!   projected back onto the exact torque. Among the many profiles with the minimum peak, the one
//!   with the least copper loss is then taken (a convex problem in `Phi²`, see `convex`): this is
//!   what puts the profile in the low-loss family (about 1.8 times the copper optimum on the
//!   RS-1410) rather than wherever the LP's vertices lead.
//! - On each finer grid (four times, or twice, the previous), the coarse optimum is interpolated in
//!   `Phi²` and refined by sequential convex steps ([`scp`]: the slopes exact in `y = Phi²`, the
//!   torque rows linearized), then bisected on the peak ([`descend`]). On the finest grid the
//!   descent also starts from the classic shape of least peak (a second start, a few convex
//!   steps), and the lower of the two is bisected. This is a local method with two starts, not a
//!   global one: on noisy tables the finest grid has several local minima (the second start finds
//!   lower ones, up to 10 % at a small torque), and how far from global a result can be is what
//!   [`min_voltage_lower_bound`] certifies (within 1.5-3 % on the shipped 8/6 at 360 samples,
//!   2-21 % on the noisy-current table).
//! - The separable model skips all of it: its minimum peak is one convex problem
//!   ([`min_peak_convex`]), global. With the loss polish, the peak and the polish are one problem
//!   too ([`min_peak_least_loss`]: the peak within 1e-4 of the global minimum by an exact penalty
//!   bound, the least loss among those profiles), its loss modelled about the optimum of a grid a
//!   24th as fine (at least 15 samples) solved to 1e-3: the loss figure depends on that point at
//!   second order only (2e-6 relative against a 45-sample optimum to 1e-8). Half the solver work of
//!   the two stages apart; the fine problem is nearly all of it (RS-1410, 360 samples: 57e6 of 59e6
//!   instructions, 15 interior-point iterations; see docs/ARCHITECTURE.md).

use vr_core::{MagneticModel, Motor};

use super::convex::{
    min_loss_convex, min_peak_convex, min_peak_convex_to, min_peak_least_loss, peak_lower_bound, SlopeBudget,
};
use super::lp::Problem;
use super::{mean_loss, peak_difference, Grid};
use crate::profile::SampledProfile;
use crate::{ControlError, Result};

const STRATEGY: &str = "min-voltage";

/// Iteration controls of the sequential LP/QP optimizers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlpOptions {
    /// First trust-region half-width, as a fraction of the flux limit.
    pub initial_trust: f64,
    /// Stop when the trust region is below this fraction of the flux limit.
    pub min_trust: f64,
    /// Stop after this many LP/QP solves.
    pub max_iterations: usize,
    /// Stop when the local model predicts an improvement below this (relative).
    pub tolerance: f64,
    /// Minimum peak voltage only: among the profiles with the minimum peak, take the one with the
    /// least copper loss (a second stage, convex in `Phi²`: see `convex`).
    pub polish_loss: bool,
}

impl Default for SlpOptions {
    fn default() -> Self {
        SlpOptions { initial_trust: 0.1, min_trust: 1e-7, max_iterations: 200, tolerance: 1e-6, polish_loss: true }
    }
}

/// A smooth feasible start: `Phi² ∝ h - h_min + margin` in every group, scaled to the torque; the
/// minimum-copper profile where that passes the flux cap.
pub(crate) fn feasible_start<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, torque: f64) -> Result<Vec<f64>> {
    let hmax = grid.h.iter().copied().fold(f64::MIN, f64::max);
    let hmin = grid.h.iter().copied().fold(f64::MAX, f64::min);
    let mut phi: Vec<f64> = grid.h.iter().map(|h| (h - hmin + 0.05 * (hmax - hmin)).sqrt()).collect();
    if grid.project(&mut phi, torque) && phi.iter().zip(&grid.cap).all(|(f, c)| *f <= *c) {
        return Ok(phi);
    }
    Ok(super::min_copper(motor, torque, grid.n)?.flux_wb)
}

/// The peak a sequential LP minimizes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Peak {
    /// The paper's (29)-(36): `E`, with `2 |Phi(n+1) - Phi(n)| <= E` (Wb per sample).
    BackEmf,
    /// What the inverter supplies, ohmic drop included: `|w (Phi(n+1) - Phi(n)) / spacing + r i|` at
    /// both ends of every step (V), which bounds the contract's central-difference bus peak.
    Bus { speed: f64 },
}

impl Peak {
    /// The true value of the peak for `phi`.
    pub fn of<M: MagneticModel>(self, motor: &Motor<M>, grid: &Grid, phi: &[f64]) -> f64 {
        match self {
            Peak::BackEmf => peak_difference(phi),
            Peak::Bus { speed } => {
                let n = phi.len();
                let gain = speed / (grid.period / n as f64);
                let r = motor.resistance_ohm();
                let i: Vec<f64> = (0..n).map(|k| motor.magnetics().current(grid.position(k), phi[k])).collect();
                (0..n)
                    .map(|k| {
                        let a = (k + 1) % n;
                        let v = gain * (phi[a] - phi[k]);
                        (v + r * i[k]).abs().max((v + r * i[a]).abs())
                    })
                    .fold(0.0, f64::max)
            }
        }
    }
}

/// `max_n |Phi(n+1) - Phi(n-1)|`: the contract's peak voltage per unit speed, in samples.
pub(crate) fn central_difference(phi: &[f64]) -> f64 {
    let n = phi.len();
    (0..n).map(|k| (phi[(k + 1) % n] - phi[(k + n - 1) % n]).abs()).fold(0.0, f64::max)
}

/// The outcome of one sequential LP.
pub(crate) struct Slp {
    pub phi: Vec<f64>,
    /// Why it stopped short of its tolerance, if it did.
    pub short: Option<String>,
}

/// Bus LPs in a row that gain only a fixed part of their prediction before they hand over to the
/// sequential QP ([`descent`]'s `crawl`).
const BUS_CRAWL: usize = 6;
/// LPs without a relative improvement of the tolerance before the loop counts as stalled.
pub(crate) const STALL_WINDOW: usize = 25;
/// Convex steps, and their relative improvement together, below which [`scp`] counts as stalled.
const SCP_STALL_WINDOW: usize = 5;
const SCP_STALL: f64 = 1e-3;

/// Sequential LP on `peak` from the feasible `phi` (exact torque): for the back-EMF peak in the
/// fluxes (the torque linearized), for the bus peak in `y = Phi²` (the slopes and the ohmic drop
/// linearized). Never fails once started: when an LP cannot be solved or the iterations run out, the
/// best feasible profile so far is returned with the reason and the gap the last LP still predicted.
pub(crate) fn slp<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    phi: Vec<f64>,
    torque: f64,
    peak: Peak,
    options: &SlpOptions,
    trust: f64,
) -> Slp {
    let n = grid.n;
    let step = |phi: &[f64], trust: f64| {
        let lin = grid.linearize(phi);
        let lp = match peak {
            Peak::BackEmf => build_lp(grid, &lin, phi, torque, trust),
            Peak::Bus { speed } => build_lp_bus(motor, grid, &lin, phi, torque, trust, speed),
        };
        let x = lp.solve()?;
        let cand = match peak {
            Peak::BackEmf => x[..n].iter().zip(&grid.cap).map(|(v, c)| v.clamp(0.0, *c)).collect(),
            Peak::Bus { .. } => x[..n].iter().zip(&grid.cap).map(|(v, c)| v.clamp(0.0, c * c).sqrt()).collect(),
        };
        Ok(Some((cand, x[n])))
    };
    let stall = (STALL_WINDOW, options.tolerance);
    // The bus LPs hand over to the sequential QP when they crawl (see [`descent`]'s `crawl`).
    let crawl = if matches!(peak, Peak::Bus { .. }) { BUS_CRAWL } else { 0 };
    descent(motor, grid, phi, torque, peak, options, trust, stall, ["LP", "LPs", "the last LP"], 0, crawl, step)
}

/// Sequential convex programming on the back-EMF peak from the feasible `phi` (exact torque): each
/// step is [`min_peak_convex`], where the slope bounds are exact and only the torque rows are
/// linearized (about the iterate, in `Phi²`), inside a trust region; its solution is projected onto
/// the exact torque and accepted when the true peak falls. For the separable model one step from
/// anywhere is the global minimum; for any other model the steps are long where the torque is
/// nearly linear in `Phi²`, which is most of a profile. Never fails once started, like [`slp`].
pub(crate) fn scp<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    phi: Vec<f64>,
    torque: f64,
    options: &SlpOptions,
    trust: f64,
) -> Slp {
    let lim = grid.flux_limit;
    let step =
        |phi: &[f64], trust: f64| min_peak_convex(grid, phi, torque, Some(trust), peak_difference(phi).max(1e-6 * lim));
    // Each step is a whole convex problem: five of them that gain less than 0.1 % of the peak
    // together are a crawl along a curved constraint, which the bisection after it finishes.
    let stall = (SCP_STALL_WINDOW, SCP_STALL);
    let names = ["convex step", "convex steps", "the last"];
    descent(motor, grid, phi, torque, Peak::BackEmf, options, trust, stall, names, 0, 0, step)
}

/// The trust-region loop of [`slp`] and [`scp`]: `step(phi, trust)` solves the local problem about
/// `phi` (its candidate fluxes and the peak it predicts; `Ok(None)` when it finds no solution), the
/// candidate is projected onto the exact torque (two ways, [`Grid::project`]'s scaled shares and
/// [`Grid::project_least_move`]'s least flux move, the lower true peak kept: on a noisy table the
/// share scaling can put a step into the profile that the least move does not, and on a smooth one
/// the other way round) and accepted when the true `peak` falls, the region
/// grows after a success and shrinks after a failure. It stops when the region is negligible, the
/// peak has moved less than `stall.1` (relative) over `stall.0` steps, or the step predicts no
/// further descent; `names` (one step, several, the last one) word the note of a loop cut short.
/// With `extend > 0`, a step whose true decrease is well above the one predicted (a model more
/// curved than the problem: the bus QP's curvature clipped at zero) is tried again at twice its
/// length, up to `extend` times, while the true peak falls. With `crawl > 0`, it stops short (with
/// a note saying so) after `crawl` steps in a row each accepted with a ratio between 0.25 and 0.75:
/// the region neither grows nor shrinks, and the steps gain a fixed part of a prediction that stays
/// far above the tolerance (the bus LPs, linearized in both the slope and the ohmic drop, on the
/// noisy-current 8/6 at 90 % and 157.08 rad/s: 2.5e-4 of the peak predicted, half of it gained, at
/// each of 20 LPs), which is the caller's cue to go on with a better model.
#[allow(clippy::too_many_arguments)]
pub(crate) fn descent<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    mut phi: Vec<f64>,
    torque: f64,
    peak: Peak,
    options: &SlpOptions,
    mut trust: f64,
    stall: (usize, f64),
    names: [&str; 3],
    extend: usize,
    crawl: usize,
    mut step: impl FnMut(&[f64], f64) -> std::result::Result<Option<(Vec<f64>, f64)>, String>,
) -> Slp {
    let lim = grid.flux_limit;
    let mut best = peak.of(motor, grid, &phi);
    let mut history = vec![best];
    let mut last_predicted = f64::NAN;
    let mut crawling = 0;
    for it in 0..options.max_iterations {
        if crawl > 0 && crawling >= crawl {
            let short = format!(
                "{} {} in a row gained between a quarter and three quarters of their prediction (the last \
                 {:.2e} of the peak)",
                crawl, names[1], last_predicted
            );
            return Slp { phi, short: Some(short) };
        }
        if trust < options.min_trust * lim {
            return Slp { phi, short: None }; // no step, however small, improves the peak
        }
        if it >= stall.0 && history[it - stall.0] - best <= stall.1 * best {
            return Slp { phi, short: None }; // the peak no longer moves
        }
        let (cand, model) = match step(&phi, trust) {
            Ok(Some(sol)) => sol,
            // A linearized problem can be badly scaled far from its optimum: a smaller region.
            Ok(None) | Err(_) if trust > 1e3 * options.min_trust * lim => {
                trust *= 0.25;
                history.push(best);
                continue;
            }
            Ok(None) => return Slp { phi, short: None },
            Err(reason) => {
                return Slp { phi, short: Some(format!("its {} could not be solved ({reason})", names[0])) };
            }
        };
        let predicted = best - model;
        last_predicted = predicted / best;
        if predicted <= options.tolerance * best {
            return Slp { phi, short: None }; // the local model sees no further descent
        }
        let onto = |cand: Vec<f64>| onto_torque(motor, grid, torque, peak, cand);
        let raw = (extend > 0).then(|| cand.clone());
        let Some((mut cand, mut e)) = onto(cand) else {
            trust *= 0.25;
            history.push(best);
            continue;
        };
        if let Some(raw) = raw.filter(|_| best - e > EXTEND_ABOVE * predicted) {
            let mut length = 1.0;
            for _ in 0..extend {
                length *= 2.0;
                let longer =
                    phi.iter().zip(&raw).zip(&grid.cap).map(|((f, r), c)| (f + length * (r - f)).clamp(0.0, *c));
                match onto(longer.collect()) {
                    Some((p, v)) if v < e => (cand, e) = (p, v),
                    _ => break,
                }
            }
        }
        let ratio = (best - e) / predicted;
        crawling = if (0.25..=0.75).contains(&ratio) { crawling + 1 } else { 0 };
        if ratio > 0.0 {
            phi = cand;
            best = e;
        }
        history.push(best);
        trust = next_trust(trust, ratio, lim);
    }
    let short = format!(
        "it stopped after {} {} with {} still predicting {:.2e} of the peak (tolerance {:.1e})",
        options.max_iterations, names[1], names[2], last_predicted, options.tolerance
    );
    Slp { phi, short: Some(short) }
}

/// `cand` onto the exact torque two ways, [`Grid::project`]'s scaled shares and
/// [`Grid::project_least_move`]'s least flux move: the one of lower true `peak`, and that peak
/// (`None` when neither projection succeeds).
pub(crate) fn onto_torque<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    peak: Peak,
    mut cand: Vec<f64>,
) -> Option<(Vec<f64>, f64)> {
    let mut moved = cand.clone();
    let scaled = grid.project(&mut cand, torque);
    let least = grid.project_least_move(&mut moved, torque);
    [(scaled, cand), (least, moved)]
        .into_iter()
        .filter(|(ok, _)| *ok)
        .map(|(_, p)| {
            let e = peak.of(motor, grid, &p);
            (p, e)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// The minimum-peak-voltage profile at torque `torque`; `speed` only scales the reported voltage.
///
/// Never worse than a classic shape: every classic shape at every overlap and turn-on of a scan
/// (`classic::candidates`) is a baseline, and the descent is restarted from the best of them when
/// it beats the sequential LP's result. Never an error once the torque is feasible: a sequential LP
/// that stops short returns its best feasible profile with a note stating the remaining gap.
pub fn min_voltage<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    samples: usize,
    options: &SlpOptions,
) -> Result<SampledProfile> {
    let grid = Grid::new(motor, torque, speed, samples)?;
    // The separable model's minimum is global (one convex problem): no classic shape can beat it.
    let classics =
        if grid.linear_in_flux_squared() { Vec::new() } else { super::classic::candidates(motor, &grid, torque) };
    min_voltage_with(motor, &grid, torque, speed, options, &classics)
}

/// A certified lower bound on the peak back-EMF (V, as [`crate::profile::ProfileMetrics`]'s
/// `peak_voltage_v`, the central difference) of every ripple-free profile at `torque` and `speed` on
/// `samples` samples: no profile, [`min_voltage`]'s included, has a lower peak.
///
/// The larger of two relaxations, each of which every ripple-free profile satisfies, so that
/// neither can be above the global minimum:
/// - one convex problem (`convex::peak_lower_bound`): the slope rows exact in `Phi²`, each phase's
///   torque replaced by its upper concave hull in `Phi²`, the torque rows `Σ τ >= T~`. Weak on a
///   saturated flux map (the torque is strongly convex in `Phi²` where the iron saturates: the
///   8/6 at half its largest ripple-free torque, 3.67 V against min-voltage's 10.32 V), and below
///   the minimum at a small torque even for the separable model (a group may give more than
///   `T~`: the RS-1410 at 60 N·m, 9 % below);
/// - a bisection on the slope bound `c` with one LP per step (`bound`): each sample has a
///   coordinate shaped from its own torque (so that the torque is nearly concave in it where it
///   rises) and its torque, confined to the hull of the curve they trace; each pair of samples two
///   apart (the central difference, the wrap included) is confined to the exact convex hull of the
///   set its coordinates can reach within `c`; the group rows `Σ τ = T~` are exact. An infeasible
///   LP proves that no profile has a peak of `c` or below.
///
/// On 120 samples at 7.854 rad/s min-voltage's peak is within 1.9 % of the bound (50 % of the
/// largest ripple-free torque) and 1.9 % (90 %) on the 8/6, 2.2 % and 4.9 % on the table with
/// the noisy current column; on 360 samples within 3.0/1.9/1.5 % (10/50/90 %) on the 8/6 and
/// 21.4/2.1/6.1 % on the noisy table; on the RS-1410 within 0.2 % (170 N·m) and 1.0 % (60 N·m, 60
/// samples): min-voltage also bounds every step, so the central differences' own minimum may lie a
/// little below its peak (on `N` samples with `N / P` even it is min-voltage's minimum on `N / 2`:
/// the even and odd samples decouple). What is left of the gap, and why: see `bound`'s module docs.
///
/// It tells how far from global a design can be at most: `(peak - bound) / bound`.
///
/// ```
/// use vr_control::design::{min_voltage, min_voltage_lower_bound, SlpOptions};
/// let motor = vr_rs1410::rs1410();
/// let w = 2.0 * std::f64::consts::PI;
/// let bound = min_voltage_lower_bound(&motor, 170.0, w, 120).unwrap();
/// let peak = min_voltage(&motor, 170.0, w, 120, &SlpOptions::default()).unwrap().metrics(&motor, w).peak_voltage_v.unwrap();
/// // min_voltage bounds every step, the bound only the central differences: 0.2 % apart here.
/// assert!(bound <= peak && peak < 1.003 * bound, "{bound} {peak}");
/// ```
pub fn min_voltage_lower_bound<M: MagneticModel>(
    motor: &Motor<M>,
    torque: f64,
    speed: f64,
    samples: usize,
) -> Result<f64> {
    let grid = Grid::new(motor, torque, speed, samples)?;
    grid.check_feasible(STRATEGY, torque)?;
    let start = feasible_start(motor, &grid, torque)?;
    let scale = peak_difference(&start).max(1e-6 * grid.flux_limit);
    let failed = || ControlError::Solver {
        strategy: STRATEGY.into(),
        reason: "the relaxation's convex problem could not be solved".into(),
    };
    // Solved again scaled by its own first answer: the solver's variables of order one, so that its
    // tolerance is one of the bound, not of the start's far larger peak.
    let first = peak_lower_bound(&grid, torque, scale).ok_or_else(failed)?;
    let mut bound = peak_lower_bound(&grid, torque, first.max(1e-9 * scale)).ok_or_else(failed)?;
    // The start is a ripple-free profile: the minimum is at most its central difference.
    let hi = central_difference(&start);
    for smoothing in super::bound::SMOOTHINGS {
        let relaxation = super::bound::Relaxation::new(&grid, torque, smoothing);
        if let (Some(proved), _) = relaxation.bisect(bound, hi) {
            bound = bound.max(proved);
        }
    }
    Ok(speed * bound / (2.0 * grid.period / grid.n as f64))
}

/// [`min_voltage`] on `grid`, with the classic shapes of its scan already made (`classics`).
pub(crate) fn min_voltage_with<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    options: &SlpOptions,
    classics: &[Vec<f64>],
) -> Result<SampledProfile> {
    let (mut phi, mut notes, polished) = match global_min_peak(motor, grid, torque, options.polish_loss)? {
        Some((phi, polished)) => (phi, Vec::new(), polished),
        None => {
            let (phi, notes) = min_voltage_on(motor, grid, torque, speed, options, Some(classics))?;
            (phi, notes, false)
        }
    };
    if options.polish_loss && !polished {
        polish(motor, grid, &mut phi, torque, POLISH_SLACK_FINE);
    }
    notes.dedup();
    Ok(SampledProfile { notes, ..grid.profile(STRATEGY, torque, speed, phi) })
}

/// Min-voltage's descent alone on `grid`, as a start for a design that reshapes it
/// (min-bus-voltage): the global minimum for the separable model, else the coarse-to-fine descent
/// without the second start, the bisection or the loss polish of [`min_voltage_with`]. The designs
/// that start from it compare it with every classic shape themselves, and go on from the best.
pub(crate) fn min_voltage_descent<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    options: &SlpOptions,
) -> Result<Vec<f64>> {
    match global_min_peak(motor, grid, torque, false)? {
        Some((phi, _)) => Ok(phi),
        None => Ok(min_voltage_on(motor, grid, torque, speed, options, None)?.0),
    }
}

/// The separable model's minimum peak by convex programming: global, so neither the sequential
/// LPs nor the classic shapes add anything. With `least_loss`, the peak and the loss polish are one
/// problem ([`min_peak_least_loss`]: the peak within [`SEPARABLE_SLACK`] of the global minimum, and
/// the least loss among those profiles), its loss modelled about the rough minimum of a grid a 24th
/// as fine (one small problem more, [`LOSS_MODEL_SAMPLES`]); the flag returned says whether it was. `None`
/// for any other model (or if the solver fails, which the sequential path then covers).
fn global_min_peak<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    least_loss: bool,
) -> Result<Option<(Vec<f64>, bool)>> {
    if !grid.linear_in_flux_squared() {
        return Ok(None);
    }
    grid.check_feasible(STRATEGY, torque)?;
    let min_peak = |g: &Grid, tolerance: Option<f64>| -> Result<Option<Vec<f64>>> {
        let start = feasible_start(motor, g, torque)?;
        // The solver's variables of order one want `scale` near the minimum peak: the flux must
        // rise from its least to its largest value and fall back within a period, half a peak a
        // step, so about 4 (max - min) / n (the start's own peak is often far above).
        let (lo, hi) = start.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), f| (lo.min(*f), hi.max(*f)));
        let spread = 4.0 * (hi - lo) / g.n as f64;
        let scale = peak_difference(&start).min(spread).max(1e-6 * g.flux_limit);
        Ok(match min_peak_convex_to(g, &start, torque, None, scale, tolerance) {
            Ok(Some((mut phi, _))) => g.project(&mut phi, torque).then_some(phi),
            _ => None,
        })
    };
    if least_loss && (grid.n / 8 / grid.p) * grid.p >= COARSEST / 2 {
        // The loss model's expansion point: the minimum peak on a grid a 24th as fine (at least
        // `LOSS_MODEL_SAMPLES`), to `LOSS_MODEL_TOLERANCE` (see there).
        let least = LOSS_MODEL_SAMPLES.div_ceil(grid.p) * grid.p;
        let coarse = ((grid.n / 24 / grid.p) * grid.p).max(least);
        let cg = Grid::new(motor, torque, 1.0, coarse)?;
        let fine = |c: Vec<f64>| {
            // The coarse peak per sample, per fine sample: of the order of the fine minimum.
            let scale = peak_difference(&c) * coarse as f64 / grid.n as f64;
            interpolate(grid, &c, torque).map(|about| (about, scale.max(1e-6 * grid.flux_limit)))
        };
        if let Some((about, scale)) = min_peak(&cg, Some(LOSS_MODEL_TOLERANCE))?.and_then(fine) {
            if let Some((mut phi, _)) = min_peak_least_loss(motor, grid, &about, torque, scale, SEPARABLE_SLACK) {
                if grid.project(&mut phi, torque) {
                    return Ok(Some((phi, true)));
                }
            }
        }
    }
    Ok(min_peak(grid, None)?.map(|phi| (phi, false)))
}

/// Relative slack on the separable model's minimum peak within which [`min_peak_least_loss`] takes
/// the least loss.
const SEPARABLE_SLACK: f64 = 1e-4;

/// Fewest samples of the coarse grid whose minimum peak [`min_peak_least_loss`] models the loss
/// about (and takes its scale and its cap rows from).
///
/// The loss figure hardly depends on that point: the loss model's error at the fine optimum is of
/// the second order in their distance, and its effect on the loss of the second order again. On
/// the RS-1410 at 360 samples, modelled about the optimum on 45 samples (solved to 1e-8) or on 15
/// (to 1e-3), the loss moves by 2e-6 relative at most (20, 60, 100, 170 N·m) and the peak by 1e-10,
/// while the coarse stage costs 3.7e6 fewer instructions (from 6.0e6).
const LOSS_MODEL_SAMPLES: usize = 15;
/// Relative tolerance of the coarse minimum peak (see [`LOSS_MODEL_SAMPLES`]).
const LOSS_MODEL_TOLERANCE: f64 = 1e-3;

/// The note of a design that stopped short of its tolerance.
pub(crate) fn stopped_short(strategy: &str, samples: usize, why: &str) -> String {
    format!("{strategy} on {samples} samples: {why}; this is the best feasible profile found, not a certified minimum")
}

/// The minimum peak on `grid` (not polished at this level), with the notes of a descent that
/// stopped short; `baselines` (the top level only) are the classic shapes it is checked against and
/// restarted from, and add the bisection.
fn min_voltage_on<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    options: &SlpOptions,
    baselines: Option<&[Vec<f64>]>,
) -> Result<(Vec<f64>, Vec<String>)> {
    let lim = grid.flux_limit;
    grid.check_feasible(STRATEGY, torque)?;
    let samples = grid.n;
    // Coarse to fine: start from the (loss-polished) optimum on a grid a quarter (or half) as fine,
    // with a small trust region; only the coarsest grid starts from scratch.
    let quarter = (samples / 4 / grid.p) * grid.p;
    let coarse = if quarter >= COARSEST { quarter } else { (samples / 2 / grid.p) * grid.p };
    let mut notes = Vec::new();
    let mut from_coarse = None;
    if coarse >= COARSEST {
        let cg = Grid::new(motor, torque, speed, coarse)?;
        // A coarse grid only gives the finer one its start: a coarse descent cut short is no
        // defect of the design (the finer grids' descent and bisection go on from it), nor is its
        // note one of the result's.
        let coarse_options = SlpOptions { max_iterations: options.max_iterations.min(COARSE_ITERATIONS), ..*options };
        let (mut c, _) = min_voltage_on(motor, &cg, torque, speed, &coarse_options, None)?;
        // Always polished: the finer grids' LPs would otherwise drift to any vertex at the same
        // peak, and the loss would jump about with the torque.
        polish(motor, &cg, &mut c, torque, POLISH_SLACK);
        from_coarse = interpolate(grid, &c, torque);
    }
    // The coarsest grid's LPs are in the fluxes (the slope rows exact, the torque linearized), the
    // finer ones in Phi² from the coarse optimum (the torque exact or nearly so, the slopes
    // linearized about a good start).
    let squared = from_coarse.is_some();
    let (start, trust) = match from_coarse {
        Some(f) => (f, 0.01 * lim),
        None => (feasible_start(motor, grid, torque)?, options.initial_trust * lim),
    };
    let run = if squared {
        scp(motor, grid, start, torque, options, trust)
    } else {
        slp(motor, grid, start, torque, Peak::BackEmf, options, trust)
    };
    let mut phi = run.phi;
    if let Some(classics) = baselines {
        // Two starts: the coarse optimum's descent (done) and the classic shape of least back-EMF
        // (by the measure the descent minimizes), given `SECOND_START_STEPS` convex steps; the lower
        // peak of the two is bisected.
        let mut short = run.short;
        if let Some(c) = classics.iter().min_by(|a, b| peak_difference(a).total_cmp(&peak_difference(b))) {
            let o = SlpOptions { max_iterations: options.max_iterations.min(SECOND_START_STEPS), ..*options };
            let again = scp(motor, grid, c.clone(), torque, &o, 0.01 * lim);
            // The classic start wins only by more than the polish's slack: at (nearly) the same
            // peak the coarse optimum's profile, whose loss the coarse polish chose, is kept.
            if peak_difference(&again.phi) < peak_difference(&phi) * (1.0 - TIE) {
                phi = again.phi;
                short = None;
            }
        }
        let (p, gap) = descend(motor, grid, phi, torque, CERTIFY);
        phi = p;
        // No classic shape of the scan is lower (each is itself a ripple-free profile).
        if let Some(c) = classics.iter().min_by(|a, b| central_difference(a).total_cmp(&central_difference(b))) {
            if central_difference(c) < central_difference(&phi) {
                phi = c.clone();
            }
        }
        if gap > CERTIFY {
            if let Some(why) = short {
                notes.push(format!("{STRATEGY} on {samples} samples: {why}"));
            }
            notes.push(format!(
                "{STRATEGY} on {samples} samples: this is the best feasible profile found; no profile with a peak \
                 {:.2} % lower was found, but the bisection could not prove a bound closer than that",
                100.0 * gap
            ));
        }
    } else if let Some(why) = run.short {
        notes.push(stopped_short(STRATEGY, samples, &why));
    }
    Ok((phi, notes))
}

/// Among the profiles within `slack` of the minimum peak of `phi`, the one with the least copper
/// loss (a convex problem in `Phi²`, see `convex`); `phi` is kept when the polish finds nothing
/// better (or its solver fails).
fn polish<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &mut Vec<f64>, torque: f64, slack: f64) {
    let best = peak_difference(phi);
    if let Ok(Some(p)) = min_loss_convex(
        motor,
        grid,
        phi,
        torque,
        &SlopeBudget::uniform(grid.n, best * (1.0 + slack)),
        // The separable model's loss is a polynomial in `Phi²` that the QP's second-order model
        // meets to 1e-9 of the loss after one solve (RS-1410: a second solve gains 7e-8 W of
        // 201.8 W); any other model's loss is followed to convergence.
        if grid.linear_in_flux_squared() { 1 } else { POLISH_ITERATIONS },
        STRATEGY,
    ) {
        // The solver meets its cones to about 1e-6 of the slope: a little over the slack is its rounding.
        if peak_difference(&p) <= best * (1.0 + 2.0 * slack) && mean_loss(motor, grid, &p) < mean_loss(motor, grid, phi)
        {
            *phi = p;
        }
    }
}

/// Relative gap on the peak within which the minimum is certified.
const CERTIFY: f64 = 1e-3;
/// Convex steps the second start (the classic shape of least back-EMF) is given before the two
/// starts are compared (the bisection finishes the better).
const SECOND_START_STEPS: usize = 12;
/// Relative peak by which the second start must beat the coarse optimum's descent to replace it.
const TIE: f64 = 1e-4;

/// Bisection on the peak `E` below that of the feasible `phi`, each step a feasibility problem
/// solved globally: in `y = Phi²` the slope bound is convex (see `convex`) and the torque rows are
/// linear (exactly for the separable model, linearized about the best profile so far for any other),
/// so the solver either finds a profile at `E` or proves that none exists. The first trial is just
/// below the start's peak (one solve certifies a start that is already optimal); after a success the
/// next trial is 20 % lower, after a failure half-way. Returns the best profile and the remaining
/// relative gap between it and the largest peak proved infeasible (1 when none was).
pub(crate) fn descend<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    mut best: Vec<f64>,
    torque: f64,
    tolerance: f64,
) -> (Vec<f64>, f64) {
    let mut hi = peak_difference(&best);
    let mut lo = 0.0f64;
    let mut e = hi * (1.0 - tolerance);
    for _ in 0..40 {
        if !(hi > 0.0) || hi - lo <= tolerance * hi {
            break;
        }
        let solved = min_loss_convex(motor, grid, &best, torque, &SlopeBudget::uniform(grid.n, e), 1, STRATEGY);
        match solved {
            Ok(Some(p)) if peak_difference(&p) <= e * (1.0 + 1e-4) && peak_difference(&p) < hi => {
                hi = peak_difference(&p);
                best = p;
                e = if lo > 0.0 { 0.5 * (lo + hi) } else { 0.8 * hi };
            }
            _ => {
                lo = lo.max(e);
                e = 0.5 * (lo + hi);
            }
        }
    }
    let gap = if lo > 0.0 { (hi - lo) / hi } else { 1.0 };
    (best, gap)
}

/// The coarsest grid of the coarse-to-fine solution (samples).
const COARSEST: usize = 60;
/// Most LPs on a coarse grid.
const COARSE_ITERATIONS: usize = 60;

/// Relative slack on the minimum peak within which the loss is polished (coarser grids, and the
/// finest).
const POLISH_SLACK: f64 = 1e-4;
const POLISH_SLACK_FINE: f64 = 1e-5;
/// QP iterations of the polish.
const POLISH_ITERATIONS: usize = 50;

/// A coarse optimum `c` interpolated onto `grid` (`Phi²` linear in position, periodic) and
/// projected onto the exact torque; `None` if the projection fails.
fn interpolate(grid: &Grid, c: &[f64], torque: f64) -> Option<Vec<f64>> {
    let coarse = c.len();
    let mut f: Vec<f64> = (0..grid.n)
        .map(|k| {
            let u = k as f64 * coarse as f64 / grid.n as f64;
            let a = u.floor() as usize % coarse;
            let t = u - u.floor();
            let (ya, yb) = (c[a] * c[a], c[(a + 1) % coarse] * c[(a + 1) % coarse]);
            (ya + t * (yb - ya)).sqrt()
        })
        .collect();
    grid.project(&mut f, torque).then_some(f)
}

/// A step is tried longer ([`descent`]'s `extend`) when its true decrease is above this many times
/// the one predicted.
const EXTEND_ABOVE: f64 = 1.25;

/// Trust-region update from the ratio of actual to predicted improvement.
pub(crate) fn next_trust(trust: f64, ratio: f64, lim: f64) -> f64 {
    if ratio > 0.75 {
        (trust * 2.0).min(lim)
    } else if ratio > 0.25 {
        trust
    } else {
        trust * 0.25
    }
}

/// The LP about `phi`: variables `[Phi_0..Phi_{N-1}, E]`, the torque (34b) linearized through
/// `lin` ([`Grid::linearize`]).
pub(crate) fn build_lp(grid: &Grid, lin: &[(f64, f64)], phi: &[f64], torque: f64, trust: f64) -> Problem {
    let n = grid.n;
    let mut lp = Problem::new(n + 1);
    torque_rows_in_flux(grid, lin, phi, torque, &mut lp);
    // Slope rows (36): ±2 (Phi(n+1) - Phi(n)) <= E.
    for k in 0..n {
        let a = (k + 1) % n;
        lp.le(vec![(a, 2.0), (k, -2.0), (n, -1.0)], 0.0);
        lp.le(vec![(a, -2.0), (k, 2.0), (n, -1.0)], 0.0);
    }
    trust_box_in_flux(grid, phi, trust, &mut lp);
    lp.q[n] = 1.0;
    lp
}

/// The torque (34b) linearized about `phi` through `lin` ([`Grid::linearize`]), one row per group,
/// in the fluxes (the first `N` variables of `lp`).
pub(crate) fn torque_rows_in_flux(grid: &Grid, lin: &[(f64, f64)], phi: &[f64], torque: f64, lp: &mut Problem) {
    for g in 0..grid.k {
        let mut row = Vec::with_capacity(grid.p);
        let mut rhs = torque;
        for i in grid.group(g) {
            let (t, dt) = lin[i];
            row.push((i, dt));
            rhs -= t - dt * phi[i];
        }
        lp.eq(row, rhs);
    }
}

/// The box (34a) within the trust region `trust` about `phi` (the flux cap: the flux or the current
/// limit), in the fluxes.
pub(crate) fn trust_box_in_flux(grid: &Grid, phi: &[f64], trust: f64, lp: &mut Problem) {
    for (k, f) in phi.iter().enumerate() {
        let cap = grid.cap[k];
        lp.le(vec![(k, 1.0)], (f + trust).min(cap));
        lp.le(vec![(k, -1.0)], -(f - trust).max(0.0));
    }
}

/// `Phi ≈ offset + slope y` about `phi` (`y = Phi²`), for every sample.
fn flux_in_squared(grid: &Grid, phi: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let floor = 1e-3 * grid.flux_limit;
    let slope: Vec<f64> = phi.iter().map(|f| 0.5 / f.max(floor)).collect();
    let offset: Vec<f64> = phi.iter().zip(&slope).map(|(f, d)| f - d * f * f).collect();
    (slope, offset)
}

/// The torque rows (34b) in `y` and the trust-region box of the bus LP.
fn squared_rows(grid: &Grid, lin: &[(f64, f64)], phi: &[f64], torque: f64, trust: f64, lp: &mut Problem) {
    for g in 0..grid.k {
        let (row, rhs) = grid.torque_row_squared(lin, phi, g, torque);
        lp.eq(row, rhs);
    }
    let floor = 1e-3 * grid.flux_limit;
    for (k, f) in phi.iter().enumerate() {
        let cap = grid.cap[k];
        let y = f * f;
        let width = 2.0 * f.max(floor) * trust;
        lp.le(vec![(k, 1.0)], (y + width).min(cap * cap));
        lp.le(vec![(k, -1.0)], -(y - width).max(0.0));
    }
}

/// The LP of the bus peak ([`Peak::Bus`]) about `phi`, in `y = Phi²`: variables `[y_0..y_{N-1}, V]`,
/// rows `±(w (Phi(k+1) - Phi(k)) / spacing + r i(e)) <= V` at both ends `e` of every step, flux and
/// current linearized in `y`.
fn build_lp_bus<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    lin: &[(f64, f64)],
    phi: &[f64],
    torque: f64,
    trust: f64,
    speed: f64,
) -> Problem {
    let n = grid.n;
    let mut lp = Problem::new(n + 1);
    squared_rows(grid, lin, phi, torque, trust, &mut lp);
    let (slope, offset) = flux_in_squared(grid, phi);
    let gain = speed / (grid.period / n as f64);
    let r = motor.resistance_ohm();
    let m = motor.magnetics();
    // i ≈ ci + di y.
    let (mut ci, mut di) = (vec![0.0; n], vec![0.0; n]);
    for k in 0..n {
        let x = grid.position(k);
        let (i, d) = (m.current(x, phi[k]), m.dcurrent_dflux(x, phi[k]));
        di[k] = d * slope[k];
        ci[k] = i + d * (offset[k] - phi[k]);
    }
    for k in 0..n {
        let a = (k + 1) % n;
        for e in [k, a] {
            // gain (sl_a y_a - sl_k y_k) + r di_e y_e + [gain (off_a - off_k) + r ci_e] <= V, and its negative.
            let mut row = vec![(a, gain * slope[a]), (k, -gain * slope[k])];
            if let Some(c) = row.iter_mut().find(|(j, _)| *j == e) {
                c.1 += r * di[e];
            }
            let c0 = gain * (offset[a] - offset[k]) + r * ci[e];
            let mut pos = row.clone();
            pos.push((n, -1.0));
            lp.le(pos, -c0);
            let mut neg: Vec<(usize, f64)> = row.iter().map(|(j, v)| (*j, -v)).collect();
            neg.push((n, -1.0));
            lp.le(neg, c0);
        }
    }
    lp.q[n] = 1.0;
    lp
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Both LPs of the optimizer, solved by clarabel (interior point) and by microlp (simplex), at
    /// a start far from the optimum and at one near it: the same optimal value.
    #[test]
    fn lps_agree_with_a_simplex_solver() {
        let motor = vr_rs1410::rs1410();
        let grid = Grid::new(&motor, 170.0, 2.0 * std::f64::consts::PI, 60).unwrap();
        let lim = motor.flux_limit_wb();
        let start = feasible_start(&motor, &grid, 170.0).unwrap();
        let near = min_voltage(&motor, 170.0, 1.0, 60, &SlpOptions::default()).unwrap().flux_wb;
        let (ls, ln) = (grid.linearize(&start), grid.linearize(&near));
        for (lp, what) in [
            (build_lp(&grid, &ls, &start, 170.0, 0.1 * lim), "flux LP at the start"),
            (build_lp(&grid, &ln, &near, 170.0, 0.01 * lim), "flux LP near the optimum"),
            (build_lp_bus(&motor, &grid, &ln, &near, 170.0, 0.01 * lim, 6.0), "bus LP near the optimum"),
            (
                super::super::bus_sqp::build_qp(&motor, &grid, &ln, &near, 170.0, 0.01 * lim, 6.0),
                "bus LP in the fluxes near the optimum",
            ),
        ] {
            let ipm = lp.objective(&lp.solve().unwrap());
            let simplex = lp.solve_microlp().unwrap();
            assert!((ipm - simplex).abs() <= 1e-6 * simplex.abs(), "{what}: clarabel {ipm} vs microlp {simplex}");
        }
    }

    /// The least-move projection meets the torque exactly, keeps the fluxes in their box, and
    /// moves each group by no more than the first-order least-squares move `|err| / |grad T|`
    /// (with a margin for the curvature): checked on a min-copper profile whose fluxes are
    /// perturbed by up to 2 %, against the torque summed independently per group.
    #[test]
    fn the_least_move_projection_is_exact_and_small() {
        let motor = vr_rs1410::rs1410();
        let torque = 120.0;
        let grid = Grid::new(&motor, torque, 1.0, 120).unwrap();
        let exact = super::super::min_copper(&motor, torque, grid.n).unwrap().flux_wb;
        let mut phi: Vec<f64> =
            exact.iter().enumerate().map(|(k, f)| f * (1.0 + 0.02 * (k as f64 * 0.7).sin())).collect();
        let before = phi.clone();
        assert!(grid.project_least_move(&mut phi, torque));
        let h = |i: usize| motor.magnetics().torque(grid.position(i), 1.0);
        for g in 0..grid.k {
            let sum: f64 = grid.group(g).map(|i| h(i) * phi[i] * phi[i]).sum();
            assert!((sum - torque).abs() < 1e-9 * torque, "group {g}: {sum}");
            let err: f64 = torque - grid.group(g).map(|i| h(i) * before[i] * before[i]).sum::<f64>();
            let grad: f64 = grid.group(g).map(|i| (2.0 * h(i) * before[i]).powi(2)).sum::<f64>().sqrt();
            let moved: f64 = grid.group(g).map(|i| (phi[i] - before[i]).powi(2)).sum::<f64>().sqrt();
            assert!(
                moved <= 1.2 * err.abs() / grad + 1e-12,
                "group {g}: moved {moved}, first order {}",
                err.abs() / grad
            );
            assert!(grid.group(g).all(|i| phi[i] >= 0.0 && phi[i] <= grid.cap[i]));
        }
    }

    /// The one-problem minimum peak with the least loss ([`min_peak_least_loss`]) against the two
    /// stages solved apart: its peak within the slack of the minimum peak, its loss no higher than
    /// that of the two-stage polish at (almost) exactly that peak, and no lower than the polish's
    /// with the whole slack (a relaxation of it).
    #[test]
    fn the_one_problem_least_loss_matches_the_two_stages() {
        let motor = vr_rs1410::rs1410();
        for (torque, samples) in [(170.0, 360), (60.0, 240), (20.0, 360)] {
            let grid = Grid::new(&motor, torque, 1.0, samples).unwrap();
            let (one, polished) = global_min_peak(&motor, &grid, torque, true).unwrap().unwrap();
            assert!(polished, "the one-problem path ran");
            let (min_peak, _) = global_min_peak(&motor, &grid, torque, false).unwrap().unwrap();
            let e = peak_difference(&min_peak);
            assert!(peak_difference(&one) <= e * (1.0 + SEPARABLE_SLACK + 1e-6), "{} {e}", peak_difference(&one));
            let (mut tight, mut loose) = (min_peak.clone(), min_peak);
            polish(&motor, &grid, &mut tight, torque, 1e-7);
            polish(&motor, &grid, &mut loose, torque, SEPARABLE_SLACK);
            let loss = |phi: &[f64]| mean_loss(&motor, &grid, phi);
            assert!(loss(&one) <= loss(&tight) * (1.0 + 1e-4), "{} {}", loss(&one), loss(&tight));
            assert!(loss(&one) >= loss(&loose) * (1.0 - 1e-6), "{} {}", loss(&one), loss(&loose));
            for g in 0..grid.k {
                assert!((grid.group_torque(&one, g) - torque).abs() < 1e-9 * torque);
            }
        }
    }

    /// The one problem leaves out the flux-limit rows of samples far below their cap near its
    /// expansion point; from a point far below the optimum (every row left out), the solution that
    /// breaks a cap is caught and the whole problem solved: the same peak, every cap kept.
    #[test]
    fn the_left_out_cap_rows_are_restored_when_a_cap_binds() {
        let motor = vr_rs1410::rs1410();
        let grid = Grid::new(&motor, 170.0, 1.0, 240).unwrap();
        let (min_peak, _) = global_min_peak(&motor, &grid, 170.0, false).unwrap().unwrap();
        let e = peak_difference(&min_peak);
        // The cap binds at the minimum peak (else this test would prove nothing).
        let binds = min_peak.iter().zip(&grid.cap).filter(|(f, c)| **f >= **c * (1.0 - 1e-6)).count();
        assert!(binds > 0, "no sample at its cap");
        let low: Vec<f64> = min_peak.iter().map(|f| 0.3 * f).collect();
        let (phi, _) = min_peak_least_loss(&motor, &grid, &low, 170.0, e, SEPARABLE_SLACK).expect("solved");
        assert!(peak_difference(&phi) <= e * (1.0 + SEPARABLE_SLACK + 1e-6), "{} {e}", peak_difference(&phi));
        for (f, c) in phi.iter().zip(&grid.cap) {
            assert!(*f <= c * (1.0 + 1e-7), "{f} above the cap {c}");
        }
        let mut exact = phi.clone();
        assert!(grid.project(&mut exact, 170.0));
        assert!(exact.iter().zip(&phi).all(|(a, b)| (a - b).abs() <= 1e-6 * grid.flux_limit), "torque not exact");
    }

    /// The separable model's minimum peak in one convex problem is global: no sequential LP from
    /// any start (the smooth start, every classic shape of the scan) gets below it, and the other
    /// convex formulation (a slope budget with `s² <= y`, the bisection's) proves that no profile
    /// has a peak 0.2 % lower.
    #[test]
    fn the_separable_minimum_peak_is_global() {
        let motor = vr_rs1410::rs1410();
        for (torque, samples) in [(170.0, 60), (100.0, 120)] {
            let grid = Grid::new(&motor, torque, 1.0, samples).unwrap();
            let (phi, _) = global_min_peak(&motor, &grid, torque, false).unwrap().unwrap();
            let e = peak_difference(&phi);
            assert!(grid.project(&mut phi.clone(), torque));
            let o = SlpOptions::default();
            let mut starts = vec![feasible_start(&motor, &grid, torque).unwrap()];
            starts.extend(super::super::classic::candidates(&motor, &grid, torque).into_iter().step_by(37));
            for start in starts {
                let run = slp(&motor, &grid, start, torque, Peak::BackEmf, &o, 0.1 * grid.flux_limit);
                assert!(
                    peak_difference(&run.phi) >= e * (1.0 - 1e-6),
                    "SLP {} below the convex {e}",
                    peak_difference(&run.phi)
                );
            }
            let below = SlopeBudget::uniform(grid.n, e * (1.0 - 2e-3));
            let none = min_loss_convex(&motor, &grid, &phi, torque, &below, 1, STRATEGY).unwrap();
            assert!(none.is_none(), "a profile below the convex minimum {e}");
        }
    }

    /// An SLP cut short returns its best feasible profile with the reason, not an error; the
    /// bisection after it (a convex feasibility problem per step, for the separable model a proof)
    /// then takes the design to the certified minimum all the same.
    #[test]
    fn an_slp_cut_short_says_so_and_the_bisection_completes_it() {
        let motor = vr_rs1410::rs1410();
        let grid = Grid::new(&motor, 170.0, 1.0, 60).unwrap();
        let o = SlpOptions { max_iterations: 2, ..SlpOptions::default() };
        let start = feasible_start(&motor, &grid, 170.0).unwrap();
        let run = slp(&motor, &grid, start, 170.0, Peak::BackEmf, &o, 0.1 * grid.flux_limit);
        let why = run.short.unwrap_or_default();
        assert!(why.contains("stopped after 2 LPs"), "{why}");
        let mut p = run.phi.clone();
        assert!(grid.project(&mut p, 170.0) && p.iter().zip(&run.phi).all(|(a, b)| (a - b).abs() < 1e-9));
        let short = min_voltage(&motor, 170.0, 1.0, 60, &o).unwrap();
        let full = min_voltage(&motor, 170.0, 1.0, 60, &SlpOptions::default()).unwrap();
        assert!(full.notes.is_empty() && short.notes.is_empty(), "{:?} {:?}", full.notes, short.notes);
        let (a, b) = (short.peak_slope(), full.peak_slope());
        assert!((a - b).abs() <= 2e-3 * b, "cut short {a} vs full {b}");
        assert!(short.metrics(&motor, 1.0).torque_ripple_pp_percent < 1e-6);
    }
}
