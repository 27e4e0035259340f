//! A motor: geometry, magnetic model, winding, flux limit, mechanics; its state equations (8)-(10).

use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use crate::geometry::{Geometry, MotionKind, PhaseGeometry};
use crate::magnetics::{MagneticModel, PhaseLayout};
use crate::ode::OdeSystem;
use crate::separable::TorqueCoefficient;
use crate::{CoreError, Result};

/// Inertia and viscous damping of the moving part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mechanics {
    /// Rotor inertia `J_m` (kg·m²) or mover mass (kg); positive.
    pub inertia: f64,
    /// Damping `D` (N·m·s/rad or N·s/m); non-negative.
    pub damping: f64,
}

/// Everything that makes a motor, before validation. Build one with [`Motor::new`].
#[derive(Debug, Clone)]
pub struct MotorParams<M> {
    /// A label for reports.
    pub name: String,
    /// Where the phases sit.
    pub geometry: Geometry,
    /// One phase's magnetic model (all phases alike, magnetically decoupled).
    pub magnetics: M,
    /// Winding resistance `r` (Ω) of each phase.
    pub resistance_ohm: f64,
    /// Largest flux linkage a phase may carry (Wb).
    pub flux_limit_wb: f64,
    /// Inertia and damping.
    pub mechanics: Mechanics,
}

/// A validated motor. Its invariants hold for its whole life: positive resistance, flux limit and
/// inertia, non-negative damping, current strictly increasing in flux up to the flux limit.
///
/// ```
/// use vr_core::{Geometry, Mechanics, Motor, MotorParams, SeparableModel};
/// let motor = Motor::new(MotorParams {
///     name: "example".into(),
///     geometry: Geometry::rotating(150, 3).unwrap(),
///     magnetics: SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap(),
///     resistance_ohm: 1.5,
///     flux_limit_wb: 0.85,
///     mechanics: Mechanics { inertia: 0.05, damping: 0.02 },
/// }).unwrap();
/// assert!((motor.max_ripple_free_torque() - 197.1).abs() < 0.1);
/// ```
#[derive(Debug, Clone)]
pub struct Motor<M> {
    name: String,
    geometry: Geometry,
    magnetics: M,
    resistance_ohm: f64,
    flux_limit_wb: f64,
    mechanics: Mechanics,
    layout: PhaseLayout,
    current_limit_a: Option<f64>,
    iron_loss: Option<IronLoss>,
    warnings: Vec<String>,
}

/// A Steinmetz-type iron-loss law of one phase, on its flux waveform `Phi(t)` over one electrical
/// period `T` (one tooth period of travel, `f = 1/T`):
///
/// `P_fe = k_h f (Phi_max - Phi_min)^beta + k_e (1/T) ∫ (dPhi/dt)² dt`
///
/// a hysteresis term from the flux's peak-to-peak excursion and a classical eddy-current term from
/// its rate of change (`1/k_e` is the equivalent core-loss resistance across the phase, in Ω). The
/// coefficients are per phase and in flux linkage (Wb), not flux density: they fold in the iron's
/// volume, cross-section and turns. The model's own energy balance does not include it: it is a
/// figure computed from the simulated flux (a post-processing loss estimate).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename = "IronLoss", deny_unknown_fields)]
pub struct IronLoss {
    /// `k_h`: energy per cycle at 1 Wb peak to peak (J/Wb^beta).
    pub hysteresis_j_per_wb_beta: f64,
    /// `beta`: the Steinmetz exponent of the flux excursion (1 to 3, typically 1.6-2.2).
    pub beta: f64,
    /// `k_e`: eddy loss per squared EMF `(dPhi/dt)²` (W/V²).
    pub eddy_w_per_v2: f64,
}

