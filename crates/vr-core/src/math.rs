//! The floating-point functions the model needs, from std or, without it, from libm (through
//! num-traits), so that the model evaluation builds for targets without std.

use num_traits::Float;

/// `sqrt(x)`.
#[inline]
pub fn sqrt(x: f64) -> f64 {
    Float::sqrt(x)
}
/// `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    Float::sin_cos(x)
}
/// `x` rounded to the nearest integer, halves away from zero.
#[inline]
pub fn round(x: f64) -> f64 {
    Float::round(x)
}
/// The largest integer at most `x`.
#[inline]
pub fn floor(x: f64) -> f64 {
    Float::floor(x)
}
/// [`floor`] without a library call: the truncating conversion, corrected for negative `x`, where
/// `|x| < 2^52` (everything a position or table index can be); [`floor`] beyond. On the baseline
/// x86-64 target `floor` is a call into libm (no SSE4.1 `roundsd`), which dominates a table lookup.
#[inline]
pub fn floor_fast(x: f64) -> f64 {
    if x.abs() < 4.5e15 {
        let t = x as i64 as f64;
        if t > x {
            t - 1.0
        } else {
            t
        }
    } else {
        floor(x)
    }
}
/// `x` rounded to the nearest integer (halves up), by [`floor_fast`].
#[inline]
pub fn round_fast(x: f64) -> f64 {
    floor_fast(x + 0.5)
}
/// `x^n`.
#[inline]
pub fn powi(x: f64, n: i32) -> f64 {
    Float::powi(x, n)
}
/// `x^y`.
#[inline]
pub fn powf(x: f64, y: f64) -> f64 {
    Float::powf(x, y)
}

/// When [`newton_increasing`] stops: at a value `|g| <= value`, or when its step or its bracket is
/// within `abs + rel |x|`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonTolerance {
    /// Absolute tolerance on the root.
    pub abs: f64,
    /// Relative tolerance on the root.
    pub rel: f64,
    /// Tolerance on the value `g` (0: none).
    pub value: f64,
}

/// The root of an increasing function by Newton's method safeguarded by a bracket: `g(x)` gives the
/// value and its slope `(g, g')`, the root lies in `[lo, hi]` (either end may be infinite: the bracket
/// is then found on the way, by steps away from the side already known), and the iteration starts
/// at `start` (a warm start from a nearby root converges in two or three evaluations). A Newton step
/// that leaves the bracket, a slope that is not positive and a value that is not a number (taken as
/// above the root) fall back to bisection. Returns the root, `±∞` when `g` stays on one side up to
/// `1e300`. vr-core's inversions ([`crate::MagneticModel::flux_at_current`], the separable model's,
/// [`crate::FluxLinkageModel::current_at_flux`]) are this one function.
#[inline]
pub fn newton_increasing<G: FnMut(f64) -> (f64, f64)>(
    mut g: G,
    start: f64,
    mut lo: f64,
    mut hi: f64,
    tol: NewtonTolerance,
) -> f64 {
    let mut x = if start >= lo && start <= hi {
        start
    } else if lo.is_finite() && hi.is_finite() {
        0.5 * (lo + hi)
    } else {
        0.0
    };
    for _ in 0..200 {
        let (v, d) = g(x);
        if v == 0.0 || v.abs() <= tol.value {
            return x;
        }
        if v < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let eps = tol.abs + tol.rel * x.abs();
        let newton = if d > 0.0 && v.is_finite() { x - v / d } else { f64::NAN };
        // Converged: a Newton step within the tolerance (at the root, rounding may put it on an end
        // of the bracket, which must not send the iteration to bisect a wide one).
        if (newton - x).abs() <= eps {
            return newton;
        }
        let mut next = newton;
        if !(next > lo && next < hi) {
            next = match (lo.is_finite(), hi.is_finite()) {
                (true, true) => 0.5 * (lo + hi),
                // Away from the known side, by a factor of about a thousand (a step that cannot
                // be taken is rare: the slope of an increasing function is positive).
                (true, false) => lo + 1024.0 * lo.abs().max(1.0),
                (false, true) => hi - 1024.0 * hi.abs().max(1.0),
                (false, false) => return f64::NAN,
            };
        }
        if next.abs() > 1e300 {
            return if next > 0.0 { f64::INFINITY } else { f64::NEG_INFINITY };
        }
        if (next - x).abs() <= eps || hi - lo <= eps {
            return next;
        }
        x = next;
    }
    x
}

/// Deterministic Gaussian numbers for simulated sensors: SplitMix64 uniforms and the Box-Muller
/// transform. The same seed gives the same sequence on every platform.
#[derive(Debug, Clone)]
pub struct GaussianNoise(u64);

impl GaussianNoise {
    /// A generator with `seed`.
    pub fn new(seed: u64) -> Self {
        GaussianNoise(seed)
    }
    /// A uniform number in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (((z ^ (z >> 31)) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// A standard normal number.
    pub fn gauss(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        sqrt(-2.0 * Float::ln(a)) * Float::cos(2.0 * core::f64::consts::PI * b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_fast_is_floor() {
        for x in [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.999_999, -2.000_001, 1e15, -1e15, 3e16, -3e16, 1e300, f64::NAN] {
            let (a, b) = (floor_fast(x), floor(x));
            assert!(a == b || (a.is_nan() && b.is_nan()), "{x}: {a} vs {b}");
        }
        for k in -2000..2000 {
            let x = k as f64 * 0.37 + 1e-9;
            assert_eq!(floor_fast(x), floor(x), "{x}");
            assert_eq!(round_fast(x), floor(x + 0.5), "{x}");
        }
    }

    #[test]
    fn newton_finds_roots_from_any_start_and_any_bracket() {
        let tol = NewtonTolerance { abs: 0.0, rel: 4.0 * f64::EPSILON, value: 0.0 };
        // x^3 + x - 10 (root 2), from either side, with and without a bracket.
        let g = |x: f64| (x * x * x + x - 10.0, 3.0 * x * x + 1.0);
        for (start, lo, hi) in [
            (0.0, f64::NEG_INFINITY, f64::INFINITY),
            (100.0, 0.0, 1e3),
            (-50.0, -1e9, f64::INFINITY),
            (1.999, 1.0, 3.0),
        ] {
            let r = newton_increasing(g, start, lo, hi, tol);
            assert!((r - 2.0).abs() < 1e-14, "from {start}: {r}");
        }
        // A slope of the wrong sign (a flat start) and a NaN region bisect inside the bracket.
        let flat = |x: f64| if x > 5.0 { (f64::NAN, f64::NAN) } else { ((x - 1.0).powi(3), 0.0) };
        let r = newton_increasing(flat, 0.0, -2.0, 10.0, tol);
        assert!((r - 1.0).abs() < 1e-5, "{r}");
        // No root: the side it lies on.
        assert_eq!(newton_increasing(|x: f64| (-1.0 - 0.0 * x, 0.0), 0.0, 0.0, f64::INFINITY, tol), f64::INFINITY);
    }

    #[test]
    fn gaussian_noise_has_zero_mean_and_unit_variance() {
        let mut g = GaussianNoise::new(42);
        let n = 200_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let v = g.gauss();
            s += v;
            s2 += v * v;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01, "{mean} {var}");
    }
}
