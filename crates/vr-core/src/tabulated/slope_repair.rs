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
//! - A cell passes when `∂Phi/∂t - ρ (h00 g_0' + h01 g_2')` is proved positive ([`MARGIN`],
//!   `ρ = 1/4`): its slope in current at least a quarter of the blend of its two positions' own
//!   curves', so that `dI/dPhi` stays within 4 times the tabulated curves' (a drive's step bound
//!   follows it), not merely finite. A table whose every cell passes is not touched at all.
//! - Each node `(a, b)` carries a level `λ` in `[0, 2]` (a grid of 1/32) that scales its cross slope
//!   `∂²Phi/∂θ∂i` by `clamp(λ - 1, 0, 1)`, and each curve step `(a, b)` (current `b` to `b + 1`) one
//!   that blends the position slope `∂Phi/∂θ` at its top node between the spline's (`α = 1`) and
//!   the node below's (`α = 0`, no rise over the step), `α = clamp(λ, 0, 1)`. The cross slope goes
//!   first: it only reshapes `∂Phi/∂θ` between two tabulated currents, so it moves the torque least.
//!   Blending `∂Phi/∂θ` toward the node below, instead of scaling it, leaves the torque below the
//!   step as it was and moves it above by the noise of the rise, not by the torque; and a step
//!   above that is not scaled is back on the spline, so the change is not carried up the table.
//! - At level 0 on a cell's four nodes and two steps, `g_1' = g_3' = 0` and `∂Phi/∂t = h00 g_0' +
//!   h01 g_2'`. In the Bernstein basis of degree 3 in `s`, `h00 = B0 + B1` and `h01 = B2 + B3`, so
//!   the Bernstein coefficients of `∂Phi/∂t` are those of `g_0'` and `g_2'`: `(m0, 3 Δ - m0 - m1,
//!   m1)` for a curve step of rise `Δ` and end slopes `m0`, `m1` (times the current step). The
//!   slopes in current are positive (Fritsch-Carlson, floored), so the proof holds at level 0 when
//!   `m0 + m1 < 3 Δ`; where Fritsch-Carlson's slopes are above that bound and the subdivided proof
//!   does not decide, both are scaled to `2.97 Δ` (a smaller slope keeps a curve monotone).
//! - A cell not proved takes, by bisection, the largest level `λ_c` for which it is proved with its
//!   nodes and steps at `min(own level, λ_c)`; they keep that minimum, shared by every cell they
//!   touch (so the patches stay C¹ and the torque, the co-energy's position derivative,
//!   continuous), and the cells around a change are checked again. Levels only fall, on a finite
//!   grid, and a cell at level 0 is proved: the iteration ends, at the latest with the offending
//!   region at level 0.
//!
//! The node flux is never changed: the model still passes through every (cleaned) table value.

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
    /// Per node `[a][b]`: the level of its cross slope (scaled by `clamp(λ - 1, 0, 1)`).
    node: Vec<Vec<u32>>,
    /// Per curve step `[a][b]` (from current `b` to `b + 1`): the level of the rise of the position
    /// slope over it (scaled by `clamp(λ, 0, 1)`; the position slopes above it move with it).
    step: Vec<Vec<u32>>,
    tightened: Vec<Vec<bool>>,
}

/// The scales of a level: (rise of the position slope, cross slope).
fn scales(level: u32) -> (f64, f64) {
    let x = level.min(LEVELS) as f64 / LEVELS as f64;
    let xi = level.saturating_sub(LEVELS) as f64 / LEVELS as f64;
    (x, xi)
}

/// A cell's levels: its four nodes' and its two curve steps'.
#[derive(Clone, Copy)]
struct Levels {
    node: [u32; 4],
    step: [u32; 2],
}

impl Levels {
    fn capped(&self, l: u32) -> Levels {
        Levels { node: self.node.map(|v| v.min(l)), step: self.step.map(|v| v.min(l)) }
    }
    fn max(&self) -> u32 {
        self.node.iter().chain(&self.step).copied().max().unwrap_or(TOP)
    }
}