impl IronLoss {
    /// Check the coefficients; the error names the field.
    pub fn check(&self) -> Result<()> {
        if !(self.hysteresis_j_per_wb_beta.is_finite() && self.hysteresis_j_per_wb_beta >= 0.0) {
            return Err(CoreError::out_of_range(
                "iron_loss.hysteresis_j_per_wb_beta",
                self.hysteresis_j_per_wb_beta,
                "a non-negative coefficient in J/Wb^beta",
            ));
        }
        if !(self.beta >= 1.0 && self.beta <= 3.0) {
            return Err(CoreError::out_of_range("iron_loss.beta", self.beta, "an exponent from 1 to 3"));
        }
        if !(self.eddy_w_per_v2.is_finite() && self.eddy_w_per_v2 >= 0.0) {
            return Err(CoreError::out_of_range(
                "iron_loss.eddy_w_per_v2",
                self.eddy_w_per_v2,
                "a non-negative coefficient in W/V²",
            ));
        }
        Ok(())
    }
}

impl<M: MagneticModel> Motor<M> {
    /// Validate `params` into a motor; the error names the field, the value and what is allowed.
    pub fn new(params: MotorParams<M>) -> Result<Self> {
        let MotorParams { name, geometry, magnetics, resistance_ohm, flux_limit_wb, mechanics } = params;
        // Bounds far outside any machine, so that products like r i and the energies stay finite.
        bounded("resistance_ohm", resistance_ohm, 1e6, "a positive resistance in Ω, at most 1 MΩ")?;
        bounded("flux_limit_wb", flux_limit_wb, 1e4, "a positive flux linkage in Wb, at most 1e4")?;
        let (inertia_field, damping_field) = match geometry.kind() {
            MotionKind::Rotating => ("mechanics.inertia_kg_m2", "mechanics.damping_nm_s_per_rad"),
            MotionKind::Linear => ("mechanics.mass_kg", "mechanics.damping_n_s_per_m"),
        };
        bounded(inertia_field, mechanics.inertia, 1e12, "a positive number, at most 1e12")?;
        if !(mechanics.damping.is_finite() && (0.0..=1e12).contains(&mechanics.damping)) {
            return Err(CoreError::out_of_range(
                damping_field,
                mechanics.damping,
                "a non-negative number, at most 1e12",
            ));
        }
        let period = geometry.period();
        check_period(&magnetics, &geometry, flux_limit_wb)?;
        check_monotone(&magnetics, period, flux_limit_wb)?;
        let warning = check_torque_sign(&magnetics, &geometry, flux_limit_wb)?;
        let layout = PhaseLayout::new(geometry.n_phases(), period);
        Ok(Motor {
            name,
            geometry,
            magnetics,
            resistance_ohm,
            flux_limit_wb,
            mechanics,
            layout,
            current_limit_a: None,
            iron_loss: None,
            warnings: warning.into_iter().collect(),
        })
    }

    /// Set the largest current (A) a design or a drive may use (`None`: the model's own data limit,
    /// if any). A limit above the data of a tabulated model is kept, with a warning.
    pub fn with_current_limit(mut self, limit_a: Option<f64>) -> Result<Self> {
        if let Some(l) = limit_a {
            bounded("current_limit_a", l, 1e9, "a positive current in A")?;
            if let Some(d) = self.magnetics.current_limit_a() {
                if l > d * (1.0 + 1e-9) {
                    self.warnings.push(alloc::format!(
                        "current_limit_a = {l} A is above the table's largest current {d} A: the model extrapolates \
                         linearly beyond the data there"
                    ));
                }
            }
        }
        self.current_limit_a = limit_a;
        Ok(self)
    }

    /// Set the iron-loss law of each phase (checked; `None` for none).
    pub fn with_iron_loss(mut self, iron_loss: Option<IronLoss>) -> Result<Self> {
        if let Some(l) = &iron_loss {
            l.check()?;
        }
        self.iron_loss = iron_loss;
        Ok(self)
    }

    /// The iron-loss law of each phase, if the motor has one.
    pub fn iron_loss(&self) -> Option<IronLoss> {
        self.iron_loss
    }

    /// Add a note for the user (what building the motor noticed).
    #[must_use]
    pub fn with_warning(mut self, warning: String) -> Self {
        self.warnings.push(warning);
        self
    }

