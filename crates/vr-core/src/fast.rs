//! Fixed-step RK4 of the flux equations (8) at constant speed, for the separable model (5).
//!
//! At constant speed the position is known in advance, `x(t) = x_0 + w t`, and the phases decouple:
//! `dPhi_j/dt = v_j - r (F(Phi_j) + R(x_j(t)) Phi_j)`. Of the four RK4 stages, two share the
//! midpoint position and the last one is the next step's first, so `R` (and `dR/dx`, for the torque)
//! is evaluated at two positions per step instead of four; `cos(kx)`, `sin(kx)` advance by rotation
//! through the fixed angle `k w h / 2` (re-seeded from the position every [`RESEED_STEPS`] steps),
//! and the first stage reuses the currents the caller computed at the start of the step. The result
//! is RK4 on the same equations as [`crate::MotorOde`] with [`crate::SpeedMode::Constant`], to
//! rounding: a test compares the two.

use alloc::vec::Vec;

use crate::magnetics::PhaseLayout;
use crate::separable::{fast_sin_cos, rotated_lanes, FourierReluctance, SeparableModel};

/// Steps between re-seeding the rotated `cos(kx)`, `sin(kx)` from the position.
pub const RESEED_STEPS: usize = 1024;

/// RK4 at constant speed for a separable model; buffers owned, no allocation per step.
#[derive(Debug, Clone)]
pub struct ConstantSpeedRk4 {
    model: SeparableModel,
    /// `F_1..F_8` (zero-padded) for the fixed-depth polynomial.
    iron: Iron,
    resistance_ohm: f64,
    step_cos: f64,
    step_sin: f64,
    h: f64,
    speed: f64,
    x: f64,
    /// `(cos, sin)(k x)` of phase 0 at the present position.
    cs: (f64, f64),
    /// Rotation by `k w h / 2`.
    half: (f64, f64),
    since_seed: usize,
    /// Per phase: `R`, `dR/dx` at the present position, `R` at the midpoint, `R`, `dR/dx` at the end.
    r_now: Vec<f64>,
    dr_now: Vec<f64>,
    r_mid: Vec<f64>,
    /// `dR/dx` at the midpoint, and `R`, `dR/dx` at the midpoint of the step before (kept for
    /// [`Self::previous_midpoint`]); `prev_valid` once there was a step before.
    dr_mid: Vec<f64>,
    r_mid_prev: Vec<f64>,
    dr_mid_prev: Vec<f64>,
    prev_valid: bool,
    has_mid: bool,
    /// Keep each step's midpoint for [`Self::previous_midpoint`] (off unless asked: it costs the
    /// fixed-step paths a little).
    keep_midpoints: bool,
    r_end: Vec<f64>,
    dr_end: Vec<f64>,
    /// `R` and `dR/dx` as polynomials in `cos(k x)` (up to four harmonics).
    cheb: Option<Cheb>,
}

/// `R(x) = R0 + Σ R_m cos(m k x)` as `P(c)` and `dR/dx = -k sin(k x) Q(c)`, polynomials in
/// `c = cos(k x)` (Chebyshev's `cos(mθ) = T_m(cos θ)`, `sin(mθ) = sin θ U_{m-1}(cos θ)`), for up
/// to four harmonics: fewer operations a lane than the harmonics' rotation, the same values to
/// rounding (the coefficients stay of the size of the `R_m` times at most 32).
#[derive(Debug, Clone)]
struct Cheb {
    /// The harmonic count `H` (1 to 4).
    h: usize,
    /// `P`'s coefficients by rising power (degree `H`).
    p: [f64; 5],
    /// `Q`'s coefficients by rising power (degree `H - 1`).
    q: [f64; 4],
    k: f64,
}

impl Cheb {
    fn new(g: &FourierReluctance) -> Option<Cheb> {
        let h = g.cos().len();
        if !(1..=4).contains(&h) {
            return None;
        }
        let mut r = [0.0; 4];
        r[..h].copy_from_slice(g.cos());
        let [r1, r2, r3, r4] = r;
        // T_2 = 2c² - 1, T_3 = 4c³ - 3c, T_4 = 8c⁴ - 8c² + 1; U_1 = 2c, U_2 = 4c² - 1, U_3 = 8c³ - 4c.
        let p = [g.r0() - r2 + r4, r1 - 3.0 * r3, 2.0 * r2 - 8.0 * r4, 4.0 * r3, 8.0 * r4];
        let q = [r1 - 3.0 * r3, 4.0 * r2 - 16.0 * r4, 12.0 * r3, 32.0 * r4];
        Some(Cheb { h, p, q, k: g.k() })
    }

    /// `R` of `L` lanes at `cos(k x) = c`, for `H` harmonics (`H = self.h`): the `R` of
    /// [`Cheb::lanes`], to the bit.
    #[inline(always)]
    fn values<const L: usize, const H: usize>(&self, c: &[f64; L]) -> [f64; L] {
        let mut r = [0.0; L];
        for j in 0..L {
            let mut v = self.p[H];
            for m in (0..H).rev() {
                v = v * c[j] + self.p[m];
            }
            r[j] = v;
        }
        r
    }

    /// `(R, dR/dx)` of `L` lanes at `(cos, sin)(k x) = (c, s)`, for `H` harmonics (`H = self.h`).
    #[inline(always)]
    fn lanes<const L: usize, const H: usize>(&self, c: &[f64; L], s: &[f64; L]) -> ([f64; L], [f64; L]) {
        let (mut r, mut dr) = ([0.0; L], [0.0; L]);
        for j in 0..L {
            let mut v = self.p[H];
            for m in (0..H).rev() {
                v = v * c[j] + self.p[m];
            }
            let mut q = self.q[H - 1];
            for m in (0..H - 1).rev() {
                q = q * c[j] + self.q[m];
            }
            r[j] = v;
            dr[j] = -self.k * s[j] * q;
        }
        (r, dr)
    }
}

/// The most iron coefficients `F_1..F_H` the stepper takes.
pub const MAX_IRON: usize = 8;

/// A constant-speed stepper of the flux equations (8), specialised to one kind of model: what a
/// drive's segment steps ask of it ([`ConstantSpeedRk4`] for the separable model (5),
/// [`crate::tabulated::ConstantSpeedTabulated`] for a flux map). At constant speed the position is
/// known in advance, so the kernel keeps it, and each substep is fused: the currents (11a) and
/// torque (11b) at its start, the inverter's voltages, the RK4 step.
///
/// The `_fixed` methods take the phases as arrays of a phase count known at compile time (the
/// drive dispatches 3 and 4 phases to them): the same arithmetic, in the same order, so the same
/// results to the bit; a kernel may override them where the fixed count lets it keep its lanes in
/// registers.
pub trait Kernel {
    /// The present position (rad or m).
    fn position(&self) -> f64;
    /// Phase currents (11a) into `current` and the total torque (11b) at the present position.
    fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64;
    /// Phase currents into `current` and the total torque at the midpoint of the step before the
    /// last one (the step a drive closes when the last one has begun), at fluxes `flux`; `None`
    /// before there were two steps, or when the kernel keeps no midpoint.
    fn previous_midpoint(&mut self, flux: &[f64], current: &mut [f64]) -> Option<f64>;
    /// One whole substep of a drive, fused: the currents (11a) and torque (11b) at the present
    /// position into `current` (the torque returned), the voltage each phase then sees,
    /// `applied[j] = apply(j, current[j])` (the inverter), and the RK4 step of `h` under it, `flux`
    /// updated in place.
    fn substep<A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64],
        apply: A,
        h: f64,
        current: &mut [f64],
        applied: &mut [f64],
    ) -> f64;
    /// [`Kernel::substep`] for `N` phases.
    #[inline(always)]
    fn substep_fixed<const N: usize, A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64; N],
        apply: A,
        h: f64,
        current: &mut [f64; N],
        applied: &mut [f64; N],
    ) -> f64 {
        self.substep(flux, apply, h, current, applied)
    }
    /// [`Kernel::previous_midpoint`] for `N` phases.
    #[inline(always)]
    fn previous_midpoint_fixed<const N: usize>(&mut self, flux: &[f64; N], current: &mut [f64; N]) -> Option<f64> {
        self.previous_midpoint(flux, current)
    }
}

