//! # vr-control: torque-sharing profiles, loops and drives for VR motors
//!
//! The cascade of the paper's Fig. 2: a static feedforward compensator turns the torque set point into
//! one flux set point per phase ([`FeedforwardStrategy`], designed by [`design`]), (11a) turns flux into
//! current, and a closed inner loop impresses it.
//!
//! ## Using a drive
//! Design a profile with [`design::design`] (or one strategy's function), wrap it in a
//! [`ProfileTable`] and a [`TableFeedforward`], and look up set points at run time. That `sqrt(K)`
//! scaling (eq. 20) is exact only for the separable model: for any other (a flux map, a model of
//! one's own) use a [`LeveledFeedforward`]; `design_feedforward` picks the right one for the model,
//! as drive files do.
//!
//! ```
//! use vr_control::design::{min_copper};
//! let motor = vr_rs1410::rs1410();
//! let p = min_copper(&motor, 170.0, 360).unwrap();
//! let m = p.metrics(&motor, 2.0 * std::f64::consts::PI);
//! assert!(m.torque_ripple_pp_percent < 1e-4);
//! ```

#![cfg_attr(not(feature = "std"), no_std)]

extern crate alloc;

#[cfg(feature = "std")]
pub mod design;
pub mod drive;
mod error;
pub mod profile;

pub use error::{ControlError, Result};
pub use profile::{
    current_set_points, AboveDesign, DesignProgress, FeedforwardStrategy, Interpolation, LeveledFeedforward,
    ProfileMetrics, ProfileTable, SampledProfile, ScalingError, ScheduledFeedforward, SpeedBlend, TableFeedforward,
};
#[cfg(feature = "std")]
pub use profile::{design_feedforward, design_scheduled_feedforward};
