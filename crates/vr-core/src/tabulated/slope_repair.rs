//! The repair of the patches where the spline interpolant between positions is not provably
//! increasing in current (a curve that barely rises next to ones that rise well, noise near the top
//! current of an FEA table): the position slopes of the offending nodes are scaled down until every
//! cell is proved, which always ends.
//!
//! ## Why it always ends with a proved interpolant
//! A cell's flux is `Phi(s, t) = Σ_p H_p(s) g_p(t)`, `H_p` the cubic Hermite basis in position
//! (`h00, h10, h01, h11`) and `g_p` the Hermite cubics in current of the four rows of the cell's
//! data ([`patches::hermite_data`]): `g_0`, `g_2` the two positions' own curves (node flux and
//! `∂Phi/∂i`), `g_1`, `g_3` the position slopes along current (`∂Phi/∂θ` and `∂²Phi/∂θ∂i`). Its
//! slope in current is `∂Phi/∂t = h00 g_0' + h01 g_2' + h10 g_1' + h11 g_3'`.
//! - Each repaired node `(a, b)` carries a level `λ` in `[0, 2]`: its cross slope `∂²Phi/∂θ∂i` is
//!   scaled by `clamp(λ - 1, 0, 1)` and its position slope `∂Phi/∂θ` by `clamp(λ, 0, 1)`. So the
//!   cross slope (which moves the torque least: it only reshapes `∂Phi/∂θ` between two tabulated
//!   currents) goes first, the position slope (the torque at the node) only if that is not enough.
//! - At `λ = 0` on a cell's four nodes `g_1 = g_3 = 0` and `∂Phi/∂t = h00 g_0' + h01 g_2'`. In the
//!   Bernstein basis of degree 3 in `s`, `h00 = B0 + B1` and `h01 = B2 + B3`, so the Bernstein
//!   coefficients of `∂Phi/∂t` are those of `g_0'` and `g_2'`: `(m0, 3 Δ - m0 - m1, m1)` for a
//!   curve step of rise `Δ` and end slopes `m0`, `m1` (times the current step). The slopes in
//!   current are positive (Fritsch-Carlson, floored), so the proof holds at the first level when
//!   `m0 + m1 < 3 Δ`; where Fritsch-Carlson's slopes are above that bound and the subdivided proof
//!   does not decide, both are scaled to `2.97 Δ` (still in Fritsch-Carlson's region: a smaller
//!   slope keeps a curve monotone).
//! - A cell not proved takes, by bisection on 1/32 steps, the largest level `λ_c` for which it is
//!   proved with its four nodes at `min(λ_node, λ_c)`; the nodes keep that minimum, shared by every
//!   cell they touch (so the patches stay C¹ and the torque, the co-energy's position derivative,
//!   continuous), and the cells around a changed node are checked again. Levels only fall, on a
//!   finite grid, and a cell whose four nodes are at 0 is proved: the iteration ends, at the latest
//!   with every node of the offending region at `λ = 0`.
//!
//! The node flux is never changed: the model still passes through every (cleaned) table value. A
//! table whose spline passes the proof is not touched at all.

use alloc::format;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use super::patches::{self, Cell, Slopes, TORQUE};
use super::proof::cell_not_increasing;

/// Levels per unit of `λ`.
const LEVELS: u32 = 32;
/// The top level: the spline's slopes.
const TOP: u32 = 2 * LEVELS;
/// The bound on `(m0 + m1) / Δ` that the slopes in current of a curve step are scaled to when
/// even zero position slopes are not proved: below Bernstein's 3 by a margin far above rounding.
const TRIANGLE: f64 = 2.97;
/// The margin `ρ`: a cell passes when `∂Phi/∂t - ρ (h00 g_0' + h01 g_2')` is proved positive, its
/// slope in current at least `ρ` times the blend of its two positions' own curves' slopes (so that
/// `dI/dPhi` between positions stays within `1 / ρ` of the tabulated curves', not merely finite).
pub(super) const MARGIN: f64 = 0.25;

