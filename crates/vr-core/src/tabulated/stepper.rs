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

use super::eval::{At, Inversion, TOL_NEAR};
use super::patches::Cubic;
use super::TabulatedModel;
use crate::fast::Kernel;
use crate::magnetics::PhaseLayout;

/// One phase's memory between steps: the end stage's evaluation (the next start's position), and
/// the midpoint's of the last step and of the step before it (`mids[gen]` and `mids[1 - gen]`).
#[derive(Debug, Clone, Copy)]
struct Phase {
    end: At,
    mids: [At; 2],
    /// Within a step: the voltage held, the first three stage slopes, and the end stage's row
    /// and fraction.
    v: f64,
    k: [f64; 3],
    end_at: (usize, f64),
    /// The start's cell and fraction (the end stage's start is extrapolated from them and the
    /// midpoint's).
    start: (usize, f64),
    /// The last sample's evaluation here ([`ConstantSpeedTabulated::sample`]: the flux, current
    /// and torque, in `end`'s cell and fraction), which the next step starts from; the flux NaN
    /// when there is none (cleared by every step).
    sample: [f64; 3],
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
    /// The last step's length (s), 0 before there was one.
    h_last: f64,
}

impl ConstantSpeedTabulated {
    /// A stepper for `layout`'s phases at `speed` from position `x0`.
    pub fn new(model: &TabulatedModel, layout: &PhaseLayout, resistance_ohm: f64, x0: f64, speed: f64) -> Self {
        let none = At { row: 0, s: 0.0, b: 0, cn: Cubic([0.0; 8]), top: 0.0, t: 0.0, i0: 0.0, hi: 1.0 };
        let shift_cells = model.shift_cells(layout.shift);
        ConstantSpeedTabulated {
            model: model.clone(),
            resistance_ohm,
            shift: layout.shift,
            speed,
            x: x0,
            phases: vec![
                Phase {
                    end: none,
                    mids: [none; 2],
                    v: 0.0,
                    k: [0.0; 3],
                    end_at: (0, 0.0),
                    start: (0, 0.0),
                    sample: [f64::NAN; 3],
                };
                layout.n_phases
            ],
            gen: 0,
            ends_here: false,
            shift_cells,
            mid_last: f64::NAN,
            mid_prev: f64::NAN,
            h_last: 0.0,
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
        let m = &self.model;
        let mut torque = 0.0;
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            if self.ends_here {
                // The end stage of the last step was here: its cell is the start.
                let mut at = self.phases[j].end;
                let f = phi.abs();
                *i = m.invert(&mut at, f, Inversion::Step(TOL_START)).copysign(*phi);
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
    fn previous_midpoint(&mut self, flux: &[f64], current: &mut [f64]) -> Option<f64> {
        self.midpoint_of(flux, current, flux.len().min(current.len()))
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
        let p = flux.len().min(current.len()).min(applied.len());
        self.step_phases(flux, apply, h, current, applied, p)
    }

    /// [`Kernel::substep`] for `N` phases: the same arithmetic in the same order, with the phase
    /// count known, so that every loop over the phases unrolls.
    #[inline(always)]
    fn substep_fixed<const N: usize, A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64; N],
        apply: A,
        h: f64,
        current: &mut [f64; N],
        applied: &mut [f64; N],
    ) -> f64 {
        self.step_phases(flux, apply, h, current, applied, N)
    }

    /// [`Kernel::previous_midpoint`] for `N` phases.
    #[inline(always)]
    fn previous_midpoint_fixed<const N: usize>(&mut self, flux: &[f64; N], current: &mut [f64; N]) -> Option<f64> {
        self.midpoint_of(flux, current, N)
    }
}

impl ConstantSpeedTabulated {
    /// [`Kernel::currents_and_torque`] at a controller sample, kept for the next step, which starts
    /// here at the same fluxes: each phase's inversion lands in its `end` cell (where the step's
    /// own would), and the step takes its current and torque from it instead of inverting again
    /// (the same values to the bit). Also what [`Self::sample_slope_torque`] and
    /// [`Self::sample_torque_at`] start from.
    pub fn sample(&mut self, flux: &[f64], current: &mut [f64]) -> f64 {
        if !self.ends_here {
            return self.currents_and_torque(flux, current);
        }
        let m = &self.model;
        let mut torque = 0.0;
        for ((phi, i), ph) in flux.iter().zip(current.iter_mut()).zip(self.phases.iter_mut()) {
            let f = phi.abs();
            *i = m.invert(&mut ph.end, f, Inversion::Step(TOL_START)).copysign(*phi);
            let t = m.torque_at(&ph.end, f);
            torque += t;
            ph.sample = [*phi, *i, t];
        }
        torque
    }

