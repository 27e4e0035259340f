//! # vr-core: the flux-state model of variable-reluctance motors
//!
//! The model of Filicori, Guarino Lo Bianco and Tonielli (IEEE TIE 1993): flux linkage is the state,
//! `dPhi_j/dt = v_j - r i_j` (1), (8); the current is an output, `i = F(Phi) + R(x) Phi` (5), (11a);
//! the torque is `T = -1/2 dR/dx Phi²` (7), (11b); `J dω/dt = Σ T_j - D ω - T_load` (9).
//!
//! ## Implementing a motor
//! Implement [`MagneticModel`] for one phase (current, its flux derivative, torque, energy), and
//! [`TorqueCoefficient`] if the torque is `Phi² h(x)`. Describe the phases with a [`Geometry`] (or
//! your own [`PhaseGeometry`]), then run [`conformance::check`] on the model: it tests the torque
//! against the energy, the derivatives, periodicity and monotonicity.
//!
//! ## Using a motor
//! [`Motor::new`] validates a [`MotorParams`]; [`MotorOde`] is its state equations as an
//! [`OdeSystem`], integrated by [`Rk4`] or [`DormandPrince`]. [`file`](mod@file) parses the RON motor file of
//! the contract into a `Motor<Magnetics>`.
//!
//! Units are SI: positions rad (rotating) or m (linear), torque N·m or N, flux Wb, current A.

#![cfg_attr(not(feature = "std"), no_std)]

extern crate alloc;

#[cfg(feature = "std")]
pub mod conformance;
pub mod error;
mod fast;
#[cfg(feature = "std")]
pub mod file;
mod geometry;
#[cfg(feature = "std")]
pub mod identify;
mod magnetics;
pub mod math;
mod motor;
pub mod ode;
mod separable;
#[cfg(feature = "std")]
pub mod tabulated;

pub use error::{CoreError, Result};
pub use fast::{ConstantSpeedRk4, MAX_IRON, RESEED_STEPS};
#[cfg(feature = "std")]
pub use file::{Magnetics, MotorFile};
pub use geometry::{Geometry, MotionKind, PhaseGeometry};
pub use magnetics::{MagneticModel, PhaseLayout};
pub use motor::{check_monotone, Mechanics, Motor, MotorOde, MotorParams, SpeedMode};
#[cfg(feature = "std")]
pub use ode::{AdaptiveOptions, AdaptiveStats, DormandPrince};
pub use ode::{OdeSystem, Rk4};
pub use separable::{fast_sin_cos, FourierReluctance, IronPolynomial, SeparableModel, TorqueCoefficient};
