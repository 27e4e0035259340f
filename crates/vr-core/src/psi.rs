//! A motor written as its flux linkage `psi(x, i)`, the way switched-reluctance machines are usually
//! described, turned into the flux-state [`MagneticModel`] `i(x, Phi)` the framework integrates.
//!
//! Implement [`FluxLinkage`] (one required method, `flux_linkage`) and wrap it in a
//! [`FluxLinkageModel`]: the adapter inverts `psi` for the current, computes the co-energy, the
//! energy and the torque, and evaluates every phase with one inversion each.
//!
//! - Current: `i(x, Phi)` solves `psi(x, i) = Phi` by safeguarded Newton iteration inside a bracket
//!   `[lo, hi]` that always holds the root (a Newton step leaving it is replaced by bisection), until
//!   the step or the bracket is at machine precision (a few ulp of `i`).
//! - Co-energy `W'(x, i) = ∫_0^i psi(x, ι) dι` and torque `T = ∂W'/∂x` at constant current
//!   `= ∫_0^i ∂psi/∂x (x, ι) dι` (which equals `-∂W/∂x` at constant flux, eq. (6)), by composite
//!   Gauss–Legendre quadrature: two panels of 8 nodes on `[0, i]`, exact for a `psi` polynomial of
//!   degree 15 in `i` on each panel; for smooth saturation curves the relative error is below about
//!   1e-10 while `psi` bends over no less than a tenth of `i` (for `1 - exp(-b i)`: `b i < 10`).
//! - Energy `W = Phi i - W'` (J).
//!
//! Conventions: `x = 0` is full alignment, `psi` is periodic in `x` with the tooth period. The
//! adapter evaluates `psi` only at `i ≥ 0`; negative flux (a phase being demagnetized passes below
//! zero) is the odd mirror: `i(x, -Phi) = -i(x, Phi)`, the energy and the torque are even in `Phi`.
//!
//! ```
//! use vr_core::{FluxLinkage, FluxLinkageModel, MagneticModel};
//! /// A 6/4 motor: psi(i, x) = a(x) (1 - exp(-b i)) + L_u i, a(x) = a0 + a1 cos(4 x).
//! struct Srm64;
//! impl FluxLinkage for Srm64 {
//!     fn flux_linkage(&self, x: f64, i: f64) -> f64 {
//!         (0.25 + 0.2 * (4.0 * x).cos()) * (1.0 - (-0.1 * i).exp()) + 0.01 * i
//!     }
//! }
//! let m = FluxLinkageModel::new(Srm64, std::f64::consts::FRAC_PI_2, 10.0).unwrap();
//! let i = m.current(0.3, 0.4);
//! assert!((Srm64.flux_linkage(0.3, i) - 0.4).abs() < 1e-15);
//! assert_eq!(m.current(0.3, -0.4), -i); // odd in flux
//! // The torque pulls toward alignment (x = 0): negative for 0 < x < period / 2.
//! assert!(m.torque(0.3, 0.4) < 0.0);
//! ```

use crate::magnetics::{MagneticModel, PhaseLayout};
use crate::{CoreError, Result};

/// The flux linkage `psi(x, i)` (Wb) of one phase at phase-local position `x` (rad or m, `x = 0` at
/// full alignment) and current `i ≥ 0` (A): the one function a motor of one's own needs. Turn it into
/// a [`MagneticModel`] with [`FluxLinkageModel`].
///
/// Contract: `psi(x, 0) = 0`; `psi` strictly increasing in `i` without bound (an unsaturated
/// leakage term `L_u i` gives that); periodic in `x` with the tooth period. Only `i ≥ 0` is asked:
/// negative current is the odd mirror `psi(x, -i) = -psi(x, i)`.
///
/// The other methods have closed forms for some models; return `Some` to use yours (faster and
/// exact), or keep the default `None` to let the adapter derive them numerically (accuracy stated
/// on [`FluxLinkageModel`]).
pub trait FluxLinkage {
    /// `psi(x, i)` (Wb), `i ≥ 0`.
    fn flux_linkage(&self, x: f64, i: f64) -> f64;
    /// `∂psi/∂i` (H), the incremental inductance, if known in closed form.
    fn dflux_dcurrent(&self, _x: f64, _i: f64) -> Option<f64> {
        None
    }
    /// `∂psi/∂x` (Wb/rad or Wb/m), if known in closed form.
    fn dflux_dposition(&self, _x: f64, _i: f64) -> Option<f64> {
        None
    }
    /// The co-energy `W'(x, i) = ∫_0^i psi(x, ι) dι` (J), if known in closed form.
    fn coenergy(&self, _x: f64, _i: f64) -> Option<f64> {
        None
    }
    /// The torque `∂W'/∂x` at constant current (N·m or N), if known in closed form.
    fn torque(&self, _x: f64, _i: f64) -> Option<f64> {
        None
    }
}