    /// Phase `j`'s `(∂i/∂Phi, T)` at the last sample ([`Self::sample`]), if it was at flux `phi`
    /// and no step has been taken since.
    pub fn sample_slope_torque(&self, j: usize, phi: f64) -> Option<(f64, f64)> {
        let ph = self.phases.get(j)?;
        (ph.sample[0].to_bits() == phi.to_bits()).then(|| (self.model.slope_at(&ph.end, phi.abs()), ph.sample[2]))
    }

    /// Phase `j`'s torque at the last sample's position ([`Self::sample`]) at another flux `phi`,
    /// its inversion from the sample's cell and fraction (a nearby flux: one or two Newton steps,
    /// to rounding); `None` when no sample was taken since the last step.
    pub fn sample_torque_at(&self, j: usize, phi: f64) -> Option<f64> {
        let ph = self.phases.get(j)?;
        if ph.sample[0].is_nan() {
            return None;
        }
        let (mut at, f) = (ph.end, phi.abs());
        self.model.invert(&mut at, f, Inversion::Step(TOL_NEAR));
        Some(self.model.torque_at(&at, f))
    }

    /// [`Kernel::previous_midpoint`] for the first `p` phases.
    #[inline(always)]
    fn midpoint_of(&mut self, flux: &[f64], current: &mut [f64], p: usize) -> Option<f64> {
        if self.mid_prev.is_nan() {
            return None;
        }
        let m = &self.model;
        let mut torque = 0.0;
        let p = p.min(self.phases.len());
        let last = 1 - self.gen;
        let (flux, current, phases) = (&flux[..p], &mut current[..p], &mut self.phases[..p]);
        for ((phi, i), ph) in flux.iter().zip(current.iter_mut()).zip(phases) {
            // In place: the next step makes this midpoint afresh before it reads it.
            let at = &mut ph.mids[last];
            let f = phi.abs();
            *i = m.invert(at, f, Inversion::Step(TOL_START)).copysign(*phi);
            torque += m.torque_at(at, f);
        }
        Some(torque)
    }

