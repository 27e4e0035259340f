//! Min-bus-voltage's descent: sequential quadratic programming on the bus peak
//! `max |w (Phi(k+1) - Phi(k)) / spacing + r i_e|` (both ends `e` of every step), in the fluxes.
//!
//! Each subproblem is the LP of the peak about the iterate (the slopes exact in the fluxes, the
//! ohmic drop `r i(theta, Phi)` and the torque rows linearized, a box trust region) plus the
//! Lagrangian's curvature: every nonlinearity is one sample's (its current, its phase torque), so
//! the Hessian is diagonal, `sum_rows z_row r i''(Phi_e) + sum_groups z_g T''(Phi)`, with the
//! multipliers `z` the previous subproblem's duals (the first subproblem is the LP). Negative
//! entries (the falling steps, where `-r i` is concave in a saturating flux) are clipped at zero,
//! which leaves a convex QP of the LP's size (clarabel). The second derivatives are central
//! differences of the model's flux derivatives. The trust-region loop and its ratio test on the
//! true peak are [`descent`]'s; the model's prediction includes the quadratic term. Because the
//! clipped model is more curved than the problem, a step that gains well above its prediction is
//! tried at twice and four times its length.
//!
//! Each candidate is projected onto the exact torque before its ratio test, and that projection
//! knows nothing of the bus rows: near the minimum it can undo all that the QP gained (the Maratos
//! effect of a minimax; the noisy-current 8/6 at 90 %, 157.08 rad/s stopped after 60 QPs with the
//! candidate on its model to 1e-5 and the projection above it). Where the projected step keeps
//! less than half its prediction, a second-order correction: the same QP with each sample's torque
//! and current offset by their linearization errors at the candidate.
//!
//! Why the fluxes and not `y = Phi²` (the earlier bus LP's variables, where the torque is nearly
//! linear): in `y` every slope row has `sqrt(y)` in it, whose curvature is large at the foot of a
//! rise (`-1/(4 Phi³)`); the Lagrangian's sum cancels it along a chain of active steps (each sample
//! ends one step and starts the next), but each row keeps it, so the model missed half of what a
//! step did and the trust region crawled (the 8/6 at 9.086 N·m, 7.854 rad/s: 13.872 V after 40 QPs,
//! a ratio of 0.4 at every step). In the fluxes the slope rows are exact and only the ohmic drop
//! is curved.

use vr_core::{MagneticModel, Motor};

use super::lp::Problem;
use super::voltage::{descent, onto_torque, torque_rows_in_flux, trust_box_in_flux, Peak, Slp, STALL_WINDOW};
use super::{Grid, SlpOptions};

/// Times a step that gains well above its prediction is doubled ([`descent`]'s `extend`).
const EXTEND: usize = 3;
/// The QPs' solver tolerance.
const QP_TOLERANCE: f64 = 1e-6;
/// A step whose projection onto the exact torque keeps less than this fraction of the predicted
/// decrease gets the second-order correction.
const SOC_BELOW: f64 = 0.5;