impl<P: FluxLinkage + ?Sized> FluxLinkage for &P {
    fn flux_linkage(&self, x: f64, i: f64) -> f64 {
        (**self).flux_linkage(x, i)
    }
    fn dflux_dcurrent(&self, x: f64, i: f64) -> Option<f64> {
        (**self).dflux_dcurrent(x, i)
    }
    fn dflux_dposition(&self, x: f64, i: f64) -> Option<f64> {
        (**self).dflux_dposition(x, i)
    }
    fn coenergy(&self, x: f64, i: f64) -> Option<f64> {
        (**self).coenergy(x, i)
    }
    fn torque(&self, x: f64, i: f64) -> Option<f64> {
        (**self).torque(x, i)
    }
}

/// `ε^(1/3)`: the step of a central difference that balances its truncation (`h²`) and rounding
/// (`ε / h`) errors.
const CBRT_EPS: f64 = 6.055_454_452_393_343e-6;

/// 8-point Gauss–Legendre nodes (positive half) and weights on `[-1, 1]`.
const GL8_X: [f64; 4] =
    [0.183_434_642_495_649_8, 0.525_532_409_916_329, 0.796_666_477_413_626_7, 0.960_289_856_497_536_3];
const GL8_W: [f64; 4] =
    [0.362_683_783_378_362, 0.313_706_645_877_887_3, 0.222_381_034_453_374_5, 0.101_228_536_290_376_3];

/// A [`FluxLinkage`] as a [`MagneticModel`]: the flux-state model `i(x, Phi)` of a motor written as
/// `psi(x, i)`.
///
/// Derived numerically where [`FluxLinkage`] gives no closed form:
/// - `∂psi/∂i`: central difference with step `h = ε^(1/3) (|i| + I_s)` (`I_s` the current scale),
///   a second-order one-sided difference for `i < h`; relative error about `ε^(2/3) ≈ 4e-11` where
///   `psi` bends on the scale of `I_s` or slower;
/// - `∂psi/∂x`: central difference with step `ε^(1/3) period / 2π`, the same accuracy for `psi`
///   varying on the tooth scale;
/// - co-energy and torque: the quadrature of the module docs (`T = ∫_0^i ∂psi/∂x dι`).
///
/// [`MagneticModel::currents_and_torque`] inverts once per phase (the trait's default inverts twice:
/// once for the current, once inside the torque).
#[derive(Debug, Clone)]
pub struct FluxLinkageModel<P> {
    psi: P,
    period: f64,
    current_scale_a: f64,
    dx: f64,
}

impl<P: FluxLinkage> FluxLinkageModel<P> {
    /// Wrap `psi` with its tooth period `period` (rad or m: `2π / rotor teeth`, or the pitch) and a
    /// typical current `current_scale_a` (A, e.g. the rated current; it sets the numerical steps and
    /// the inversion's first bracket). Refuses a `psi` that is not zero at zero current, not finite,
    /// or not increasing at the scale current at alignment.
    pub fn new(psi: P, period: f64, current_scale_a: f64) -> Result<Self> {
        if !(period.is_finite() && period > 0.0) {
            return Err(CoreError::out_of_range("period", period, "a positive tooth period in rad or m (2π / teeth)"));
        }
        if !(current_scale_a.is_finite() && current_scale_a > 0.0) {
            return Err(CoreError::out_of_range(
                "current_scale_a",
                current_scale_a,
                "a positive typical current in A (e.g. the rated current)",
            ));
        }
        let m =
            FluxLinkageModel { psi, period, current_scale_a, dx: CBRT_EPS * period / (2.0 * core::f64::consts::PI) };
        for x in [0.0, 0.25 * period, 0.5 * period] {
            let p0 = m.psi.flux_linkage(x, 0.0);
            if !(p0.abs() <= 1e-12 * (1.0 + m.psi.flux_linkage(x, current_scale_a).abs())) {
                return Err(CoreError::Inconsistent {
                    field: "flux_linkage".into(),
                    reason: alloc::format!("psi(x = {x}, i = 0) = {p0} Wb: the flux linkage must be 0 at zero current"),
                });
            }
            let (a, b) = (m.psi.flux_linkage(x, 0.5 * current_scale_a), m.psi.flux_linkage(x, current_scale_a));
            if !(a.is_finite() && b.is_finite() && b > a && a > 0.0) {
                return Err(CoreError::Inconsistent {
                    field: "flux_linkage".into(),
                    reason: alloc::format!(
                        "psi(x = {x}, i) = {a} Wb at i = {} A and {b} Wb at i = {current_scale_a} A: the flux \
                         linkage must be finite, positive and strictly increasing in the current i ≥ 0",
                        0.5 * current_scale_a
                    ),
                });
            }
        }
        Ok(m)
    }