impl ConstantSpeedRk4 {
    /// A stepper for `layout`'s phases at `speed`, step `h` (s), from position `x0`; `None` when the
    /// iron polynomial has more than [`MAX_IRON`] coefficients (integrate generically then).
    pub fn new(
        model: &SeparableModel,
        layout: &PhaseLayout,
        resistance_ohm: f64,
        x0: f64,
        speed: f64,
        h: f64,
    ) -> Option<Self> {
        let n = layout.n_phases;
        let iron = Iron::new(model.iron().coeffs())?;
        let (s, c) = fast_sin_cos(0.5 * model.airgap().k() * speed * h);
        let mut me = ConstantSpeedRk4 {
            model: model.clone(),
            iron,
            resistance_ohm,
            step_cos: layout.step_cos,
            step_sin: layout.step_sin,
            h,
            speed,
            x: x0,
            cs: (1.0, 0.0),
            half: (c, s),
            since_seed: 0,
            r_now: alloc::vec![0.0; n],
            dr_now: alloc::vec![0.0; n],
            r_mid: alloc::vec![0.0; n],
            dr_mid: alloc::vec![0.0; n],
            r_mid_prev: alloc::vec![0.0; n],
            dr_mid_prev: alloc::vec![0.0; n],
            prev_valid: false,
            has_mid: false,
            keep_midpoints: false,
            r_end: alloc::vec![0.0; n],
            dr_end: alloc::vec![0.0; n],
            cheb: Cheb::new(model.airgap()),
        };
        me.seed();
        Some(me)
    }

    /// `cos`, `sin` of `k x` from the position, and `R`, `dR/dx` there.
    fn seed(&mut self) {
        let (s, c) = fast_sin_cos(self.model.airgap().k() * self.x);
        self.cs = (c, s);
        let (a, b) = (self.step_cos, self.step_sin);
        fill(&self.model, self.cs, (a, b), &mut self.r_now, Some(&mut self.dr_now));
        self.since_seed = 0;
    }

    /// Keep each step's midpoint from now on, for [`Self::previous_midpoint`].
    pub fn keep_midpoints(&mut self) {
        self.keep_midpoints = true;
    }

    /// For a step of `h`: the rotation by `k w h / 2` (recomputed when `h` changes), `R` at the
    /// midpoint and `R`, `dR/dx` at the end into the buffers; returns the end's `(cos, sin)(k x)`.
    #[inline(always)]
    fn prepare(&mut self, h: f64, n: usize) -> (f64, f64) {
        if h != self.h {
            let (s, c) = small_sin_cos(0.5 * self.model.airgap().k() * self.speed * h);
            self.half = (c, s);
            self.h = h;
        }
        let rot = |(c, s): (f64, f64), (a, b): (f64, f64)| (c * a - s * b, s * a + c * b);
        let mid = rot(self.cs, self.half);
        let end = rot(mid, self.half);
        let phase = (self.step_cos, self.step_sin);
        let keep = self.keep_midpoints;
        if keep {
            core::mem::swap(&mut self.r_mid, &mut self.r_mid_prev);
            core::mem::swap(&mut self.dr_mid, &mut self.dr_mid_prev);
            self.prev_valid = self.has_mid;
            self.has_mid = true;
        }
        if n == 3 {
            // Three phases (the common case): midpoint and end, six lanes in one pass.
            let (rm, drm, re, dre) = fill_mid_end_3(&self.model, self.cheb.as_ref(), mid, end, phase);
            // Whole arrays (one length check a buffer, not one an element).
            self.r_mid[..3].copy_from_slice(&rm);
            self.r_end[..3].copy_from_slice(&re);
            self.dr_end[..3].copy_from_slice(&dre);
            if keep {
                self.dr_mid[..3].copy_from_slice(&drm);
            }
        } else {
            fill(&self.model, mid, phase, &mut self.r_mid, keep.then_some(&mut self.dr_mid));
            fill(&self.model, end, phase, &mut self.r_end, Some(&mut self.dr_end));
        }
        end
    }

    /// Move to the end of a step of `h` whose end is at `end`: the end's `R` become the present ones.
    #[inline(always)]
    fn advance(&mut self, end: (f64, f64), h: f64) {
        self.x += self.speed * h;
        self.cs = end;
        core::mem::swap(&mut self.r_now, &mut self.r_end);
        core::mem::swap(&mut self.dr_now, &mut self.dr_end);
        self.since_seed += 1;
        if self.since_seed >= RESEED_STEPS {
            self.seed();
        }
    }

    /// One RK4 step of the stepper's `h` under the phase voltages `voltages_v`, from `flux` (updated
    /// in place) and the currents `current_now` at the present position (from
    /// [`Self::currents_and_torque`]).
    #[inline]
    pub fn step(&mut self, flux: &mut [f64], voltages_v: &[f64], current_now: &[f64]) {
        self.step_h(flux, voltages_v, current_now, self.h);
    }

    /// [`Self::step`] with a step `h` of its own (a PWM edge inside the step); the rotation is
    /// recomputed when `h` changes.
    #[inline]
    pub fn step_h(&mut self, flux: &mut [f64], voltages_v: &[f64], current_now: &[f64], h: f64) {
        let n = flux.len();
        let end = self.prepare(h, n);
        let lanes = Lanes { iron: &self.iron, r: self.resistance_ohm, h, r_mid: &self.r_mid, r_end: &self.r_end };
        // The phases side by side, stage by stage, so that their polynomials run in parallel: three
        // at a time when the phase count allows (the common case), four otherwise.
        if n % 3 == 0 {
            for base in (0..n).step_by(3) {
                lanes.chunk::<3>(base, 3, flux, voltages_v, current_now);
            }
        } else {
            for base in (0..n).step_by(4) {
                lanes.chunk::<4>(base, 4.min(n - base), flux, voltages_v, current_now);
            }
        }
        self.advance(end, h);
    }
}

impl Kernel for ConstantSpeedRk4 {
    /// The present position (rad or m).
    #[inline]
    fn position(&self) -> f64 {
        self.x
    }

