//! The least lossy profile under the bus from a profile that already fits, on any model: a
//! feasible trust-region sequential convex method.
//!
//! `min` mean copper loss subject to the exact ripple-free torque (34b), the flux cap (34a) and the
//! bus `max_n |w (Phi(n+1) - Phi(n-1)) / (2 period / N) + r i(n)| <= V` (the contract's bus peak).
//! For a flux map the torque is not linear in `Phi²` (it is strongly convex in it where the iron
//! saturates), so [`super::convex`]'s problem with the torque rows linearized about the iterate and
//! no trust region can be inconsistent far from the optimum and stop before its first step (the
//! speed-scheduled profile of a 16/12 flux map at a tenth of its torque then fell back to a classic
//! shape 40 % lossier than the copper-level profiles that fit). Here every iterate fits:
//!
//! - each step is one convex problem in `y = Phi²` (the slopes exact through `s² <= y`, as in
//!   `convex`): the loss's second-order model, the torque rows linearized about the iterate (so that
//!   the iterate itself satisfies them), each step's rise and fall within what the bus leaves after
//!   the ohmic drop of the iterate's currents (or the step the iterate already takes, where that is
//!   more: the iterate is always a solution), and `Phi` within a trust region about the iterate;
//! - its solution is put back on the exact torque by the least flux move
//!   ([`Grid::project_least_move`]) and accepted only when it fits under the bus (the contract's
//!   central difference, the currents its own) and its true loss is lower; the region grows after
//!   a step the model predicted well and shrinks after a rejected one.
//!
//! So the result is never lossier than the start and always fits. `ScheduledDesigner` starts it
//! from the least lossy of: the minimum-loss problem from the copper optimum and from the best
//! fitting shape of the scan ([`fit_from`], the same convex problem with no trust region, re-solved
//! until its solution fits); the classic shapes of the scan that fit; and the classic shape found
//! by [`refined_classic`], a pattern search on overlap and turn-on from every family's best shape
//! of the scan, to a 256th of the scan's spacing; or from the minimum-peak-voltage profile where
//! none of those fits; and from the blend of that start with the copper optimum nearest the copper
//! optimum that still fits. So the design is never lossier than the least lossy shape that the
//! search finds in any family. That is a guarantee to the search's resolution, not over the
//! continuum of overlaps and turn-ons: a shape in a sliver of fitting overlaps and turn-ons that
//! the search does not reach could still be less lossy. Tested against a finer brute-force scan
//! (20 overlaps x 30 turn-ons x 4 families, none of the scan's own) on every unseen, shipped and
//! quirky flux map, at a tenth and half the torque, under the tightest and a doubled bus: never
//! lossier, the least margin 0.1 %. The descent itself is local (the problem is not convex in
//! `Phi²` on a flux map): it only improves on its start.

use vr_core::{MagneticModel, Motor};

use super::convex::sample_terms;
use super::lp::Problem;
use super::scheduled::peak_bus_voltage;
use super::{mean_loss, Grid};

/// Largest trust region (a fraction of the flux limit), and the smallest before the loop stops.
const TRUST_MAX: f64 = 0.25;
const TRUST_MIN: f64 = 1e-5;
/// The loop stops when a step's model predicts less than this (relative) decrease of the loss.
const TOLERANCE: f64 = 1e-5;
/// The bus rows aim this fraction below the bus, against the change of the currents in a step
/// (raised after a step that the currents' change took over the bus, lowered after an accepted one).
const MARGIN: f64 = 1e-4;
const MARGIN_MAX: f64 = 0.02;
/// The solver's tolerance for [`convex_step`] (gap and feasibility, on problems of order one).
const STEP_TOLERANCE: f64 = 1e-8;
/// [`min_loss_scaled`]'s: at 1e-8 its problems end `AlmostSolved` after the solver's 200
/// iterations on the fine 8/6 flux map; at 1e-6 they are solved in about 65, and the polish
/// loses no more (measured on issue 19's points, see `min_loss_scaled`).
const POLISH_TOLERANCE: f64 = 1e-6;