impl Work<'_> {
    fn nx(&self) -> usize {
        self.values.len()
    }
    fn nodes(&self, a: usize, b: usize) -> [(usize, usize); 4] {
        let a1 = (a + 1) % self.nx();
        [(a, b), (a, b + 1), (a1, b), (a1, b + 1)]
    }
    fn levels(&self, a: usize, b: usize) -> Levels {
        let a1 = (a + 1) % self.nx();
        Levels { node: self.nodes(a, b).map(|(p, q)| self.node[p][q]), step: [self.step[a][b], self.step[a1][b]] }
    }
    /// Set cell `(a, b)`'s levels, and the slopes that follow from them.
    fn set(&mut self, a: usize, b: usize, l: &Levels) {
        for (k, (p, q)) in self.nodes(a, b).into_iter().enumerate() {
            self.node[p][q] = l.node[k];
            self.cur.fxi[p][q] =
                if l.node[k] >= TOP { self.spline.fxi[p][q] } else { self.spline.fxi[p][q] * scales(l.node[k]).1 };
        }
        let a1 = (a + 1) % self.nx();
        for (k, p) in [a, a1].into_iter().enumerate() {
            if self.step[p][b] != l.step[k] {
                self.step[p][b] = l.step[k];
                self.position_slopes(p);
            }
        }
    }
    /// The position slopes of column `a` from its steps' levels: up the column, each node's the
    /// blend `(1 - α) (the node below's) + α (its spline value)` of the step below it, so that a
    /// step at `α = 0` does not rise and one at `α = 1` is back on the spline (a scaled rise is
    /// taken up by the steps above that are not scaled, not carried to the top of the table).
    fn position_slopes(&mut self, a: usize) {
        let (sp, fx) = (&self.spline.fx[a], &mut self.cur.fx[a]);
        for (b, &l) in self.step[a].iter().enumerate() {
            // Step `b` ends at node `b + 1`.
            fx[b + 1] = if l >= LEVELS {
                sp[b + 1]
            } else {
                let alpha = scales(l).0;
                (1.0 - alpha) * fx[b] + alpha * sp[b + 1]
            };
        }
    }
    fn proved(&self, a: usize, b: usize) -> bool {
        proved_with_margin(patches::hermite_data(self.values, self.currents, &self.cur, self.htheta, a, b))
    }
    /// The cells whose proof node `(a, b)`'s slopes enter: those it is a corner of.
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
        node: vec![vec![TOP; ni]; nx],
        step: vec![vec![TOP; nb]; nx],
        tightened: vec![vec![false; ni]; nx],
    };
    let mut queue = failing.clone();
    let mut queued = vec![false; nx * nb];
    for &(a, b) in &queue {
        queued[a * nb + b] = true;
    }
    // Each visit of a cell that is not proved lowers a level or tightens a step: bounded.
    let mut budget = (TOP as usize + 4) * 6 * nx * nb + 16;
    while let Some((a, b)) = queue.pop() {
        queued[a * nb + b] = false;
        if w.proved(a, b) {
            continue;
        }
        budget = budget.checked_sub(1).ok_or((a, b))?;
        let was = w.levels(a, b);
        let a1 = (a + 1) % nx;
        let before = [w.cur.fx[a].clone(), w.cur.fx[a1].clone()];
        let mut changed: Vec<(usize, usize)> = Vec::new();
        let try_level = |w: &mut Work, l: u32| {
            w.set(a, b, &was.capped(l));
            w.proved(a, b)
        };
        if !try_level(&mut w, 0) {
            changed.extend(w.tighten(a, b));
            if !try_level(&mut w, 0) {
                return Err((a, b));
            }
        }
        // The largest level proved: `lo` proved, `hi` not (the levels as they were).
        let (mut lo, mut hi) = (0, was.max());
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if try_level(&mut w, mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        try_level(&mut w, lo);
        let now = w.levels(a, b);
        for (k, &(p, q)) in w.nodes(a, b).iter().enumerate() {
            if now.node[k] != was.node[k] {
                changed.push((p, q));
            }
        }
        // A step's level moves the position slopes of the nodes above it, up to the next step on
        // the spline.
        for (k, p) in [a, a1].into_iter().enumerate() {
            for (q, (old, new)) in before[k].iter().zip(&w.cur.fx[p]).enumerate() {
                if old != new {
                    changed.push((p, q));
                }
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
    let crossed = w.node.iter().flatten().filter(|l| **l < TOP).count();
    let min_xi = scales(w.node.iter().flatten().copied().min().unwrap_or(TOP)).1;
    let risen = w.step.iter().flatten().filter(|l| **l < LEVELS).count();
    let min_rise = scales(w.step.iter().flatten().copied().min().unwrap_or(TOP)).0;
    let shift = (0..nx)
        .flat_map(|a| (0..nb + 1).map(move |b| (a, b)))
        .map(|(a, b)| ((w.cur.fx[a][b] - w.spline.fx[a][b]) * w.htheta).abs())
        .fold(0.0, f64::max);
    let tightened = w.tightened.iter().flatten().filter(|t| **t).count();
    let units = |a: usize, s: f64| (d.positions[a] + s * (d.positions[1] - d.positions[0])) / d.position_scale;
    let (fa, fb) = failing.first().copied().unwrap_or((0, 0));
    let mut what = format!(
        "the cross slopes d2Phi/dx di scaled down at {crossed} nodes (to {min_xi:.3} of the spline's at the least)"
    );
    if risen > 0 {
        what += &format!(
            ", and over {risen} current steps the rise of the position slope dPhi/dx too (its top node blended \
             toward the one below, keeping {min_rise:.3} of the spline's at the least; the position slopes moved \
             by at most {shift:.3e} Wb per position step)"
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

#[cfg(test)]
mod tests {
    use super::super::testdata::*;
    use super::super::{Alignment, TableRow, TabulatedModel};
    use super::*;
    use crate::MagneticModel;

    /// SplitMix64 in [0, 1).
    fn uniform(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Tables no FEA tool would write, made to defeat the spline between positions: every curve
    /// strictly increasing in current, but with steps that rise by anything from 0.2 % to 100 % of
    /// the largest, drawn afresh at every position. Each loads (never refused), its interpolant is
    /// increasing on a dense grid between the nodes (checked here by sampling, apart from the
    /// proof), passes through every node, and the repair said what it did.
    #[test]
    fn any_increasing_table_loads_with_an_increasing_interpolant() {
        let mut state = 7u64;
        let (mut repaired, mut tightened) = (0, 0);
        for case in 0..40 {
            let nx = 6 + case % 5;
            let ni = 5 + case % 4;
            let mut rows = Vec::new();
            let mut grid = vec![vec![0.0; ni]; nx];
            for (a, col) in grid.iter_mut().enumerate() {
                for b in 1..ni {
                    let rise = 0.002 + uniform(&mut state) * if uniform(&mut state) < 0.5 { 1.0 } else { 0.01 };
                    col[b] = col[b - 1] + rise;
                }
                for (b, v) in col.iter().enumerate() {
                    let x = P6 * a as f64 / nx as f64;
                    rows.push(TableRow { position: x, current_a: 2.0 * b as f64, value: *v, line: rows.len() + 2 });
                }
            }
            let m = TabulatedModel::from_table(&data(rows), P6, Alignment::At(0.0), None)
                .unwrap_or_else(|e| panic!("case {case}: {e}"));
            if m.warnings().iter().any(|w| w.contains("not provably increasing")) {
                repaired += 1;
            }
            if m.warnings().iter().any(|w| w.contains("Bernstein's bound")) {
                tightened += 1;
            }
            for (a, col) in grid.iter().enumerate() {
                for (b, v) in col.iter().enumerate() {
                    let x = P6 * a as f64 / nx as f64;
                    assert!((m.flux_at_current(x, 2.0 * b as f64) - v).abs() < 1e-12, "case {case}: node ({a}, {b})");
                }
            }
            let top = 2.0 * (ni - 1) as f64;
            for k in 0..(40 * nx) {
                let x = P6 * (k as f64 + 0.5) / (40 * nx) as f64;
                let mut last = m.flux_at_current(x, 0.0);
                for q in 1..=(60 * ni) {
                    let phi = m.flux_at_current(x, top * q as f64 / (60 * ni) as f64);
                    assert!(
                        phi > last,
                        "case {case}: not increasing at x {x}, {} A",
                        top * q as f64 / (60 * ni) as f64
                    );
                    last = phi;
                }
            }
        }
        // The tables do defeat the spline: most needed the repair.
        assert!(repaired > 20, "{repaired} of 40 repaired");
        // Fritsch-Carlson's slopes never needed the last resort here (it has its own test).
        assert_eq!(tightened, 0);
    }

    /// A fine table (1/3° x 0.4 A) whose 0.2 % flux noise is larger than its steps over the top
    /// fifth of the current, where the slope is cut to 30 % (deep saturation): about a hundred cells
    /// are repaired, and the torque moves by under 2 % of its largest, the flux by under 0.2 %
    /// (the figures the warning states, from the spline's cells and the repaired ones).
    #[test]
    fn a_table_noisier_than_its_steps_moves_the_torque_little() {
        let mut state = 5u64;
        let (nx, ni) = (180, 51);
        let mut rows = Vec::new();
        for a in 0..nx {
            let x = P6 * a as f64 / nx as f64;
            let u = 0.5 * (1.0 + (6.0 * x).cos());
            let w = u * u * (3.0 - 2.0 * u);
            for b in 0..ni {
                let i = 20.0 * b as f64 / (ni - 1) as f64;
                let clean = 0.008 * i + w * 0.35 * (1.0 - (-0.3 * (0.6 + 0.4 * w) * i).exp())
                    - if i > 16.0 { 0.7 * 0.008 * (i - 16.0) } else { 0.0 };
                // About N(0, 0.002): the sum of four uniforms, centred and scaled.
                let g = ((0..4).map(|_| uniform(&mut state)).sum::<f64>() - 2.0) * 3f64.sqrt();
                let value = if b == 0 { 0.0 } else { clean * (1.0 + 0.002 * g) };
                rows.push(TableRow { position: x, current_a: i, value, line: rows.len() + 2 });
            }
        }
        let m = TabulatedModel::from_table(&data(rows), P6, Alignment::At(0.0), None).unwrap();
        let note = m.warnings().iter().find(|w| w.contains("not provably increasing")).cloned().unwrap_or_default();
        let pct = |after: &str| -> f64 {
            let head = note.split(after).next().unwrap_or("");
            head.rsplit('(').next().and_then(|v| v.trim_end_matches(" % ").trim().parse().ok()).unwrap_or(f64::NAN)
        };
        let cells: usize = note
            .split("current in ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        assert!(cells > 50, "{note}");
        assert!(pct("% of the largest flux") < 0.2 && pct("% of the largest torque") < 2.0, "{note}");
    }

    /// The last resort: slopes in current of three times the secant at both ends of a straight
    /// curve step (outside every monotone region: `∂Phi/∂t = 3 Δ (1 - 2t)²` vanishes mid-step) are
    /// not proved even with no position slopes; the steps' slopes are scaled to Bernstein's bound
    /// where that is so, and then every cell is proved.
    #[test]
    fn slopes_in_current_beyond_bernsteins_bound_are_scaled_to_it() {
        let (nx, ni) = (4, 3);
        let currents = [0.0, 1.0, 2.0];
        let values: Vec<Vec<f64>> =
            (0..nx).map(|a| (0..ni).map(|b| (1.0 + 0.1 * a as f64) * b as f64).collect()).collect();
        let fi: Vec<Vec<f64>> = values.iter().map(|c| vec![3.0 * (c[1] - c[0]); ni]).collect();
        let spline = Slopes { fi, fx: vec![vec![0.0; ni]; nx], fxi: vec![vec![0.0; ni]; nx] };
        let htheta = 2.0 * core::f64::consts::PI / nx as f64;
        let cells = patches::cells(&values, &currents, htheta, 1.0, &spline);
        let positions: Vec<f64> = (0..nx).map(|a| a as f64 * htheta).collect();
        let lines = vec![vec![0; ni]; nx];
        let d = Describe { positions: &positions, position_scale: 1.0, lines: &lines };
        let r = prove_increasing(&values, &currents, htheta, 1.0, &spline, &cells, &d).unwrap().unwrap();
        assert!(r.note.contains("Bernstein's bound"), "{}", r.note);
        // Only lowered, and only where needed (a step next to a lowered one may keep 3x).
        let (old, new): (Vec<f64>, Vec<f64>) =
            (spline.fi.iter().flatten().copied().collect(), r.slopes.fi.iter().flatten().copied().collect());
        assert!(old.iter().zip(&new).all(|(o, n)| n <= o) && old.iter().zip(&new).any(|(o, n)| n < o));
        let repaired = patches::cells(&values, &currents, htheta, 1.0, &r.slopes);
        assert!(repaired.iter().all(|c| cell_not_increasing(c).is_none()));
    }

    /// At level 0 on a cell's four nodes its slope in current is the blend of its two positions'
    /// own curves, proved at once (Bernstein's coefficients are those of the two curves); the
    /// repaired slopes keep the patches C1: the torque is continuous across every node position.
    #[test]
    fn the_repair_keeps_the_torque_continuous() {
        let mut state = 99u64;
        let (nx, ni) = (8, 6);
        let mut rows = Vec::new();
        for a in 0..nx {
            let mut v = 0.0;
            for b in 0..ni {
                if b > 0 {
                    v += 0.002 + uniform(&mut state);
                }
                rows.push(TableRow { position: P6 * a as f64 / nx as f64, current_a: b as f64, value: v, line: 0 });
            }
        }
        let m = TabulatedModel::from_table(&data(rows), P6, Alignment::At(0.0), None).unwrap();
        assert!(m.warnings().iter().any(|w| w.contains("not provably increasing")), "{:?}", m.warnings());
        for a in 0..nx {
            let x = P6 * a as f64 / nx as f64;
            for i in [0.3, 1.7, 2.5, 3.9, 4.6] {
                let (lo, hi) = (m.torque_at_current(x - 1e-10, i), m.torque_at_current(x + 1e-10, i));
                assert!((lo - hi).abs() < 1e-6 * (1.0 + lo.abs()), "node {a}, {i} A: {lo} vs {hi}");
            }
        }
    }
}
