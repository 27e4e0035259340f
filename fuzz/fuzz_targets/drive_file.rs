//! A drive file, any text, on the built-in RS-1410: parsed, validated and, when valid and short,
//! built and run for at most a few milliseconds; never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vr_drive::control::drive::{parse_drive_file, FeedforwardFile, MotorSource};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(mut f) = parse_drive_file(text) else { return };
    // Bounded work per input: a short run, small designs.
    f.duration_s = f.duration_s.min(2e-3);
    f.motor = MotorSource::Builtin("rs1410".into());
    // Designs of bounded size (the validation of larger ones is the same code).
    match &mut f.feedforward {
        FeedforwardFile::Profile { samples, strategy, .. } => {
            *samples = (*samples).min(360);
            if strategy == "min-bus-voltage" {
                return;
            }
        }
        FeedforwardFile::Scheduled { samples, speeds, .. } => {
            *samples = (*samples).min(120);
            speeds.truncate(3);
        }
        FeedforwardFile::Angles { .. } => {}
        FeedforwardFile::AngleTable { torques, angles, .. } => {
            torques.truncate(8);
            angles.truncate(64);
        }
    }
    let Ok(mut d) = f.into_drive(|_| Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?)) else {
        return;
    };
    if d.planned_steps() <= 20_000 {
        let _ = d.run(None);
    }
});
