//! RK4 at constant speed for a flux map: the drive's fast path, the same integration as the generic
//! [`crate::Rk4`] on [`crate::MotorOde`] (to rounding), at a fraction of its cost.
//!
//! At constant speed the phases are decoupled, `dPhi_j/dt = v_j - r i(x_j(t), Phi_j)`, and every
//! stage position is known in advance (`x`, `x + w h/2` twice, `x + w h`). Each evaluation is kept
//! where the next one can use it:
//! - a position's cell row, fraction `s` and the cubic in current of the cell last used there
//!   ([`At`]) are computed once for the two midpoint stages, and the end stage's serve the next
//!   step's start (the same position), so a step computes two columns of cubics a phase, not four;
//! - each inversion starts from the cell and the fraction `t` of the one before it (a nearby cell
//!   and a nearby `t`: one or two Newton steps instead of a search and four or five), and the cell
//!   is checked against the cubic's own ends, with no separate search;
//! - the torque (the co-energy's position derivative) is evaluated once per step, at its start, and
//!   at the midpoints the drive's Simpson sums ask for ([`ConstantSpeedTabulated::previous_midpoint`]),
//!   each at the position and cell its stages left.

use alloc::vec;
use alloc::vec::Vec;

use super::patches::{column, dcolumn, newton_near, Patch};
use super::TabulatedModel;
use crate::magnetics::PhaseLayout;

/// One position's evaluation: the row of cells `row = a (ni - 1)` and the fraction `s` along it,
/// the cell `b` last used there with its cubic in current `cn` (`Phi = Σ cn_n t^n`), and the
/// fraction `t` of the last inversion in it.
#[derive(Debug, Clone, Copy)]
struct At {
    row: usize,
    s: f64,
    b: usize,
    cn: [f64; 4],
    t: f64,
}

/// One phase's memory between steps: the end stage's evaluation (the next start's position), and
/// the midpoint's of the last step and of the step before it (`mids[gen]` and `mids[1 - gen]`).
#[derive(Debug, Clone, Copy)]
struct Phase {
    end: At,
    mids: [At; 2],
}

/// RK4 at constant speed for a [`TabulatedModel`]; buffers owned, no allocation per step.
#[derive(Debug, Clone)]
pub struct ConstantSpeedTabulated {
    model: TabulatedModel,
    resistance_ohm: f64,
    shift: f64,
    speed: f64,
    x: f64,
    phases: Vec<Phase>,
    /// Which of `Phase::mids` is the last step's.
    gen: usize,
    /// The phases' `end` are at the present position (after a step).
    ends_here: bool,
    /// When the phase shift is a whole number of the table's position cells (an 8/6 table at 1°,
    /// say), that number: every phase then has phase 0's fraction `s`, its cell row that many rows on.
    shift_cells: Option<usize>,
    /// The midpoint positions of the last step and of the step before it (NaN before there was
    /// one), for [`Self::previous_midpoint`].
    mid_last: f64,
    mid_prev: f64,
}

impl ConstantSpeedTabulated {
    /// A stepper for `layout`'s phases at `speed` from position `x0`.
    pub fn new(model: &TabulatedModel, layout: &PhaseLayout, resistance_ohm: f64, x0: f64, speed: f64) -> Self {
        let none = At { row: 0, s: 0.0, b: 0, cn: [0.0; 4], t: 0.0 };
        let cells = layout.shift * model.k * model.inv_htheta;
        let whole = crate::math::round_fast(cells);
        // Far below a cell's rounding of `s` over a run, so the shared `s` is each phase's own.
        let shift_cells = ((cells - whole).abs() <= 1e-9 * cells.abs().max(1.0) && whole >= 0.0)
            .then(|| whole as usize % model.nx);
        ConstantSpeedTabulated {
            model: model.clone(),
            resistance_ohm,
            shift: layout.shift,
            speed,
            x: x0,
            phases: vec![Phase { end: none, mids: [none; 2] }; layout.n_phases],
            gen: 0,
            ends_here: false,
            shift_cells,
            mid_last: f64::NAN,
            mid_prev: f64::NAN,
        }
    }

    /// The present position (rad or m).
    pub fn position(&self) -> f64 {
        self.x
    }