/// The least lossy profile under the bus that [`least_loss_under_bus`] finds from the fitting
/// `start` and from the profile between it and the copper optimum `copper` (`Phi²` blended, put on
/// the exact torque) nearest the copper optimum that still fits (no blend when `copper` is `None`:
/// a copper optimum that jumps); never lossier than `start`.
pub(crate) fn least_loss_from<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    copper: Option<&[f64]>,
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
) -> Vec<f64> {
    let loss = |p: &[f64]| mean_loss(motor, grid, p);
    let mut from = start.to_vec();
    if let Some(b) = copper.and_then(|c| blend_start(motor, grid, c, start, torque, speed, bus_voltage_v)) {
        if loss(&b) < loss(&from) {
            from = b;
        }
    }
    // One descent, with the bus rows of [`bus_rows`] (where the iterate sits at the bus, the step
    // rows' fixed currents let a step raise the ohmic drop over it) and each step's second-order
    // correction of the torque (which put the rows' conservative stops right: the end-row 8/6 at
    // 10 %, 0.98 of the bus's end, 65.72 W with the rows before, 13.76 W now, as without them).
    // Session 13 ran a descent without the rows first and the rows' one only where that stalled;
    // with the correction the second one is no longer needed.
    match least_loss_under_bus(motor, grid, &from, torque, speed, bus_voltage_v, ITERATIONS) {
        Some(p) if loss(&p) < loss(start) => p,
        _ if loss(&from) < loss(start) => from,
        _ => start.to_vec(),
    }
}

/// Most convex problems of [`least_loss_from`].
const ITERATIONS: usize = 60;

/// The blend `Phi² = (1 - t) copper² + t start²` (put on the exact torque by the least flux move)
/// with the smallest `t` found by bisection that fits under the bus; `None` when no blend short of
/// `start` itself does.
fn blend_start<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    copper: &[f64],
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
) -> Option<Vec<f64>> {
    if copper.len() != start.len() {
        return None;
    }
    let at = |t: f64| -> Option<Vec<f64>> {
        let mut phi: Vec<f64> = copper.iter().zip(start).map(|(c, s)| ((1.0 - t) * c * c + t * s * s).sqrt()).collect();
        (grid.project_least_move(&mut phi, torque)
            && exact(grid, &phi, torque)
            && peak_bus_voltage(motor, grid, speed, &phi) <= bus_voltage_v)
            .then_some(phi)
    };
    let (mut lo, mut hi, mut best) = (0.0, 1.0, None);
    for _ in 0..16 {
        let t = 0.5 * (lo + hi);
        match at(t) {
            Some(p) => {
                hi = t;
                best = Some(p);
            }
            None => lo = t,
        }
    }
    best
}

/// A classic shape of the scan with its copper loss and its bus peak at the design point.
pub(crate) struct Scanned<'s> {
    pub shape: super::ClassicShape,
    pub overlap_fraction: f64,
    pub turn_on: f64,
    pub flux: &'s [f64],
    pub loss: f64,
    pub bus: f64,
}