/// Whether a cell of Hermite data `g` ([`patches::hermite_data`]) is proved increasing in current
/// with the [`MARGIN`]: the data with its rows of node flux and slope in current (the two
/// positions' own curves) times `1 - ρ`, by the proof of [`cell_not_increasing`].
fn proved_with_margin(mut g: [[f64; 4]; 4]) -> bool {
    for r in [0, 2] {
        for v in g[r].iter_mut() {
            *v *= 1.0 - MARGIN;
        }
    }
    cell_not_increasing(&patches::hermite_coefficients(&g)).is_none()
}

/// What the repair made of the spline slopes: the slopes, and the note that says what changed.
pub(super) struct Repaired {
    pub slopes: Slopes,
    pub note: String,
}

/// Where the cells and positions are, for the note: the positions (SI, table origin), the file's
/// position unit, the line of each node.
pub(super) struct Describe<'a> {
    pub positions: &'a [f64],
    pub position_scale: f64,
    pub lines: &'a [Vec<usize>],
}

struct Work<'a> {
    values: &'a [Vec<f64>],
    currents: &'a [f64],
    htheta: f64,
    spline: &'a Slopes,
    cur: Slopes,
    level: Vec<Vec<u32>>,
    tightened: Vec<Vec<bool>>,
}

fn scales(level: u32) -> (f64, f64) {
    let x = level.min(LEVELS) as f64 / LEVELS as f64;
    let xi = level.saturating_sub(LEVELS) as f64 / LEVELS as f64;
    (x, xi)
}

impl Work<'_> {
    fn nx(&self) -> usize {
        self.values.len()
    }
    fn set_level(&mut self, a: usize, b: usize, level: u32) {
        let (x, xi) = scales(level);
        self.level[a][b] = level;
        self.cur.fx[a][b] = if level >= LEVELS { self.spline.fx[a][b] } else { self.spline.fx[a][b] * x };
        self.cur.fxi[a][b] = if level >= TOP { self.spline.fxi[a][b] } else { self.spline.fxi[a][b] * xi };
    }
    fn proved(&self, a: usize, b: usize) -> bool {
        proved_with_margin(patches::hermite_data(self.values, self.currents, &self.cur, self.htheta, a, b))
    }
    fn nodes(&self, a: usize, b: usize) -> [(usize, usize); 4] {
        let a1 = (a + 1) % self.nx();
        [(a, b), (a, b + 1), (a1, b), (a1, b + 1)]
    }
    /// The cells that node `(a, b)` is a corner of.
    fn cells_of(&self, a: usize, b: usize) -> impl Iterator<Item = (usize, usize)> {
        let (nx, nb) = (self.nx(), self.currents.len() - 1);
        let am = (a + nx - 1) % nx;
        [(am, b.wrapping_sub(1)), (am, b), (a, b.wrapping_sub(1)), (a, b)].into_iter().filter(move |c| c.1 < nb)
    }
    /// Scale the slopes in current of the curve steps `b` at positions `a` and `a + 1` to at most
    /// [`TRIANGLE`] times the step's rise; the nodes whose slope changed.
    fn tighten(&mut self, a: usize, b: usize) -> Vec<(usize, usize)> {
        let hi = self.currents[b + 1] - self.currents[b];
        let mut changed = Vec::new();
        for aa in [a, (a + 1) % self.nx()] {
            let rise = self.values[aa][b + 1] - self.values[aa][b];
            let sum = hi * (self.cur.fi[aa][b] + self.cur.fi[aa][b + 1]);
            if sum > TRIANGLE * rise {
                let f = TRIANGLE * rise / sum;
                for bb in [b, b + 1] {
                    self.cur.fi[aa][bb] *= f;
                    self.tightened[aa][bb] = true;
                    changed.push((aa, bb));
                }
            }
        }
        changed
    }
}