    /// What building the motor noticed (end point dropped, table mirrored, a limit beyond the data).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The largest current (A) a design or a drive may use: the motor's own limit, else the model's
    /// data limit, else none.
    pub fn current_limit_a(&self) -> Option<f64> {
        self.current_limit_a.or_else(|| self.magnetics.current_limit_a())
    }

    /// The motor's explicit current limit (A), as set by [`Motor::with_current_limit`].
    pub fn explicit_current_limit_a(&self) -> Option<f64> {
        self.current_limit_a
    }

    /// The largest flux (Wb) a phase may carry at phase-local position `x`: the flux limit, or less
    /// where the current limit is reached first.
    pub fn flux_cap(&self, x: f64) -> f64 {
        match self.current_limit_a() {
            Some(l) => self.magnetics.flux_at_current(x, l).min(self.flux_limit_wb),
            None => self.flux_limit_wb,
        }
    }

    /// The label.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }
    /// One phase's magnetic model.
    pub fn magnetics(&self) -> &M {
        &self.magnetics
    }
    /// Winding resistance (Ω).
    pub fn resistance_ohm(&self) -> f64 {
        self.resistance_ohm
    }
    /// Flux limit (Wb).
    pub fn flux_limit_wb(&self) -> f64 {
        self.flux_limit_wb
    }
    /// Inertia and damping.
    pub fn mechanics(&self) -> Mechanics {
        self.mechanics
    }
    /// Number of phases.
    pub fn n_phases(&self) -> usize {
        self.layout.n_phases
    }
    /// Tooth period (rad or m).
    pub fn period(&self) -> f64 {
        self.geometry.period()
    }
    /// Phase layout for [`MagneticModel::currents_and_torque`].
    pub fn layout(&self) -> &PhaseLayout {
        &self.layout
    }
    /// Phase-local position of phase `j` at motor position `x`.
    pub fn phase_position(&self, x: f64, j: usize) -> f64 {
        x + j as f64 * self.layout.shift
    }
    /// Phase currents (11a) into `current`, returning the total torque (11b).
    pub fn currents_and_torque(&self, x: f64, flux: &[f64], current: &mut [f64]) -> f64 {
        self.magnetics.currents_and_torque(x, &self.layout, flux, current)
    }
    /// Phase currents (11a) only, into `current`.
    pub fn currents(&self, x: f64, flux: &[f64], current: &mut [f64]) {
        self.magnetics.currents(x, &self.layout, flux, current)
    }
    /// Total torque (11b) at position `x` with phase fluxes `flux`.
    pub fn torque(&self, x: f64, flux: &[f64]) -> f64 {
        flux.iter().enumerate().map(|(j, phi)| self.magnetics.torque(self.phase_position(x, j), *phi)).sum()
    }
    /// Total magnetic energy `Σ_j W_j` (J).
    pub fn magnetic_energy(&self, x: f64, flux: &[f64]) -> f64 {
        flux.iter().enumerate().map(|(j, phi)| self.magnetics.energy(self.phase_position(x, j), *phi)).sum()
    }
    /// Kinetic energy `J ω² / 2` (J).
    pub fn kinetic_energy(&self, omega: f64) -> f64 {
        0.5 * self.mechanics.inertia * omega * omega
    }
    /// Incremental inductance `1 / (∂i/∂Phi)` (H) of a phase at phase-local position `x` and flux `phi`.
    pub fn inductance_h(&self, x: f64, phi: f64) -> f64 {
        1.0 / self.magnetics.dcurrent_dflux(x, phi)
    }

    /// The largest torque one phase gives within the flux and current limits, and the phase-local
    /// position where it does (N·m or N): `max_x T(x, flux_cap(x))` on 3600 samples per step.
    pub fn peak_torque(&self) -> (f64, f64) {
        let n = 3600;
        (0..n)
            .map(|k| {
                let x = k as f64 * self.period() / n as f64;
                (self.magnetics.torque(x, self.flux_cap(x)), x)
            })
            .fold((f64::MIN, 0.0), |a, b| if b.0 > a.0 { b } else { a })
    }