/// The least lossy classic shape under `bus_voltage_v` at `speed` that a pattern search on overlap
/// and turn-on finds from the scan `scan` (every family at its overlaps and turn-ons): from each
/// family's least lossy shape that fits (or, where none of the family's fits, its least bus peak)
/// and from the scan's least bus peak, moves along both axes and both diagonals, the steps halved
/// from half the scan's spacing (0.05 of the phase shift, a 48th of the period) [`LEVELS`] times,
/// each move taken when the shape fits and is less lossy, or, while it does not fit, when its bus
/// peak is lower. The scan's grid misses shapes that fit where none of its own does, or that fit
/// with less loss (the least lossy shape that fits lies on the edge of the shapes that fit, which
/// the grid crosses); this finds them, in every family, to a 256th of the scan's spacing. `None`
/// when no shape found fits. Its fluxes and loss.
pub(crate) fn refined_classic<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    scan: &[Scanned],
) -> Option<(Vec<f64>, f64)> {
    use super::ClassicShape;
    let fits = |s: &Scanned| s.bus <= bus_voltage_v;
    let mut seeds: Vec<&Scanned> = Vec::new();
    for family in [ClassicShape::Linear, ClassicShape::Cubic, ClassicShape::Sinusoidal, ClassicShape::Exponential] {
        let of = || scan.iter().filter(move |s| s.shape == family);
        let seed = of()
            .filter(|s| fits(s))
            .min_by(|a, b| a.loss.total_cmp(&b.loss))
            .or_else(|| of().min_by(|a, b| a.bus.total_cmp(&b.bus)));
        seeds.extend(seed);
    }
    // The least bus peak of all, which near the end of the bus lies in another basin of overlaps
    // and turn-ons than the least lossy shape that fits.
    seeds.extend(scan.iter().min_by(|a, b| a.bus.total_cmp(&b.bus)));
    seeds.dedup_by(|a, b| a.shape == b.shape && a.overlap_fraction == b.overlap_fraction && a.turn_on == b.turn_on);
    let full = super::classic::whole_shares(grid, torque);
    seeds
        .into_iter()
        .filter_map(|seed| refine(motor, grid, torque, speed, bus_voltage_v, seed, &full))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Halvings of the steps of [`refined_classic`]'s pattern search.
const LEVELS: usize = 8;

/// The bus peak at `speed` ([`peak_bus_voltage`] to the bit) and the copper loss
/// ([`mean_loss`] to the bit) of `phi`, each sample's current evaluated once.
pub(crate) fn bus_and_loss<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, speed: f64, phi: &[f64]) -> (f64, f64) {
    let n = phi.len();
    let spacing2 = 2.0 * grid.period / n as f64;
    let r = motor.resistance_ohm();
    let (mut peak, mut sum) = (0.0f64, 0.0);
    for k in 0..n {
        let i = motor.magnetics().current(grid.position(k), phi[k]);
        let d = phi[(k + 1) % n] - phi[(k + n - 1) % n];
        peak = peak.max((speed * d / spacing2 + r * i).abs());
        sum += i.powi(2);
    }
    (peak, r * grid.p as f64 * sum / grid.n as f64)
}

/// A move of the pattern search: its score, overlap, turn-on and fluxes.
type Move = ((u8, f64), f64, f64, Vec<f64>);

