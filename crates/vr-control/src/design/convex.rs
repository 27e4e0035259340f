//! Minimum copper loss under a slope (peak-voltage) bound, solved as a convex problem in `y = Phi²`.
//!
//! In the squared fluxes `y_n = Phi_n²` the ripple-free torque (31), (34b) is linear,
//! `Σ_j h(x_j) y_j = T~`, the flux limit (34a) is a box `0 <= y <= Phi_max²`, and a slope bound
//! `|Phi_a - Phi_b| <= c` (36) is the pair `y_a <= y_b + 2 c sqrt(y_b) + c²` (and `a`, `b` swapped):
//! the right-hand side is concave in `y_b`, so each is a convex constraint. With an auxiliary
//! `s_b <= sqrt(y_b)` (a second-order cone, `s_b² <= y_b`) it reads `y_a - y_b - 2 c s_b <= c²`,
//! exactly, because the bound only loosens as `s_b` grows. The feasible set is therefore convex, and
//! the mean copper loss `r Σ i(x, sqrt(y))²` is convex in `y` for every separable model whose `F`
//! has non-negative coefficients (it is a sum of powers `y^p`, `p >= 1`, with positive weights): the
//! speed-scheduled problem then has one minimum, the global one.
//!
//! The solver is sequential: a separable second-order model of the loss about the iterate, minimized
//! over the exact feasible set (an SOCP, clarabel), then a backtracking line search on the true loss
//! along the segment (which stays feasible, the set being convex). No trust region, no projection.

use vr_core::{MagneticModel, Motor};

use super::lp::{Problem, Row};
use super::{mean_loss, Grid};
use crate::{ControlError, Result};

/// Derivative and (non-negative) curvature of one sample's loss `r i(x, sqrt(y))²` in `y = Phi²`.
pub(crate) fn sample_terms<M: MagneticModel>(motor: &Motor<M>, x: f64, y: f64) -> (f64, f64) {
    let r = motor.resistance_ohm();
    let m = motor.magnetics();
    // dL/dy = r i i' / Phi (from dPhi/dy = 1 / (2 Phi)); at Phi -> 0, i / Phi -> i'(0).
    let grad = |y: f64| {
        let phi = y.max(0.0).sqrt();
        let d = m.dcurrent_dflux(x, phi);
        let ratio = if phi > 1e-9 { m.current(x, phi) / phi } else { d };
        r * d * ratio
    };
    let g = grad(y);
    let dy = 1e-5 * y.max(1e-2);
    let curv = if y > dy { (grad(y + dy) - grad(y - dy)) / (2.0 * dy) } else { (grad(y + dy) - g) / dy };
    (g, curv.max(1e-9 * r))
}

/// How far the flux may rise and fall from each sample `k` to the next (Wb): `Phi(k+1) - Phi(k) <=
/// up[k]` and `Phi(k) - Phi(k+1) <= down[k]`. Two neighbouring steps bound the central difference,
/// so `up[k] = (V - r i) spacing / w` over both ends of step `k` bounds the voltage
/// `w (Phi(n+1) - Phi(n-1)) / (2 spacing) + r i(n)` by the bus `V` (and `down` with `+ r i`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SlopeBudget {
    pub up: Vec<f64>,
    pub down: Vec<f64>,
}

impl SlopeBudget {
    /// The same rise and fall everywhere: `2 |Phi(n+1) - Phi(n)| <= difference`, hence
    /// `|Phi(n+1) - Phi(n-1)| <= difference` (the paper's back-EMF bound, ohmic drop left out).
    pub fn uniform(n: usize, difference: f64) -> Self {
        SlopeBudget { up: vec![0.5 * difference; n], down: vec![0.5 * difference; n] }
    }
}