    /// The largest torque every position can reach without ripple within the flux and current
    /// limits, using only the phases that give positive torque: `min_x Σ_j max(T_j(x_j, cap_j), 0)`
    /// (N·m or N), with the model's own torque (for the separable model `Phi_max² h`), on 3600
    /// samples per step refined by golden-section search around the smallest.
    pub fn max_ripple_free_torque(&self) -> f64 {
        let f = |x: f64| -> f64 {
            (0..self.n_phases())
                .map(|j| {
                    let xj = self.phase_position(x, j);
                    self.magnetics.torque(xj, self.flux_cap(xj)).max(0.0)
                })
                .sum()
        };
        let n = 3600;
        let dx = self.period() / n as f64;
        let (mut best_n, mut best) = (0, f64::INFINITY);
        for k in 0..n {
            let v = f(k as f64 * dx);
            if v < best {
                best = v;
                best_n = k;
            }
        }
        let (mut a, mut b) = ((best_n as f64 - 1.0) * dx, (best_n as f64 + 1.0) * dx);
        let g = 0.5 * (crate::math::sqrt(5.0) - 1.0);
        for _ in 0..60 {
            let c = b - g * (b - a);
            let d = a + g * (b - a);
            if f(c) < f(d) {
                b = d;
            } else {
                a = c;
            }
        }
        best.min(f(0.5 * (a + b)))
    }
}

impl<M: TorqueCoefficient> Motor<M> {
    /// Peak torque coefficient `max_x h(x)` (N·m/Wb² or N/Wb²), on 3600 samples per step.
    pub fn peak_torque_coefficient(&self) -> f64 {
        let n = 3600;
        (0..n).map(|k| self.magnetics.torque_coefficient(k as f64 * self.period() / n as f64)).fold(f64::MIN, f64::max)
    }
}

fn bounded(field: &str, value: f64, max: f64, expected: &str) -> Result<()> {
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(CoreError::out_of_range(field, value, expected))
    }
}

/// The samples of the quick checks [`check_period`] and [`check_torque_sign`] use: fractions of a
/// period away from alignment and unalignment, and fractions of the flux limit.
const QUICK_POSITIONS: [f64; 3] = [0.113, 0.371, 0.709];
const QUICK_FLUXES: [f64; 3] = [0.3, 0.7, 1.0];

/// Whether `current(x + t) = current(x)` within 1e-6 of the largest current at the quick samples;
/// the first sample that differs, `(x, phi, i(x), i(x + t))`, if not.
fn periodic_with<M: MagneticModel + ?Sized>(m: &M, base: f64, t: f64, lim: f64) -> Option<(f64, f64, f64, f64)> {
    let mut worst: Option<(f64, f64, f64, f64)> = None;
    let (mut scale, mut err) = (0.0f64, 0.0f64);
    for a in QUICK_POSITIONS {
        for b in QUICK_FLUXES {
            let (x, phi) = (a * base, b * lim);
            let (i0, i1) = (m.current(x, phi), m.current(x + t, phi));
            scale = scale.max(i0.abs()).max(i1.abs());
            let e = (i1 - i0).abs();
            if !(e <= err) {
                err = e;
                worst = Some((x, phi, i0, i1));
            }
        }
    }
    if err <= 1e-6 * scale {
        None
    } else {
        worst
    }
}