    /// Phase currents into `current` and the total torque at the present position.
    pub fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64 {
        let m = &self.model;
        let mut torque = 0.0;
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            if self.ends_here {
                // The end stage of the last step was here: its cell is the start.
                let mut at = self.phases[j].end;
                let f = phi.abs();
                *i = m.invert(&mut at, f, TOL_START).copysign(*phi);
                torque += m.torque_at(&at, f);
            } else {
                let e = m.evaluate(self.x + j as f64 * self.shift, *phi);
                *i = e.0;
                torque += e.3;
            }
        }
        torque
    }

    /// Phase currents into `current` and the total torque at the midpoint of the step before the
    /// last one (the step a drive closes when the last one has begun), at fluxes `flux`; `None`
    /// before there were two steps. Each phase's inversion starts from the cell and fraction its
    /// midpoint stages left there.
    pub fn previous_midpoint(&self, flux: &[f64], current: &mut [f64]) -> Option<f64> {
        if self.mid_prev.is_nan() {
            return None;
        }
        let m = &self.model;
        let mut torque = 0.0;
        for ((phi, i), ph) in flux.iter().zip(current.iter_mut()).zip(&self.phases) {
            let mut at = ph.mids[1 - self.gen];
            let f = phi.abs();
            *i = m.invert(&mut at, f, TOL_START).copysign(*phi);
            torque += m.torque_at(&at, f);
        }
        Some(torque)
    }

    /// One whole substep of a drive: the currents and torque at the present position into `current`
    /// (the torque returned), the voltage each phase then sees, `applied[j] = apply(j, current[j])`,
    /// and the RK4 step of `h` under it, `flux` updated in place.
    pub fn substep<A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64],
        apply: A,
        h: f64,
        current: &mut [f64],
        applied: &mut [f64],
    ) -> f64 {
        let m = &self.model;
        let r = self.resistance_ohm;
        let (dm, de) = (0.5 * self.speed * h, self.speed * h);
        let mut torque = 0.0;
        let p = flux.len().min(self.phases.len());
        let gen = 1 - self.gen;
        // Phase 0's stage cells, the others' a whole number of cell rows on when they share `s`.
        let top = m.ni - 1;
        let (mut a_mid, s_mid) = m.locate_x(self.x + dm);
        let (mut a_end, s_end) = m.locate_x(self.x + de);
        for (j, ph) in self.phases[..p].iter_mut().enumerate() {
            let x = self.x + j as f64 * self.shift;
            let phi = flux[j];
            // The start: where the last step's end stage was, else found afresh.
            let mut at = if self.ends_here { ph.end } else { m.at(x, ph.end.b, ph.end.t) };
            let f = phi.abs();
            let i1 = m.invert(&mut at, f, TOL_START).copysign(phi);
            torque += m.torque_at(&at, f);
            current[j] = i1;
            let v = apply(j, i1);
            applied[j] = v;
            let k1 = v - r * i1;
            let ((row_mid, s_mid), (row_end, s_end)) = match self.shift_cells {
                Some(c) => {
                    if j > 0 {
                        a_mid = if a_mid + c >= m.nx { a_mid + c - m.nx } else { a_mid + c };
                        a_end = if a_end + c >= m.nx { a_end + c - m.nx } else { a_end + c };
                    }
                    ((a_mid * top, s_mid), (a_end * top, s_end))
                }
                None => {
                    let ((am, sm), (ae, se)) = (m.locate_x(x + dm), m.locate_x(x + de));
                    ((am * top, sm), (ae * top, se))
                }
            };
            // The midpoint: one position, two stages.
            let mut mid = m.at_cell(row_mid, s_mid, at.b, at.t);
            let k2 = v - r * m.current(&mut mid, phi + 0.5 * h * k1);
            let k3 = v - r * m.current(&mut mid, phi + 0.5 * h * k2);
            let mut end = m.at_cell(row_end, s_end, mid.b, mid.t);
            let k4 = v - r * m.current(&mut end, phi + h * k3);
            flux[j] = phi + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4);
            (ph.mids[gen], ph.end) = (mid, end);
        }
        self.gen = gen;
        self.ends_here = true;
        (self.mid_prev, self.mid_last) = (self.mid_last, self.x + dm);
        self.x += self.speed * h;
        torque
    }
}

