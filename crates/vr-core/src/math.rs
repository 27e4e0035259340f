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