/// Check that the model repeats with the geometry's tooth period (compare the current at `x` and
/// `x + period` at 9 samples); if it does not, look for the period it does repeat with (a rotor of
/// 1 to 360 teeth, or a simple fraction of a linear pitch) and name both. A model that also repeats
/// with half or a third of the period (and is not constant in `x`) is refused too: the geometry then
/// counts too few teeth, and the phases sit at the wrong shifts.
pub fn check_period<M: MagneticModel + ?Sized>(model: &M, geometry: &Geometry, flux_limit_wb: f64) -> Result<()> {
    let period = geometry.period();
    let (what, unit) = match *geometry {
        Geometry::Rotating { teeth, .. } => (alloc::format!("Rotating(teeth: {teeth})"), "rad"),
        Geometry::Linear { pitch_m, .. } => (alloc::format!("Linear(pitch_m: {pitch_m})"), "m"),
    };
    let describe = |t: f64| match geometry.kind() {
        MotionKind::Rotating => {
            let teeth = crate::math::round(2.0 * core::f64::consts::PI / t);
            alloc::format!("{t:.6} rad ({:.4}°), the period of {teeth} rotor teeth: set teeth: {teeth}", t.to_degrees())
        }
        MotionKind::Linear => alloc::format!("{t:.6} m: set pitch_m: {t}"),
    };
    let candidates: Vec<f64> = match *geometry {
        Geometry::Rotating { teeth, .. } => {
            (1..=360u32).rev().filter(|m| *m != teeth).map(|m| 2.0 * core::f64::consts::PI / f64::from(m)).collect()
        }
        Geometry::Linear { pitch_m, .. } => {
            [0.25, 1.0 / 3.0, 0.5, 2.0 / 3.0, 0.75, 4.0 / 3.0, 1.5, 2.0, 3.0, 4.0].iter().map(|r| r * pitch_m).collect()
        }
    };
    if let Some((x, phi, i0, i1)) = periodic_with(model, period, period, flux_limit_wb) {
        let found = candidates.iter().find(|t| periodic_with(model, period, **t, flux_limit_wb).is_none());
        let hint = match (found, geometry.kind()) {
            (Some(t), MotionKind::Rotating) => alloc::format!(
                "; it repeats every {} (teeth counts the rotor's teeth: the 4 of a 6/4 motor, not the 6 \
                 stator poles)",
                describe(*t)
            ),
            (Some(t), MotionKind::Linear) => alloc::format!("; it repeats every {}", describe(*t)),
            (None, _) => "; it repeats with no rotor of 1 to 360 teeth (or simple fraction of the pitch) either: \
                          make the model periodic in x with the tooth period"
                .into(),
        };
        return Err(CoreError::Inconsistent {
            field: "geometry".into(),
            reason: alloc::format!(
                "{what} has a tooth period of {period:.6} {unit}, but the model is not periodic with it: current \
                 {i0} A at x = {x:.6} {unit} and {i1} A at x + {period:.6} {unit}, flux {phi} Wb{hint}"
            ),
        });
    }
    // Periodic with a fraction of the period too, and not constant in x?
    let varies = {
        let i: Vec<f64> = (0..12).map(|a| model.current(period * a as f64 / 12.0, flux_limit_wb)).collect();
        let (lo, hi) = i.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
        hi - lo > 1e-6 * hi.abs().max(lo.abs())
    };
    if varies {
        for m in [2.0, 3.0] {
            if periodic_with(model, period, period / m, flux_limit_wb).is_none() {
                return Err(CoreError::Inconsistent {
                    field: "geometry".into(),
                    reason: alloc::format!(
                        "{what} has a tooth period of {period:.6} {unit}, but the model repeats within it already, \
                         every {} (the phases would sit at the wrong shifts)",
                        describe(period / m)
                    ),
                });
            }
        }
    }
    Ok(())
}

