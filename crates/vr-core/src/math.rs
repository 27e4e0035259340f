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