/// The bus peak's descent from the feasible `phi` (exact torque), never failing once started (see
/// [`super::voltage::slp`], whose [`Peak::Bus`] this is).
pub(crate) fn sqp<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    phi: Vec<f64>,
    torque: f64,
    speed: f64,
    options: &SlpOptions,
    trust: f64,
) -> Slp {
    let n = grid.n;
    let bus = Peak::Bus { speed };
    let mut duals: Option<Vec<f64>> = None;
    let step = |phi: &[f64], trust: f64| {
        let lin = grid.linearize(phi);
        let curvature = duals
            .as_deref()
            .map(|z| curvature(motor, grid, phi, z).into_iter().map(|v| v.max(0.0)).collect::<Vec<_>>());
        let solve = |lin: &[(f64, f64)], shift: Option<&[f64]>| {
            let mut qp = build_qp_shifted(motor, grid, lin, phi, torque, trust, speed, shift);
            // Solved to 1e-6 (gap and feasibility), not the default 1e-8: fewer interior-point
            // iterations, and fewer QPs in all (the 8/6 at 9.086 N·m, 7.854 rad/s: 39 against 60).
            qp.tolerance = QP_TOLERANCE;
            if let Some(h) = &curvature {
                qp.p_diag = h.iter().copied().chain([0.0]).collect();
                for (k, f) in phi.iter().enumerate() {
                    qp.q[k] = -h[k] * f;
                }
            }
            qp.solve_with_duals()?.ok_or_else(|| "LP/QP solver ended PrimalInfeasible".to_string())
        };
        let (x, z) = solve(&lin, None)?;
        // The model's peak: the bound `V` and the quadratic term about `phi`.
        let quadratic = |x: &[f64]| {
            curvature
                .as_ref()
                .map_or(0.0, |h| 0.5 * h.iter().zip(phi).zip(x).map(|((h, f), v)| h * (v - f).powi(2)).sum::<f64>())
        };
        let model = x[n] + quadratic(&x);
        let clip = |x: &[f64]| x[..n].iter().zip(&grid.cap).map(|(v, c)| v.clamp(0.0, *c)).collect::<Vec<f64>>();
        let cand = clip(&x);
        duals = Some(z);
        // The second-order correction: where the step projected onto the exact torque would not
        // keep half of what the model predicts (the projection, blind to the bus rows, lifts the
        // peak: the Maratos effect of a minimax), the same QP again with each sample's torque and
        // current offset by their linearization errors at the candidate, so that its rows hold
        // there to second order; the better of the two steps is taken (the model's prediction,
        // for the ratio test, stays the first QP's).
        let best = bus.of(motor, grid, phi);
        let first = onto_torque(motor, grid, torque, bus, cand.clone()).map_or(f64::INFINITY, |(_, e)| e);
        if best - first >= SOC_BELOW * (best - model) || best <= model {
            return Ok(Some((cand, model)));
        }
        let m = motor.magnetics();
        let soc_lin: Vec<(f64, f64)> = lin
            .iter()
            .enumerate()
            .map(|(i, &(t, dt))| (t + grid.torque(i, cand[i]) - (t + dt * (cand[i] - phi[i])), dt))
            .collect();
        let shift: Vec<f64> = (0..n)
            .map(|k| {
                let x = grid.position(k);
                m.current(x, cand[k]) - m.current(x, phi[k]) - m.dcurrent_dflux(x, phi[k]) * (cand[k] - phi[k])
            })
            .collect();
        let Ok((xs, _)) = solve(&soc_lin, Some(&shift)) else { return Ok(Some((cand, model))) };
        let corrected = clip(&xs);
        let second = onto_torque(motor, grid, torque, bus, corrected.clone()).map_or(f64::INFINITY, |(_, e)| e);
        Ok(Some((if second < first { corrected } else { cand }, model)))
    };
    let stall = (STALL_WINDOW, options.tolerance);
    let names = ["QP", "QPs", "the last QP"];
    descent(motor, grid, phi, torque, bus, options, trust, stall, names, EXTEND, 0, step)
}

/// The LP of the bus peak about `phi`: variables `[Phi_0..Phi_{N-1}, V]`; rows, in this order (the
/// order of the duals [`curvature`] reads): the torque of each group linearized, the trust-region
/// box of each sample (upper, lower), and for each step `k -> k+1` and each end `e` of it (`k`,
/// then `k+1`) `w (Phi(k+1) - Phi(k)) / spacing + r i(e) <= V` and its negative, the current
/// linearized.
#[cfg(test)]
pub(crate) fn build_qp<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    lin: &[(f64, f64)],
    phi: &[f64],
    torque: f64,
    trust: f64,
    speed: f64,
) -> Problem {
    build_qp_shifted(motor, grid, lin, phi, torque, trust, speed, None)
}

/// [`build_qp`] with each sample's linearized current offset by `shift` (A; the second-order
/// correction's).
#[allow(clippy::too_many_arguments)]
fn build_qp_shifted<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    lin: &[(f64, f64)],
    phi: &[f64],
    torque: f64,
    trust: f64,
    speed: f64,
    shift: Option<&[f64]>,
) -> Problem {
    let n = grid.n;
    let mut lp = Problem::new(n + 1);
    torque_rows_in_flux(grid, lin, phi, torque, &mut lp);
    trust_box_in_flux(grid, phi, trust, &mut lp);
    let gain = speed / (grid.period / n as f64);
    let r = motor.resistance_ohm();
    let m = motor.magnetics();
    // r i ≈ r (ci + di Phi).
    let (mut ci, mut di) = (vec![0.0; n], vec![0.0; n]);
    for k in 0..n {
        let x = grid.position(k);
        let (i, d) = (m.current(x, phi[k]), m.dcurrent_dflux(x, phi[k]));
        di[k] = d;
        ci[k] = i - d * phi[k] + shift.map_or(0.0, |s| s[k]);
    }
    for k in 0..n {
        let a = (k + 1) % n;
        for e in [k, a] {
            let mut row = vec![(a, gain), (k, -gain)];
            if let Some(c) = row.iter_mut().find(|(j, _)| *j == e) {
                c.1 += r * di[e];
            }
            let c0 = r * ci[e];
            let mut pos = row.clone();
            pos.push((n, -1.0));
            lp.le(pos, -c0);
            let neg = row.iter().map(|(j, v)| (*j, -v)).chain([(n, -1.0)]).collect();
            lp.le(neg, c0);
        }
    }
    lp.q[n] = 1.0;
    lp
}