    /// [`Kernel::substep`] for the first `p` phases (`p` a constant where the phase count is known).
    #[inline(always)]
    fn step_phases<A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64],
        apply: A,
        h: f64,
        current: &mut [f64],
        applied: &mut [f64],
        p: usize,
    ) -> f64 {
        let m = &self.model;
        let r = self.resistance_ohm;
        let (dm, de) = (0.5 * self.speed * h, self.speed * h);
        let mut torque = 0.0;
        let p = p.min(self.phases.len());
        let gen = 1 - self.gen;
        // Phase 0's stage cells, the others' a whole number of cell rows on when they share `s`.
        let top = m.ni - 1;
        let (mut a_mid, s_mid) = m.locate_x(self.x + dm);
        let (mut a_end, s_end) = m.locate_x(self.x + de);
        let phases = &mut self.phases[..p];
        let (flux, current, applied) = (&mut flux[..p], &mut current[..p], &mut applied[..p]);
        // How far on from the last step's midpoint to this step's, in units of the way from it to here.
        let on = if self.h_last > 0.0 { h / self.h_last } else { 0.0 };
        // Stage by stage over the phases, so that the phases' inversions (each a chain of dependent
        // divisions) overlap in the processor instead of waiting for one another.
        for (j, ph) in phases.iter_mut().enumerate() {
            let x = self.x + j as f64 * self.shift;
            let phi = flux[j];
            // The start: where the last step's end stage was (in place: it is the step's to
            // overwrite), else found afresh.
            if !self.ends_here {
                ph.end = m.at(x, ph.end.b, ph.end.t);
            }
            let at = &mut ph.end;
            let f = phi.abs();
            // A sample here at this flux inverted it already, from the same cell (the same values).
            let i1 = if ph.sample[0].to_bits() == phi.to_bits() {
                torque += ph.sample[2];
                ph.sample[1]
            } else {
                let i1 = m.invert(at, f, Inversion::Step(TOL_START)).copysign(phi);
                torque += m.torque_at(at, f);
                i1
            };
            ph.sample[0] = f64::NAN;
            let (at_b, at_t) = (at.b, at.t);
            current[j] = i1;
            let v = apply(j, i1);
            applied[j] = v;
            // The midpoint stages' start: under the same voltage as the last step, in the same cell,
            // the fraction on along the line through the last step's midpoint and this start (a
            // second-order guess); else the start's own.
            let last_mid = &ph.mids[1 - gen];
            let t_mid = if v == ph.v && last_mid.b == at_b && on > 0.0 {
                (at_t + (at_t - last_mid.t) * on).clamp(0.0, 1.0)
            } else {
                at_t
            };
            (ph.v, ph.k[0], ph.start) = (v, v - r * i1, (at_b, at_t));
            let ((row_mid, s_mid), end_at) = match self.shift_cells {
                Some(c) => {
                    if j > 0 {
                        (a_mid, a_end) = (m.cell_on(a_mid, c), m.cell_on(a_end, c));
                    }
                    ((a_mid * top, s_mid), (a_end * top, s_end))
                }
                None => {
                    let ((am, sm), (ae, se)) = (m.locate_x(x + dm), m.locate_x(x + de));
                    ((am * top, sm), (ae * top, se))
                }
            };
            // The midpoint: one position, two stages.
            ph.mids[gen] = m.at_cell(row_mid, s_mid, at_b, t_mid);
            ph.end_at = end_at;
        }
        for (ph, phi) in phases.iter_mut().zip(&*flux) {
            ph.k[1] = ph.v - r * m.current(&mut ph.mids[gen], phi + 0.5 * h * ph.k[0]);
        }
        for (ph, phi) in phases.iter_mut().zip(&*flux) {
            let mid = &mut ph.mids[gen];
            ph.k[2] = ph.v - r * m.current(mid, phi + 0.5 * h * ph.k[1]);
            // The end stage's start: the fraction on along the line through the start's and the
            // midpoint's (the same cell), a step's second-order guess instead of the midpoint's first.
            let t = if mid.b == ph.start.0 { (2.0 * mid.t - ph.start.1).clamp(0.0, 1.0) } else { mid.t };
            ph.end = m.at_cell(ph.end_at.0, ph.end_at.1, mid.b, t);
        }
        for (ph, phi) in phases.iter_mut().zip(flux.iter_mut()) {
            let k4 = ph.v - r * m.current(&mut ph.end, *phi + h * ph.k[2]);
            *phi += h / 6.0 * (ph.k[0] + 2.0 * (ph.k[1] + ph.k[2]) + k4);
        }
        self.gen = gen;
        self.ends_here = true;
        (self.mid_prev, self.mid_last) = (self.mid_last, self.x + dm);
        self.x += self.speed * h;
        self.h_last = h;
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
    /// The signed current at flux `phi` at `at` ([`Self::invert`]), to the stages' tolerance.
    #[inline(always)]
    fn current(&self, at: &mut At, phi: f64) -> f64 {
        self.invert(at, phi.abs(), Inversion::Step(TOL_STAGE)).copysign(phi)
    }
}