/// Minimum mean copper loss subject to exact torque, the flux limit and the slope budget, from the
/// expansion point `start` (feasibility not needed). `Ok(None)` when no profile meets the bound.
pub(crate) fn min_loss_convex<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    start: &[f64],
    torque: f64,
    budget: &SlopeBudget,
    max_iterations: usize,
    strategy: &str,
) -> Result<Option<Vec<f64>>> {
    let n = grid.n;
    let lim2 = motor.flux_limit_wb().powi(2);
    let weight = grid.p as f64 / n as f64;
    // The fixed part of the problem: variables [y_0..y_{N-1}, s_0..s_{N-1}]. The torque rows are the
    // model's torque linearized in `y` about the iterate, renewed every iteration (exact, and the
    // same every time, for the separable model).
    let mut base = Problem::new(2 * n);
    // Each step's rise and fall bounded (two neighbouring steps then bound the central difference).
    for k in 0..n {
        let (a, b) = ((k + 1) % n, k);
        let (up, down) = (budget.up[k], budget.down[k]);
        base.le(vec![(a, 1.0), (b, -1.0), (n + b, -2.0 * up)], up * up);
        base.le(vec![(b, 1.0), (a, -1.0), (n + a, -2.0 * down)], down * down);
    }
    for k in 0..n {
        base.le(vec![(k, 1.0)], lim2.min(grid.cap[k] * grid.cap[k]));
        base.le(vec![(k, -1.0)], 0.0);
        // (y + 1, 2 s, y - 1) in the cone: s² <= y.
        base.soc([(vec![(k, -1.0)], 1.0), (vec![(n + k, -2.0)], 0.0), (vec![(k, -1.0)], -1.0)]);
    }
    base.tolerance = 1e-8;
    let loss_of = |y: &[f64]| {
        let phi: Vec<f64> = y.iter().map(|v| v.max(0.0).sqrt()).collect();
        mean_loss(motor, grid, &phi)
    };
    let mut y: Vec<f64> = start.iter().map(|f| f * f).collect();
    let mut feasible = false;
    let mut loss = f64::INFINITY;
    let project = |y: &mut Vec<f64>| grid.project_squared(y, torque);
    for _ in 0..max_iterations {
        let mut qp = base.clone();
        let phi: Vec<f64> = y.iter().map(|v| v.max(0.0).sqrt()).collect();
        let lin = grid.linearize(&phi);
        for g in 0..grid.k {
            let (row, rhs) = grid.torque_row_squared(&lin, &phi, g, torque);
            qp.eq(row, rhs);
        }
        qp.p_diag = vec![0.0; 2 * n];
        for (k, yk) in y.iter().enumerate() {
            let (g, h) = sample_terms(motor, grid.position(k), *yk);
            qp.p_diag[k] = weight * h;
            qp.q[k] = weight * (g - h * yk);
        }
        let sol = match qp.solve_or_infeasible() {
            Ok(Some(sol)) => sol,
            // A general model's linearized torque rows can be inconsistent far from the optimum:
            // after a feasible iterate, stop there; before one, no solution found.
            Ok(None) | Err(_) if feasible => break,
            Ok(None) => return Ok(None),
            // Only a convex problem's solver failure is an error; a linearization's is not.
            Err(_) if !grid.linear_in_flux_squared() => return Ok(None),
            Err(reason) => return Err(ControlError::Solver { strategy: strategy.into(), reason }),
        };
        let mut target: Vec<f64> = sol[..n].iter().map(|v| v.clamp(0.0, lim2)).collect();
        if !project(&mut target) {
            break;
        }
        if !feasible {
            // The first solution is feasible: take it whole.
            y = target;
            loss = loss_of(&y);
            feasible = true;
            continue;
        }
        // Backtracking on the true loss along the (feasible) segment.
        let predicted: f64 = (0..n)
            .map(|k| {
                let d = target[k] - y[k];
                -(qp.q[k] + qp.p_diag[k] * y[k]) * d - 0.5 * qp.p_diag[k] * d * d
            })
            .sum();
        match backtrack(&y, &target, loss, predicted, &project, &loss_of) {
            Some((cand, l)) => (y, loss) = (cand, l),
            None => break,
        }
    }
    let mut phi: Vec<f64> = y.iter().map(|v| v.max(0.0).sqrt()).collect();
    // Remove the solver's last 1e-9 of torque error (a scaling per group, far below the slope margin).
    grid.project(&mut phi, torque);
    Ok(Some(phi))
}

/// The backtracking line search of the loss polishes ([`min_loss_convex`],
/// `under_bus::min_loss_scaled`): from the feasible `y` (in `Phi²`, its true loss `loss`) toward the
/// feasible `target`, the longest of 20 halved steps whose projection (`project`) succeeds and whose
/// true loss (`loss_of`) falls by at least 1e-4 of the step's share of the model's `predicted` gain
/// (Armijo). `None` when the predicted gain is negligible or no step is accepted.
pub(crate) fn backtrack(
    y: &[f64],
    target: &[f64],
    loss: f64,
    predicted: f64,
    project: &dyn Fn(&mut Vec<f64>) -> bool,
    loss_of: &dyn Fn(&[f64]) -> f64,
) -> Option<(Vec<f64>, f64)> {
    if predicted <= 1e-10 * loss.max(1.0) {
        return None;
    }
    let mut step = 1.0;
    for _ in 0..20 {
        let mut cand: Vec<f64> = y.iter().zip(target).map(|(a, b)| a + step * (b - a)).collect();
        if project(&mut cand) {
            let l = loss_of(&cand);
            if l <= loss - 1e-4 * step * predicted {
                return Some((cand, l));
            }
        }
        step *= 0.5;
    }
    None
}

/// One minimum-peak problem (29)-(36) in `y = Phi²`, solved as a single convex program.
///
/// The slope bound `|Phi_a - Phi_b| <= E/2` reads `y_a <= y_b + E sqrt(y_b) + E²/4` (see the
/// module). In `u = E²` the middle term is the geometric mean `sqrt(u y_b)`, which is concave in
/// `(u, y_b)` jointly: with `t_b² <= u y_b` (a rotated second-order cone) each bound is the linear
/// row `y_a - y_b - t_b - u/4 <= 0`, exact because it only loosens as `t_b` grows. Minimizing `u`
/// over that set is convex; with the torque rows linear in `y` (the separable model, eq. 11b) it is
/// the whole problem, and its solution is the global minimum peak. For any other model the torque
/// rows are linearized about `about` and `trust` (flux units) bounds the step.
///
/// Without a trust region most steps take a cheaper exact form (see [`PeakProblem`]).
///
/// `scale` (Wb per sample, a peak of the order of the solution's) keeps the solver's variables of
/// order one. Returns the fluxes and the predicted peak `E`, or `None` when no profile meets the
/// (linearized) rows.
pub(crate) fn min_peak_convex(
    grid: &Grid,
    about: &[f64],
    torque: f64,
    trust: Option<f64>,
    scale: f64,
) -> std::result::Result<Option<(Vec<f64>, f64)>, String> {
    min_peak_convex_to(grid, about, torque, trust, scale, None)
}

/// [`min_peak_convex`] solved to the relative `tolerance` instead of its own 1e-8.
pub(crate) fn min_peak_convex_to(
    grid: &Grid,
    about: &[f64],
    torque: f64,
    trust: Option<f64>,
    scale: f64,
    tolerance: Option<f64>,
) -> std::result::Result<Option<(Vec<f64>, f64)>, String> {
    let problem = |cones: bool| {
        let mut pp = PeakProblem::new(grid, about, torque, trust, scale, None, cones);
        if let Some(t) = tolerance {
            pp.qp.tolerance = t;
        }
        pp
    };
    let mut pp = problem(true);
    let mut x = pp.qp.solve_or_infeasible()?.map(|x| pp.full(&x));
    if x.as_ref().is_some_and(|x| !pp.exact(x)) {
        pp = problem(false);
        x = pp.qp.solve_or_infeasible()?.map(|x| pp.full(&x));
    }
    Ok(x.map(|x| pp.solution(grid, &x)))
}

