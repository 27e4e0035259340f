//! The paper's separable model `i = F(Phi) + R(x) Phi`, eqs. (5), (12), (16).

use alloc::format;
use alloc::vec::Vec;

use crate::magnetics::{MagneticModel, PhaseLayout};
use crate::{CoreError, Result};

/// Models whose torque is quadratic in flux, `T = Phi² h(x)`, eq. (7). The torque-sharing optimizers
/// need this capability.
pub trait TorqueCoefficient: MagneticModel {
    /// `h(x) = -1/2 dR/dx` (N·m/Wb², or N/Wb² for a linear motor) at phase-local position `x`.
    fn torque_coefficient(&self, x: f64) -> f64;
}

impl<T: TorqueCoefficient + ?Sized> TorqueCoefficient for &T {
    fn torque_coefficient(&self, x: f64) -> f64 {
        (**self).torque_coefficient(x)
    }
}
impl<T: TorqueCoefficient + ?Sized> TorqueCoefficient for alloc::boxed::Box<T> {
    fn torque_coefficient(&self, x: f64) -> f64 {
        (**self).torque_coefficient(x)
    }
}

/// `(sin θ, cos θ)` by a 512-entry table of `θ_n = 2π n / 512` and Taylor series of the remainder
/// (|r| <= π/512, truncation below 1e-25): several times faster than libm's `sin_cos`, accurate to
/// rounding of the argument. The model evaluates one of these per call, the harmonics by recurrence
/// and the other phases by rotation.
#[inline]
pub fn fast_sin_cos(theta: f64) -> (f64, f64) {
    #[cfg(not(feature = "std"))]
    {
        crate::math::sin_cos(theta)
    }
    #[cfg(feature = "std")]
    {
        fast_sin_cos_table(theta)
    }
}

#[cfg(feature = "std")]
#[inline]
fn fast_sin_cos_table(theta: f64) -> (f64, f64) {
    use std::sync::OnceLock;
    const N: usize = 512;
    static TABLE: OnceLock<Box<[(f64, f64)]>> = OnceLock::new();
    let table = TABLE.get_or_init(|| {
        (0..N)
            .map(|n| (2.0 * std::f64::consts::PI * n as f64 / N as f64).sin_cos())
            .collect::<Vec<_>>()
            .into_boxed_slice()
    });
    if !theta.is_finite() || theta.abs() > 1e12 {
        return theta.sin_cos();
    }
    // θ = n Δ + r, Δ = 2π / N split in two parts (Cody-Waite) so that r keeps its digits.
    // 2π/512 = π/256 to 30 bits, and the rest (from a 50-digit π), so that n * DELTA_HI is exact.
    const DELTA_HI: f64 = 0.012271846295334399;
    const DELTA_LO: f64 = 7.750731091254222e-12;
    const INV_DELTA: f64 = N as f64 / (2.0 * std::f64::consts::PI);
    let n = crate::math::round_fast(theta * INV_DELTA);
    let r = (theta - n * DELTA_HI) - n * DELTA_LO;
    let idx = (n as i64 & (N as i64 - 1)) as usize;
    let (sn, cn) = table[idx];
    let r2 = r * r;
    const S1: f64 = -1.0 / 6.0;
    const S2: f64 = 1.0 / 120.0;
    const S3: f64 = -1.0 / 5040.0;
    const C1: f64 = -0.5;
    const C2: f64 = 1.0 / 24.0;
    const C3: f64 = -1.0 / 720.0;
    const C4: f64 = 1.0 / 40320.0;
    let sr = r + r * r2 * (S1 + r2 * (S2 + r2 * S3));
    let cr = 1.0 + r2 * (C1 + r2 * (C2 + r2 * (C3 + r2 * C4)));
    (sn * cr + cn * sr, cn * cr - sn * sr)
}

/// The iron part `F(Phi) = sign(Phi) Σ_{r=1..H} F_r |Phi|^r` (A), eq. (12) with the odd extension.
#[derive(Debug, Clone, PartialEq)]
pub struct IronPolynomial {
    coeffs: Vec<f64>,
}

