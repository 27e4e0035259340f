//! The magnetic-model trait: one phase in flux-state form.

/// How the phases of a motor are laid out, handed to [`MagneticModel::currents_and_torque`] so that a
/// model can evaluate every phase at once (for example by rotating one cosine instead of computing one
/// per phase).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseLayout {
    /// Number of phases.
    pub n_phases: usize,
    /// Shift between adjacent phases, `period / n_phases` (rad or m).
    pub shift: f64,
    /// `cos(2π / n_phases)`: the electrical angle between adjacent phases is always `2π / n_phases`.
    pub step_cos: f64,
    /// `sin(2π / n_phases)`.
    pub step_sin: f64,
}

impl PhaseLayout {
    /// The layout of `n_phases` phases over a tooth period `period`.
    pub fn new(n_phases: usize, period: f64) -> Self {
        let n = n_phases.max(1);
        let (s, c) = crate::math::sin_cos(2.0 * core::f64::consts::PI / n as f64);
        PhaseLayout { n_phases: n, shift: period / n as f64, step_cos: c, step_sin: s }
    }
}

/// Where the inversions of `current` stop: the Newton step within `1e-15 (1 + |phi|)` Wb.
pub(crate) const FLUX_TOLERANCE: crate::math::NewtonTolerance =
    crate::math::NewtonTolerance { abs: 1e-15, rel: 1e-15, value: 0.0 };

/// One phase of a variable-reluctance motor in flux-state form, at phase-local position `x` (rad or
/// m, `x = 0` at full alignment) and flux linkage `phi` (Wb).
///
/// Invariants an implementation keeps (the [`conformance`](crate::conformance) kit checks them):
/// - `current` is strictly increasing in `phi` at every position, up to the motor's flux limit;
/// - `dcurrent_dflux` is the derivative of `current` in `phi`;
/// - `energy(x, phi) = ∫_0^phi current(x, φ) dφ` (the magnetic energy `W`, J);
/// - `torque(x, phi) = -∂W/∂x` at constant flux, eq. (6): N·m for a rotating motor, N for a linear one;
/// - everything is periodic in `x` with the tooth period `2π/k`.
///
/// Evaluation never fails: configuration errors are caught when a model is built.
///
/// ```
/// use vr_core::{MagneticModel, SeparableModel};
/// // The paper's separable model (5), (12), (16) with k = 150 rotor teeth.
/// let m = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap();
/// let i = m.current(0.0, 0.5);
/// assert!((m.flux_at_current(0.0, i) - 0.5).abs() < 1e-10);
/// // No torque at alignment: the reluctance is at its minimum.
/// assert!(m.torque(0.0, 0.5).abs() < 1e-9);
/// ```
pub trait MagneticModel {
    /// Current `i(x, phi)` (A), eq. (11a).
    fn current(&self, x: f64, phi: f64) -> f64;
    /// `∂i/∂phi` (A/Wb): the inverse incremental inductance.
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64;
    /// Torque (N·m) or force (N) of the phase, eq. (7): `-∂W/∂x` at constant flux.
    fn torque(&self, x: f64, phi: f64) -> f64;
    /// Magnetic energy `W(x, phi) = ∫_0^phi i dφ` (J).
    fn energy(&self, x: f64, phi: f64) -> f64;

    /// Co-energy `W' = phi i - W` (J).
    fn coenergy(&self, x: f64, phi: f64) -> f64 {
        phi * self.current(x, phi) - self.energy(x, phi)
    }

    /// The flux at which the phase carries current `i` at position `x` (the inverse of `current`),
    /// by safeguarded Newton iteration ([`crate::math::newton_increasing`]) from the unsaturated
    /// guess `i / (∂i/∂phi at zero flux)`; relies on the monotonicity invariant.
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        if i == 0.0 || !i.is_finite() {
            return if i.is_finite() { 0.0 } else { f64::NAN };
        }
        let start = i / self.dcurrent_dflux(x, 0.0);
        let g = |phi: f64| (self.current(x, phi) - i, self.dcurrent_dflux(x, phi));
        crate::math::newton_increasing(g, start, f64::NEG_INFINITY, f64::INFINITY, FLUX_TOLERANCE)
    }

    /// Currents of every phase at motor position `x` (phase `j` at `x + j * layout.shift`) into
    /// `current`, returning the total torque `Σ_j T_j`, eq. (11b). Override for speed.
    fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        for (j, (phi, i)) in flux.iter().zip(current.iter_mut()).enumerate() {
            let xj = x + j as f64 * layout.shift;
            *i = self.current(xj, *phi);
            torque += self.torque(xj, *phi);
        }
        torque
    }

    /// Currents of every phase only (no torque), as [`MagneticModel::currents_and_torque`] lays them
    /// out: what a controller needs to turn flux set points into current set points. Override for speed.
    fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        let _ = self.currents_and_torque(x, layout, flux, current);
    }

    /// The largest current (A) the model's data cover, if the model comes from data (a flux map):
    /// beyond it the model extrapolates, and a design or a drive must say so. `None` by default.
    fn current_limit_a(&self) -> Option<f64> {
        None
    }

    /// The model as the paper's separable model (5), when it is one: lets integrators that know its
    /// structure take a faster path (see [`crate::ConstantSpeedRk4`]). `None` by default.
    fn as_separable(&self) -> Option<&crate::SeparableModel> {
        None
    }

    /// The model as a flux map, when it is one: lets the drive take its constant-speed fast path
    /// ([`crate::tabulated::ConstantSpeedTabulated`]). `None` by default.
    #[cfg(feature = "std")]
    fn as_tabulated(&self) -> Option<&crate::tabulated::TabulatedModel> {
        None
    }
}

macro_rules! forward_magnetic_model {
    ($($t:ty),*) => {$(
        impl<M: MagneticModel + ?Sized> MagneticModel for $t {
            fn current(&self, x: f64, phi: f64) -> f64 { (**self).current(x, phi) }
            fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 { (**self).dcurrent_dflux(x, phi) }
            fn torque(&self, x: f64, phi: f64) -> f64 { (**self).torque(x, phi) }
            fn energy(&self, x: f64, phi: f64) -> f64 { (**self).energy(x, phi) }
            fn coenergy(&self, x: f64, phi: f64) -> f64 { (**self).coenergy(x, phi) }
            fn flux_at_current(&self, x: f64, i: f64) -> f64 { (**self).flux_at_current(x, i) }
            fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
                (**self).currents_and_torque(x, layout, flux, current)
            }
            fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
                (**self).currents(x, layout, flux, current)
            }
            fn as_separable(&self) -> Option<&crate::SeparableModel> {
                (**self).as_separable()
            }
            #[cfg(feature = "std")]
            fn as_tabulated(&self) -> Option<&crate::tabulated::TabulatedModel> {
                (**self).as_tabulated()
            }
            fn current_limit_a(&self) -> Option<f64> {
                (**self).current_limit_a()
            }
        }
    )*};
}
forward_magnetic_model!(&M, &mut M, alloc::boxed::Box<M>, alloc::sync::Arc<M>);