    /// Phase currents (11a) into `current` and the total torque (11b) at the present position.
    #[inline]
    fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        for j in 0..flux.len() {
            let phi = flux[j];
            current[j] = self.iron.value(phi) + self.r_now[j] * phi;
            torque -= 0.5 * self.dr_now[j] * phi * phi;
        }
        torque
    }

    /// Phase currents (11a) into `current` and the total torque (11b) at the midpoint of the step
    /// before the last one (the step a drive closes when the last one has begun), at fluxes `flux`;
    /// `None` before there were two steps, or without [`Self::keep_midpoints`]. The midpoint's `R` and `dR/dx` come from that step's own
    /// RK4 stages, so this costs the iron polynomial alone.
    #[inline]
    fn previous_midpoint(&mut self, flux: &[f64], current: &mut [f64]) -> Option<f64> {
        if !self.prev_valid {
            return None;
        }
        let mut torque = 0.0;
        for j in 0..flux.len() {
            let phi = flux[j];
            current[j] = self.iron.value(phi) + self.r_mid_prev[j] * phi;
            torque -= 0.5 * self.dr_mid_prev[j] * phi * phi;
        }
        Some(torque)
    }

    /// One whole substep of a drive, fused: the currents (11a) and torque (11b) at the present
    /// position into `current` (returned: the torque), the voltage each phase then sees,
    /// `applied[j] = apply(j, current[j])` (the inverter), and the RK4 step of `h` under it. The same
    /// as [`Self::currents_and_torque`], the inverter and [`Self::step_h`] in turn, with the currents
    /// and voltages kept in registers on the way from one to the next.
    #[inline]
    fn substep<A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64],
        apply: A,
        h: f64,
        current: &mut [f64],
        applied: &mut [f64],
    ) -> f64 {
        let n = flux.len();
        if n % 3 != 0 {
            let torque = self.currents_and_torque(flux, current);
            for j in 0..n {
                applied[j] = apply(j, current[j]);
            }
            self.step_h(flux, applied, current, h);
            return torque;
        }
        let end = self.prepare(h, n);
        let lanes = Lanes { iron: &self.iron, r: self.resistance_ohm, h, r_mid: &self.r_mid, r_end: &self.r_end };
        let mut torque = 0.0;
        for base in (0..n).step_by(3) {
            let mut f = [0.0; 3];
            let mut i = [0.0; 3];
            let mut v = [0.0; 3];
            for j in 0..3 {
                f[j] = flux[base + j];
                i[j] = self.iron.value(f[j]) + self.r_now[base + j] * f[j];
                torque -= 0.5 * self.dr_now[base + j] * f[j] * f[j];
                v[j] = apply(base + j, i[j]);
                current[base + j] = i[j];
                applied[base + j] = v[j];
            }
            let out = lanes.stages::<3>(base, &f, &v, &i);
            // Element by element: `copy_from_slice` of a run-time length is a call to memmove.
            for (d, o) in flux[base..base + 3].iter_mut().zip(out) {
                *d = o;
            }
        }
        self.advance(end, h);
        torque
    }

    /// [`Kernel::substep`] for three phases (`N = 3`, the common case) with the phases, the
    /// reluctances and the iron polynomial's form fixed before the loop: the same arithmetic in the
    /// same order, so the same result to the bit; other phase counts take [`Kernel::substep`].
    #[inline(always)]
    fn substep_fixed<const N: usize, A: Fn(usize, f64) -> f64>(
        &mut self,
        flux: &mut [f64; N],
        apply: A,
        h: f64,
        current: &mut [f64; N],
        applied: &mut [f64; N],
    ) -> f64 {
        if N != 3 {
            return self.substep(flux, apply, h, current, applied);
        }
        let end = self.prepare(h, N);
        let (rn, dn, rm, re) = (arr(&self.r_now), arr(&self.dr_now), arr(&self.r_mid), arr(&self.r_end));
        let (r, f) = (self.resistance_ohm, *flux);
        let torque = match self.iron.odd {
            Some(c) => fused(|p| odd_value(c, p), r, h, &f, &rn, &dn, &rm, &re, apply, flux, current, applied),
            None => fused(|p| self.iron.general(p), r, h, &f, &rn, &dn, &rm, &re, apply, flux, current, applied),
        };
        self.advance(end, h);
        torque
    }

    /// [`Kernel::previous_midpoint`] for `N` phases, the iron polynomial's form fixed before the loop.
    #[inline(always)]
    fn previous_midpoint_fixed<const N: usize>(&mut self, flux: &[f64; N], current: &mut [f64; N]) -> Option<f64> {
        if !self.prev_valid {
            return None;
        }
        let (rm, dm) = (arr(&self.r_mid_prev), arr(&self.dr_mid_prev));
        Some(match self.iron.odd {
            Some(c) => currents_with(|p| odd_value(c, p), &rm, &dm, flux, current),
            None => currents_with(|p| self.iron.general(p), &rm, &dm, flux, current),
        })
    }
}

/// The first `N` values of `v`.
#[inline(always)]
fn arr<const N: usize>(v: &[f64]) -> [f64; N] {
    let mut a = [0.0; N];
    a.copy_from_slice(&v[..N]);
    a
}

/// Currents (11a) into `current` and the torque (11b) of `N` phases at fluxes `flux`, with the
/// iron polynomial `iron` and the reluctances `rr`, `dR/dx` `dr`, phase by phase in order.
#[inline(always)]
fn currents_with<const N: usize, F: Fn(f64) -> f64>(
    iron: F,
    rr: &[f64; N],
    dr: &[f64; N],
    flux: &[f64; N],
    current: &mut [f64; N],
) -> f64 {
    let mut torque = 0.0;
    for j in 0..N {
        let phi = flux[j];
        current[j] = iron(phi) + rr[j] * phi;
        torque -= 0.5 * dr[j] * phi * phi;
    }
    torque
}

/// The fused substep of `N` phases from fluxes `f` (the result into `flux`): the currents and torque
/// at the start (`R`, `dR/dx` there `rn`, `dn`), the inverter, and the RK4 stages with `R` at the
/// midpoint `rm` and at the end `re`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fused<const N: usize, F: Fn(f64) -> f64, A: Fn(usize, f64) -> f64>(
    iron: F,
    r: f64,
    h: f64,
    f: &[f64; N],
    rn: &[f64; N],
    dn: &[f64; N],
    rm: &[f64; N],
    re: &[f64; N],
    apply: A,
    flux: &mut [f64; N],
    current: &mut [f64; N],
    applied: &mut [f64; N],
) -> f64 {
    let torque = currents_with(&iron, rn, dn, f, current);
    for j in 0..N {
        applied[j] = apply(j, current[j]);
    }
    *flux = rk4_lanes(&iron, r, h, f, applied, current, rm, re);
    torque
}

/// RK4 of `L` phases side by side from fluxes `f`, voltages `v` and present currents `i`, with `R`
/// at the midpoint `rm` and at the end `re`: the new fluxes.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rk4_lanes<const L: usize, F: Fn(f64) -> f64>(
    iron: F,
    r: f64,
    h: f64,
    f: &[f64; L],
    v: &[f64; L],
    i: &[f64; L],
    rm: &[f64; L],
    re: &[f64; L],
) -> [f64; L] {
    // One stage: the flux slopes `v - r i(Phi)` at `Phi = f + dt k` with the reluctances `rr`.
    let stage = |k: &[f64; L], dt: f64, rr: &[f64; L]| {
        let mut out = [0.0; L];
        for j in 0..L {
            let p = f[j] + dt * k[j];
            out[j] = v[j] - r * (iron(p) + rr[j] * p);
        }
        out
    };
    let mut k1 = [0.0; L];
    for j in 0..L {
        k1[j] = v[j] - r * i[j];
    }
    let k2 = stage(&k1, 0.5 * h, rm);
    let k3 = stage(&k2, 0.5 * h, rm);
    let k4 = stage(&k3, h, re);
    let mut out = [0.0; L];
    for j in 0..L {
        out[j] = f[j] + h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
    }
    out
}

/// `L` constant-speed steppers of three phases stepped together (structure of arrays: each
/// quantity of a phase as an array of its `L` lanes), so that one step of every lane is the scalar
/// step's operations on `L`-wide vectors: the operating points of a map or a sweep, each lane its
/// own speed, position, step length and voltages, on the same equations. Each lane's arithmetic is
/// [`Kernel::substep_fixed`]'s and [`Kernel::previous_midpoint_fixed`]'s, operation for operation
/// and in the same order (no fused multiply-adds), so its results are that stepper's to the bit:
/// the branches of a lane (the inverter, a new step length's rotation, the re-seeding) become
/// selects or are taken for that lane alone.
///
/// Loaded from `L` [`ConstantSpeedRk4`]s of the same equations that keep their midpoints and
/// have taken a step ([`KernelLanes::load`], [`KernelLanes::load_lane`]), stepped, and stored back
/// ([`KernelLanes::store_lane`]).
#[derive(Debug, Clone)]
pub struct KernelLanes<const L: usize> {
    model: SeparableModel,
    cheb: Cheb,
    iron: Iron,
    r: f64,
    phase: (f64, f64),
    k: f64,
    h: [f64; L],
    speed: [f64; L],
    x: [f64; L],
    c: [f64; L],
    s: [f64; L],
    half_c: [f64; L],
    half_s: [f64; L],
    since_seed: [usize; L],
    r_now: [[f64; L]; 3],
    dr_now: [[f64; L]; 3],
    r_mid: [[f64; L]; 3],
    dr_mid: [[f64; L]; 3],
    r_mid_prev: [[f64; L]; 3],
    dr_mid_prev: [[f64; L]; 3],
}

// The lanes' loops index several arrays at once, lane by lane: that is their form.
#[allow(clippy::needless_range_loop)]
impl<const L: usize> KernelLanes<L> {
    /// Lanes of `first`'s equations, lane 0 loaded from it; `None` unless it has three phases,
    /// `R` as a polynomial in `cos(k x)` (up to four harmonics), keeps its midpoints and has
    /// taken a step (so that [`Kernel::previous_midpoint`] has one).
    pub fn load(first: &ConstantSpeedRk4) -> Option<Self> {
        let mut me = Self::new(first)?;
        me.load_lane(0, first).then_some(me)
    }