impl IronPolynomial {
    /// `coeffs = [F_1, ..., F_H]` (A at Phi in Wb); non-empty and finite.
    pub fn new(coeffs: Vec<f64>) -> Result<Self> {
        check_list("magnetics.iron", &coeffs)?;
        Ok(IronPolynomial { coeffs })
    }
    /// `[F_1, ..., F_H]`.
    pub fn coeffs(&self) -> &[f64] {
        &self.coeffs
    }
    /// `F(phi)` (A).
    #[inline]
    pub fn value(&self, phi: f64) -> f64 {
        let a = phi.abs();
        // Horner on a * (F_1 + F_2 a + ... + F_H a^(H-1)).
        let mut acc = 0.0;
        for c in self.coeffs.iter().rev() {
            acc = acc * a + c;
        }
        (acc * a).copysign(phi)
    }
    /// `dF/dphi` (A/Wb).
    #[inline]
    pub fn derivative(&self, phi: f64) -> f64 {
        let a = phi.abs();
        let mut acc = 0.0;
        for (r, c) in self.coeffs.iter().enumerate().rev() {
            acc = acc * a + (r as f64 + 1.0) * c;
        }
        acc
    }
    /// `(F(phi), dF/dphi)` in one Horner pass (what a Newton step needs).
    #[inline]
    pub fn value_and_derivative(&self, phi: f64) -> (f64, f64) {
        let a = phi.abs();
        // F = a P(a) signed as phi, dF/dphi = P(a) + a P'(a), P = F_1 + F_2 a + ... + F_H a^(H-1).
        let (mut p, mut dp) = (0.0, 0.0);
        for c in self.coeffs.iter().rev() {
            dp = dp * a + p;
            p = p * a + c;
        }
        ((p * a).copysign(phi), p + a * dp)
    }
    /// `G(phi) = ∫_0^phi F dφ = Σ F_r |phi|^(r+1) / (r+1)` (J).
    pub fn integral(&self, phi: f64) -> f64 {
        let a = phi.abs();
        let mut acc = 0.0;
        for (r, c) in self.coeffs.iter().enumerate().rev() {
            acc = acc * a + c / (r as f64 + 2.0);
        }
        acc * a * a
    }
}

/// The air-gap part `R(x) = R0 + Σ_{m=1..L} R_m cos(m k x)` (A/Wb), eq. (16).
#[derive(Debug, Clone, PartialEq)]
pub struct FourierReluctance {
    r0: f64,
    cos: Vec<f64>,
    k: f64,
}

impl FourierReluctance {
    /// `r0 = R0`, `cos = [R_1, ..., R_L]` (A/Wb), `k` the spatial frequency of the teeth.
    pub fn new(r0: f64, cos: Vec<f64>, k: f64) -> Result<Self> {
        if !r0.is_finite() {
            return Err(CoreError::out_of_range("magnetics.airgap.r0", r0, "a finite number (A/Wb)"));
        }
        check_list("magnetics.airgap.cos", &cos)?;
        if !(k.is_finite() && k > 0.0) {
            return Err(CoreError::out_of_range("geometry", k, "a positive spatial frequency"));
        }
        Ok(FourierReluctance { r0, cos, k })
    }
    /// `R0`.
    pub fn r0(&self) -> f64 {
        self.r0
    }
    /// `[R_1, ..., R_L]`.
    pub fn cos(&self) -> &[f64] {
        &self.cos
    }
    /// The spatial frequency `k`.
    pub fn k(&self) -> f64 {
        self.k
    }
    /// `(R(x), dR/dx)` given `cos(kx)`, `sin(kx)`: harmonics by the Chebyshev recurrence.
    #[inline]
    pub fn value_and_slope_cs(&self, c1: f64, s1: f64) -> (f64, f64) {
        let mut r = self.r0;
        let mut dr = 0.0;
        let (mut c, mut s) = (c1, s1);
        let (mut cp, mut sp) = (1.0, 0.0);
        let two_c1 = 2.0 * c1;
        for (m, rm) in self.cos.iter().enumerate() {
            r += rm * c;
            dr -= (m as f64 + 1.0) * rm * s;
            let cn = two_c1 * c - cp;
            let sn = two_c1 * s - sp;
            cp = c;
            sp = s;
            c = cn;
            s = sn;
        }
        (r, dr * self.k)
    }
    /// `(R, dR/dx)` of `L` lanes side by side, lane `j` given `cos(k x_j)` and `sin(k x_j)`: the
    /// recurrence of [`Self::value_and_slope_cs`], so that the lanes' chains run in parallel.
    #[inline(always)]
    pub fn value_and_slope_lanes<const L: usize>(&self, c1: &[f64; L], s1: &[f64; L]) -> ([f64; L], [f64; L]) {
        let mut r = [self.r0; L];
        let mut dr = [0.0; L];
        let (mut ch, mut sh) = (*c1, *s1);
        // The next harmonic by rotation through the first, `e^{i(m+1)θ} = e^{imθ} e^{iθ}`: no
        // carried previous harmonic (two lanes' arrays fewer than the Chebyshev recurrence, which
        // matters when the lanes outnumber the registers).
        for (m, rm) in self.cos.iter().enumerate() {
            let mf = (m + 1) as f64 * rm;
            for j in 0..L {
                r[j] += rm * ch[j];
                dr[j] -= mf * sh[j];
                let cn = ch[j] * c1[j] - sh[j] * s1[j];
                sh[j] = sh[j] * c1[j] + ch[j] * s1[j];
                ch[j] = cn;
            }
        }
        for d in dr.iter_mut() {
            *d *= self.k;
        }
        (r, dr)
    }
    /// `(R(x), dR/dx)`.
    #[inline]
    pub fn value_and_slope(&self, x: f64) -> (f64, f64) {
        let (s, c) = fast_sin_cos(self.k * x);
        self.value_and_slope_cs(c, s)
    }
    /// `R(x)` (A/Wb).
    pub fn value(&self, x: f64) -> f64 {
        self.value_and_slope(x).0
    }
    /// `dR/dx` (A/Wb per rad or m), eq. (19).
    pub fn slope(&self, x: f64) -> f64 {
        self.value_and_slope(x).1
    }
}

