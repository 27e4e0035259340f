//! # vr-core: the flux-state model of variable-reluctance motors
//!
//! The model of Filicori, Guarino Lo Bianco and Tonielli (IEEE TIE 1993): flux linkage is the state,
//! `dPhi_j/dt = v_j - r i_j` (1), (8); the current is an output, `i = F(Phi) + R(x) Phi` (5), (11a);
//! the torque is `T = -1/2 dR/dx Phi²` (7), (11b); `J dω/dt = Σ T_j - D ω - T_load` (9).
//!
//! ## Implementing a motor
//! Write the flux linkage `psi(x, i)` as a [`FluxLinkage`] and wrap it in a [`FluxLinkageModel`]
//! (inversion, co-energy and torque done for you), or implement [`MagneticModel`] for one phase
//! directly (current, its flux derivative, torque, energy). Describe the phases with a [`Geometry`]
//! (or your own [`PhaseGeometry`]); [`Motor::new`] checks the model's period against it, the
//! monotonicity and the torque's sign, and [`conformance::check_motor`] tests the torque against the
//! energy, the derivatives, periodicity and monotonicity on a grid. [`TorqueCoefficient`] (a torque
//! `Phi² h(x)`) is optional: the profile optimizers' fast paths use only [`SeparableModel`]
//! (through [`MagneticModel::as_separable`]).
//!
//! ## Using a motor
//! [`Motor::new`] validates a [`MotorParams`]; [`MotorOde`] is its state equations as an
//! [`OdeSystem`], integrated by [`Rk4`] or [`DormandPrince`]. [`file`](mod@file) parses the RON motor file of
//! the contract into a `Motor<Magnetics>`.
//!
//! Units are SI: positions rad (rotating) or m (linear), torque N·m or N, flux Wb, current A.
//!
//! ## Example
//! The paper's separable model of the RS-1410 (reference parameters): current and torque of one phase,
//! and the torque as the energy's derivative at constant flux (eq. 6).
//!
//! ```
//! use vr_core::{MagneticModel, SeparableModel};
//!
//! let k = 150.0; // rotor teeth: the spatial frequency of R(x) in 1/rad
//! let m = SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], k).unwrap();
//! let (x, phi) = (0.004, 0.6);
//! let i = m.current(x, phi); // eq. (5)
//! assert!(i > 0.0);
//! let h = 1e-7;
//! let dw_dx = (m.energy(x + h, phi) - m.energy(x - h, phi)) / (2.0 * h);
//! assert!((m.torque(x, phi) + dw_dx).abs() < 1e-5 * m.torque(x, phi).abs().max(1.0));
//! ```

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
mod psi;
mod separable;
#[cfg(feature = "std")]
pub mod tabulated;

pub use error::{CoreError, Result};
pub use fast::{ConstantSpeedRk4, Kernel, KernelLanes, SeparableController, MAX_IRON, RESEED_STEPS};
#[cfg(feature = "std")]
pub use file::{CustomMagnetics, Magnetics, MotorFile};
pub use geometry::{Geometry, MotionKind, PhaseGeometry};
pub use magnetics::{MagneticModel, PhaseLayout};
pub use motor::{check_monotone, IronLoss, Mechanics, Motor, MotorOde, MotorParams, SpeedMode};
#[cfg(feature = "std")]
pub use ode::{AdaptiveOptions, AdaptiveStats, DormandPrince};
pub use ode::{OdeSystem, Rk4};
pub use psi::{FluxLinkage, FluxLinkageModel};
pub use separable::{fast_sin_cos, FourierReluctance, IronPolynomial, SeparableModel, TorqueCoefficient};