/// The pattern search of [`refined_classic`] from one seed shape: the fluxes and loss of the
/// least lossy shape found that fits.
fn refine<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    seed: &Scanned,
    full: &[f64],
) -> Option<(Vec<f64>, f64)> {
    // (fits, loss or bus peak): lower is better, fitting first.
    let score = |bus: f64, loss: f64| if bus <= bus_voltage_v { (0u8, loss) } else { (1, bus) };
    let better = |a: (u8, f64), b: (u8, f64)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    let shape = seed.shape;
    let mut best = (seed.overlap_fraction, seed.turn_on, seed.flux.to_vec());
    let mut best_score = score(seed.bus, seed.loss);
    let (mut d_ov, mut d_on) = (0.05, grid.period / 48.0);
    for _ in 0..LEVELS {
        loop {
            let mut moved: Option<Move> = None;
            for (a, b) in
                [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
            {
                let ov = (best.0 + a * d_ov).clamp(0.01, 1.0);
                let on = best.1 + b * d_on;
                if ov == best.0 && b == 0.0 {
                    continue;
                }
                let Some(p) = super::classic::shape_on(grid, shape, ov, on, torque, full) else {
                    continue;
                };
                let (bus, loss) = bus_and_loss(motor, grid, speed, &p);
                let sc = score(bus, loss);
                if better(sc, best_score) && !matches!(&moved, Some((s, ..)) if !better(sc, *s)) {
                    moved = Some((sc, ov, on, p));
                }
            }
            let Some((sc, ov, on, p)) = moved else { break };
            best = (ov, on, p);
            best_score = sc;
        }
        d_ov *= 0.5;
        d_on *= 0.5;
    }
    (best_score.0 == 0).then_some((best.2, best_score.1))
}

/// Whether `phi` carries exactly `torque` in every group (to the projection's 1e-9).
fn exact(grid: &Grid, phi: &[f64], torque: f64) -> bool {
    (0..grid.k).all(|g| (grid.group_torque(phi, g) - torque).abs() <= 1e-8 * torque.abs())
}

/// The least lossy profile under `bus_voltage_v` at `speed` found from `start`, which must fit
/// (exact torque, bus peak at most the bus); `None` when it does not, or when no step improves on
/// it. At most `max_iterations` convex problems, each with [`bus_rows`].
pub(crate) fn least_loss_under_bus<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    max_iterations: usize,
) -> Option<Vec<f64>> {
    let n = grid.n;
    if !(speed > 0.0) || start.len() != n {
        return None;
    }
    let fits = |phi: &[f64]| peak_bus_voltage(motor, grid, speed, phi) <= bus_voltage_v;
    if !fits(start) || !exact(grid, start, torque) {
        return None;
    }
    // The trust region in units of the start's own peak flux (a small torque's is a few hundredths
    // of the limit: a region in units of the limit let the torque's linearization error, which the
    // projection puts right by moving fluxes, take steps far over the bus).
    let lim = flux_scale(grid, start);
    let mut margin = MARGIN;
    let mut phi = start.to_vec();
    let mut loss = mean_loss(motor, grid, &phi);
    let mut trust = 0.05 * lim;
    let mut improved = false;
    for _ in 0..max_iterations {
        if trust < TRUST_MIN * lim {
            break;
        }
        let i = currents(motor, grid, &phi);
        let aim = bus_voltage_v * (1.0 - margin);
        // The step's problem, its torque rows shifted by `error` (the second-order correction's).
        let step = |error: Option<&[f64]>| {
            convex_step(motor, grid, &phi, loss, torque, speed, aim, (&i, &i), Some(trust), STEP_TOLERANCE, true, error)
        };
        let Some((sol, predicted)) = step(None) else {
            trust *= 0.25;
            continue;
        };
        if predicted <= TOLERANCE * loss {
            break;
        }
        let mut cand = sol.clone();
        if !grid.project_least_move(&mut cand, torque) {
            trust *= 0.25;
            continue;
        }
        if !fits(&cand) {
            // Second-order correction: the torque rows' error at the step (the torque is not
            // linear in `Phi²` on a flux map) moved by the projection over the bus; the same
            // problem with the rows shifted by that error lands on the torque to second order.
            let error: Vec<f64> = (0..grid.k).map(|g| grid.group_torque(&sol, g) - torque).collect();
            if let Some((mut c2, _)) = step(Some(&error)) {
                if grid.project_least_move(&mut c2, torque) && fits(&c2) {
                    cand = c2;
                }
            }
        }
        if !fits(&cand) {
            // Over the bus by the currents' change in the step: aim further below it.
            margin = (4.0 * margin).min(MARGIN_MAX);
            trust *= 0.5;
            continue;
        }
        let l = mean_loss(motor, grid, &cand);
        let ratio = (loss - l) / predicted;
        if ratio > 0.0 {
            margin = (0.5 * margin).max(MARGIN);
            phi = cand;
            loss = l;
            improved = true;
        }
        trust = if ratio > 0.75 {
            (2.0 * trust).min(TRUST_MAX * lim)
        } else if ratio > 0.25 {
            trust
        } else {
            0.25 * trust
        };
    }
    improved.then_some(phi)
}