/// The problem of [`min_peak_convex`]: variables `[y (n), w, t' (one per sample that needs it)]`,
/// objective `w = (E / scale)²`.
///
/// Each step `k -> k+1` is bounded both ways, `|sqrt(y_{k+1}) - sqrt(y_k)| <= E/2`, in one of two
/// exact forms:
/// - the pair of rows `y_a - y_b - t_b - u/4 <= 0` (both directions) with the rotated cones
///   `t_b² <= u y_b` of both samples ([`min_peak_convex`]'s form, 2 rows, 2 variables and 6 cone
///   rows a step);
/// - without a trust region, where the expansion point's larger flux of the two, at `r`, is at
///   least `scale` (about twice the half step `E/2`): the one cone `(y_o - y_r - u/4)² <= u y_r`
///   (`o` the other sample), 3 cone rows and no variable. It says `|sqrt(y_o) - sqrt(y_r)| <= E/2`
///   where `sqrt(y_r) >= E/2`; below, it also asks `sqrt(y_o) >= E/2 - sqrt(y_r)`, which the true
///   bound does not. The solution is therefore accepted only if every such root keeps
///   `sqrt(y_r) >= E/2` (with a margin, [`PeakProblem::exact`]): in a neighbourhood of it the two
///   feasible sets are then the same, so it is a local, hence (convex problem) the global,
///   minimum of the whole problem. Otherwise the caller solves again with the first form
///   throughout ([`min_peak_least_loss`]: at the steps whose root was not exact, then, if another
///   is not, throughout). The cone form leaves the problem 40 % smaller (RS-1410, 360 samples: 1 703 rows
///   and columns in the solver's linear system against 2 783), each interior-point iteration
///   cheaper and no more of them.
///
/// [`min_peak_least_loss`] also eliminates each torque group's row ([`PeakProblem::build`]): its
/// variables are then the samples kept, `w` and the `t'`, and [`PeakProblem::full`] lifts a
/// solution back to every sample (RS-1410, 360 samples: 1 358 rows and columns instead of 1 598,
/// the same 15 iterations, 7 % fewer instructions).
///
/// `near`: a profile close to the solution (an interpolated coarser optimum). The flux-limit rows
/// `y <= cap²` of the samples where it is below [`CAP_ROW_FRACTION`] of the cap are left out: not
/// binding, they only slow the solver (on the RS-1410 at 170 N·m 37 rows are left of 360, one of
/// them binding, and the interior-point method needs 15 iterations instead of 18 with the 141 above
/// 70 %). The caller checks the solution against every cap ([`within_caps`]) and solves again with
/// all rows if one is exceeded, so the problem solved is always the whole one (on the RS-1410 from
/// 10 to 180 N·m, 360 samples, it never had to).
pub(crate) struct PeakProblem {
    pub qp: Problem,
    /// Index of `w` in a full solution `[y (n), w]` (see [`PeakProblem::full`]).
    w: usize,
    scale: f64,
    /// The steps `k` in the one-cone form and their roots `r`.
    roots: Vec<(usize, usize)>,
    /// The samples eliminated through their group's torque row, `y_d = a + Σ b_i y_i`; empty when
    /// the problem's variables are the samples' own (see [`PeakProblem::new`]).
    eliminated: Vec<Eliminated>,
    /// The problem's variable of each sample (`usize::MAX` for an eliminated one), of `w` last.
    column: Vec<usize>,
}

/// Which form [`PeakProblem::build`] gives each step `k -> k+1`.
#[derive(Debug, Clone, Default)]
struct Forms {
    /// The one-cone form wherever it applies (else the rows' form throughout).
    cones: bool,
    /// Steps in the rows' form all the same (their root was not exact); empty for none.
    rows: Vec<bool>,
}

impl Forms {
    fn rows(&self, k: usize) -> bool {
        self.rows.get(k).copied().unwrap_or(false)
    }
}

/// One sample expressed through its torque group: `y_d = constant + Σ coefficient_i y_i`.
struct Eliminated {
    sample: usize,
    constant: f64,
    terms: Vec<(usize, f64)>,
}

impl PeakProblem {
    /// The problem in the samples' own variables (see [`PeakProblem::build`]).
    fn new(
        grid: &Grid,
        about: &[f64],
        torque: f64,
        trust: Option<f64>,
        scale: f64,
        near: Option<&[f64]>,
        cones: bool,
    ) -> Self {
        Self::build(grid, about, torque, trust, scale, near, &Forms { cones, ..Forms::default() }, false)
    }