    /// Lanes of `first`'s equations, none loaded yet (each lane to be loaded by
    /// [`KernelLanes::load_lane`]: a run keeps one `KernelLanes` and loads its lanes at every
    /// period); `None` unless `first` has three phases, `R` as a polynomial in `cos(k x)` (up to
    /// four harmonics) and keeps its midpoints.
    pub fn new(first: &ConstantSpeedRk4) -> Option<Self> {
        let cheb = first.cheb.clone()?;
        if !(first.r_now.len() == 3 && first.keep_midpoints) {
            return None;
        }
        let z = [[0.0; L]; 3];
        Some(KernelLanes {
            model: first.model.clone(),
            cheb,
            iron: first.iron.clone(),
            r: first.resistance_ohm,
            phase: (first.step_cos, first.step_sin),
            k: first.model.airgap().k(),
            h: [0.0; L],
            speed: [0.0; L],
            x: [0.0; L],
            c: [0.0; L],
            s: [0.0; L],
            half_c: [0.0; L],
            half_s: [0.0; L],
            since_seed: [0; L],
            r_now: z,
            dr_now: z,
            r_mid: z,
            dr_mid: z,
            r_mid_prev: z,
            dr_mid_prev: z,
        })
    }

    /// Whether `a` and `b` step the same equations (model, resistance, phase layout), so that
    /// they can be lanes of one [`KernelLanes`] (the model compared in full: check it once, not at
    /// every [`KernelLanes::load_lane`]).
    pub fn same_equations(a: &ConstantSpeedRk4, b: &ConstantSpeedRk4) -> bool {
        a.model == b.model
            && a.resistance_ohm.to_bits() == b.resistance_ohm.to_bits()
            && a.step_cos.to_bits() == b.step_cos.to_bits()
            && a.step_sin.to_bits() == b.step_sin.to_bits()
            && a.r_now.len() == b.r_now.len()
    }

    /// Load lane `l` from `k`, a stepper of the lanes' equations (see
    /// [`KernelLanes::same_equations`]: not checked here); `false` (nothing loaded) if it keeps
    /// no midpoint or has none yet.
    pub fn load_lane(&mut self, l: usize, k: &ConstantSpeedRk4) -> bool {
        let fits = l < L && k.keep_midpoints && k.prev_valid && k.has_mid && k.r_now.len() == 3;
        if !fits {
            return false;
        }
        (self.h[l], self.speed[l], self.x[l]) = (k.h, k.speed, k.x);
        (self.c[l], self.s[l]) = k.cs;
        (self.half_c[l], self.half_s[l]) = k.half;
        self.since_seed[l] = k.since_seed;
        for j in 0..3 {
            self.r_now[j][l] = k.r_now[j];
            self.dr_now[j][l] = k.dr_now[j];
            self.r_mid[j][l] = k.r_mid[j];
            self.dr_mid[j][l] = k.dr_mid[j];
            self.r_mid_prev[j][l] = k.r_mid_prev[j];
            self.dr_mid_prev[j][l] = k.dr_mid_prev[j];
        }
        true
    }

    /// Store lane `l` back into `k` (the stepper it was loaded from): `k` is then where its own
    /// steps would have brought it.
    pub fn store_lane(&self, l: usize, k: &mut ConstantSpeedRk4) {
        (k.h, k.speed, k.x) = (self.h[l], self.speed[l], self.x[l]);
        k.cs = (self.c[l], self.s[l]);
        k.half = (self.half_c[l], self.half_s[l]);
        k.since_seed = self.since_seed[l];
        for j in 0..3 {
            k.r_now[j] = self.r_now[j][l];
            k.dr_now[j] = self.dr_now[j][l];
            k.r_mid[j] = self.r_mid[j][l];
            k.dr_mid[j] = self.dr_mid[j][l];
            k.r_mid_prev[j] = self.r_mid_prev[j][l];
            k.dr_mid_prev[j] = self.dr_mid_prev[j][l];
        }
    }

    /// The lanes' positions (rad or m).
    #[inline(always)]
    pub fn positions(&self) -> [f64; L] {
        self.x
    }

