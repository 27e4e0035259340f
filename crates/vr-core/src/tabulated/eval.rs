//! Evaluation at one position, shared by the model's own methods and the constant-speed stepper:
//! a position's cell row and fraction ([`At`]), the cell holding a flux found from a hint or from
//! the flux bins and checked against the cell's own cubic, the inversion in current, and the
//! figures at the point found (torque, `∂i/∂Phi`, co-energy) each computed only when asked for.

use super::patches::{column, newton_near, solve_cubic, Cubic, Patch, SPAN, TORQUE};
use super::TabulatedModel;

/// One position's evaluation: the row of cells `row = a (ni - 1)` and the fraction `s` along it,
/// the cell `b` last used there with its cubic in current `cn` (`Phi = Σ c_n t^n`) and its flux at
/// the top of the cell `top`, and the fraction `t` of the last inversion in it (`1` above the
/// table's top current).
#[derive(Debug, Clone, Copy)]
pub(super) struct At {
    pub row: usize,
    pub s: f64,
    pub b: usize,
    pub cn: Cubic,
    pub top: f64,
    pub t: f64,
    /// The cell's first current and its current span (A).
    pub i0: f64,
    pub hi: f64,
}

/// How [`TabulatedModel::invert`] solves its cell's cubic in current.
#[derive(Debug, Clone, Copy)]
pub(super) enum Inversion {
    /// Afresh, from the inverse function's Hermite guess, to rounding ([`solve_cubic`]).
    Fresh,
    /// Newton from the last `t` until a step below this ([`newton_near`]).
    Step(f64),
}

/// Where a phase's last evaluation of the current landed (its cell along current and the fraction
/// through it): the start of the next one nearby ([`TabulatedModel::currents_near`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CellHint {
    b: usize,
    t: f64,
}

/// Newton tolerance in `t` of [`TabulatedModel::currents_near`]: the error after the last step is
/// of order its square, at rounding.
pub(super) const TOL_NEAR: f64 = 1e-9;

impl TabulatedModel {
    /// [`crate::MagneticModel::currents`] of every phase at motor position `x` (phase `j` at `x + j
    /// layout.shift`), each phase's inversion started from `hints[j]` (a nearby evaluation's cell
    /// and fraction; updated to this one's): no search of the flux bins and one or two Newton steps
    /// instead of a solve from scratch, the same current to rounding (Newton to a step below
    /// `1e-9` of the cell). What a controller evaluates every period at positions and fluxes near
    /// the last ones.
    pub fn currents_near(
        &self,
        x: f64,
        layout: &crate::PhaseLayout,
        flux: &[f64],
        hints: &mut [CellHint],
        current: &mut [f64],
    ) {
        let n = flux.len().min(current.len()).min(hints.len());
        let top = self.ni - 1;
        let shift = self.shift_cells(layout.shift);
        let (mut a, s0) = self.locate_x(x);
        for j in 0..n {
            let s = match shift {
                Some(c) => {
                    if j > 0 {
                        a = self.cell_on(a, c);
                    }
                    s0
                }
                None => {
                    let (aj, sj) = self.locate_x(x + j as f64 * layout.shift);
                    a = aj;
                    sj
                }
            };
            let h = hints[j];
            let mut at = self.at_cell(a * top, s, h.b.min(top - 1), h.t);
            let f = flux[j].abs();
            current[j] = self.invert(&mut at, f, Inversion::Step(TOL_NEAR)).copysign(flux[j]);
            hints[j] = CellHint { b: at.b, t: at.t };
        }
    }

    /// The evaluation at position `x`, in cell `b` (a start for the search), the last fraction `t`.
    #[inline(always)]
    pub(super) fn at(&self, x: f64, b: usize, t: f64) -> At {
        let (a, s) = self.locate_x(x);
        self.at_cell(a * (self.ni - 1), s, b, t)
    }

    /// The evaluation at cell row `row` and fraction `s`, in cell `b`, the last fraction `t`.
    #[inline(always)]
    pub(super) fn at_cell(&self, row: usize, s: f64, b: usize, t: f64) -> At {
        let mut at = At { row, s, b, cn: Cubic([0.0; 8]), top: 0.0, t, i0: 0.0, hi: 0.0 };
        self.load(&mut at);
        at
    }

    /// `at`'s cubic in current and current span, from its cell.
    #[inline(always)]
    fn load(&self, at: &mut At) {
        let c = &self.cells[at.row + at.b];
        let cn = column(c, at.s);
        // The same sum as `Patch::top_flux`, so that both say the same about a flux beyond the top.
        let top = cn[0] + cn[1] + cn[2] + cn[3];
        (at.cn, at.top, at.i0, at.hi) = (Cubic::new(cn), top, c[SPAN], c[SPAN + 1]);
    }

    /// When a phase shift of `shift` (rad or m) is a whole number of the table's position cells
    /// (an 8/6 table at 1°, say), that number modulo the period's: every phase then has phase 0's
    /// fraction `s`, its cell row that many rows on.
    pub(super) fn shift_cells(&self, shift: f64) -> Option<usize> {
        let cells = shift * self.k * self.inv_htheta;
        let whole = crate::math::round_fast(cells);
        // Far below what a position's rounding moves `s` by over a run.
        ((cells - whole).abs() <= 1e-9 * cells.abs().max(1.0) && (0.0..1e15).contains(&whole))
            .then(|| whole as usize % self.nx)
    }