    /// `eliminate`: each torque group's row is solved for the sample of its largest coefficient,
    /// which leaves the problem (one variable and one row fewer a group: RS-1410, 360 samples, 240
    /// of 1 598 rows and columns of the solver's linear system) instead of being one of its rows.
    /// The same problem, exactly: the rows and the objective are rewritten, not relaxed. Only
    /// without a trust region (the rows are then exact).
    #[allow(clippy::too_many_arguments)]
    fn build(
        grid: &Grid,
        about: &[f64],
        torque: f64,
        trust: Option<f64>,
        scale: f64,
        near: Option<&[f64]>,
        forms: &Forms,
        eliminate: bool,
    ) -> Self {
        let n = grid.n;
        // u = s w with s = scale², t = sqrt(s) t'.
        let s = scale * scale;
        let rs = scale;
        let w = n;
        // Which form each step takes: its root in the one-cone form, or `None`.
        let root: Vec<Option<usize>> = (0..n)
            .map(|k| {
                let (a, b) = ((k + 1) % n, k);
                let r = if about[a] > about[b] { a } else { b };
                (forms.cones && !forms.rows(k) && trust.is_none() && about[r] >= scale).then_some(r)
            })
            .collect();
        // The samples that need a `t'`: both ends of every step in the rows' form.
        let mut t_of = vec![usize::MAX; n];
        let mut count = n + 1;
        for (k, r) in root.iter().enumerate() {
            if r.is_none() {
                for i in [k, (k + 1) % n] {
                    if t_of[i] == usize::MAX {
                        t_of[i] = count;
                        count += 1;
                    }
                }
            }
        }
        // The torque rows, and the samples they eliminate.
        let lin = grid.linearize(about);
        let mut torque_rows = Vec::with_capacity(grid.k);
        let mut eliminated = Vec::new();
        let mut of_sample = vec![usize::MAX; n];
        for g in 0..grid.k {
            let (mut row, mut rhs) = grid.torque_row_squared(&lin, about, g, torque);
            let top = row.iter().fold(0.0f64, |m, (_, v)| m.max(v.abs()));
            if trust.is_none() && top > 0.0 {
                row.iter_mut().for_each(|(_, v)| *v /= top);
                rhs /= top;
            }
            let pivot = row.iter().copied().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
            match pivot {
                Some((d, c)) if eliminate && trust.is_none() && c != 0.0 => {
                    of_sample[d] = eliminated.len();
                    let terms = row.iter().filter(|(i, _)| *i != d).map(|&(i, v)| (i, -v / c)).collect();
                    eliminated.push(Eliminated { sample: d, constant: rhs / c, terms });
                }
                _ => torque_rows.push((row, rhs)),
            }
        }
        // The problem's columns: the samples kept, then `w` and the `t'`.
        let mut column = vec![usize::MAX; count];
        let mut next = 0;
        for (j, c) in column.iter_mut().enumerate() {
            if j >= n || of_sample[j] == usize::MAX {
                *c = next;
                next += 1;
            }
        }
        // A row in the samples' variables, rewritten in the problem's.
        let lift = |row: Vec<(usize, f64)>, rhs: f64| -> (Vec<(usize, f64)>, f64) {
            if eliminated.is_empty() {
                return (row, rhs);
            }
            let (mut out, mut b) = (Vec::with_capacity(row.len() + 2), rhs);
            for (j, v) in row {
                if j < n && of_sample[j] != usize::MAX {
                    let e = &eliminated[of_sample[j]];
                    b -= v * e.constant;
                    out.extend(e.terms.iter().map(|&(i, c)| (column[i], v * c)));
                } else {
                    out.push((column[j], v));
                }
            }
            (out, b)
        };
        let mut qp = Problem::new(next);
        let le = |qp: &mut Problem, row, rhs| {
            let (row, rhs) = lift(row, rhs);
            qp.le(row, rhs);
        };
        let soc = |qp: &mut Problem, rows: [Row; 3]| {
            let [a, b, c] = rows;
            qp.soc([lift(a.0, a.1), lift(b.0, b.1), lift(c.0, c.1)]);
        };
        let mut roots = Vec::new();
        let c = 2.0 / rs;
        for (k, r) in root.iter().enumerate() {
            let (a, b) = ((k + 1) % n, k);
            match *r {
                None => {
                    // y_a - y_b - sqrt(s) t'_b - s w / 4 <= 0, and a, b swapped.
                    le(&mut qp, vec![(a, 1.0), (b, -1.0), (t_of[b], -rs), (w, -0.25 * s)], 0.0);
                    le(&mut qp, vec![(b, 1.0), (a, -1.0), (t_of[a], -rs), (w, -0.25 * s)], 0.0);
                }
                Some(r) => {
                    let o = if r == a { b } else { a };
                    // (w + y_r, 2 (y_o - y_r - s w / 4) / sqrt(s), w - y_r) in the cone.
                    soc(
                        &mut qp,
                        [
                            (vec![(w, -1.0), (r, -1.0)], 0.0),
                            (vec![(o, -c), (r, c), (w, 0.5 * rs)], 0.0),
                            (vec![(w, -1.0), (r, 1.0)], 0.0),
                        ],
                    );
                    roots.push((k, r));
                }
            }
        }
        for (row, rhs) in torque_rows {
            let (row, rhs) = lift(row, rhs);
            qp.eq(row, rhs);
        }
        let floor = 1e-3 * grid.flux_limit;
        for (k, &f) in about.iter().enumerate() {
            let cap2 = grid.cap[k] * grid.cap[k];
            let (mut lo, mut hi) = (0.0, cap2);
            if let Some(trust) = trust {
                let y = f * f;
                let width = 2.0 * f.max(floor) * trust;
                lo = (y - width).max(0.0);
                hi = (y + width).min(cap2);
            }
            let far_below = near.is_some_and(|p| p[k] < CAP_ROW_FRACTION * grid.cap[k]);
            if trust.is_some() || !far_below {
                le(&mut qp, vec![(k, 1.0)], hi);
            }
            if lo > 0.0 {
                le(&mut qp, vec![(k, -1.0)], -lo);
            }
            if t_of[k] != usize::MAX {
                // (w + y, 2 t', w - y) in the cone: t'² <= w y (and so y, w >= 0).
                soc(
                    &mut qp,
                    [(vec![(w, -1.0), (k, -1.0)], 0.0), (vec![(t_of[k], -2.0)], 0.0), (vec![(w, -1.0), (k, 1.0)], 0.0)],
                );
            }
        }
        qp.q[column[w]] = 1.0;
        // The peak to 1e-8 of itself: far inside the 1e-3 to which a design's minimum is certified.
        qp.tolerance = 1e-8;
        PeakProblem { qp, w, scale, roots, eliminated, column }
    }

