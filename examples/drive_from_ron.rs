//! Load a drive file and run it.
//!
//! ```sh
//! cargo run --release --example drive_from_ron [examples/configs/rs1410-best.ron]
//! ```

use std::path::{Path, PathBuf};

use vr_drive::control::drive::{parse_drive_file, MotorSource};
use vr_drive::control::ControlError;

/// Run the example on the file named on the command line, or on `rs1410-best.ron`.
pub fn main() -> anyhow::Result<()> {
    let path: PathBuf = std::env::args().nth(1).map(PathBuf::from).unwrap_or_else(default_file);
    run(&path)
}

/// The shipped best-loop drive.
pub fn default_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/rs1410-best.ron")
}

/// Load the drive file at `path` and run it.
pub fn run(path: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path)?;
    let file = parse_drive_file(&text).map_err(|e| anyhow::anyhow!("{}:{e}", path.display()))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    // Motor files named in the drive file are relative to it.
    let mut drive = file.into_drive(|src| match src {
        MotorSource::File(f) => {
            let text = std::fs::read_to_string(base.join(f))
                .map_err(|e| ControlError::out_of_range("motor.File", f, format!("a readable file ({e})")))?;
            Ok(vr_drive::core::file::parse_motor(&text)?)
        }
        MotorSource::Builtin(_) => Ok(vr_drive::core::file::parse_motor(vr_drive::rs1410::RS1410_RON)?),
        MotorSource::Inline(m) => Ok(m.clone().into_motor()?),
    })?;
    let (s, _) = drive.run(None)?;
    println!("{}: {} + {}", path.display(), drive.feedforward.name(), drive.inner.name());
    println!(
        "torque {:.2}, ripple {:.2} % p-p, switching {:.1} kHz",
        s.torque_mean,
        s.torque_ripple_pp_percent,
        s.max_switching_hz / 1e3
    );
    Ok(())
}