/// `cos`, `sin` of `n` phases into the first lanes, phase 0 at `cs`, each next one rotated by `step`
/// (the electrical angle between phases); returns the lanes and the rotation after the last.
#[inline(always)]
pub(crate) fn rotated_lanes<const L: usize>(
    cs: (f64, f64),
    step: (f64, f64),
    n: usize,
) -> ([f64; L], [f64; L], (f64, f64)) {
    let (mut c1, mut s1) = ([1.0; L], [0.0; L]);
    let (mut c, mut s) = cs;
    for j in 0..n.min(L) {
        c1[j] = c;
        s1[j] = s;
        let cn = c * step.0 - s * step.1;
        s = s * step.0 + c * step.1;
        c = cn;
    }
    (c1, s1, (c, s))
}

/// The separable flux-state model of the paper, eq. (5): `i = F(Phi) + R(x) Phi`,
/// `T = -1/2 dR/dx Phi²` (7), `W = G(Phi) + R(x) Phi²/2`.
#[derive(Debug, Clone, PartialEq)]
pub struct SeparableModel {
    iron: IronPolynomial,
    airgap: FourierReluctance,
}

impl SeparableModel {
    /// From `F_1..F_H`, `R0`, `R_1..R_L` and the spatial frequency `k` of the teeth.
    pub fn new(iron: Vec<f64>, r0: f64, cos: Vec<f64>, k: f64) -> Result<Self> {
        Ok(SeparableModel { iron: IronPolynomial::new(iron)?, airgap: FourierReluctance::new(r0, cos, k)? })
    }
    /// From its two parts.
    pub fn from_parts(iron: IronPolynomial, airgap: FourierReluctance) -> Self {
        SeparableModel { iron, airgap }
    }
    /// The iron part `F`.
    pub fn iron(&self) -> &IronPolynomial {
        &self.iron
    }
    /// The air-gap part `R`.
    pub fn airgap(&self) -> &FourierReluctance {
        &self.airgap
    }
}