    /// A full solution `[y (n), w]` of the problem's solution `x`.
    fn full(&self, x: &[f64]) -> Vec<f64> {
        let n = self.w;
        let mut y: Vec<f64> =
            (0..=n).map(|j| if self.column[j] == usize::MAX { 0.0 } else { x[self.column[j]] }).collect();
        for e in &self.eliminated {
            y[e.sample] = e.constant + e.terms.iter().map(|&(i, c)| c * y[i]).sum::<f64>();
        }
        y
    }

    /// Sets the objective's separable quadratic `weight (q_k y_k + p_k y_k² / 2)` over the samples
    /// (beside `w`), rewritten in the problem's variables where a sample is eliminated.
    fn set_samples_quadratic(&mut self, weight: f64, p: &[f64], q: &[f64]) {
        let qp = &mut self.qp;
        qp.p_diag = vec![0.0; qp.n];
        qp.p_upper.clear();
        qp.q.iter_mut().for_each(|v| *v = 0.0);
        qp.q[self.column[self.w]] = 1.0;
        for k in 0..self.w {
            let j = self.column[k];
            if j != usize::MAX {
                qp.p_diag[j] += weight * p[k];
                qp.q[j] += weight * q[k];
            }
        }
        // p/2 (a + Σ b_i y_i)² + q (a + Σ b_i y_i): linear (p a + q) b_i, quadratic p b_i b_j.
        for e in &self.eliminated {
            let (pd, qd) = (weight * p[e.sample], weight * q[e.sample]);
            for (m, &(i, bi)) in e.terms.iter().enumerate() {
                let ci = self.column[i];
                qp.q[ci] += (pd * e.constant + qd) * bi;
                qp.p_diag[ci] += pd * bi * bi;
                for &(j, bj) in &e.terms[m + 1..] {
                    let cj = self.column[j];
                    let (r, c) = if ci < cj { (ci, cj) } else { (cj, ci) };
                    qp.p_upper.push((r, c, pd * bi * bj));
                }
            }
        }
    }

    /// The peak `E` of a full solution.
    fn peak(&self, x: &[f64]) -> f64 {
        self.scale * x[self.w].max(0.0).sqrt()
    }

    /// Whether the one-cone steps of a full solution are exact: every root's flux at least `E/2`
    /// (with 0.1 % to spare for the solver's tolerance).
    fn exact(&self, x: &[f64]) -> bool {
        self.inexact(x).is_empty()
    }

    /// The steps in the one-cone form whose root is not exact in a full solution `x` (see
    /// [`PeakProblem::exact`]).
    fn inexact(&self, x: &[f64]) -> Vec<usize> {
        let half = 0.5 * self.peak(x) * (1.0 + 1e-3);
        self.roots.iter().filter(|&&(_, r)| x[r].max(0.0).sqrt() < half).map(|&(k, _)| k).collect()
    }

    /// The fluxes and the peak `E` of a full solution.
    fn solution(&self, grid: &Grid, x: &[f64]) -> (Vec<f64>, f64) {
        let phi = x[..grid.n].iter().zip(&grid.cap).map(|(v, c)| v.clamp(0.0, c * c).sqrt()).collect();
        (phi, self.peak(x))
    }
}

/// Flux (as a fraction of the sample's cap) below which [`PeakProblem`] leaves a sample's cap
/// row out when given a profile near the solution.
const CAP_ROW_FRACTION: f64 = 0.95;

/// Whether the `y` of a solution `x` meets every sample's cap (to the solver's feasibility
/// tolerance, relative to the cap).
fn within_caps(grid: &Grid, x: &[f64]) -> bool {
    x[..grid.n].iter().zip(&grid.cap).all(|(y, c)| *y <= c * c * (1.0 + 1e-7))
}

/// The separable model's minimum peak and, among the profiles at that peak, the least copper loss,
/// in one convex problem: [`PeakProblem`]'s objective `w = (E / scale)²` plus `eps` times the
/// loss's second-order model in `y` about `about` (exact in the slopes and the torque; the loss
/// model is [`sample_terms`]'s, accurate where `about` is near the optimum, as an interpolated
/// coarser optimum is).
///
/// Lexicographic by an exact penalty bound: for the solution `w_e` and any minimum-peak profile
/// `w*`, `w_e + eps M(y_e) <= w* + eps M(y*)`, so `w_e - w* <= eps (max M - min M)` over the box
/// `0 <= y <= cap²` (the model is separable: its range is a sum of one-dimensional ranges). `eps` is
/// chosen so that this is at most `2 slack w*`, which keeps the peak `E = scale sqrt(w)` within
/// `slack` of the global minimum, and checked again with the solution's own `w` (solved once more
/// with a smaller `eps` if the first guess of `w*` was too high). Returns the fluxes and `E`, or
/// `None` when the solver fails (the caller then solves the two stages apart).
pub(crate) fn min_peak_least_loss<M: MagneticModel>(
    motor: &Motor<M>,
    grid: &Grid,
    about: &[f64],
    torque: f64,
    scale: f64,
    slack: f64,
) -> Option<(Vec<f64>, f64)> {
    let n = grid.n;
    // The cap rows far from binding left out, and the steps in their one-cone form; all cap rows if
    // the solution exceeds a cap, and the steps whose cone is not exact in the rows' form (the
    // second time, every step).
    let mut all_caps = false;
    let mut forms = Forms { cones: true, rows: Vec::new() };
    let build = |all_caps: bool, forms: &Forms| {
        PeakProblem::build(grid, about, torque, None, scale, (!all_caps).then_some(about), forms, true)
    };
    let mut base = build(all_caps, &forms);
    let weight = grid.p as f64 / n as f64;
    // The loss model per sample, `q y + p y² / 2`, and its range over the box.
    let mut p_y = vec![0.0; n];
    let mut q_y = vec![0.0; n];
    let mut range = 0.0;
    for (k, f) in about.iter().enumerate() {
        let y0 = f * f;
        let (g, h) = sample_terms(motor, grid.position(k), y0);
        let (p, q) = (weight * h, weight * (g - h * y0));
        let top = grid.cap[k] * grid.cap[k];
        let m = |y: f64| q * y + 0.5 * p * y * y;
        let vertex = (-q / p).clamp(0.0, top);
        let (lo, hi) = (m(0.0).min(m(top)).min(m(vertex)), m(0.0).max(m(top)));
        range += hi - lo;
        p_y[k] = p;
        q_y[k] = q;
    }
    if !(range.is_finite() && range > 0.0) {
        return None;
    }
    // `scale` is of the order of the peak: half of it, squared, as the first guess of `w*`, checked
    // after the solve (interpolation roughens `about`, whose own peak may be well above the minimum).
    let mut guess = 0.25;
    for _ in 0..6 {
        let eps = 2.0 * slack * guess / range;
        base.set_samples_quadratic(eps, &p_y, &q_y);
        // The loss term is at most `2 slack` of the objective, and its range over the box is far
        // wider than over the profiles at the minimum peak: a gap of 1e-9 resolves the loss to
        // about 2e-5 (RS-1410, 360 samples; 3e-9 left it 5e-4 high at 20 N·m, 1e-4 at 60 N·m).
        base.qp.tolerance = 1e-9;
        let x = base.full(&base.qp.solve_or_infeasible().ok()??);
        let (caps_kept, inexact) = (within_caps(grid, &x), base.inexact(&x));
        if !caps_kept || !inexact.is_empty() {
            if !caps_kept && all_caps {
                return None;
            }
            all_caps |= !caps_kept;
            if !inexact.is_empty() {
                if forms.rows.is_empty() {
                    forms.rows = vec![false; n];
                    inexact.iter().for_each(|&k| forms.rows[k] = true);
                } else {
                    forms.cones = false;
                }
            }
            base = build(all_caps, &forms);
            continue;
        }
        let w = x[base.w].max(0.0);
        // `w* >= w - eps range`: the bound holds if `eps range <= 2 slack (w - eps range)`.
        if eps * range <= 2.0 * slack * (w - eps * range) {
            return Some(base.solution(grid, &x));
        }
        guess = 0.25 * w;
    }
    None
}