/// A profile under `bus_voltage_v` at `speed` from any `start` (a copper optimum over the bus):
/// [`convex_step`] about it with no trust region and no allowance for the start's own steps, its
/// solution put on the exact torque by the least flux move; re-solved about each solution, with
/// the currents of every solution so far setting the budgets (the largest for rises, the smallest
/// for falls), until one fits, for each margin below the bus in turn (at most `rounds` problems a
/// margin). `None` when none fits. What `scheduled`'s minimum-loss problem does, scaled to order
/// one (its raw units cost a flux map dozens of interior-point iterations a problem).
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit_from<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    margins: &[f64],
    rounds: usize,
) -> Option<Vec<f64>> {
    if !(speed > 0.0) || start.len() != grid.n {
        return None;
    }
    for &margin in margins {
        let mut hi = currents(motor, grid, start);
        let mut lo = hi.clone();
        let mut from = start.to_vec();
        for _ in 0..rounds {
            let loss = mean_loss(motor, grid, &from);
            let aim = bus_voltage_v * (1.0 - margin);
            let Some((mut phi, _)) =
                convex_step(motor, grid, &from, loss, torque, speed, aim, (&hi, &lo), None, STEP_TOLERANCE, true, None)
            else {
                break;
            };
            if !grid.project_least_move(&mut phi, torque) {
                break;
            }
            if peak_bus_voltage(motor, grid, speed, &phi) <= bus_voltage_v {
                return Some(polish_fit(motor, grid, phi, torque, speed, bus_voltage_v, aim, rounds));
            }
            for (k, i) in currents(motor, grid, &phi).into_iter().enumerate() {
                hi[k] = hi[k].max(i);
                lo[k] = lo[k].min(i);
            }
            from = phi;
        }
    }
    None
}

/// [`fit_from`]'s solution `phi` that fits, improved by the same problem about it (the budgets
/// from its own currents) while its solution, or the point halfway or a quarter of the way to it in
/// `Phi²`, put on the exact torque, fits and loses less; at most `rounds` problems.
#[allow(clippy::too_many_arguments)]
fn polish_fit<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    mut phi: Vec<f64>,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    aim: f64,
    rounds: usize,
) -> Vec<f64> {
    let mut loss = mean_loss(motor, grid, &phi);
    'rounds: for _ in 0..rounds {
        let i = currents(motor, grid, &phi);
        let Some((target, predicted)) =
            convex_step(motor, grid, &phi, loss, torque, speed, aim, (&i, &i), None, STEP_TOLERANCE, true, None)
        else {
            break;
        };
        if predicted <= TOLERANCE * loss {
            break;
        }
        for t in [1.0, 0.5, 0.25] {
            let mut cand: Vec<f64> =
                phi.iter().zip(&target).map(|(a, b)| ((1.0 - t) * a * a + t * b * b).sqrt()).collect();
            if !grid.project_least_move(&mut cand, torque)
                || peak_bus_voltage(motor, grid, speed, &cand) > bus_voltage_v
            {
                continue;
            }
            let l = mean_loss(motor, grid, &cand);
            if l < loss {
                (phi, loss) = (cand, l);
                continue 'rounds;
            }
        }
        break;
    }
    phi
}