impl MagneticModel for SeparableModel {
    #[inline]
    fn current(&self, x: f64, phi: f64) -> f64 {
        self.iron.value(phi) + self.airgap.value(x) * phi
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        self.iron.derivative(phi) + self.airgap.value(x)
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        -0.5 * self.airgap.slope(x) * phi * phi
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        self.iron.integral(phi) + 0.5 * self.airgap.value(x) * phi * phi
    }
    /// The generic safeguarded Newton iteration ([`MagneticModel::flux_at_current`]) with `R(x)`
    /// evaluated once instead of at every iterate: the same iterates, to the bit, without their
    /// harmonics.
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        self.flux_at_current_near(x, i, f64::NAN)
    }
    #[inline]
    fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
        // One sine and cosine for phase 0, the other phases by rotation through 2π/n_phases; then the
        // phases four at a time, lane by lane, so that their harmonic recurrences and polynomials run
        // side by side instead of one long dependency chain.
        const LANES: usize = 4;
        let (s0, c0) = fast_sin_cos(self.airgap.k * x);
        let mut cs = (c0, s0);
        let mut torque = 0.0;
        for (fl, cur) in flux.chunks(LANES).zip(current.chunks_mut(LANES)) {
            let n = fl.len();
            let (c1, s1, next) = rotated_lanes::<LANES>(cs, (layout.step_cos, layout.step_sin), n);
            cs = next;
            let mut phi = [0.0; LANES];
            phi[..n].copy_from_slice(fl);
            // R and dR/dx by the Chebyshev recurrence, all lanes at once.
            let (r, dr) = self.airgap.value_and_slope_lanes(&c1, &s1);
            // F(Phi) by Horner on |Phi|, all lanes at once.
            let mut a = [0.0; LANES];
            let mut acc = [0.0; LANES];
            for j in 0..LANES {
                a[j] = phi[j].abs();
            }
            for cf in self.iron.coeffs.iter().rev() {
                for j in 0..LANES {
                    acc[j] = acc[j] * a[j] + cf;
                }
            }
            for j in 0..n {
                cur[j] = (acc[j] * a[j]).copysign(phi[j]) + r[j] * phi[j];
                torque -= 0.5 * dr[j] * phi[j] * phi[j];
            }
        }
        torque
    }
    #[inline]
    fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        self.currents_only(x, layout, flux, current)
    }
    fn as_separable(&self) -> Option<&SeparableModel> {
        Some(self)
    }
}

impl SeparableModel {
    /// [`MagneticModel::flux_at_current`] started at `guess` (a flux near the root, such as the
    /// last sample's flux of a loop that observes it: two or three Newton steps instead of five or
    /// six), or at the generic unsaturated guess when `guess` is not finite. The root to the same
    /// tolerance either way.
    pub fn flux_at_current_near(&self, x: f64, i: f64, guess: f64) -> f64 {
        self.invert(self.airgap.value(x), i, guess)
    }

    /// [`Self::flux_at_current_near`] of every phase at motor position `x` (phase `j` at
    /// `x + j layout.shift`, as [`MagneticModel::currents`] lays them out): the flux carrying
    /// `current[j]`, from `guess[j]`, into `flux[j]`; one sine and cosine for all the phases.
    pub fn fluxes_at_currents_near(
        &self,
        x: f64,
        layout: &PhaseLayout,
        current: &[f64],
        guess: &[f64],
        flux: &mut [f64],
    ) {
        self.for_each_reluctance(x, layout, flux.len(), |j, r| flux[j] = self.invert(r, current[j], guess[j]));
    }

    /// `∂i/∂Phi` of every phase at motor position `x` (laid out as [`MagneticModel::currents`]) and
    /// flux `flux[j]`, into `out[j]`: one sine and cosine for all the phases.
    pub fn dcurrents_dfluxes(&self, x: f64, layout: &PhaseLayout, flux: &[f64], out: &mut [f64]) {
        self.for_each_reluctance(x, layout, out.len(), |j, r| out[j] = self.iron.derivative(flux[j]) + r);
    }

    /// The flux carrying `i` where the air gap's reluctance is `r`, from `guess`.
    #[inline]
    fn invert(&self, r: f64, i: f64, guess: f64) -> f64 {
        if i == 0.0 || !i.is_finite() {
            return if i.is_finite() { 0.0 } else { f64::NAN };
        }
        let start = if guess.is_finite() { guess } else { i / (self.iron.derivative(0.0) + r) };
        let g = |phi: f64| {
            let (f, d) = self.iron.value_and_derivative(phi);
            (f + r * phi - i, d + r)
        };
        crate::math::newton_increasing(g, start, f64::NEG_INFINITY, f64::INFINITY, crate::magnetics::FLUX_TOLERANCE)
    }

    /// `f(j, R(x_j))` for phases `0..n` at motor position `x` (phase `j` at `x + j layout.shift`):
    /// one sine and cosine, the other phases by rotation, the harmonics by the cosine recurrence.
    #[inline]
    fn for_each_reluctance(&self, x: f64, layout: &PhaseLayout, n: usize, mut f: impl FnMut(usize, f64)) {
        let (mut s, mut c) = fast_sin_cos(self.airgap.k * x);
        for j in 0..n {
            let mut r = self.airgap.r0;
            let (mut ch, mut cp) = (c, 1.0);
            for rm in &self.airgap.cos {
                r += rm * ch;
                let cn = 2.0 * c * ch - cp;
                cp = ch;
                ch = cn;
            }
            f(j, r);
            let cn = c * layout.step_cos - s * layout.step_sin;
            s = s * layout.step_cos + c * layout.step_sin;
            c = cn;
        }
    }