    /// [`Kernel::substep_fixed`] of every lane: from the fluxes `flux[j][l]`, the currents and
    /// torque at the present positions (the torques returned), the voltages `applied` the inverter
    /// gives each phase under the command `cmd` (an asymmetric half-bridge with `half_bridge`,
    /// [`Kernel::substep_fixed`]'s `apply`: `0` where the command is negative and the current not
    /// positive, else the command), and the RK4 step of `h[l]`.
    #[inline(always)]
    pub fn substep(
        &mut self,
        flux: &mut [[f64; L]; 3],
        cmd: &[[f64; L]; 3],
        half_bridge: bool,
        h: &[f64; L],
        current: &mut [[f64; L]; 3],
        applied: &mut [[f64; L]; 3],
    ) -> [f64; L] {
        match (self.cheb.h, self.iron.odd) {
            (3, Some(c)) => self.substep_h::<3, _>(|p| odd_value(c, p), flux, cmd, half_bridge, h, current, applied),
            (1, Some(c)) => self.substep_h::<1, _>(|p| odd_value(c, p), flux, cmd, half_bridge, h, current, applied),
            (2, Some(c)) => self.substep_h::<2, _>(|p| odd_value(c, p), flux, cmd, half_bridge, h, current, applied),
            (4, Some(c)) => self.substep_h::<4, _>(|p| odd_value(c, p), flux, cmd, half_bridge, h, current, applied),
            (hh, None) => {
                let iron = self.iron.clone();
                let g = |p| iron.general(p);
                match hh {
                    1 => self.substep_h::<1, _>(g, flux, cmd, half_bridge, h, current, applied),
                    2 => self.substep_h::<2, _>(g, flux, cmd, half_bridge, h, current, applied),
                    4 => self.substep_h::<4, _>(g, flux, cmd, half_bridge, h, current, applied),
                    _ => self.substep_h::<3, _>(g, flux, cmd, half_bridge, h, current, applied),
                }
            }
            (_, Some(c)) => self.substep_h::<3, _>(|p| odd_value(c, p), flux, cmd, half_bridge, h, current, applied),
        }
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn substep_h<const H: usize, F: Fn(f64) -> f64>(
        &mut self,
        iron: F,
        flux: &mut [[f64; L]; 3],
        cmd: &[[f64; L]; 3],
        half_bridge: bool,
        h: &[f64; L],
        current: &mut [[f64; L]; 3],
        applied: &mut [[f64; L]; 3],
    ) -> [f64; L] {
        // The rotation by `k w h / 2` where the step length changed (`prepare`).
        let mut theta = [0.0; L];
        for l in 0..L {
            theta[l] = 0.5 * self.k * self.speed[l] * h[l];
        }
        let (ts, tc) = small_sin_cos_lanes(&theta);
        // Each lane's step length is new at nearly every step (the segments between the PWM edges
        // differ): then every lane takes the series (one vector evaluation); where one does not,
        // lane by lane.
        let mut each = false;
        for l in 0..L {
            each |= !(theta[l].abs() < 0.125) | (h[l] == self.h[l]);
        }
        if each {
            for l in 0..L {
                if h[l] != self.h[l] {
                    let (sn, cs) = if theta[l].abs() < 0.125 { (ts[l], tc[l]) } else { fast_sin_cos(theta[l]) };
                    (self.half_c[l], self.half_s[l]) = (cs, sn);
                    self.h[l] = h[l];
                }
            }
        } else {
            (self.half_c, self.half_s, self.h) = (tc, ts, *h);
        }
        let (hc, hs) = (self.half_c, self.half_s);
        let (mc, ms) = rotate_lanes(&self.c, &self.s, &hc, &hs);
        let (ec, es) = rotate_lanes(&mc, &ms, &hc, &hs);
        // The midpoint's and the end's three phases (`rotated_lanes`, then `Cheb::lanes`).
        let (cm, sm) = phase_lanes(&mc, &ms, self.phase);
        let (ce, se) = phase_lanes(&ec, &es, self.phase);
        self.r_mid_prev = self.r_mid;
        self.dr_mid_prev = self.dr_mid;
        let mut re = [[0.0; L]; 3];
        let mut dre = [[0.0; L]; 3];
        for j in 0..3 {
            (self.r_mid[j], self.dr_mid[j]) = self.cheb.lanes::<L, H>(&cm[j], &sm[j]);
            (re[j], dre[j]) = self.cheb.lanes::<L, H>(&ce[j], &se[j]);
        }
        // The currents and torque at the start, the inverter (`currents_with`, `fused`).
        let f = *flux;
        let mut torque = [0.0; L];
        for j in 0..3 {
            for l in 0..L {
                let phi = f[j][l];
                let i = iron(phi) + self.r_now[j][l] * phi;
                current[j][l] = i;
                torque[l] -= 0.5 * self.dr_now[j][l] * phi * phi;
                let v = cmd[j][l];
                applied[j][l] = if half_bridge & (v < 0.0) & (i <= 0.0) { 0.0 } else { v };
            }
        }
        // RK4 (`rk4_lanes`).
        let r = self.r;
        let (v, i, rm) = (&*applied, &*current, &self.r_mid);
        let mut k1 = [[0.0; L]; 3];
        for j in 0..3 {
            for l in 0..L {
                k1[j][l] = v[j][l] - r * i[j][l];
            }
        }
        let mut hh = [0.0; L];
        for l in 0..L {
            hh[l] = 0.5 * h[l];
        }
        let k2 = stage_lanes(&iron, r, &f, v, &k1, &hh, rm);
        let k3 = stage_lanes(&iron, r, &f, v, &k2, &hh, rm);
        let k4 = stage_lanes(&iron, r, &f, v, &k3, h, &re);
        for j in 0..3 {
            for l in 0..L {
                flux[j][l] = f[j][l] + h[l] / 6.0 * (k1[j][l] + 2.0 * (k2[j][l] + k3[j][l]) + k4[j][l]);
            }
        }
        // `advance`.
        for l in 0..L {
            self.x[l] += self.speed[l] * h[l];
            self.since_seed[l] += 1;
        }
        (self.c, self.s) = (ec, es);
        (self.r_now, self.dr_now) = (re, dre);
        for l in 0..L {
            if self.since_seed[l] >= RESEED_STEPS {
                self.seed_lane(l);
            }
        }
        torque
    }

    /// [`ConstantSpeedRk4::seed`] of lane `l`.
    #[cold]
    fn seed_lane(&mut self, l: usize) {
        let (s, c) = fast_sin_cos(self.k * self.x[l]);
        (self.c[l], self.s[l]) = (c, s);
        let (mut r, mut dr) = (alloc::vec![0.0; 3], alloc::vec![0.0; 3]);
        fill(&self.model, (c, s), self.phase, &mut r, Some(&mut dr));
        for j in 0..3 {
            self.r_now[j][l] = r[j];
            self.dr_now[j][l] = dr[j];
        }
        self.since_seed[l] = 0;
    }

    /// [`Kernel::previous_midpoint_fixed`] of every lane (each has one: see [`KernelLanes::load`]):
    /// the currents at the fluxes `flux` into `current`, the torques returned.
    #[inline(always)]
    pub fn previous_midpoint(&self, flux: &[[f64; L]; 3], current: &mut [[f64; L]; 3]) -> [f64; L] {
        match self.iron.odd {
            Some(c) => self.midpoint_with(|p| odd_value(c, p), flux, current),
            None => self.midpoint_with(|p| self.iron.general(p), flux, current),
        }
    }

    #[inline(always)]
    fn midpoint_with<F: Fn(f64) -> f64>(&self, iron: F, flux: &[[f64; L]; 3], current: &mut [[f64; L]; 3]) -> [f64; L] {
        let mut torque = [0.0; L];
        for j in 0..3 {
            for l in 0..L {
                let phi = flux[j][l];
                current[j][l] = iron(phi) + self.r_mid_prev[j][l] * phi;
                torque[l] -= 0.5 * self.dr_mid_prev[j][l] * phi * phi;
            }
        }
        torque
    }
}

/// `(c, s)` rotated by `(hc, hs)`, lane by lane (`prepare`'s `rot`).
#[inline(always)]
fn rotate_lanes<const L: usize>(c: &[f64; L], s: &[f64; L], hc: &[f64; L], hs: &[f64; L]) -> ([f64; L], [f64; L]) {
    let (mut rc, mut rs) = ([0.0; L], [0.0; L]);
    for l in 0..L {
        rc[l] = c[l] * hc[l] - s[l] * hs[l];
        rs[l] = s[l] * hc[l] + c[l] * hs[l];
    }
    (rc, rs)
}

/// Phase 0's `(cos, sin)(k x)` of each lane and the other two phases' (`rotated_lanes::<3>`).
#[inline(always)]
fn phase_lanes<const L: usize>(c0: &[f64; L], s0: &[f64; L], (pa, pb): (f64, f64)) -> ([[f64; L]; 3], [[f64; L]; 3]) {
    let (mut c, mut s) = ([[0.0; L]; 3], [[0.0; L]; 3]);
    let (mut cc, mut ss) = (*c0, *s0);
    for j in 0..3 {
        c[j] = cc;
        s[j] = ss;
        for l in 0..L {
            let cn = cc[l] * pa - ss[l] * pb;
            ss[l] = ss[l] * pa + cc[l] * pb;
            cc[l] = cn;
        }
    }
    (c, s)
}

/// One RK4 stage of every lane (`rk4_lanes`' `stage`): the slopes `v - r i(Phi)` at
/// `Phi = f + dt k` with the reluctances `rr`.
#[inline(always)]
fn stage_lanes<const L: usize, F: Fn(f64) -> f64>(
    iron: &F,
    r: f64,
    f: &[[f64; L]; 3],
    v: &[[f64; L]; 3],
    k: &[[f64; L]; 3],
    dt: &[f64; L],
    rr: &[[f64; L]; 3],
) -> [[f64; L]; 3] {
    let mut out = [[0.0; L]; 3];
    for j in 0..3 {
        for l in 0..L {
            let p = f[j][l] + dt[l] * k[j][l];
            out[j][l] = v[j][l] - r * (iron(p) + rr[j][l] * p);
        }
    }
    out
}

/// [`small_sin_cos`]'s Taylor series of `L` lanes (`(sin, cos)`; only where `|θ| < 1/8` is it
/// [`small_sin_cos`]'s value).
#[inline(always)]
fn small_sin_cos_lanes<const L: usize>(theta: &[f64; L]) -> ([f64; L], [f64; L]) {
    let (mut s, mut c) = ([0.0; L], [0.0; L]);
    for l in 0..L {
        let t = theta[l];
        let y = t * t;
        s[l] = t
            * (1.0
                + y * (-1.0 / 6.0
                    + y * (1.0 / 120.0 + y * (-1.0 / 5040.0 + y * (1.0 / 362_880.0 + y * (-1.0 / 39_916_800.0))))));
        c[l] =
            1.0 + y * (-0.5 + y * (1.0 / 24.0 + y * (-1.0 / 720.0 + y * (1.0 / 40_320.0 + y * (-1.0 / 3_628_800.0)))));
    }
    (s, c)
}

/// `(sin θ, cos θ)` of a step's rotation: below 1/8 (a segment's rotation, whose length changes
/// from one segment to the next) by their Taylor series to `θ^11` and `θ^10` (the rest below
/// `2e-21`, under rounding), otherwise [`fast_sin_cos`].
#[inline(always)]
fn small_sin_cos(theta: f64) -> (f64, f64) {
    if !(theta.abs() < 0.125) {
        return fast_sin_cos(theta);
    }
    let y = theta * theta;
    let s = theta
        * (1.0
            + y * (-1.0 / 6.0
                + y * (1.0 / 120.0 + y * (-1.0 / 5040.0 + y * (1.0 / 362_880.0 + y * (-1.0 / 39_916_800.0))))));
    let c = 1.0 + y * (-0.5 + y * (1.0 / 24.0 + y * (-1.0 / 720.0 + y * (1.0 / 40_320.0 + y * (-1.0 / 3_628_800.0)))));
    (s, c)
}

/// The iron polynomial `F` as the stepper evaluates it.
#[derive(Debug, Clone)]
struct Iron {
    /// `F_1..F_8`, zero-padded.
    c: [f64; MAX_IRON],
    /// `[F_1, F_3, F_5]` when `F` is odd of degree five at most.
    odd: Option<[f64; 3]>,
}

impl Iron {
    /// `F` of the coefficients `F_1..F_H`; `None` for more than [`MAX_IRON`].
    #[inline]
    fn new(coeffs: &[f64]) -> Option<Iron> {
        if coeffs.len() > MAX_IRON {
            return None;
        }
        let mut c = [0.0; MAX_IRON];
        for (d, s) in c.iter_mut().zip(coeffs) {
            *d = *s;
        }
        // An odd polynomial of degree five at most (the paper's form, F_2 = F_4 = 0): Horner in Phi².
        let odd = (coeffs.len() <= 5 && c[1] == 0.0 && c[3] == 0.0 && c[5..].iter().all(|v| *v == 0.0))
            .then_some([c[0], c[2], c[4]]);
        Some(Iron { c, odd })
    }