/// The minimum-loss problem `convex::min_loss_convex` solves (its sequential QPs in `y = Phi²` from
/// `start`, the first solution taken whole, then each step backtracked on the true loss, at most
/// `max_iterations` QPs), each QP the scaled [`convex_step`] with no trust region, the budgets from
/// the bus `aim` and the currents `(hi, lo)`: the same rows (and the central differences, which
/// the step rows imply), variables and objective of order one, solved to [`POLISH_TOLERANCE`].
/// min-bus-voltage's loss polish: on the fine 8/6 flux map at 450 rad/s the raw problems took 46 to
/// 198 interior-point iterations each and all ended `AlmostSolved`; these are solved in about 65.
/// `None` when the first problem has no solution.
#[allow(clippy::too_many_arguments)]
pub(crate) fn min_loss_scaled<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    start: &[f64],
    torque: f64,
    speed: f64,
    aim: f64,
    (hi, lo): (&[f64], &[f64]),
    max_iterations: usize,
) -> Option<Vec<f64>> {
    let n = grid.n;
    if start.len() != n || hi.len() != n || lo.len() != n {
        return None;
    }
    let weight = grid.p as f64 / n as f64;
    let project = |y: &mut Vec<f64>| grid.project_squared(y, torque);
    let flux = |y: &[f64]| -> Vec<f64> { y.iter().map(|v| v.max(0.0).sqrt()).collect() };
    let mut y: Vec<f64> = start.iter().map(|f| f * f).collect();
    let mut feasible = false;
    let mut loss = mean_loss(motor, grid, start);
    for _ in 0..max_iterations {
        let phi = flux(&y);
        let Some((sol, _)) =
            convex_step(motor, grid, &phi, loss, torque, speed, aim, (hi, lo), None, POLISH_TOLERANCE, false, None)
        else {
            if feasible {
                break;
            }
            return None;
        };
        let mut target: Vec<f64> = sol.iter().map(|f| f * f).collect();
        if !project(&mut target) {
            break;
        }
        if !feasible {
            // The first solution is feasible: take it whole.
            y = target;
            loss = mean_loss(motor, grid, &flux(&y));
            feasible = true;
            continue;
        }
        // Backtracking on the true loss along the (feasible) segment, as `min_loss_convex` does.
        let predicted: f64 = (0..n)
            .map(|k| {
                let (g, h) = sample_terms(motor, grid.position(k), y[k]);
                let d = target[k] - y[k];
                -weight * g * d - 0.5 * weight * h * d * d
            })
            .sum();
        let loss_of = |c: &[f64]| mean_loss(motor, grid, &flux(c));
        match super::convex::backtrack(&y, &target, loss, predicted, &project, &loss_of) {
            Some((cand, l)) => (y, loss) = (cand, l),
            None => break,
        }
    }
    let mut phi = flux(&y);
    // Remove the solver's last 1e-9 of torque error (a scaling per group, far below the slope margin).
    grid.project(&mut phi, torque);
    Some(phi)
}

/// The contract's bus peak about each sample `k` where the iterate `phi` comes near it
/// (`|w (Phi(k+1) - Phi(k-1)) / (2 period / N) + r i(k)|` above [`NEAR_BUS`] of `aim`), as one
/// linear row in the step's variables that bounds it from above: each flux that adds to it by the
/// tangent of `sqrt(y)` (`Phi <= y / 2c + c / 2`, `c` its flux at `phi`, at least a thousandth of the
/// limit), each that takes from it by the cone variable `t <= sqrt(y)`, the current by its tangent
/// in the flux. At most what `aim` leaves, or what the row gives at `phi` where that is more (so
/// that `phi` satisfies it: there the bus may not rise to first order). The step rows' budgets
/// take the iterate's currents as fixed, so where the iterate is at the bus they let a step raise
/// the current there and go over it by the drop's change, most of all where the flux rises from
/// zero: the trust region then shrank to nothing (the 8/6 at half torque and 0.9 of the bus's end
/// stopped 20 % above the loss it reached at 0.98).
fn bus_rows<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    phi: &[f64],
    speed: f64,
    aim: f64,
    scale: f64,
    qp: &mut Problem,
) {
    let y_scale = scale * scale;
    let n = grid.n;
    let r = motor.resistance_ohm();
    let slope = speed / (2.0 * grid.period / n as f64);
    let lim = grid.flux_limit;
    let floor = 1e-3 * lim;
    for k in 0..n {
        let (a, b) = ((k + 1) % n, (k + n - 1) % n);
        let x = grid.position(k);
        let i = motor.magnetics().current(x, phi[k]);
        let v = slope * (phi[a] - phi[b]) + r * i;
        if v.abs() <= NEAR_BUS * aim {
            continue;
        }
        let h = 1e-6 * lim;
        let lo = (phi[k] - h).max(0.0);
        let di = (motor.magnetics().current(x, phi[k] + h) - motor.magnetics().current(x, lo)) / (phi[k] + h - lo);
        // Rise (v > 0): slope (Phi_a - Phi_b) + r i_k; fall: slope (Phi_b - Phi_a) - r i_k.
        let (up, down) = if v > 0.0 { (a, b) } else { (b, a) };
        let mut row: Vec<(usize, f64)> = Vec::with_capacity(4);
        let mut constant = 0.0;
        let mut at_phi = 0.0;
        // A flux that adds, by its tangent: coefficient `c_y` on y, plus `c0`.
        let mut tangent = |j: usize, w: f64, row: &mut Vec<(usize, f64)>| {
            let c = phi[j].max(floor);
            row.push((j, w / (2.0 * c) * y_scale));
            constant += w * 0.5 * c;
            at_phi += w * (phi[j] * phi[j] / (2.0 * c) + 0.5 * c);
        };
        tangent(up, slope, &mut row);
        if v > 0.0 {
            tangent(k, r * di, &mut row);
        }
        // A flux that takes from it, by the cone variable `t` (`t <= Phi`; `t = Phi` at `phi`).
        row.push((n + down, -slope * scale));
        at_phi -= slope * phi[down];
        let current_constant = if v > 0.0 { r * (i - di * phi[k]) } else { -r * (i - di * phi[k]) };
        if v <= 0.0 {
            row.push((n + k, -r * di * scale));
            at_phi -= r * di * phi[k];
        }
        constant += current_constant;
        at_phi += current_constant;
        let rhs = aim.max(at_phi) - constant;
        qp.le(row.into_iter().map(|(j, c)| (j, c / aim)).collect(), rhs / aim);
    }
}

