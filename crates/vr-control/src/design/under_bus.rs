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
//! from the least lossy of the minimum-loss problems' own result, the classic shapes of the scan
//! that fit and the scan refined about its two best shapes ([`refined_classic`], a pattern search
//! on overlap and turn-on), or from the minimum-peak-voltage profile where none of those fits; and
//! from the blend of that start with the copper optimum nearest the copper optimum that still fits.
//! So the design is no lossier than any shape of the scan or of its refinement. It is a local
//! method on a non-convex problem: a classic shape in a basin of overlaps and turn-ons that neither
//! reaches can still be less lossy (on the mildly saturated 8/6 of `tests/it/unseen_tables.rs` at a
//! tenth of its torque under its tightest bus, 4.3 %).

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

/// The least lossy profile under the bus that [`least_loss_under_bus`] finds from the fitting
/// `start` and from the profile between it and the copper optimum `copper` (`Phi²` blended, put on
/// the exact torque) nearest the copper optimum that still fits; never lossier than `start`.
pub(crate) fn least_loss_from<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    copper: &[f64],
    start: &[f64],
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
) -> Vec<f64> {
    let loss = |p: &[f64]| mean_loss(motor, grid, p);
    let mut from = start.to_vec();
    if let Some(b) = blend_start(motor, grid, copper, start, torque, speed, bus_voltage_v) {
        if loss(&b) < loss(&from) {
            from = b;
        }
    }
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

/// The classic shape nearest the bus, refined: from two shapes of the scan at `speed` (the least
/// lossy that fits under `bus_voltage_v`, and the one with the least bus peak), a pattern
/// search on its overlap and turn-on (steps halved from a twentieth of the phase shift and a 48th
/// of the period, eight times), each move taken when the shape fits and is less lossy, or, while it
/// does not fit, when its bus peak is lower. The scan's grid of overlaps and turn-ons misses shapes
/// that fit where none of its own does, or that fit with less loss; this finds them nearby. `None`
/// when no shape carries the torque, or no refined one fits. The least lossy refined shape that
/// fits.
pub(crate) fn refined_classic<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
) -> Option<Vec<f64>> {
    use super::classic::{best_classic, ClassicObjective};
    let n = grid.n;
    // Two seeds: the least lossy shape that fits, and the one nearest to fitting (the least bus
    // peak), which near the end of the bus lies in another basin of overlaps and turn-ons.
    let seeds = [ClassicObjective::LossUnderBus(bus_voltage_v), ClassicObjective::BusPeak]
        .into_iter()
        .filter_map(|objective| best_classic(motor, torque, speed, n, objective).ok().flatten());
    seeds
        .filter_map(|seed| refine(motor, grid, torque, speed, bus_voltage_v, seed))
        .min_by(|a, b| mean_loss(motor, grid, a).total_cmp(&mean_loss(motor, grid, b)))
}