    /// `(F(phi), dF/dphi)`: [`crate::IronPolynomial::value_and_derivative`] to rounding (the value
    /// is [`Iron::value`]'s, to the bit). An odd `F` by Horner in `phi²`; otherwise both
    /// polynomials in `a = |phi|` by Estrin's scheme.
    #[inline(always)]
    fn value_and_derivative(&self, phi: f64) -> (f64, f64) {
        match self.odd {
            Some([f1, f3, f5]) => {
                let y = phi * phi;
                (phi * (f1 + y * (f3 + y * f5)), f1 + y * (3.0 * f3 + y * (5.0 * f5)))
            }
            None => {
                let c = &self.c;
                let a = phi.abs();
                let a2 = a * a;
                let a4 = a2 * a2;
                let d0 = c[0] + 2.0 * c[1] * a;
                let d1 = 3.0 * c[2] + 4.0 * c[3] * a;
                let d2 = 5.0 * c[4] + 6.0 * c[5] * a;
                let d3 = 7.0 * c[6] + 8.0 * c[7] * a;
                (self.general(phi), (d0 + d1 * a2) + (d2 + d3 * a2) * a4)
            }
        }
    }

    /// `F(phi)`: [`crate::IronPolynomial::value`], to rounding. An odd `F` by Horner in `phi²`
    /// (depth three), otherwise `a (F_1 + F_2 a + ... + F_8 a^7)` at `a = |phi|` by Estrin's scheme
    /// (depth four instead of eight), signed as `phi`.
    #[inline(always)]
    fn value(&self, phi: f64) -> f64 {
        match self.odd {
            Some(c) => odd_value(c, phi),
            None => self.general(phi),
        }
    }

    /// `F(phi)` by Estrin's scheme in `|phi|` (any `F`).
    #[inline(always)]
    fn general(&self, phi: f64) -> f64 {
        let c = &self.c;
        let a = phi.abs();
        let a2 = a * a;
        let a4 = a2 * a2;
        let q0 = c[0] + c[1] * a;
        let q1 = c[2] + c[3] * a;
        let q2 = c[4] + c[5] * a;
        let q3 = c[6] + c[7] * a;
        let p = (q0 + q1 * a2) + (q2 + q3 * a2) * a4;
        (p * a).copysign(phi)
    }
}

/// An odd `F(phi) = F_1 phi + F_3 phi³ + F_5 phi⁵` (`c = [F_1, F_3, F_5]`) by Horner in `phi²`.
#[inline(always)]
fn odd_value([f1, f3, f5]: [f64; 3], phi: f64) -> f64 {
    let y = phi * phi;
    phi * (f1 + y * (f3 + y * f5))
}

/// What one chunk of phases needs for a step.
struct Lanes<'a> {
    iron: &'a Iron,
    r: f64,
    h: f64,
    r_mid: &'a [f64],
    r_end: &'a [f64],
}

impl Lanes<'_> {
    /// The RK4 stages of phases `base..base + m` (`m <= L`), side by side.
    #[inline(always)]
    fn chunk<const L: usize>(&self, base: usize, m: usize, flux: &mut [f64], v_in: &[f64], i_now: &[f64]) {
        let mut f = [0.0; L];
        let mut v = [0.0; L];
        let mut i = [0.0; L];
        // Element by element: `copy_from_slice` of a run-time length is a call to memmove.
        for j in 0..m {
            (f[j], v[j], i[j]) = (flux[base + j], v_in[base + j], i_now[base + j]);
        }
        let out = self.stages::<L>(base, &f, &v, &i);
        for (d, o) in flux[base..base + m].iter_mut().zip(out) {
            *d = o;
        }
    }

    /// RK4 of phases `base..base + L` from fluxes `f`, voltages `v` and present currents `i`: the new
    /// fluxes (lanes past the phase count are ignored by the caller).
    #[inline(always)]
    fn stages<const L: usize>(&self, base: usize, f: &[f64; L], v: &[f64; L], i: &[f64; L]) -> [f64; L] {
        let mut rm = [0.0; L];
        let mut re = [0.0; L];
        for j in 0..L {
            if base + j < self.r_mid.len() {
                rm[j] = self.r_mid[base + j];
                re[j] = self.r_end[base + j];
            }
        }
        rk4_lanes(|p| self.iron.value(p), self.r, self.h, f, v, i, &rm, &re)
    }
}

/// `R`, `dR/dx` of three phases at the midpoint `mid` and at the end `end` (phase 0's
/// `(cos, sin)(k x)`, the others rotated by `phase`): six lanes, by the polynomials in `cos(k x)`
/// for up to four harmonics, otherwise through the harmonic recurrence.
#[inline(always)]
fn fill_mid_end_3(
    model: &SeparableModel,
    cheb: Option<&Cheb>,
    mid: (f64, f64),
    end: (f64, f64),
    phase: (f64, f64),
) -> ([f64; 3], [f64; 3], [f64; 3], [f64; 3]) {
    let (cm, sm, _) = rotated_lanes::<3>(mid, phase, 3);
    let (ce, se, _) = rotated_lanes::<3>(end, phase, 3);
    // The harmonic counts of the identified models (the RS-1410's is 3) with their loops unrolled.
    match cheb {
        Some(ch) if ch.h == 1 => mid_end::<1>(ch, (&cm, &sm), (&ce, &se)),
        Some(ch) if ch.h == 2 => mid_end::<2>(ch, (&cm, &sm), (&ce, &se)),
        Some(ch) if ch.h == 3 => mid_end::<3>(ch, (&cm, &sm), (&ce, &se)),
        Some(ch) if ch.h == 4 => mid_end::<4>(ch, (&cm, &sm), (&ce, &se)),
        _ => {
            let g = model.airgap();
            let (vm, dm) = g.value_and_slope_lanes(&cm, &sm);
            let (ve, de) = g.value_and_slope_lanes(&ce, &se);
            (vm, dm, ve, de)
        }
    }
}

type Lanes3<'a> = (&'a [f64; 3], &'a [f64; 3]);

/// `R`, `dR/dx` of the midpoint's and the end's three lanes (`(cos, sin)(k x)` each), for `H`
/// harmonics.
#[inline(always)]
fn mid_end<const H: usize>(
    ch: &Cheb,
    (cm, sm): Lanes3<'_>,
    (ce, se): Lanes3<'_>,
) -> ([f64; 3], [f64; 3], [f64; 3], [f64; 3]) {
    // The six lanes in one evaluation (the same operations a lane, in wider registers).
    let c = [cm[0], cm[1], cm[2], ce[0], ce[1], ce[2]];
    let s = [sm[0], sm[1], sm[2], se[0], se[1], se[2]];
    let (v, d) = ch.lanes::<6, H>(&c, &s);
    ([v[0], v[1], v[2]], [d[0], d[1], d[2]], [v[3], v[4], v[5]], [d[3], d[4], d[5]])
}