/// The quick energy-consistency check of [`Motor::new`]: the model's torque against `-∂W/∂x` at
/// constant flux (eq. 6, central differences with step `1e-5 period`) at 9 samples (3 positions, 3
/// fluxes up to the limit). A torque of the opposite sign at every sample where either is more than
/// 1 % of the largest is refused; a torque off by more than 10 % somewhere is a warning (the
/// conformance kit, [`crate::conformance::check_motor`], then says where and how much).
pub fn check_torque_sign<M: MagneticModel + ?Sized>(
    model: &M,
    geometry: &Geometry,
    flux_limit_wb: f64,
) -> Result<Option<String>> {
    let period = geometry.period();
    let (unit, tunit) = (geometry.kind().position_unit(), geometry.kind().torque_unit());
    let h = 1e-5 * period;
    let mut samples = [(0.0, 0.0, 0.0, 0.0); 9];
    let mut scale = 0.0f64;
    for (k, s) in samples.iter_mut().enumerate() {
        let (x, phi) = (QUICK_POSITIONS[k / 3] * period, QUICK_FLUXES[k % 3] * flux_limit_wb);
        let t = model.torque(x, phi);
        let d = -(model.energy(x + h, phi) - model.energy(x - h, phi)) / (2.0 * h);
        scale = scale.max(t.abs()).max(d.abs());
        *s = (x, phi, t, d);
    }
    if !(scale > 0.0 && scale.is_finite()) {
        return Ok(None);
    }
    let significant: Vec<_> = samples.iter().filter(|s| s.2.abs().max(s.3.abs()) > 0.01 * scale).collect();
    if significant.len() >= 2 && significant.iter().all(|s| s.2 * s.3 < 0.0) {
        let (x, phi, t, d) = *significant[significant.len() - 1];
        return Err(CoreError::Inconsistent {
            field: "magnetics".into(),
            reason: alloc::format!(
                "the model's torque has the opposite sign of -dW/dx at constant flux: T = {t:.6} {tunit} but \
                 -dW/dx = {d:.6} {tunit} at x = {x:.6} {unit}, flux {phi} Wb (and at every other sample); eq. (6) \
                 wants T = -dW/dx, a torque that pulls each phase toward alignment at x = 0: negate the torque"
            ),
        });
    }
    let worst = significant
        .iter()
        .map(|s| ((s.2 - s.3).abs() / s.2.abs().max(s.3.abs()), *s))
        .fold((0.0, None), |a, (e, s)| if e > a.0 { (e, Some(s)) } else { a });
    Ok(match worst {
        (e, Some((x, phi, t, d))) if e > 0.1 => Some(alloc::format!(
            "magnetics: the model's torque differs from -dW/dx at constant flux by {:.0} %: T = {t:.6} {tunit} but \
             -dW/dx = {d:.6} {tunit} at x = {x:.6} {unit}, flux {phi} Wb; run vr_core::conformance::check_motor",
            100.0 * e
        )),
        _ => None,
    })
}

/// Check that the current is strictly increasing in flux on a grid of 96 positions over a step and 128
/// fluxes in `[-limit, limit]`, by the sign of `∂i/∂Phi` and of the current differences.
pub fn check_monotone<M: MagneticModel + ?Sized>(model: &M, period: f64, flux_limit_wb: f64) -> Result<()> {
    if let Some(sep) = model.as_separable() {
        return check_monotone_separable(sep, period, flux_limit_wb);
    }
    let (nx, nf) = (96, 128);
    for a in 0..nx {
        let x = period * a as f64 / nx as f64;
        let mut prev = f64::NEG_INFINITY;
        for b in 0..=2 * nf {
            let phi = flux_limit_wb * (b as f64 / nf as f64 - 1.0);
            let i = model.current(x, phi);
            let slope = model.dcurrent_dflux(x, phi);
            if !(slope > 0.0 && i > prev && i.is_finite()) {
                return Err(CoreError::NotMonotone { position: x, flux_wb: phi, slope });
            }
            prev = i;
        }
    }
    Ok(())
}