/// Newton tolerance in `t` at the start of a step (the currents and torque the drive reports): the
/// next step's error is below `1e-14` of the cell.
const TOL_START: f64 = 1e-7;
/// Newton tolerance in `t` at the inner stages: the error after the last step is below about `1e-10`
/// of the cell's current span, far below the RK4 truncation error.
const TOL_STAGE: f64 = 1e-5;

impl TabulatedModel {
    /// The evaluation at position `x`, in cell `b` (a start for the search), the last fraction `t`.
    #[inline(always)]
    fn at(&self, x: f64, b: usize, t: f64) -> At {
        let (a, s) = self.locate_x(x);
        self.at_cell(a * (self.ni - 1), s, b, t)
    }

    /// The evaluation at cell row `row` and fraction `s`, in cell `b`, the last fraction `t`.
    #[inline(always)]
    fn at_cell(&self, row: usize, s: f64, b: usize, t: f64) -> At {
        At { row, s, b, cn: column(&self.cells[row + b], s), t }
    }

    /// Move `at` to the cell holding flux `f >= 0` (the top cell above the table), walking from
    /// its cell and checking against each cubic's own ends (`Phi` at `t = 0` and `t = 1`).
    #[inline(always)]
    fn settle(&self, at: &mut At, f: f64) {
        let top = self.ni - 1;
        if f < at.cn[0] {
            while at.b > 0 {
                at.b -= 1;
                at.cn = column(&self.cells[at.row + at.b], at.s);
                if f >= at.cn[0] {
                    break;
                }
            }
        } else {
            while at.b + 1 < top && f > at.cn[0] + at.cn[1] + at.cn[2] + at.cn[3] {
                at.b += 1;
                at.cn = column(&self.cells[at.row + at.b], at.s);
            }
        }
    }

    /// `|i|` at flux `f >= 0` at `at` (moved to the cell holding it, its `t` updated): Newton in
    /// the cell's cubic from the last `t` when the cell is the same, else from the secant.
    #[inline(always)]
    fn invert(&self, at: &mut At, f: f64, tol: f64) -> f64 {
        let b0 = at.b;
        self.settle(at, f);
        let (b, cn) = (at.b, at.cn);
        let top = self.ni - 1;
        let hi = self.currents[b + 1] - self.currents[b];
        let p1 = cn[0] + cn[1] + cn[2] + cn[3];
        if b + 1 == top && f > p1 {
            // Beyond the largest current: linear with the last slope.
            at.t = 1.0;
            let slope = (cn[1] + 2.0 * cn[2] + 3.0 * cn[3]) / hi;
            self.currents[top] + (f - p1) / slope
        } else {
            let span = p1 - cn[0];
            let start = if b == b0 { at.t } else if span > 0.0 { (f - cn[0]) / span } else { 0.5 };
            at.t = newton_near(&cn, f, start, tol);
            self.currents[b] + hi * at.t
        }
    }

    /// The signed current at flux `phi` at `at` (see [`Self::invert`]), to the stages' tolerance.
    #[inline(always)]
    fn current(&self, at: &mut At, phi: f64) -> f64 {
        self.invert(at, phi.abs(), TOL_STAGE).copysign(phi)
    }

    /// The torque `∂W'/∂x|_i` at `at` after [`Self::invert`] of flux `f` there.
    #[inline(always)]
    fn torque_at(&self, at: &At, f: f64) -> f64 {
        let (b, s, t) = (at.b, at.s, at.t);
        let c = &self.cells[at.row + b];
        let hi = self.currents[b + 1] - self.currents[b];
        let cn = &at.cn;
        let wco_s = if b + 2 == self.ni && f > cn[0] + cn[1] + cn[2] + cn[3] {
            let patch = Patch::new(c, s, hi);
            patch.beyond((f - patch.top_flux()) / patch.top_slope()).3
        } else {
            let ds = dcolumn(c, s);
            let cumd = c[17] + s * (2.0 * c[18] + 3.0 * s * c[19]);
            cumd + hi * t * (ds[0] + t * (ds[1] / 2.0 + t * (ds[2] / 3.0 + t * ds[3] / 4.0)))
        };
        wco_s * self.dsdx
    }
}
