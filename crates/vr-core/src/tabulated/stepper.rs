//! RK4 at constant speed for a flux map: the drive's fast path, the same integration as the generic
//! [`crate::Rk4`] on [`crate::MotorOde`] (to rounding), at a fraction of its cost.
//!
//! At constant speed the phases are decoupled, `dPhi_j/dt = v_j - r i(x_j(t), Phi_j)`, and every
//! stage position is known in advance (`x`, `x + w h/2` twice, `x + w h`). Per phase the stepper keeps
//! the cell it last found and the fraction `t` through it, so each stage's inversion starts from a
//! nearby cell and a nearby `t` (one or two Newton steps instead of a search and four or five), and
//! the cubic in current at the midpoint is computed once for the two midpoint stages. The stages
//! need only the current; the torque is evaluated once per step, at its start.

use alloc::vec;
use alloc::vec::Vec;

use super::patches::{column, newton_cubic, Patch};
use super::TabulatedModel;
use crate::fast::Kernel;
use crate::magnetics::PhaseLayout;

/// One phase's memory: the cell row `b` last used, and the fraction `t` through it.
#[derive(Debug, Clone, Copy)]
struct Hint {
    b: usize,
    t: f64,
}

/// RK4 at constant speed for a [`TabulatedModel`]; buffers owned, no allocation per step.
#[derive(Debug, Clone)]
pub struct ConstantSpeedTabulated {
    model: TabulatedModel,
    resistance_ohm: f64,
    shift: f64,
    speed: f64,
    x: f64,
    hints: Vec<Hint>,
    /// The midpoint positions of the last step and of the step before it (NaN before there was
    /// one), for [`Self::previous_midpoint`].
    mid_last: f64,
    mid_prev: f64,
}

impl ConstantSpeedTabulated {
    /// A stepper for `layout`'s phases at `speed` from position `x0`.
    pub fn new(model: &TabulatedModel, layout: &PhaseLayout, resistance_ohm: f64, x0: f64, speed: f64) -> Self {
        ConstantSpeedTabulated {
            model: model.clone(),
            resistance_ohm,
            shift: layout.shift,
            speed,
            x: x0,
            hints: vec![Hint { b: 0, t: 0.0 }; layout.n_phases],
            mid_last: f64::NAN,
            mid_prev: f64::NAN,
        }
    }
}

impl Kernel for ConstantSpeedTabulated {
    /// The present position (rad or m).
    fn position(&self) -> f64 {
        self.x
    }

    /// Phase currents into `current` and the total torque at the present position.
    fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            let e = self.model.evaluate(self.x + j as f64 * self.shift, *phi);
            *i = e.0;
            torque += e.3;
        }
        torque
    }

    /// Phase currents into `current` and the total torque at the midpoint of the step before the
    /// last one (the step a drive closes when the last one has begun), at fluxes `flux`; `None`
    /// before there were two steps. Each phase's search starts from the cell and fraction its
    /// stages last used, which lie next to it.
    fn previous_midpoint(&self, flux: &[f64], current: &mut [f64]) -> Option<f64> {
        if self.mid_prev.is_nan() {
            return None;
        }
        let mut torque = 0.0;
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            let mut hint = self.hints[j];
            let (ij, tj) = self.model.torque_hinted(self.mid_prev + j as f64 * self.shift, *phi, &mut hint);
            *i = ij;
            torque += tj;
        }
        Some(torque)
    }

    /// One whole substep of a drive: the currents and torque at the present position into `current`
    /// (the torque returned), the voltage each phase then sees, `applied[j] = apply(j, current[j])`,
    /// and the RK4 step of `h` under it, `flux` updated in place.
    fn substep<A: Fn(usize, f64) -> f64>(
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
        for j in 0..flux.len() {
            let x = self.x + j as f64 * self.shift;
            let hint = &mut self.hints[j];
            let phi = flux[j];
            let (i1, t1) = m.torque_hinted(x, phi, hint);
            torque += t1;
            current[j] = i1;
            let v = apply(j, i1);
            applied[j] = v;
            let k1 = v - r * i1;
            // The midpoint: one position, two stages.
            let (a, s) = m.locate_x(x + dm);
            let mut mid = CellAt::new(a, s);
            let k2 = v - r * mid.current(m, phi + 0.5 * h * k1, hint);
            let k3 = v - r * mid.current(m, phi + 0.5 * h * k2, hint);
            let (a, s) = m.locate_x(x + de);
            let mut end = CellAt::new(a, s);
            let k4 = v - r * end.current(m, phi + h * k3, hint);
            flux[j] = phi + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4);
        }
        (self.mid_prev, self.mid_last) = (self.mid_last, self.x + dm);
        self.x += self.speed * h;
        torque
    }
}