/// A certified lower bound on the minimum peak (29)-(36) for any model: the largest central
/// difference `|Phi(k+1) - Phi(k-1)|` (Wb), the peak voltage's measure (`ProfileMetrics`); `None`
/// if the solver fails.
///
/// At every sample the phase torque `f(y) = T(x, sqrt(y))` is replaced by the least concave
/// function above it on `[0, cap²]` (its upper concave hull, from 65 points, raised by an eighth of
/// the largest second difference there, which bounds what the curve can rise above a chord between
/// two points). Every feasible profile meets the relaxed torque rows `Σ τ <= Σ hull(y)`, `Σ τ >= T~`
/// with `τ` its own phase torques, and the slope rows are exact in `y` (as in [`min_peak_convex`]). So
/// the relaxation's minimum, one convex problem, is at or below every feasible profile's peak, the
/// global minimum's included. For the separable model the hull is the torque itself (linear in
/// `y`), but the rows `Σ τ >= T~` still let a group give more than the design torque where a
/// phase's torque is negative (`τ` below its hull), so the bound can fall short of the minimum
/// (RS-1410 at 60 N·m on 60 samples: 9 % low; at 170 N·m on 120 samples 0.2 %).
///
/// On a flux map the bound is weak (the 8/6 at 50 % and 90 % of its largest ripple-free torque:
/// 64 % and 26 % below the designed minimum), the torque being strongly convex in `y` where the
/// iron saturates. [`super::bound`]'s relaxation is far tighter; `min_voltage_lower_bound` takes the
/// larger of the two.
pub(crate) fn peak_lower_bound(grid: &Grid, torque: f64, scale: f64) -> Option<f64> {
    const POINTS: usize = 64;
    let n = grid.n;
    let s = scale * scale;
    let rs = scale;
    // Variables: [y (n), t' (n), w, tau (n)].
    let (w, tau) = (2 * n, 2 * n + 1);
    let mut qp = Problem::new(3 * n + 1);
    // The central difference `|Phi(k+1) - Phi(k-1)| <= E`: `y_a <= y_b + 2 sqrt(u y_b) + u`.
    for k in 0..n {
        let (a, b) = ((k + 1) % n, (k + n - 1) % n);
        qp.le(vec![(a, 1.0), (b, -1.0), (n + b, -2.0 * rs), (w, -s)], 0.0);
        qp.le(vec![(b, 1.0), (a, -1.0), (n + a, -2.0 * rs), (w, -s)], 0.0);
    }
    for g in 0..grid.k {
        qp.le(grid.group(g).map(|i| (tau + i, -1.0)).collect(), -torque);
    }
    for k in 0..n {
        let cap2 = grid.cap[k] * grid.cap[k];
        qp.le(vec![(k, 1.0)], cap2);
        qp.soc([(vec![(w, -1.0), (k, -1.0)], 0.0), (vec![(n + k, -2.0)], 0.0), (vec![(w, -1.0), (k, 1.0)], 0.0)]);
        let pts: Vec<(f64, f64)> = (0..=POINTS)
            .map(|m| {
                let y = cap2 * m as f64 / POINTS as f64;
                (y, grid.torque(k, y.sqrt()))
            })
            .collect();
        let margin = pts.windows(3).map(|p| (p[2].1 - 2.0 * p[1].1 + p[0].1).abs()).fold(0.0, f64::max) / 8.0;
        // The upper hull (monotone chain, left to right).
        let mut hull: Vec<(f64, f64)> = Vec::with_capacity(pts.len());
        for &p in &pts {
            while hull.len() >= 2 {
                let (o, a) = (hull[hull.len() - 2], hull[hull.len() - 1]);
                // Drop `a` while it lies on or below the chord from `o` to `p`.
                if (a.0 - o.0) * (p.1 - o.1) - (a.1 - o.1) * (p.0 - o.0) >= 0.0 {
                    hull.pop();
                } else {
                    break;
                }
            }
            hull.push(p);
        }
        if hull.len() < 2 {
            // A zero cap: the phase gives its torque at zero flux only.
            qp.le(vec![(tau + k, 1.0)], pts[0].1 + margin);
            continue;
        }
        for seg in hull.windows(2) {
            let slope = (seg[1].1 - seg[0].1) / (seg[1].0 - seg[0].0);
            // tau <= f0 + slope (y - y0) + margin.
            qp.le(vec![(tau + k, 1.0), (k, -slope)], seg[0].1 - slope * seg[0].0 + margin);
        }
    }
    qp.q[w] = 1.0;
    qp.tolerance = 1e-8;
    // The solver's own tolerance on the objective, below the bound: 1e-6 of it is far below.
    let x = qp.solve_or_infeasible().ok()??;
    Some(scale * x[w].max(0.0).sqrt() * (1.0 - 1e-6))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each sample's loss model `q y + p y² / 2` about `about` (unweighted), as `(p, q)`.
    fn loss_model<M: MagneticModel>(motor: &Motor<M>, grid: &Grid, about: &[f64]) -> (Vec<f64>, Vec<f64>) {
        (0..grid.n)
            .map(|k| {
                let y0 = about[k] * about[k];
                let (g, h) = sample_terms(motor, grid.position(k), y0);
                (h, g - h * y0)
            })
            .unzip()
    }

    /// The one-cone form of a step and the rows' form give the same minimum peak and profile: all
    /// steps in the cone form, none, and a mix (a third of the expansion point at zero flux, whose
    /// steps take the rows' form). The peak is checked independently on the profile (the largest
    /// step), and a root below half a step is refused.
    #[test]
    fn the_one_cone_steps_give_the_rows_minimum() {
        let motor = vr_rs1410::rs1410();
        for torque in [170.0, 60.0] {
            let grid = Grid::new(&motor, torque, 1.0, 120).unwrap();
            let start = super::super::voltage::feasible_start(&motor, &grid, torque).unwrap();
            let scale = super::super::peak_difference(&start);
            let solve = |about: &[f64], cones: bool, scale: f64| {
                let pp = PeakProblem::new(&grid, about, torque, None, scale, None, cones);
                let x = pp.qp.solve_or_infeasible().unwrap().unwrap();
                (pp.solution(&grid, &x), pp, x)
            };
            let ((rows, first), _, _) = solve(&start, false, scale);
            // Again scaled by its own peak (the solver's tolerance one of the peak's), the reference.
            let ((rows, e_rows), plain, _) = solve(&rows, false, first);
            assert!(plain.roots.is_empty());
            // Near the optimum (and scaled by its peak) every step takes the cone form.
            let ((all, e_all), pp, x) = solve(&rows, true, e_rows);
            assert_eq!(pp.roots.len(), grid.n, "{torque} N·m: every step in the cone form");
            assert!(pp.exact(&x));
            let mut mixed_about = rows.clone();
            mixed_about.iter_mut().take(grid.n / 3).for_each(|f| *f = 0.0);
            let ((mixed, e_mixed), pm, xm) = solve(&mixed_about, true, e_rows);
            assert!(pm.roots.len() > grid.n / 2 && pm.roots.len() < grid.n, "{}", pm.roots.len());
            assert!(pm.exact(&xm));
            let largest_step =
                |phi: &[f64]| (0..grid.n).map(|k| 2.0 * (phi[(k + 1) % grid.n] - phi[k]).abs()).fold(0.0, f64::max);
            for (phi, e, what) in [(&all, e_all, "cones"), (&mixed, e_mixed, "mixed")] {
                assert!((e - e_rows).abs() <= 1e-7 * e_rows, "{torque} N·m {what}: {e} vs rows {e_rows}");
                assert!((largest_step(phi) - e_rows).abs() <= 1e-5 * e_rows, "{what}: {}", largest_step(phi));
                for g in 0..grid.k {
                    assert!((grid.group_torque(phi, g) - torque).abs() <= 1e-6 * torque, "{what}: group {g}");
                }
            }
            // A root whose flux falls below half a step is not exact.
            let mut low = x.clone();
            low[pp.roots[0].1] = (0.4 * e_all).powi(2);
            assert!(!pp.exact(&low));
        }
    }

    /// Where the least-loss profile takes a phase's flux near zero (the RS-1410 near its largest
    /// ripple-free torque) some roots of the one-cone form are not exact; those steps alone in the
    /// rows' form give the minimum of the rows' form throughout (an independent formulation of the
    /// same bounds, with the same loss term): the same objective and peak, every root left in the
    /// cone form exact, and the profile's largest step, computed from the fluxes, within that peak.
    #[test]
    fn the_steps_whose_root_is_not_exact_alone_take_the_rows_form() {
        let motor = vr_rs1410::rs1410();
        let torque = 190.0;
        let grid = Grid::new(&motor, torque, 1.0, 120).unwrap();
        let start = super::super::voltage::feasible_start(&motor, &grid, torque).unwrap();
        let scale = super::super::peak_difference(&start);
        let rows_only = Forms { cones: false, rows: Vec::new() };
        let plain = PeakProblem::build(&grid, &start, torque, None, scale, None, &rows_only, true);
        let (about, e) = plain.solution(&grid, &plain.full(&plain.qp.solve_or_infeasible().unwrap().unwrap()));
        let weight = grid.p as f64 / grid.n as f64;
        let (p, q) = loss_model(&motor, &grid, &about);
        // A loss term large enough to take the fluxes of the phases that give little torque low.
        let eps = 1e-2;
        let solve = |forms: &Forms| {
            let mut pp = PeakProblem::build(&grid, &about, torque, None, e, None, forms, true);
            pp.set_samples_quadratic(eps * weight, &p, &q);
            pp.qp.tolerance = 1e-10;
            let x = pp.full(&pp.qp.solve_or_infeasible().unwrap().unwrap());
            let model: f64 = (0..grid.n).map(|k| q[k] * x[k] + 0.5 * p[k] * x[k] * x[k]).sum();
            (x[grid.n] + eps * weight * model, pp, x)
        };
        let (o_rows, _, x_rows) = solve(&rows_only);
        let (_, pp, x) = solve(&Forms { cones: true, rows: Vec::new() });
        let inexact = pp.inexact(&x);
        let least = x_rows[..grid.n].iter().fold(f64::INFINITY, |m, y| m.min(y.max(0.0).sqrt()));
        assert!(!inexact.is_empty(), "no root inexact (least flux {least}, peak {e})");
        let mut rows = vec![false; grid.n];
        inexact.iter().for_each(|&k| rows[k] = true);
        let (o_mixed, pm, xm) = solve(&Forms { cones: true, rows });
        assert!(pm.exact(&xm), "{:?}", pm.inexact(&xm));
        assert_eq!(pm.roots.len(), pp.roots.len() - inexact.len());
        assert!((o_mixed - o_rows).abs() <= 1e-7 * o_rows, "objective: mixed {o_mixed} vs rows {o_rows}");
        let ((mixed, e_mixed), (_, e_rows)) = (pm.solution(&grid, &xm), pm.solution(&grid, &x_rows));
        assert!((e_mixed - e_rows).abs() <= 1e-5 * e_rows, "peak: mixed {e_mixed} vs rows {e_rows}");
        let largest_step =
            |phi: &[f64]| (0..grid.n).map(|k| 2.0 * (phi[(k + 1) % grid.n] - phi[k]).abs()).fold(0.0, f64::max);
        assert!(largest_step(&mixed) <= e_mixed * (1.0 + 1e-6), "{} above {e_mixed}", largest_step(&mixed));
        for g in 0..grid.k {
            assert!((grid.group_torque(&mixed, g) - torque).abs() <= 1e-6 * torque, "group {g}");
        }
    }

    /// The problem with each torque group's row eliminated is the same problem: from the same
    /// expansion point, with the same loss term, its solution (lifted back to every sample) gives
    /// the same peak and loss model as the problem in the samples' own variables, and meets the
    /// rows the elimination took out of the solver: each group's torque, computed from the fluxes,
    /// and every step's bound, from the largest step of the profile.
    #[test]
    fn the_eliminated_torque_rows_hold_and_give_the_same_minimum() {
        let motor = vr_rs1410::rs1410();
        for torque in [170.0, 60.0] {
            let grid = Grid::new(&motor, torque, 1.0, 120).unwrap();
            let start = super::super::voltage::feasible_start(&motor, &grid, torque).unwrap();
            let scale = super::super::peak_difference(&start);
            let plain = PeakProblem::new(&grid, &start, torque, None, scale, None, false);
            let x = plain.full(&plain.qp.solve_or_infeasible().unwrap().unwrap());
            let (about, e) = plain.solution(&grid, &x);
            let weight = grid.p as f64 / grid.n as f64;
            let (p, q) = loss_model(&motor, &grid, &about);
            // Large enough that the loss moves the solution off the minimum peak (a lost term would show).
            let eps = 1e-2;
            let solve = |eliminate: bool| {
                let mut pp = PeakProblem::build(
                    &grid,
                    &about,
                    torque,
                    None,
                    e,
                    Some(&about),
                    &Forms { cones: true, ..Forms::default() },
                    eliminate,
                );
                pp.set_samples_quadratic(eps * weight, &p, &q);
                pp.qp.tolerance = 1e-10;
                let x = pp.full(&pp.qp.solve_or_infeasible().unwrap().unwrap());
                assert!(pp.exact(&x) && within_caps(&grid, &x));
                let model: f64 = (0..grid.n).map(|k| q[k] * x[k] + 0.5 * p[k] * x[k] * x[k]).sum();
                // The objective, from the samples: `w` and the loss term.
                let objective = x[grid.n] + eps * weight * model;
                (pp.solution(&grid, &x), model, objective, pp.qp.n)
            };
            let ((phi_rows, e_rows), m_rows, o_rows, n_rows) = solve(false);
            let ((phi, e_elim), m_elim, o_elim, n_elim) = solve(true);
            assert_eq!(n_rows - n_elim, grid.k, "{torque} N·m: one variable fewer a group");
            assert!((o_elim - o_rows).abs() <= 1e-8 * o_rows, "{torque} N·m: objective {o_elim} vs {o_rows}");
            assert!((e_elim - e_rows).abs() <= 1e-5 * e_rows, "{torque} N·m: peak {e_elim} vs {e_rows}");
            // Along the objective's flat face the two solutions may part a little (the objective says it all).
            assert!((m_elim - m_rows).abs() <= 1e-4 * m_rows.abs(), "{torque} N·m: loss model {m_elim} vs {m_rows}");
            let largest_step =
                |phi: &[f64]| (0..grid.n).map(|k| 2.0 * (phi[(k + 1) % grid.n] - phi[k]).abs()).fold(0.0, f64::max);
            assert!(largest_step(&phi) <= e_elim * (1.0 + 1e-6), "{} above {e_elim}", largest_step(&phi));
            assert!((largest_step(&phi) - largest_step(&phi_rows)).abs() <= 1e-5 * e_rows);
            for g in 0..grid.k {
                let t = grid.group_torque(&phi, g);
                assert!((t - torque).abs() <= 1e-7 * torque, "{torque} N·m: group {g} gives {t}");
            }
        }
    }
}
