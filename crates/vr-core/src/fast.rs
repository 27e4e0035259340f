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
use crate::separable::{fast_sin_cos, SeparableModel};

/// Steps between re-seeding the rotated `cos(kx)`, `sin(kx)` from the position.
pub const RESEED_STEPS: usize = 1024;

/// RK4 at constant speed for a separable model; buffers owned, no allocation per step.
#[derive(Debug, Clone)]
pub struct ConstantSpeedRk4 {
    model: SeparableModel,
    /// `F_1..F_8` (zero-padded) for the fixed-depth polynomial.
    iron: [f64; MAX_IRON],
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
    r_end: Vec<f64>,
    dr_end: Vec<f64>,
}

/// The most iron coefficients `F_1..F_H` the stepper takes.
pub const MAX_IRON: usize = 8;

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
        let coeffs = model.iron().coeffs();
        if coeffs.len() > MAX_IRON {
            return None;
        }
        let mut iron = [0.0; MAX_IRON];
        iron[..coeffs.len()].copy_from_slice(coeffs);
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
            r_end: alloc::vec![0.0; n],
            dr_end: alloc::vec![0.0; n],
        };
        me.seed();
        Some(me)
    }

    /// The present position (rad or m).
    pub fn position(&self) -> f64 {
        self.x
    }

    /// `cos`, `sin` of `k x` from the position, and `R`, `dR/dx` there.
    fn seed(&mut self) {
        let (s, c) = fast_sin_cos(self.model.airgap().k() * self.x);
        self.cs = (c, s);
        let (a, b) = (self.step_cos, self.step_sin);
        fill(&self.model, self.cs, (a, b), &mut self.r_now, Some(&mut self.dr_now));
        self.since_seed = 0;
    }

    /// Phase currents (11a) into `current` and the total torque (11b) at the present position.
    #[inline]
    pub fn currents_and_torque(&self, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        for j in 0..flux.len() {
            let phi = flux[j];
            current[j] = iron_value(&self.iron, phi) + self.r_now[j] * phi;
            torque -= 0.5 * self.dr_now[j] * phi * phi;
        }
        torque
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
        if h != self.h {
            let (s, c) = fast_sin_cos(0.5 * self.model.airgap().k() * self.speed * h);
            self.half = (c, s);
            self.h = h;
        }
        let n = flux.len();
        let r = self.resistance_ohm;
        let rot = |(c, s): (f64, f64), (a, b): (f64, f64)| (c * a - s * b, s * a + c * b);
        let mid = rot(self.cs, self.half);
        let end = rot(mid, self.half);
        let phase = (self.step_cos, self.step_sin);
        fill_value(&self.model, mid, phase, &mut self.r_mid);
        fill(&self.model, end, phase, &mut self.r_end, Some(&mut self.dr_end));
        let lanes = Lanes { iron: &self.iron, r, h, r_mid: &self.r_mid, r_end: &self.r_end };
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
        self.x += self.speed * h;
        self.cs = end;
        core::mem::swap(&mut self.r_now, &mut self.r_end);
        core::mem::swap(&mut self.dr_now, &mut self.dr_end);
        self.since_seed += 1;
        if self.since_seed >= RESEED_STEPS {
            self.seed();
        }
    }
}

/// `a (F_1 + F_2 a + ... + F_8 a^7)` at `a = |phi|` by Estrin's scheme (depth three instead of
/// eight), signed as `phi`: [`crate::IronPolynomial::value`] with the zero-padded coefficients.
#[inline(always)]
fn iron_value(c: &[f64; MAX_IRON], phi: f64) -> f64 {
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

/// What one chunk of phases needs for a step.
struct Lanes<'a> {
    iron: &'a [f64; MAX_IRON],
    r: f64,
    h: f64,
    r_mid: &'a [f64],
    r_end: &'a [f64],
}

impl Lanes<'_> {
    /// The RK4 stages of phases `base..base + m` (`m <= L`), side by side.
    #[inline(always)]
    fn chunk<const L: usize>(&self, base: usize, m: usize, flux: &mut [f64], v_in: &[f64], i_now: &[f64]) {
        let (r, h) = (self.r, self.h);
        let mut f = [0.0; L];
        let mut v = [0.0; L];
        let mut rm = [0.0; L];
        let mut re = [0.0; L];
        let mut k1 = [0.0; L];
        for j in 0..m {
            f[j] = flux[base + j];
            v[j] = v_in[base + j];
            rm[j] = self.r_mid[base + j];
            re[j] = self.r_end[base + j];
            k1[j] = v[j] - r * i_now[base + j];
        }
        let stage = |k: &[f64; L], frac: f64, rr: &[f64; L]| {
            let mut out = [0.0; L];
            for j in 0..L {
                let p = f[j] + frac * h * k[j];
                out[j] = v[j] - r * (iron_value(self.iron, p) + rr[j] * p);
            }
            out
        };
        let k2 = stage(&k1, 0.5, &rm);
        let k3 = stage(&k2, 0.5, &rm);
        let k4 = stage(&k3, 1.0, &re);
        for j in 0..m {
            flux[base + j] = f[j] + h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
        }
    }
}

/// `R` of every phase only, phase 0 at `(cos, sin)(k x) = cs`, the others rotated by `phase`.
#[inline]
fn fill_value(model: &SeparableModel, cs: (f64, f64), phase: (f64, f64), r: &mut [f64]) {
    let (mut c, mut s) = cs;
    let air = model.airgap();
    for rj in r.iter_mut() {
        let mut v = air.r0();
        let (mut ch, mut cp) = (c, 1.0);
        for rm in air.cos() {
            v += rm * ch;
            let cn = 2.0 * c * ch - cp;
            cp = ch;
            ch = cn;
        }
        *rj = v;
        let cn = c * phase.0 - s * phase.1;
        s = s * phase.0 + c * phase.1;
        c = cn;
    }
}

/// `R` (and `dR/dx`) of every phase, phase 0 at `(cos, sin)(k x) = cs`, the others rotated by `phase`.
#[inline]
fn fill(model: &SeparableModel, cs: (f64, f64), phase: (f64, f64), r: &mut [f64], mut dr: Option<&mut Vec<f64>>) {
    let (mut c, mut s) = cs;
    for j in 0..r.len() {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Geometry, MagneticModel, Mechanics, Motor, MotorOde, MotorParams, Rk4, SpeedMode};

    #[test]
    fn matches_generic_rk4_at_constant_speed() {
        let model = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap();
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
        assert!(motor.magnetics().as_separable().is_some());
    }
}
