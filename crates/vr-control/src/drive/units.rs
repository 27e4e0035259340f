//! Speeds in drive files: a number (rad/s, or m/s for a linear motor) or revolutions per minute
//! written as `Rpm(750)`.
//!
//! RON hands an untagged enum its variant as a one-entry map, so `Rpm(750)` keeps its name where a
//! plain visitor would see only `(750)`. A file that uses `Rpm` is marked (per thread, while
//! [`parse_drive_file`](super::parse_drive_file) runs) so that a linear motor can refuse it.

use core::cell::Cell;
use core::f64::consts::PI;

use serde::{Deserialize, Deserializer};

std::thread_local! {
    static RPM_SEEN: Cell<bool> = const { Cell::new(false) };
}

#[derive(Deserialize)]
#[serde(untagged, expecting = "a speed: a number (rad/s or m/s) or Rpm(n)")]
enum SpeedInput {
    Value(f64),
    Unit(SpeedUnit),
}

#[derive(Deserialize)]
enum SpeedUnit {
    Rpm(f64),
}

/// `deserialize_with` for a speed field.
pub(crate) fn speed<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(match SpeedInput::deserialize(d)? {
        SpeedInput::Value(v) => v,
        SpeedInput::Unit(SpeedUnit::Rpm(n)) => {
            RPM_SEEN.with(|c| c.set(true));
            n * PI / 30.0
        }
    })
}

/// Run `parse`, telling whether it read an `Rpm` speed.
pub(crate) fn watching_rpm<T>(parse: impl FnOnce() -> T) -> (T, bool) {
    RPM_SEEN.with(|c| c.set(false));
    let out = parse();
    (out, RPM_SEEN.with(|c| c.replace(false)))
}
