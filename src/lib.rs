//! # vr-drive
//!
//! Variable-reluctance motors: model, identify, control ripple-free, simulate. One facade over the
//! workspace crates.
pub use vr_control as control;
pub use vr_core as core;
pub use vr_linear as linear;
pub use vr_rs1410 as rs1410;
pub mod map;
pub mod tables;