    /// The wrapped flux linkage.
    pub fn flux_linkage(&self) -> &P {
        &self.psi
    }
    /// The tooth period given at construction (rad or m).
    pub fn period(&self) -> f64 {
        self.period
    }
    /// The current scale given at construction (A).
    pub fn current_scale_a(&self) -> f64 {
        self.current_scale_a
    }

    /// `∂psi/∂i` (H) at `i ≥ 0`: closed form or the difference of the type docs.
    pub fn inductance_h(&self, x: f64, i: f64) -> f64 {
        if let Some(d) = self.psi.dflux_dcurrent(x, i) {
            return d;
        }
        let h = CBRT_EPS * (i + self.current_scale_a);
        let f = |c: f64| self.psi.flux_linkage(x, c);
        if i >= h {
            let (a, b) = (i - h, i + h);
            (f(b) - f(a)) / (b - a)
        } else {
            // Second order, one-sided: (-3 f(i) + 4 f(i + h) - f(i + 2h)) / 2h.
            (-3.0 * f(i) + 4.0 * f(i + h) - f(i + 2.0 * h)) / (2.0 * h)
        }
    }

    /// `∂psi/∂x` (Wb per rad or m) at `i ≥ 0`.
    fn dpsi_dx(&self, x: f64, i: f64) -> f64 {
        if let Some(d) = self.psi.dflux_dposition(x, i) {
            return d;
        }
        let (a, b) = (x - self.dx, x + self.dx);
        (self.psi.flux_linkage(b, i) - self.psi.flux_linkage(a, i)) / (b - a)
    }

    /// `Σ w_k g(ι_k)` over the composite Gauss–Legendre rule on `[0, i]` (two panels of 8 nodes).
    fn quadrature(&self, i: f64, g: impl Fn(f64) -> f64) -> f64 {
        let half = 0.5 * i;
        let r = 0.5 * half; // half-width of each panel
        let mut s = 0.0;
        for c in [r, half + r] {
            for (xk, wk) in GL8_X.iter().zip(&GL8_W) {
                s += wk * (g(c - r * xk) + g(c + r * xk));
            }
        }
        s * r
    }

    /// The co-energy `W'(x, i)` (J) at `i ≥ 0`.
    pub fn coenergy_at_current(&self, x: f64, i: f64) -> f64 {
        match self.psi.coenergy(x, i) {
            Some(w) => w,
            None => self.quadrature(i, |c| self.psi.flux_linkage(x, c)),
        }
    }

    /// The torque `∂W'/∂x` at constant current (N·m or N) at `i ≥ 0`.
    pub fn torque_at_current(&self, x: f64, i: f64) -> f64 {
        if let Some(t) = self.psi.torque(x, i) {
            return t;
        }
        if self.psi.dflux_dposition(x, 0.0).is_some() {
            return self.quadrature(i, |c| self.dpsi_dx(x, c));
        }
        // ∫ of a central difference in x = the central difference of ∫: one pass over the nodes.
        let (a, b) = (x - self.dx, x + self.dx);
        self.quadrature(i, |c| self.psi.flux_linkage(b, c) - self.psi.flux_linkage(a, c)) / (b - a)
    }