/// `R` (and `dR/dx`) of every phase, phase 0 at `(cos, sin)(k x) = cs`, the others rotated by `phase`:
/// up to four phases side by side, more one after the other.
#[inline]
fn fill(model: &SeparableModel, cs: (f64, f64), phase: (f64, f64), r: &mut [f64], dr: Option<&mut Vec<f64>>) {
    const L: usize = 4;
    let n = r.len();
    if n <= L {
        let (c1, s1, _) = rotated_lanes::<L>(cs, phase, n);
        let (v, d) = model.airgap().value_and_slope_lanes(&c1, &s1);
        for (o, vj) in r.iter_mut().zip(v) {
            *o = vj;
        }
        if let Some(dr) = dr {
            for (o, dj) in dr.iter_mut().zip(d) {
                *o = dj;
            }
        }
        return;
    }
    let (mut c, mut s) = cs;
    let mut dr = dr;
    for j in 0..n {
        let (v, d) = model.airgap().value_and_slope_cs(c, s);
        r[j] = v;
        if let Some(dr) = dr.as_deref_mut() {
            dr[j] = d;
        }
        let cn = c * phase.0 - s * phase.1;
        s = s * phase.0 + c * phase.1;
        c = cn;
    }
}

/// The controller's (11a) of a separable model, every phase at one motor position, in the
/// stepper's forms: what an inner loop asks of its estimate each period (the currents at the set
/// points, the deadbeat observer's inverse at the measured currents). `R` of each phase by the
/// polynomials in `cos(k x)` ([`ConstantSpeedRk4`]'s), `F` by Horner in `Phi²` when it is odd (the
/// paper's form), else by Estrin's scheme: the model's own values to rounding, at about half the
/// operations of [`crate::MagneticModel::currents`] and
/// [`SeparableModel::fluxes_at_currents_near`] (a test compares them). It keeps the reluctances of
/// the last position asked for (a sample's set points and observer are at the same one).
#[derive(Debug, Clone)]
pub struct SeparableController {
    iron: Iron,
    cheb: Cheb,
    k: f64,
    step: (f64, f64),
    /// The last position asked for, its phase count and reluctances (the set points' currents and
    /// the observer are at the same sample).
    last: core::cell::Cell<(f64, usize, [f64; CONTROLLER_LANES])>,
}

/// The most phases [`SeparableController`] takes.
const CONTROLLER_LANES: usize = 4;

impl SeparableController {
    /// The evaluation of `model` on `layout`'s phases; `None` for more than four phases or four
    /// harmonics, or more than [`MAX_IRON`] iron coefficients (take the model's own methods then).
    pub fn new(model: &SeparableModel, layout: &PhaseLayout) -> Option<Self> {
        if layout.n_phases > CONTROLLER_LANES {
            return None;
        }
        Some(SeparableController {
            iron: Iron::new(model.iron().coeffs())?,
            cheb: Cheb::new(model.airgap())?,
            k: model.airgap().k(),
            step: (layout.step_cos, layout.step_sin),
            last: core::cell::Cell::new((f64::NAN, 0, [0.0; CONTROLLER_LANES])),
        })
    }

    /// `R` of the first `n` phases at motor position `x` (the rest of the lanes padding).
    #[inline(always)]
    fn reluctances(&self, x: f64, n: usize) -> [f64; CONTROLLER_LANES] {
        let (x_last, n_last, r_last) = self.last.get();
        if x == x_last && n == n_last {
            return r_last;
        }
        let (s, c) = fast_sin_cos(self.k * x);
        let (cl, _, _) = rotated_lanes::<CONTROLLER_LANES>((c, s), self.step, n);
        let r = match self.cheb.h {
            1 => self.cheb.values::<CONTROLLER_LANES, 1>(&cl),
            2 => self.cheb.values::<CONTROLLER_LANES, 2>(&cl),
            3 => self.cheb.values::<CONTROLLER_LANES, 3>(&cl),
            _ => self.cheb.values::<CONTROLLER_LANES, 4>(&cl),
        };
        self.last.set((x, n, r));
        r
    }

    /// The currents (11a) of every phase at motor position `x` carrying `flux`, into `current`.
    pub fn currents(&self, x: f64, flux: &[f64], current: &mut [f64]) {
        let n = flux.len().min(current.len()).min(CONTROLLER_LANES);
        let r = self.reluctances(x, n);
        for j in 0..n {
            current[j] = self.iron.value(flux[j]) + r[j] * flux[j];
        }
    }

    /// The fluxes of every phase at motor position `x` carrying `current`, into `flux`: the inverse
    /// of (11a) by the safeguarded Newton iteration of the model's own inverse
    /// ([`SeparableModel::fluxes_at_currents_near`]: the same start, `guess[j]` when finite, the
    /// same tolerance), so the same root to that tolerance.
    pub fn fluxes_at_currents(&self, x: f64, current: &[f64], guess: &[f64], flux: &mut [f64]) {
        let n = flux.len().min(current.len()).min(guess.len()).min(CONTROLLER_LANES);
        let r = self.reluctances(x, n);
        for j in 0..n {
            flux[j] = self.invert(r[j], current[j], guess[j]);
        }
    }

    /// The flux carrying `i` where the air gap's reluctance is `r`, from `guess`.
    #[inline(always)]
    fn invert(&self, r: f64, i: f64, guess: f64) -> f64 {
        if i == 0.0 || !i.is_finite() {
            return if i.is_finite() { 0.0 } else { f64::NAN };
        }
        let start = if guess.is_finite() { guess } else { i / (self.iron.c[0] + r) };
        let g = |phi: f64| {
            let (f, d) = self.iron.value_and_derivative(phi);
            (f + r * phi - i, d + r)
        };
        let tol = crate::magnetics::FLUX_TOLERANCE;
        // Plain Newton while it converges (from a warm start, three steps): the iterates and the
        // stop of `newton_increasing`, whose bracket only acts on a step that leaves it; anything
        // else (a step out of bounds, a slow start) goes on safeguarded from where it is.
        let mut x = start;
        for _ in 0..4 {
            let (v, d) = g(x);
            if v == 0.0 || v.abs() <= tol.value {
                return x;
            }
            let next = x - v / d;
            if !(d > 0.0 && next.abs() < 1e300) {
                break;
            }
            if (next - x).abs() <= tol.abs + tol.rel * x.abs() {
                return next;
            }
            x = next;
        }
        crate::math::newton_increasing(g, x, f64::NEG_INFINITY, f64::INFINITY, tol)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Geometry, MagneticModel, Mechanics, Motor, MotorOde, MotorParams, Rk4, SpeedMode};

    #[test]
    fn small_angle_sine_and_cosine_are_libms() {
        for k in -2000..=2000 {
            let th = 0.13 * k as f64 / 2000.0;
            let (s, c) = small_sin_cos(th);
            let (s0, c0) = th.sin_cos();
            // Within rounding below 1/8 (the series), within the table's 1e-15 above.
            let (ts, tc) =
                if th.abs() < 0.125 { (2.0 * f64::EPSILON * s0.abs(), 2.0 * f64::EPSILON) } else { (1e-15, 1e-15) };
            assert!((s - s0).abs() <= ts && (c - c0).abs() <= tc, "{th}: {s} {c} vs {s0} {c0}");
        }
    }

    #[test]
    fn the_polynomials_in_cos_are_the_fourier_series() {
        // R and dR/dx against the series summed term by term with libm's cosines and sines, for one
        // to four harmonics, over two periods of the teeth.
        let all = [-6.0, 0.9, -0.2, 0.05];
        for h in 1..=4 {
            let g = FourierReluctance::new(0.7, all[..h].to_vec(), 150.0).unwrap();
            let ch = Cheb::new(&g).unwrap();
            for k in 0..2000 {
                let x = 4.0 * core::f64::consts::PI / 150.0 * k as f64 / 2000.0;
                let th = 150.0 * x;
                let (c, s) = ([th.cos(); 1], [th.sin(); 1]);
                let (r, dr) = match h {
                    1 => ch.lanes::<1, 1>(&c, &s),
                    2 => ch.lanes::<1, 2>(&c, &s),
                    3 => ch.lanes::<1, 3>(&c, &s),
                    _ => ch.lanes::<1, 4>(&c, &s),
                };
                let r_ref = 0.7 + (1..=h).map(|m| all[m - 1] * (m as f64 * th).cos()).sum::<f64>();
                let dr_ref = -150.0 * (1..=h).map(|m| m as f64 * all[m - 1] * (m as f64 * th).sin()).sum::<f64>();
                assert!((r[0] - r_ref).abs() < 1e-13, "{h} harmonics at {x}: R {} vs {r_ref}", r[0]);
                assert!((dr[0] - dr_ref).abs() < 1e-10, "{h} harmonics at {x}: dR/dx {} vs {dr_ref}", dr[0]);
            }
        }
        // Five harmonics take the recurrence.
        assert!(Cheb::new(&FourierReluctance::new(0.0, vec![1.0; 5], 150.0).unwrap()).is_none());
    }