    /// Phase currents only (the controller's (11a)): the rotation and the lanes of
    /// `currents_and_torque`, without the slope of R.
    #[inline]
    fn currents_only(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        self.for_each_reluctance(x, layout, flux.len(), |j, r| current[j] = self.iron.value(flux[j]) + r * flux[j]);
    }
}

impl TorqueCoefficient for SeparableModel {
    fn torque_coefficient(&self, x: f64) -> f64 {
        -0.5 * self.airgap.slope(x)
    }
}

/// Most coefficients of a polynomial or a Fourier series in a motor file.
pub const MAX_COEFFICIENTS: usize = 256;

pub(crate) fn check_list(field: &str, values: &[f64]) -> Result<()> {
    if values.is_empty() {
        return Err(CoreError::out_of_range(field, "[]", "a non-empty list of finite coefficients"));
    }
    if values.len() > MAX_COEFFICIENTS {
        return Err(CoreError::out_of_range(
            field,
            alloc::format!("{} coefficients", values.len()),
            alloc::format!("at most {MAX_COEFFICIENTS} (a model with more terms than that is a table: use a flux map)"),
        ));
    }
    if let Some((n, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(CoreError::out_of_range(format!("{field}[{n}]"), v, "a finite number"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rs() -> SeparableModel {
        SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0).unwrap()
    }

    #[test]
    fn flux_at_current_is_the_generic_inverse_to_the_bit() {
        // The model behind a wrapper that keeps only the required methods: the trait's own inverse.
        struct Generic(SeparableModel);
        impl MagneticModel for Generic {
            fn current(&self, x: f64, phi: f64) -> f64 {
                self.0.current(x, phi)
            }
            fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
                self.0.dcurrent_dflux(x, phi)
            }
            fn torque(&self, x: f64, phi: f64) -> f64 {
                self.0.torque(x, phi)
            }
            fn energy(&self, x: f64, phi: f64) -> f64 {
                self.0.energy(x, phi)
            }
        }
        for m in [
            rs(),
            SeparableModel::new(vec![8.99, 0.12, 2.61, 0.5, 9.78], 0.1, vec![-6.0, 0.9, -0.2, 0.05], 150.0).unwrap(),
        ] {
            let g = Generic(m.clone());
            for k in 0..200 {
                let x = 0.0419 * k as f64 / 200.0 - 0.01;
                let i = -30.0 + 60.0 * ((k * 37) % 200) as f64 / 200.0;
                let (a, b) = (m.flux_at_current(x, i), g.flux_at_current(x, i));
                assert_eq!(a.to_bits(), b.to_bits(), "x {x}, i {i}: {a} vs {b}");
                // And it is the inverse: the current at the flux is i.
                assert!((m.current(x, a) - i).abs() < 1e-12 * (1.0 + i.abs()), "x {x}, i {i}");
                // A warm start, near or far, finds the same root.
                for guess in [a * 1.01, a - 0.02, -a, 3.0, f64::NAN] {
                    let w = m.flux_at_current_near(x, i, guess);
                    assert!((w - a).abs() <= 4e-15 * (1.0 + a.abs()), "x {x}, i {i}, from {guess}: {w} vs {a}");
                }
            }
            assert_eq!(m.flux_at_current(0.0, 0.0), 0.0);
            assert!(m.flux_at_current(0.0, f64::NAN).is_nan());
        }
    }

    #[test]
    fn all_phases_invert_as_each_one() {
        let m = rs();
        let layout = PhaseLayout::new(3, 2.0 * std::f64::consts::PI / 150.0);
        let (current, guess) = ([3.0, -0.5, 12.0], [0.3, f64::NAN, 0.9]);
        let mut flux = [0.0; 3];
        m.fluxes_at_currents_near(0.0123, &layout, &current, &guess, &mut flux);
        for j in 0..3 {
            let xj = 0.0123 + j as f64 * layout.shift;
            assert!((flux[j] - m.flux_at_current(xj, current[j])).abs() < 1e-14, "phase {j}");
            assert!((m.current(xj, flux[j]) - current[j]).abs() < 1e-12, "phase {j}");
        }
        let mut slope = [0.0; 3];
        m.dcurrents_dfluxes(0.0123, &layout, &flux, &mut slope);
        for j in 0..3 {
            let xj = 0.0123 + j as f64 * layout.shift;
            assert!((slope[j] - m.dcurrent_dflux(xj, flux[j])).abs() < 1e-12 * slope[j].abs(), "phase {j}");
        }
    }

    #[test]
    fn iron_is_odd_with_derivative_and_integral() {
        let f = rs().iron().clone();
        for phi in [-0.8, -0.3, 0.1, 0.6] {
            assert!((f.value(phi) + f.value(-phi)).abs() < 1e-14);
            let d = 1e-6;
            let fd = (f.value(phi + d) - f.value(phi - d)) / (2.0 * d);
            assert!((fd - f.derivative(phi)).abs() < 1e-6);
            let (v, dv) = f.value_and_derivative(phi);
            assert!((v - f.value(phi)).abs() < 1e-15 && (dv - f.derivative(phi)).abs() < 1e-13);
            let gd = (f.integral(phi + d) - f.integral(phi - d)) / (2.0 * d);
            assert!((gd - f.value(phi)).abs() < 1e-6);
        }
        // F(0.5) = 9*0.5 + 3*0.125 + 10*0.03125
        assert!((f.value(0.5) - (4.5 + 0.375 + 0.3125)).abs() < 1e-14);
    }

    #[test]
    fn recurrence_matches_direct_cosines() {
        let r = rs().airgap().clone();
        for x in [0.0, 0.003, 0.011, -0.02] {
            let direct: f64 = r.cos().iter().enumerate().map(|(m, c)| c * ((m as f64 + 1.0) * 150.0 * x).cos()).sum();
            let slope: f64 = r
                .cos()
                .iter()
                .enumerate()
                .map(|(m, c)| -c * (m as f64 + 1.0) * 150.0 * ((m as f64 + 1.0) * 150.0 * x).sin())
                .sum();
            assert!((r.value(x) - direct).abs() < 1e-12);
            assert!((r.slope(x) - slope).abs() < 1e-9);
        }
    }

    #[test]
    fn fast_sin_cos_matches_libm() {
        let mut worst = 0.0f64;
        for n in 0..200_001 {
            let th = -50.0 + 100.0 * n as f64 / 200_000.0 + 1e-7 * (n % 7) as f64;
            let (s, c) = fast_sin_cos(th);
            let (s0, c0) = th.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        }
        assert!(worst < 1e-15, "{worst}");
        // Large arguments (long runs) keep the accuracy of the argument itself.
        let th = 150.0 * 12.566;
        let (s, c) = fast_sin_cos(th);
        assert!((s - th.sin()).abs() < 1e-12 && (c - th.cos()).abs() < 1e-12);
        assert!(fast_sin_cos(f64::NAN).0.is_nan());
    }

    #[test]
    fn rotation_matches_per_phase_evaluation() {
        let m = rs();
        let layout = PhaseLayout::new(3, 2.0 * std::f64::consts::PI / 150.0);
        let flux = [0.2, 0.5, 0.8];
        let mut fast = [0.0; 3];
        let t_fast = m.currents_and_torque(0.0123, &layout, &flux, &mut fast);
        let mut t_slow = 0.0;
        for j in 0..3 {
            let xj = 0.0123 + j as f64 * layout.shift;
            assert!((fast[j] - m.current(xj, flux[j])).abs() < 1e-12);
            t_slow += m.torque(xj, flux[j]);
        }
        assert!((t_fast - t_slow).abs() < 1e-9);
    }

    #[test]
    fn refuses_empty_or_nan_coefficients() {
        assert!(SeparableModel::new(vec![], 0.0, vec![-6.0], 150.0).is_err());
        assert!(SeparableModel::new(vec![9.0], 0.0, vec![], 150.0).is_err());
        let e = SeparableModel::new(vec![9.0, f64::NAN], 0.0, vec![-6.0], 150.0).unwrap_err();
        assert!(e.to_string().contains("magnetics.iron[1]"), "{e}");
        assert!(SeparableModel::new(vec![9.0], f64::INFINITY, vec![-6.0], 150.0).is_err());
    }
}
