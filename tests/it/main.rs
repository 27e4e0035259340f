//! The integration tests of vr-drive: one binary, data-driven where it can be.
#![allow(clippy::unwrap_used)]

mod angles;
mod cli;
mod design_tools;
mod drive;
mod examples;
mod figures_cli;
mod files;
mod hardening;
mod identify;
mod limits;
mod map;
mod model;
mod own_motor;
mod quirks;
mod speed;
mod stepping;
mod tabulated;
mod unseen_tables;
mod voltage_limited;

use vr_drive::core::{Magnetics, Motor};

/// The two motors every physics test runs on: the rotating RS-1410 and the linear example, both as
/// parsed from their shipped files.
pub fn motors() -> Vec<Motor<Magnetics>> {
    vec![
        vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON).expect("rs1410.ron is valid"),
        vr_drive::core::file::parse_motor(vr_drive::linear::LINEAR_EXAMPLE_RON).expect("linear-example.ron is valid"),
    ]
}

/// Deterministic pseudo-random numbers in [0, 1) (SplitMix64), for inputs that must not depend on a seed file.
pub struct SplitMix(pub u64);
impl SplitMix {
    /// The next number in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}