/// The diagonal Hessian in the fluxes of [`build_qp`]'s Lagrangian, its rows weighted by their
/// multipliers `z` (clarabel's duals, in the rows' order; [`sqp`] clips its negative entries): the
/// torque rows' `z_g T''(Phi)` and the bus rows' `(z_pos - z_neg) r i''(Phi_e)`, the second
/// derivatives by central differences of the model's flux derivatives (a step of 1e-4 of the flux,
/// one-sided at the cap).
fn curvature<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, phi: &[f64], z: &[f64]) -> Vec<f64> {
    let n = grid.n;
    let floor = 1e-3 * grid.flux_limit;
    let r = motor.resistance_ohm();
    let m = motor.magnetics();
    let (mut lo, mut hi) = (phi.to_vec(), phi.to_vec());
    for k in 0..n {
        let d = 1e-4 * phi[k].max(floor);
        hi[k] = (phi[k] + d).min(grid.cap[k]);
        lo[k] = (hi[k] - 2.0 * d).max(0.0);
    }
    let mut h = vec![0.0; n];
    let (up, down) = (grid.linearize(&hi), grid.linearize(&lo));
    for (g, zg) in z[..grid.k].iter().enumerate() {
        for i in grid.group(g) {
            h[i] += zg * (up[i].1 - down[i].1) / (hi[i] - lo[i]);
        }
    }
    // Each sample's rows' weight: it ends one step and starts the next, two rows (and their
    // negatives) each.
    let bus = grid.k + 2 * n;
    let mut weight = vec![0.0; n];
    for k in 0..n {
        let a = (k + 1) % n;
        for (j, e) in [k, a].into_iter().enumerate() {
            weight[e] += z[bus + 4 * k + 2 * j] - z[bus + 4 * k + 2 * j + 1];
        }
    }
    for (k, w) in weight.iter().enumerate() {
        let x = grid.position(k);
        let d2 = (m.dcurrent_dflux(x, hi[k]) - m.dcurrent_dflux(x, lo[k])) / (hi[k] - lo[k]);
        h[k] += w * r * d2;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The diagonal Hessian against the true Lagrangian: the rows of [`build_qp`] written out
    /// from the model (each step's `±(w (Phi(k+1) - Phi(k)) / spacing + r i(e))`, each group's
    /// torque), weighted by arbitrary multipliers in the rows' order, and differenced twice along
    /// each flux; and the Lagrangian is separable: a mixed difference of two neighbouring fluxes is
    /// zero. The RS-1410 at 120 N·m: its torque `h Phi²` and its current are both curved in `Phi`.
    #[test]
    fn the_curvature_is_the_lagrangians_second_difference() {
        let motor = vr_rs1410::rs1410();
        let (torque, speed) = (120.0, 6.0);
        let grid = Grid::new(&motor, torque, speed, 60).unwrap();
        let n = grid.n;
        let phi = super::super::min_copper(&motor, torque, n).unwrap().flux_wb;
        let phi: Vec<f64> = phi.iter().enumerate().map(|(k, f)| 0.9 * f + 0.02 * grid.cap[k]).collect();
        let rows = grid.k + 6 * n;
        let z: Vec<f64> = (0..rows).map(|j| 0.5 + 0.4 * (j as f64 * 1.7).sin()).collect();
        let gain = speed / (grid.period / n as f64);
        let r = motor.resistance_ohm();
        let lagrangian = |f: &[f64]| -> f64 {
            let i = |k: usize| motor.magnetics().current(grid.position(k), f[k]);
            let mut l: f64 = (0..grid.k).map(|g| z[g] * (grid.group_torque(f, g) - torque)).sum();
            let bus = grid.k + 2 * n;
            for k in 0..n {
                let a = (k + 1) % n;
                for (j, e) in [k, a].into_iter().enumerate() {
                    let v = gain * (f[a] - f[k]) + r * i(e);
                    l += z[bus + 4 * k + 2 * j] * v - z[bus + 4 * k + 2 * j + 1] * v;
                }
            }
            l
        };
        let h = curvature(&motor, &grid, &phi, &z);
        let l0 = lagrangian(&phi);
        let largest = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(largest > 0.0);
        for k in 0..n {
            let d = 1e-4 * grid.cap[k];
            let at = |dk: f64, dj: f64| {
                let mut f = phi.clone();
                f[k] += dk;
                f[(k + 1) % n] += dj;
                lagrangian(&f)
            };
            let second = (at(d, 0.0) - 2.0 * l0 + at(-d, 0.0)) / (d * d);
            assert!((second - h[k]).abs() <= 1e-4 * largest, "sample {k}: {second} against {}", h[k]);
            let mixed = (at(d, d) - at(d, -d) - at(-d, d) + at(-d, -d)) / (4.0 * d * d);
            assert!(mixed.abs() <= 1e-4 * largest, "samples {k}, {}: {mixed}", k + 1);
        }
    }
}