/// The separable model's `∂i/∂Phi = F'(|Phi|) + R(x)` is a sum of a function of the flux and one of
/// the position, so its minimum is `min F' + min R`, each bounded rigorously: the minimum over a grid
/// less a Lipschitz margin (`Σ m k |R_m|` for `R`, `Σ r (r-1) |F_r| Phi_max^(r-2)` for `F'`) times half
/// the spacing; the grid is refined until the bound decides (positive everywhere, or not positive at
/// a sample), up to about a million points.
fn check_monotone_separable(m: &crate::SeparableModel, period: f64, lim: f64) -> Result<()> {
    let (airgap, f) = (m.airgap(), m.iron().coeffs());
    let lip_r: f64 = airgap.cos().iter().enumerate().map(|(j, c)| (j + 1) as f64 * airgap.k() * c.abs()).sum();
    let lip_f: f64 = f
        .iter()
        .enumerate()
        .skip(1)
        .map(|(j, c)| (j * (j + 1)) as f64 * c.abs() * crate::math::powi(lim, j as i32 - 1))
        .sum();
    let dfdphi = |a: f64| f.iter().enumerate().rev().fold(0.0, |acc, (j, c)| acc * a + (j + 1) as f64 * c);
    let mut n = 16 * (airgap.cos().len() + f.len()) + 256;
    loop {
        let (mut rmin, mut xr) = (f64::INFINITY, 0.0);
        for a in 0..n {
            let x = period * a as f64 / n as f64;
            let r = airgap.value(x);
            if r < rmin {
                (rmin, xr) = (r, x);
            }
        }
        let (mut fmin, mut pf) = (f64::INFINITY, 0.0);
        for b in 0..=n {
            let phi = lim * b as f64 / n as f64;
            let d = dfdphi(phi);
            if d < fmin {
                (fmin, pf) = (d, phi);
            }
        }
        let lower = rmin - lip_r * 0.5 * period / n as f64 + fmin - lip_f * 0.5 * lim / n as f64;
        if lower > 0.0 && (rmin + fmin).is_finite() {
            return Ok(());
        }
        if !(rmin + fmin > 0.0) || n >= 1 << 20 {
            return Err(CoreError::NotMonotone { position: xr, flux_wb: pf, slope: rmin + fmin });
        }
        n *= 4;
    }
}

/// How the moving part is driven in a simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedMode {
    /// Free: `J dω/dt = Σ T_j - D ω - T_load`, eq. (9).
    Free,
    /// Held at its present speed by a dynamometer: `dω/dt = 0`.
    Constant,
}

/// The state equations (8)-(10) of a motor as an ODE system, with the phase voltages and the load
/// torque as held inputs. State layout: `[Phi_0, ..., Phi_{P-1}, ω, x]`.
#[derive(Debug, Clone)]
pub struct MotorOde<'a, M> {
    /// The motor.
    pub motor: &'a Motor<M>,
    /// Phase voltages `v_j` (V), held over a step.
    pub voltages_v: Vec<f64>,
    /// Load torque (N·m or N), opposing positive motion.
    pub load_torque: f64,
    /// Free or constant speed.
    pub speed_mode: SpeedMode,
}

impl<'a, M: MagneticModel> MotorOde<'a, M> {
    /// Zero voltages, no load, free rotor.
    pub fn new(motor: &'a Motor<M>) -> Self {
        MotorOde { motor, voltages_v: vec![0.0; motor.n_phases()], load_torque: 0.0, speed_mode: SpeedMode::Free }
    }
    /// Length of the state vector, `n_phases + 2`.
    pub fn dim(&self) -> usize {
        self.motor.n_phases() + 2
    }
}

impl<M: MagneticModel> OdeSystem for MotorOde<'_, M> {
    #[inline]
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
        let p = self.motor.layout.n_phases;
        let (omega, x) = (y[p], y[p + 1]);
        // Currents land in dy first, then become dPhi/dt = v - r i (8).
        let torque = self.motor.currents_and_torque(x, &y[..p], &mut dy[..p]);
        let r = self.motor.resistance_ohm;
        for (d, v) in dy[..p].iter_mut().zip(&self.voltages_v) {
            *d = v - r * *d;
        }
        dy[p] = match self.speed_mode {
            SpeedMode::Free => {
                (torque - self.motor.mechanics.damping * omega - self.load_torque) / self.motor.mechanics.inertia
            }
            SpeedMode::Constant => 0.0,
        };
        dy[p + 1] = omega;
    }
}