/// The flux that scales [`convex_step`]'s variables to order one: the profile's own peak (a
/// small torque's fluxes are a few hundredths of the limit, and scaled by the limit its problems
/// ended `InsufficientProgress`), at least a thousandth of the limit.
fn flux_scale(grid: &Grid, phi: &[f64]) -> f64 {
    phi.iter().fold(1e-3 * grid.flux_limit, |m, f| m.max(*f))
}

/// Where [`bus_rows`] bounds the linearized bus peak: above this fraction of the aim.
const NEAR_BUS: f64 = 0.9;

/// Phase current at each sample of a profile (A).
fn currents<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &[f64]) -> Vec<f64> {
    phi.iter().enumerate().map(|(k, f)| motor.magnetics().current(grid.position(k), *f)).collect()
}

/// One convex problem in `y = Phi²` about `phi` (its loss `loss`): the loss's second-order model,
/// the torque rows linearized about `phi`, each step's rise and fall (and the central difference
/// about each sample) within what the bus `aim` leaves after the ohmic drop of the currents
/// `(hi, lo)` (the largest at both ends for rises, the smallest for falls), the flux within its
/// cap and, with `trust` `t`, within `t` of `phi` (and under [`bus_rows`]), where the budgets are also never below the step
/// `phi` already takes (so that `phi` itself is a solution). Its fluxes `sqrt(y)` (each within its
/// cap) and the loss decrease the model predicts; `None` when the solver finds no solution.
#[allow(clippy::too_many_arguments)]
fn convex_step<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    phi: &[f64],
    loss: f64,
    torque: f64,
    speed: f64,
    aim: f64,
    (hi, lo): (&[f64], &[f64]),
    trust: Option<f64>,
    tolerance: f64,
    own_scale: bool,
    torque_error: Option<&[f64]>,
) -> Option<(Vec<f64>, f64)> {
    let n = grid.n;
    let flux_limit = grid.flux_limit;
    let lim = if own_scale { flux_scale(grid, phi) } else { flux_limit };
    let r = motor.resistance_ohm();
    let spacing = grid.period / n as f64;
    let weight = grid.p as f64 / n as f64;
    // With a trust region the iterate stays a solution: no budget below the step it takes.
    let keep = |b: f64| if trust.is_some() { b } else { f64::NEG_INFINITY };
    // Variables [u_0..u_{N-1}, t_0..t_{N-1}], scaled to order one: `u = y / Phi_max²` with
    // `y = Phi²`, `t = s / Phi_max` with `s² <= y` (so `t² <= u`); the rows and the objective
    // scaled too (the solver stalls on the raw units of a small machine).
    let y_scale = lim * lim;
    let mut qp = Problem::new(2 * n);
    for k in 0..n {
        let a = (k + 1) % n;
        let step = phi[a] - phi[k];
        // Rise and fall of step k: what the bus leaves over the ohmic drop at both ends, or the
        // step the iterate already takes; never below zero (the cone rows need c >= 0).
        let up = ((aim - r * hi[k].max(hi[a])) * spacing / speed).max(keep(step)).max(0.0) / lim;
        let down = ((aim + r * lo[k].min(lo[a])) * spacing / speed).max(keep(-step)).max(0.0) / lim;
        qp.le(vec![(a, 1.0), (k, -1.0), (n + k, -2.0 * up)], up * up);
        qp.le(vec![(k, 1.0), (a, -1.0), (n + a, -2.0 * down)], down * down);
        // The contract's central difference about `a` itself, where a start steeper than the
        // steps' budgets (a classic shape's edge) lets the two steps about `a` share it.
        let b = (a + 1) % n;
        let rise = phi[b] - phi[k];
        let up2 = ((2.0 * aim - 2.0 * r * hi[a]) * spacing / speed).max(keep(rise)).max(0.0) / lim;
        let down2 = ((2.0 * aim + 2.0 * r * lo[a]) * spacing / speed).max(keep(-rise)).max(0.0) / lim;
        qp.le(vec![(b, 1.0), (k, -1.0), (n + k, -2.0 * up2)], up2 * up2);
        qp.le(vec![(k, 1.0), (b, -1.0), (n + b, -2.0 * down2)], down2 * down2);
    }
    for (k, (f, cap)) in phi.iter().zip(&grid.cap).enumerate() {
        let (lo, hi) = match trust {
            Some(trust) => ((f - trust).max(0.0) / lim, (f + trust).min(*cap) / lim),
            None => (0.0, cap.min(flux_limit) / lim),
        };
        qp.le(vec![(k, 1.0)], hi * hi);
        qp.le(vec![(k, -1.0)], -(lo * lo));
        qp.soc([(vec![(k, -1.0)], 1.0), (vec![(n + k, -2.0)], 0.0), (vec![(k, -1.0)], -1.0)]);
    }
    if trust.is_some() {
        bus_rows(motor, grid, phi, speed, aim, lim, &mut qp);
    }
    let lin = grid.linearize(phi);
    for g in 0..grid.k {
        let (row, mut rhs) = grid.torque_row_squared(&lin, phi, g, torque);
        if let Some(e) = torque_error {
            rhs -= e[g];
        }
        qp.eq(row.into_iter().map(|(j, v)| (j, v * y_scale / torque)).collect(), rhs / torque);
    }
    qp.p_diag = vec![0.0; 2 * n];
    let y0: Vec<f64> = phi.iter().map(|f| f * f).collect();
    let loss_scale = loss.max(1e-12);
    let (mut grad, mut curv) = (vec![0.0; n], vec![0.0; n]);
    for (k, yk) in y0.iter().enumerate() {
        let (g, h) = sample_terms(motor, grid.position(k), *yk);
        (grad[k], curv[k]) = (weight * g, weight * h);
        qp.p_diag[k] = curv[k] * y_scale * y_scale / loss_scale;
        qp.q[k] = (grad[k] - curv[k] * yk) * y_scale / loss_scale;
    }
    qp.tolerance = tolerance;
    let sol = qp.solve_or_infeasible().ok().flatten()?;
    let sol: Vec<f64> = sol[..n].iter().map(|u| u * y_scale).collect();
    let predicted: f64 = (0..n)
        .map(|k| {
            let d = sol[k].clamp(0.0, flux_limit * flux_limit) - y0[k];
            -grad[k] * d - 0.5 * curv[k] * d * d
        })
        .sum();
    let fluxes = sol.iter().zip(&grid.cap).map(|(v, c)| v.max(0.0).sqrt().min(*c)).collect();
    Some((fluxes, predicted))
}
