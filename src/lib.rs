//! # vr-drive
//!
//! Variable-reluctance motors: model, identify, control ripple-free, simulate. One facade over the
//! workspace crates, the loading of files as the `vrd` command line loads them ([`tables`]), and what
//! its commands `info`, `check`, `identify` and `simulate` compute behind their options
//! ([`commands`]: the command line and the Python package both call it).
//! With `default-features = false` the library comes without the command line's dependencies.
//!
//! ## Example
//! A shipped flux-map motor and a shipped drive file, one call each; then the drive's run.
//!
//! ```
//! let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
//! let motor = vr_drive::tables::load_motor(&root.join("examples/motors/srm-6-4.ron")).unwrap();
//! assert_eq!(motor.n_phases(), 3);
//! let mut drive = vr_drive::tables::load_drive(&root.join("examples/configs/rs1410-best.ron")).unwrap();
//! drive.duration_s = 0.004;
//! let (summary, _) = drive.run(None).unwrap();
//! assert!((summary.torque_mean - 170.0).abs() < 5.0);
//! ```
pub use vr_control as control;
pub use vr_core as core;
pub use vr_linear as linear;
pub use vr_rs1410 as rs1410;
pub mod angles;
pub mod cache;
pub mod commands;
pub mod figures;
pub mod map;
pub mod tables;

/// What a program on the facade uses most, one `use vr_drive::prelude::*;` away: the motor types and
/// the `psi(i, x)` adapter, the design entry points, the feedforwards (the leveled one for any model
/// whose torque is not `Phi² h(x)`), the drive builder and its parts, and the loaders.
pub mod prelude {
    pub use crate::tables::{load_drive, load_drive_with, load_motor, MotorRegistry};
    pub use vr_control::design::{design, DesignPoint, Strategy};
    pub use vr_control::drive::{
        Bridge, DeadbeatFlux, Drive, DriveBuilder, DriveFile, FluxObserver, Inverter, Load, MotorSource, RunningDrive,
        SimSummary, SlidingModeCurrent, TorqueCommand,
    };
    pub use vr_control::profile::FEEDFORWARD_LEVELS;
    pub use vr_control::{
        design_feedforward, FeedforwardStrategy, Interpolation, LeveledFeedforward, ProfileTable, SampledProfile,
        TableFeedforward,
    };
    pub use vr_core::conformance;
    pub use vr_core::{
        FluxLinkage, FluxLinkageModel, Geometry, MagneticModel, Magnetics, Mechanics, Motor, MotorParams,
    };
}

/// The guides of `docs/`, whose Rust blocks are compiled and run as doctests.
pub mod guide {
    #[doc = include_str!("../docs/how-to-add-a-motor.md")]
    pub mod how_to_add_a_motor {}
    #[doc = include_str!("../docs/drive-files.md")]
    pub mod drive_files {}
}