    /// Cell `a` moved `c < nx` cells on, periodically.
    #[inline(always)]
    pub(super) fn cell_on(&self, a: usize, c: usize) -> usize {
        if a + c >= self.nx {
            a + c - self.nx
        } else {
            a + c
        }
    }

    /// Move `at` to the cell holding flux `f >= 0` (the top cell above the table), walking from
    /// its cell and checking against each cubic's own ends (`Phi` at `t = 0` and `t = 1`).
    #[inline(always)]
    pub(super) fn settle(&self, at: &mut At, f: f64) {
        let top = self.ni - 1;
        if f < at.cn.c(0) {
            while at.b > 0 {
                at.b -= 1;
                self.load(at);
                if f >= at.cn.c(0) {
                    break;
                }
            }
        } else {
            // The flux test first: it fails on nearly every call (the cell holds the flux).
            while f > at.top && at.b + 1 < top {
                at.b += 1;
                self.load(at);
            }
        }
    }

    /// Whether flux `f` at `at` (settled) is above the table's top current.
    #[inline(always)]
    fn beyond(&self, at: &At, f: f64) -> bool {
        f > at.top && at.b + 2 == self.ni
    }

    /// `|i|` at flux `f >= 0` at `at`, moved to the cell holding it ([`Self::settle`]), its `t`
    /// updated: above the table linear with the last slope; else as `how` says, from the last `t`
    /// when the cell is the same (from the secant when not).
    #[inline(always)]
    pub(super) fn invert(&self, at: &mut At, f: f64, how: Inversion) -> f64 {
        let b0 = at.b;
        self.settle(at, f);
        let (b, hi, p1) = (at.b, at.hi, at.top);
        if f > p1 && b + 2 == self.ni {
            at.t = 1.0;
            let slope = at.cn.slope(1.0) / hi;
            at.i0 + hi + (f - p1) / slope
        } else {
            let cn = &at.cn;
            let start = || {
                let span = p1 - cn.c(0);
                if b == b0 {
                    at.t
                } else if span > 0.0 {
                    (f - cn.c(0)) / span
                } else {
                    0.5
                }
            };
            at.t = match how {
                Inversion::Fresh => solve_cubic(cn, p1, f),
                Inversion::Step(tol) => newton_near(cn, f, start(), tol),
            };
            at.i0 + hi * at.t
        }
    }

    /// The evaluation at cell row `a`, fraction `s`, of flux `f >= 0` found afresh: the cell from
    /// the flux bins of the nearer node, the inversion from the inverse function's Hermite guess to
    /// rounding ([`solve_cubic`]); `|i|` returned.
    #[inline(always)]
    pub(super) fn find_at(&self, a: usize, s: f64, f: f64) -> (At, f64) {
        let q = ((f * self.inv_bin) as usize).min(self.nbins - 1);
        let a_near = if s < 0.5 { a } else { self.cell_on(a, 1) };
        let b = self.bins[a_near * self.nbins + q] as usize;
        let mut at = self.at_cell(a * (self.ni - 1), s, b, 0.0);
        let i = self.invert(&mut at, f, Inversion::Fresh);
        (at, i)
    }

    /// [`Self::find_at`] at position `x`.
    #[inline(always)]
    pub(super) fn find(&self, x: f64, f: f64) -> (At, f64) {
        let (a, s) = self.locate_x(x);
        self.find_at(a, s, f)
    }

    /// The torque `∂W'/∂x|_i` at `at` after an inversion of flux `f` there: inside the table from
    /// the cell's own torque coefficients (a quadratic in `s` of quartics in `t`).
    #[inline(always)]
    pub(super) fn torque_at(&self, at: &At, f: f64) -> f64 {
        let (s, t) = (at.s, at.t);
        let c = &self.cells[at.row + at.b];
        if self.beyond(at, f) {
            let patch = Patch::new(c, s, at.hi);
            patch.beyond((f - patch.top_flux()) / patch.top_slope()).3 * self.dsdx
        } else {
            let e = |n: usize| c[TORQUE + n] + s * (c[TORQUE + 5 + n] + s * c[TORQUE + 10 + n]);
            e(0) + t * (e(1) + t * (e(2) + t * (e(3) + t * e(4))))
        }
    }

    /// `∂i/∂Phi` at `at` after an inversion of flux `f` there.
    #[inline(always)]
    pub(super) fn slope_at(&self, at: &At, f: f64) -> f64 {
        let t = if self.beyond(at, f) { 1.0 } else { at.t };
        at.hi / at.cn.slope(t)
    }

    /// The co-energy `W'` at `at` after an inversion of flux `f` there.
    #[inline(always)]
    pub(super) fn coenergy_at(&self, at: &At, f: f64) -> f64 {
        let (s, t, hi) = (at.s, at.t, at.hi);
        let c = &self.cells[at.row + at.b];
        if self.beyond(at, f) {
            let patch = Patch::new(c, s, hi);
            patch.beyond((f - patch.top_flux()) / patch.top_slope()).2
        } else {
            let cn = |n: usize| at.cn.c(n);
            let cum = c[16] + s * (c[17] + s * (c[18] + s * c[19]));
            cum + hi * t * (cn(0) + t * (cn(1) / 2.0 + t * (cn(2) / 3.0 + t * cn(3) / 4.0)))
        }
    }
}