/// A position's column of cells, with the cubic in current of the cell last used cached.
struct CellAt {
    a: usize,
    s: f64,
    b: usize,
    cn: [f64; 4],
}

impl CellAt {
    fn new(a: usize, s: f64) -> Self {
        CellAt { a, s, b: usize::MAX, cn: [0.0; 4] }
    }
    /// The current at flux `phi` here, the search starting from `hint` (updated).
    #[inline]
    fn current(&mut self, m: &TabulatedModel, phi: f64, hint: &mut Hint) -> f64 {
        let f = phi.abs();
        let top = m.ni - 1;
        let row = self.a * top;
        let b = m.cell_from(row, self.s, f, hint.b);
        let hi = m.currents[b + 1] - m.currents[b];
        if b != self.b {
            self.cn = column(&m.cells[row + b], self.s);
            self.b = b;
        }
        let cn = self.cn;
        let p1 = cn[0] + cn[1] + cn[2] + cn[3];
        let i = if b + 1 == top && f > p1 {
            let slope = (cn[1] + 2.0 * cn[2] + 3.0 * cn[3]) / hi;
            hint.t = 1.0;
            m.currents[top] + (f - p1) / slope
        } else {
            let t = newton_cubic(&cn, f, if b == hint.b { hint.t } else { 0.5 }, TOL_STAGE);
            hint.t = t;
            m.currents[b] + hi * t
        };
        hint.b = b;
        i.copysign(phi)
    }
}

/// Newton tolerance in `t` at the start of a step (the currents and torque the drive reports): the
/// next step's error is below `1e-14` of the cell.
const TOL_START: f64 = 1e-7;
/// Newton tolerance in `t` at the inner stages: the error after the last step is below about `1e-10`
/// of the cell's current span, far below the RK4 truncation error.
const TOL_STAGE: f64 = 1e-5;

impl TabulatedModel {
    /// The cell row at fraction `s` of position row `row` holding flux `f >= 0`, walking from `b`.
    #[inline]
    fn cell_from(&self, row: usize, s: f64, f: f64, b: usize) -> usize {
        let top = self.ni - 1;
        let base = |b: usize| {
            let c = &self.cells[row + b];
            c[0] + s * (c[4] + s * (c[8] + s * c[12]))
        };
        let mut b = b.min(top - 1);
        while b > 0 && base(b) > f {
            b -= 1;
        }
        while b + 1 < top && base(b + 1) <= f {
            b += 1;
        }
        b
    }

    /// `(i, T)` at `(x, Phi)`, the cell search and the inversion starting from `hint` (updated).
    #[inline]
    fn torque_hinted(&self, x: f64, phi: f64, hint: &mut Hint) -> (f64, f64) {
        let (a, s) = self.locate_x(x);
        let f = phi.abs();
        let top = self.ni - 1;
        let row = a * top;
        let b = self.cell_from(row, s, f, hint.b);
        let hi = self.currents[b + 1] - self.currents[b];
        let patch = Patch::new(&self.cells[row + b], s, hi);
        let (i, wco_s);
        if b + 1 == top && f > patch.top_flux() {
            let e = (f - patch.top_flux()) / patch.top_slope();
            wco_s = patch.beyond(e).3;
            i = self.currents[top] + e;
            hint.t = 1.0;
        } else {
            let t = newton_cubic(&patch.cn, f, if b == hint.b { hint.t } else { 0.5 }, TOL_START);
            wco_s = patch.coenergy(t).1;
            i = self.currents[b] + hi * t;
            hint.t = t;
        }
        hint.b = b;
        (i.copysign(phi), wco_s * self.dsdx)
    }
}