    /// The current `i ≥ 0` (A) with `psi(x, i) = phi` for `phi ≥ 0`: safeguarded Newton inside a
    /// bracket, to machine precision. `+∞` when `psi` stays below `phi` up to 1e300 A (a `psi`
    /// bounded in `i` breaks the contract; the motor's monotonicity check then names it).
    pub fn current_at_flux(&self, x: f64, phi: f64) -> f64 {
        if !(phi > 0.0) {
            return if phi == 0.0 { 0.0 } else { f64::NAN };
        }
        if !phi.is_finite() {
            return f64::NAN;
        }
        // First guess from the unsaturated slope, which psi's concavity makes an underestimate.
        let d0 = self.inductance_h(x, 0.0);
        let mut i = if d0 > 0.0 && d0.is_finite() { phi / d0 } else { self.current_scale_a };
        if !(i > 0.0 && i.is_finite()) {
            i = self.current_scale_a;
        }
        // Newton from below stays below a concave psi's root, so the bracket may never close: the
        // step (or the bracket) within a few ulp ends it.
        let g = |c: f64| (self.psi.flux_linkage(x, c) - phi, self.inductance_h(x, c));
        let tol = crate::math::NewtonTolerance { abs: 0.0, rel: 2.0 * f64::EPSILON, value: 0.0 };
        crate::math::newton_increasing(g, i, 0.0, f64::INFINITY, tol)
    }
}

impl<P: FluxLinkage> MagneticModel for FluxLinkageModel<P> {
    /// `i(x, Phi)`, inverting `psi` (odd in `Phi`).
    fn current(&self, x: f64, phi: f64) -> f64 {
        let i = self.current_at_flux(x, phi.abs());
        if phi < 0.0 {
            -i
        } else {
            i
        }
    }
    /// `1 / (∂psi/∂i)` at the current that carries `phi`.
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        1.0 / self.inductance_h(x, self.current_at_flux(x, phi.abs()))
    }
    /// `∂W'/∂x` at constant current, at the current that carries `phi` (even in `Phi`).
    fn torque(&self, x: f64, phi: f64) -> f64 {
        self.torque_at_current(x, self.current_at_flux(x, phi.abs()))
    }
    /// `W = Phi i - W'` (even in `Phi`).
    fn energy(&self, x: f64, phi: f64) -> f64 {
        let (p, i) = (phi.abs(), self.current_at_flux(x, phi.abs()));
        p * i - self.coenergy_at_current(x, i)
    }
    fn coenergy(&self, x: f64, phi: f64) -> f64 {
        self.coenergy_at_current(x, self.current_at_flux(x, phi.abs()))
    }
    /// `psi(x, i)` itself (odd in `i`): no inversion.
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        let p = self.psi.flux_linkage(x, i.abs());
        if i < 0.0 {
            -p
        } else {
            p
        }
    }
    /// One inversion per phase: the current found is reused for the torque.
    fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        for (j, (phi, out)) in flux.iter().zip(current.iter_mut()).enumerate() {
            let xj = x + j as f64 * layout.shift;
            let i = self.current_at_flux(xj, phi.abs());
            *out = if *phi < 0.0 { -i } else { i };
            if i != 0.0 {
                torque += self.torque_at_current(xj, i);
            }
        }
        torque
    }
    fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        for (j, (phi, out)) in flux.iter().zip(current.iter_mut()).enumerate() {
            *out = self.current(x + j as f64 * layout.shift, *phi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Srm64;
    impl FluxLinkage for Srm64 {
        fn flux_linkage(&self, x: f64, i: f64) -> f64 {
            // -expm1 for 1 - exp: accurate at small currents.
            -(0.25 + 0.2 * crate::math::sin_cos(4.0 * x).1) * num_traits::Float::exp_m1(-0.1 * i) + 0.01 * i
        }
    }

    #[test]
    fn inverts_to_machine_precision_and_is_odd() {
        let m = FluxLinkageModel::new(Srm64, core::f64::consts::FRAC_PI_2, 10.0).unwrap();
        for k in 0..50 {
            let x = 0.031 * k as f64;
            for phi in [1e-6, 0.01, 0.2, 0.6, 1.5] {
                let i = m.current(x, phi);
                assert!((Srm64.flux_linkage(x, i) - phi).abs() <= 4.0 * f64::EPSILON * phi, "{x} {phi} {i}");
                assert_eq!(m.current(x, -phi), -i);
            }
        }
        assert_eq!(m.current(0.1, 0.0), 0.0);
        assert!(m.current(0.1, f64::NAN).is_nan());
    }

    #[test]
    fn refuses_a_bad_psi() {
        struct Offset;
        impl FluxLinkage for Offset {
            fn flux_linkage(&self, _x: f64, i: f64) -> f64 {
                0.1 + i
            }
        }
        assert!(FluxLinkageModel::new(Offset, 1.0, 1.0).is_err());
        assert!(FluxLinkageModel::new(Srm64, 0.0, 1.0).is_err());
        assert!(FluxLinkageModel::new(Srm64, 1.0, f64::NAN).is_err());
    }
}