/// The pattern search of [`refined_classic`] from one seed shape.
fn refine<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    torque: f64,
    speed: f64,
    bus_voltage_v: f64,
    seed: (crate::profile::SampledProfile, super::ClassicShape, super::ClassicOptions),
) -> Option<Vec<f64>> {
    use super::classic::{classic, ClassicOptions};
    let n = grid.n;
    let (profile, shape, options) = seed;
    // (fits, loss or bus peak): lower is better, fitting first.
    let score = |phi: &[f64]| {
        let bus = peak_bus_voltage(motor, grid, speed, phi);
        if bus <= bus_voltage_v {
            (0, mean_loss(motor, grid, phi))
        } else {
            (1, bus)
        }
    };
    let better = |a: (u8, f64), b: (u8, f64)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    let mut best = (options.overlap_fraction, options.turn_on.unwrap_or(0.0), profile.flux_wb);
    let mut best_score = score(&best.2);
    let (mut d_ov, mut d_on) = (0.05, grid.period / 48.0);
    for _ in 0..8 {
        loop {
            let mut moved = false;
            for (a, b) in [(d_ov, 0.0), (-d_ov, 0.0), (0.0, d_on), (0.0, -d_on)] {
                let ov = (best.0 + a).clamp(0.01, 1.0);
                let on = best.1 + b;
                let Ok(p) =
                    classic(motor, shape, torque, n, &ClassicOptions { turn_on: Some(on), overlap_fraction: ov })
                else {
                    continue;
                };
                let sc = score(&p.flux_wb);
                if better(sc, best_score) {
                    best = (ov, on, p.flux_wb);
                    best_score = sc;
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        d_ov *= 0.5;
        d_on *= 0.5;
    }
    (best_score.0 == 0).then_some(best.2)
}

/// Whether `phi` carries exactly `torque` in every group (to the projection's 1e-9).
fn exact(grid: &Grid, phi: &[f64], torque: f64) -> bool {
    (0..grid.k).all(|g| (grid.group_torque(phi, g) - torque).abs() <= 1e-8 * torque.abs())
}

/// The least lossy profile under `bus_voltage_v` at `speed` found from `start`, which must fit
/// (exact torque, bus peak at most the bus); `None` when it does not, or when no step improves on
/// it. At most `max_iterations` convex problems.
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
    let lim = grid.flux_limit;
    let r = motor.resistance_ohm();
    let m = motor.magnetics();
    let spacing = grid.period / n as f64;
    let weight = grid.p as f64 / n as f64;
    let mut margin = MARGIN;
    let mut phi = start.to_vec();
    let mut loss = mean_loss(motor, grid, &phi);
    let mut trust = 0.05 * lim;
    let mut improved = false;
    for _ in 0..max_iterations {
        if trust < TRUST_MIN * lim {
            break;
        }
        let i: Vec<f64> = (0..n).map(|k| m.current(grid.position(k), phi[k])).collect();
        let aim = bus_voltage_v * (1.0 - margin);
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
            let up = ((aim - r * i[k].max(i[a])) * spacing / speed).max(step).max(0.0) / lim;
            let down = ((aim + r * i[k].min(i[a])) * spacing / speed).max(-step).max(0.0) / lim;
            qp.le(vec![(a, 1.0), (k, -1.0), (n + k, -2.0 * up)], up * up);
            qp.le(vec![(k, 1.0), (a, -1.0), (n + a, -2.0 * down)], down * down);
            // The contract's central difference about `a` itself, where a start steeper than the
            // steps' budgets (a classic shape's edge) lets the two steps about `a` share it.
            let b = (a + 1) % n;
            let rise = phi[b] - phi[k];
            let up2 = ((2.0 * aim - 2.0 * r * i[a]) * spacing / speed).max(rise).max(0.0) / lim;
            let down2 = ((2.0 * aim + 2.0 * r * i[a]) * spacing / speed).max(-rise).max(0.0) / lim;
            qp.le(vec![(b, 1.0), (k, -1.0), (n + k, -2.0 * up2)], up2 * up2);
            qp.le(vec![(k, 1.0), (b, -1.0), (n + b, -2.0 * down2)], down2 * down2);
        }
        for (k, (f, cap)) in phi.iter().zip(&grid.cap).enumerate() {
            let lo = (f - trust).max(0.0) / lim;
            let hi = (f + trust).min(*cap) / lim;
            qp.le(vec![(k, 1.0)], hi * hi);
            qp.le(vec![(k, -1.0)], -(lo * lo));
            qp.soc([(vec![(k, -1.0)], 1.0), (vec![(n + k, -2.0)], 0.0), (vec![(k, -1.0)], -1.0)]);
        }
        let lin = grid.linearize(&phi);
        for g in 0..grid.k {
            let (row, rhs) = grid.torque_row_squared(&lin, &phi, g, torque);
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
        qp.tolerance = 1e-8;
        let sol = match qp.solve_or_infeasible() {
            Ok(Some(sol)) => sol,
            _ => {
                trust *= 0.25;
                continue;
            }
        };
        let sol: Vec<f64> = sol[..n].iter().map(|u| u * y_scale).collect();
        let predicted: f64 = (0..n)
            .map(|k| {
                let d = sol[k].clamp(0.0, lim * lim) - y0[k];
                -grad[k] * d - 0.5 * curv[k] * d * d
            })
            .sum();
        if predicted <= TOLERANCE * loss {
            break;
        }
        let mut cand: Vec<f64> = sol[..n].iter().zip(&grid.cap).map(|(v, c)| v.max(0.0).sqrt().min(*c)).collect();
        if !grid.project_least_move(&mut cand, torque) {
            trust *= 0.25;
            continue;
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