    #[test]
    fn the_controllers_evaluations_are_the_models_own() {
        // Odd and general iron polynomials, one to four harmonics, three and four phases: the
        // currents against the model's all-phase (11a), the inverse against the current it was
        // asked for (the model's own (11a) at the flux found) and the model's own inverse, from a
        // warm guess and from none, at the same position twice (the kept reluctances) and others.
        let models = [
            SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap(),
            SeparableModel::new(vec![8.99, 0.12, 2.61, 0.5, 9.78], 0.1, vec![-6.0, 0.9, -0.2, 0.05], 150.0).unwrap(),
            SeparableModel::new(vec![5.0, 1.0], 7.0, vec![-4.0], 50.0).unwrap(),
            SeparableModel::new(vec![6.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0], 6.5, vec![-3.0, 0.4], 8.0).unwrap(),
        ];
        let mut checked = 0;
        for model in &models {
            for phases in [3, 4] {
                let layout = PhaseLayout::new(phases, 2.0 * core::f64::consts::PI / model.airgap().k());
                let ctl = SeparableController::new(model, &layout).unwrap();
                for k in 0..300 {
                    let x = 0.0137 * k as f64 - 1.3;
                    let flux: Vec<f64> = (0..phases).map(|j| 0.9 * ((k * 7 + j * 3) as f64 * 0.37).sin()).collect();
                    let (mut a, mut b) = (vec![0.0; phases], vec![0.0; phases]);
                    ctl.currents(x, &flux, &mut a);
                    model.currents(x, &layout, &flux, &mut b);
                    for j in 0..phases {
                        assert!((a[j] - b[j]).abs() <= 1e-12 * (1.0 + b[j].abs()), "{model:?} {x} {j}: {a:?} vs {b:?}");
                    }
                    // The inverse at these currents, and at zero and a large current.
                    let mut current = a.clone();
                    current[0] = if k % 5 == 0 { 0.0 } else { current[0] };
                    current[1] = if k % 7 == 0 { 40.0 * current[1].signum() } else { current[1] };
                    let guess: Vec<f64> =
                        (0..phases).map(|j| if k % 3 == 0 { f64::NAN } else { flux[j] + 1e-4 }).collect();
                    let (mut fa, mut fb) = (vec![0.0; phases], vec![0.0; phases]);
                    ctl.fluxes_at_currents(x, &current, &guess, &mut fa);
                    model.fluxes_at_currents_near(x, &layout, &current, &guess, &mut fb);
                    for j in 0..phases {
                        let xj = x + j as f64 * layout.shift;
                        let i_back = model.current(xj, fa[j]);
                        assert!((i_back - current[j]).abs() <= 1e-11 * (1.0 + current[j].abs()), "{x} {j}");
                        assert!((fa[j] - fb[j]).abs() <= 1e-14 * (1.0 + fb[j].abs()), "{x} {j}: {fa:?} vs {fb:?}");
                        checked += 1;
                    }
                }
            }
        }
        assert_eq!(checked, 4 * 300 * 7);
        // More than four phases or four harmonics: not taken (the model's own methods then).
        let five = PhaseLayout::new(5, 1.0);
        assert!(SeparableController::new(&models[0], &five).is_none());
        let h5 = SeparableModel::new(vec![9.0], 0.0, vec![1.0; 5], 150.0).unwrap();
        assert!(SeparableController::new(&h5, &PhaseLayout::new(3, 1.0)).is_none());
    }

    #[test]
    fn matches_generic_rk4_at_constant_speed() {
        // The paper's odd iron polynomial, and one with even terms (as identified), and more harmonics.
        matches_generic(
            SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap(),
        );
        matches_generic(
            SeparableModel::new(vec![8.99, 0.12, 2.61, 0.5, 9.78], 0.1, vec![-6.0, 0.9, -0.2, 0.05], 150.0).unwrap(),
        );
    }

    fn matches_generic(model: SeparableModel) {
        let motor = Motor::new(MotorParams {
            name: "rs".into(),
            geometry: Geometry::rotating(150, 3).unwrap(),
            magnetics: model.clone(),
            resistance_ohm: 1.5,
            flux_limit_wb: 0.85,
            mechanics: Mechanics { inertia: 0.05, damping: 0.02 },
        })
        .unwrap();
        let (w, h) = (3.0, 1e-6);
        let mut fast = ConstantSpeedRk4::new(&model, motor.layout(), 1.5, 0.01, w, h).unwrap();
        let mut ode = MotorOde::new(&motor);
        ode.speed_mode = SpeedMode::Constant;
        let mut rk = Rk4::new(5);
        let mut y = [0.3, 0.5, 0.7, w, 0.01];
        let mut flux = [0.3, 0.5, 0.7];
        let (mut ia, mut ib) = ([0.0; 3], [0.0; 3]);
        let mut worst = 0.0f64;
        for n in 0..5000 {
            // Voltages that change every 20 steps, like a sampled inverter.
            let v = [300.0 * ((n / 20) as f64).sin(), -200.0, 100.0 * ((n / 20) as f64 * 0.7).cos()];
            let ta = fast.currents_and_torque(&flux, &mut ia);
            let tb = motor.currents_and_torque(y[4], &y[..3], &mut ib);
            worst = worst.max((ta - tb).abs() / 100.0);
            for j in 0..3 {
                worst = worst.max((ia[j] - ib[j]).abs());
            }
            fast.step(&mut flux, &v, &ia);
            ode.voltages_v.copy_from_slice(&v);
            rk.step(&ode, 0.0, &mut y, h);
            for j in 0..3 {
                worst = worst.max((flux[j] - y[j]).abs());
            }
            worst = worst.max((fast.position() - y[4]).abs());
        }
        assert!(worst < 1e-11, "largest difference {worst:e}");
        // The fused substep is the same three operations in one.
        let mut a = ConstantSpeedRk4::new(&model, motor.layout(), 1.5, 0.2, w, h).unwrap();
        let mut b = a.clone();
        let (mut fa, mut fb) = ([0.3, 0.5, 0.7], [0.3, 0.5, 0.7]);
        let (mut ca, mut cb, mut va, mut vb) = ([0.0; 3], [0.0; 3], [0.0; 3], [0.0; 3]);
        let apply = |j: usize, i: f64| if j == 1 && i <= 0.0 { 0.0 } else { [250.0, -250.0, 10.0][j] };
        for _ in 0..3000 {
            let ta = a.substep(&mut fa, apply, h, &mut ca, &mut va);
            let tb = b.currents_and_torque(&fb, &mut cb);
            for j in 0..3 {
                vb[j] = apply(j, cb[j]);
            }
            b.step_h(&mut fb, &vb, &cb, h);
            assert_eq!((ta, fa, ca, va), (tb, fb, cb, vb));
        }
        assert!(motor.magnetics().as_separable().is_some());
        // The previous step's midpoint: the generic model at the midpoint's position.
        let mut a = ConstantSpeedRk4::new(&model, motor.layout(), 1.5, 0.2, w, h).unwrap();
        a.keep_midpoints();
        let f = [0.3, 0.5, 0.7];
        let (mut ca, mut cb) = ([0.0; 3], [0.0; 3]);
        assert_eq!(a.previous_midpoint(&f, &mut ca), None);
        let mut flux = f;
        let mut x = 0.2;
        for k in 0..40 {
            let hk = h * (1.0 + 0.3 * (k % 3) as f64);
            a.substep(&mut flux, |_, _| 100.0, hk, &mut ca, &mut cb);
            if k > 0 {
                let t = a.previous_midpoint(&f, &mut ca).unwrap();
                let tg = motor.currents_and_torque(x - 0.5 * w * h * (1.0 + 0.3 * ((k - 1) % 3) as f64), &f, &mut cb);
                assert!((t - tg).abs() < 1e-9 * tg.abs(), "{t} vs {tg}");
                for j in 0..3 {
                    assert!((ca[j] - cb[j]).abs() < 1e-9 * cb[j].abs());
                }
            }
            x += w * hk;
        }
    }
}