/// Prove the spline patches (`spline` slopes, `cells`) of the flux `values` (positions at spacing
/// `htheta` in θ, currents `currents`) increasing in current with the [`MARGIN`]: `None` when they
/// are (left as they are), else the repaired slopes and the note; `Err` names the cell that even
/// the last resort does not prove (a curve step rising by less than rounding can show).
pub(super) fn prove_increasing(
    values: &[Vec<f64>],
    currents: &[f64],
    htheta: f64,
    dsdx: f64,
    spline: &Slopes,
    cells: &[Cell],
    describe: &Describe,
) -> Result<Option<Repaired>, (usize, usize)> {
    let (nx, ni) = (values.len(), currents.len());
    let nb = ni - 1;
    let failing: Vec<(usize, usize)> = (0..nx)
        .flat_map(|a| (0..nb).map(move |b| (a, b)))
        .filter(|&(a, b)| !proved_with_margin(patches::hermite_data(values, currents, spline, htheta, a, b)))
        .collect();
    if failing.is_empty() {
        return Ok(None);
    }
    let mut w = Work {
        values,
        currents,
        htheta,
        spline,
        cur: spline.clone(),
        level: vec![vec![TOP; ni]; nx],
        tightened: vec![vec![false; ni]; nx],
    };
    let mut queue = failing.clone();
    let mut queued = vec![false; nx * nb];
    for &(a, b) in &queue {
        queued[a * nb + b] = true;
    }
    // Each visit of a cell that is not proved lowers a level or tightens a step: bounded.
    let mut budget = (TOP as usize + 4) * 4 * nx * nb + 16;
    while let Some((a, b)) = queue.pop() {
        queued[a * nb + b] = false;
        if w.proved(a, b) {
            continue;
        }
        budget = budget.checked_sub(1).ok_or((a, b))?;
        let nodes = w.nodes(a, b);
        let was: Vec<u32> = nodes.iter().map(|&(p, q)| w.level[p][q]).collect();
        let mut changed: Vec<(usize, usize)> = Vec::new();
        let try_level = |w: &mut Work, l: u32| {
            for (k, &(p, q)) in nodes.iter().enumerate() {
                w.set_level(p, q, was[k].min(l));
            }
            w.proved(a, b)
        };
        if !try_level(&mut w, 0) {
            changed.extend(w.tighten(a, b));
            if !try_level(&mut w, 0) {
                return Err((a, b));
            }
        }
        // The largest level proved: `lo` proved, `hi` not (the nodes as they were).
        let (mut lo, mut hi) = (0, *was.iter().max().unwrap_or(&TOP));
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if try_level(&mut w, mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        try_level(&mut w, lo);
        for (k, &(p, q)) in nodes.iter().enumerate() {
            if w.level[p][q] != was[k] {
                changed.push((p, q));
            }
        }
        for &(p, q) in &changed {
            for (ca, cb) in w.cells_of(p, q).collect::<Vec<_>>() {
                if !queued[ca * nb + cb] {
                    queued[ca * nb + cb] = true;
                    queue.push((ca, cb));
                }
            }
        }
    }
    let note = describe_repair(&w, dsdx, cells, &failing, describe);
    Ok(Some(Repaired { slopes: w.cur, note }))
}

/// `∂W'/∂x` of a cell at `(s, t)`, from its torque coefficients.
fn cell_torque(c: &Cell, s: f64, t: f64) -> f64 {
    (0..3)
        .rev()
        .map(|m| (0..5).rev().fold(0.0, |acc, n| acc * t + c[TORQUE + 5 * m + n]))
        .fold(0.0, |acc, v| acc * s + v)
}

/// The flux of a cell at `(s, t)`.
fn cell_flux(c: &Cell, s: f64, t: f64) -> f64 {
    (0..4).rev().map(|m| (0..4).rev().fold(0.0, |acc, n| acc * t + c[4 * m + n])).fold(0.0, |acc, v| acc * s + v)
}

fn describe_repair(w: &Work, dsdx: f64, spline_cells: &[Cell], failing: &[(usize, usize)], d: &Describe) -> String {
    let (values, currents) = (w.values, w.currents);
    let (nx, nb) = (values.len(), currents.len() - 1);
    let repaired = patches::cells(values, currents, w.htheta, dsdx, &w.cur);
    let (mut dflux, mut peak_flux) = (0.0f64, 0.0f64);
    // (change, a, b, s, t) of the torque, and the spline's largest torque.
    let (mut dtorque, mut peak_torque) = ((0.0f64, 0, 0, 0.0, 0.0), 0.0f64);
    for a in 0..nx {
        for b in 0..nb {
            let (old, new) = (&spline_cells[a * nb + b], &repaired[a * nb + b]);
            for s in [0.0, 0.25, 0.5, 0.75] {
                for t in [0.25, 0.5, 0.75, 1.0] {
                    let f = cell_flux(old, s, t);
                    peak_flux = peak_flux.max(f.abs());
                    dflux = dflux.max((cell_flux(new, s, t) - f).abs());
                    let tq = cell_torque(old, s, t);
                    peak_torque = peak_torque.max(tq.abs());
                    let dt = (cell_torque(new, s, t) - tq).abs();
                    if dt > dtorque.0 {
                        dtorque = (dt, a, b, s, t);
                    }
                }
            }
        }
    }
    let nodes = |keep: &dyn Fn(u32) -> bool| w.level.iter().flatten().filter(|l| keep(**l)).count();
    let cross_only = nodes(&|l| (LEVELS..TOP).contains(&l));
    let position_too = nodes(&|l| l < LEVELS);
    let min_level = w.level.iter().flatten().copied().min().unwrap_or(TOP);
    let (min_x, min_xi) = scales(min_level);
    let tightened = w.tightened.iter().flatten().filter(|t| **t).count();
    let units = |a: usize, s: f64| (d.positions[a] + s * (d.positions[1] - d.positions[0])) / d.position_scale;
    let (fa, fb) = failing.first().copied().unwrap_or((0, 0));
    let mut what = format!(
        "the cross slopes d2Phi/dx di scaled down at {} nodes (to {:.3} of the spline's at the least)",
        cross_only + position_too,
        if position_too > 0 { 0.0 } else { min_xi }
    );
    if position_too > 0 {
        what += &format!(
            ", and at {position_too} of them the position slopes dPhi/dx too (to {min_x:.3} of the spline's at the \
             least)"
        );
    }
    if tightened > 0 {
        what += &format!(
            ", and the slopes in current dPhi/di at {tightened} nodes to 2.97 times the step's secant (Bernstein's \
             bound)"
        );
    }
    let (dt, ta, tb, ts, tt) = dtorque;
    format!(
        "the spline interpolant between positions is not provably increasing in current in {} of {} cells (the \
         first between position {} and the next (table units) from {} A to {} A, line {}: a curve that barely \
         rises next to ones that rise well); so {what}, until every cell is proved increasing (the model still \
         passes through every node, C1, the torque continuous; elsewhere it is the spline's); between the nodes \
         the flux moved by at most {dflux:.3e} Wb ({:.3} % of the largest flux) and the torque by at most \
         {dt:.3e} ({:.2} % of the largest torque) at position {} (table units), {} A",
        failing.len(),
        nx * nb,
        units(fa, 0.0),
        currents[fb],
        currents[fb + 1],
        d.lines[fa][fb + 1],
        100.0 * dflux / peak_flux.max(1e-300),
        100.0 * dt / peak_torque.max(1e-300),
        units(ta, ts),
        currents[tb] + tt * (currents[tb + 1] - currents[tb]),
    )
}
