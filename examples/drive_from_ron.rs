//! Load a drive file and run it.
//!
//! ```sh
//! cargo run --release --example drive_from_ron [examples/configs/rs1410-best.ron]
//! ```

use std::path::{Path, PathBuf};

/// Run the example on the file named on the command line, or on `rs1410-best.ron`.
pub fn main() -> anyhow::Result<()> {
    let path: PathBuf = std::env::args().nth(1).map(PathBuf::from).unwrap_or_else(default_file);
    run(&path)
}

/// The shipped best-loop drive.
pub fn default_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs/rs1410-best.ron")
}

/// Load the drive file at `path` (its motor resolved as the command line does: files relative to it,
/// flux maps, built-in motors by name) and run it.
pub fn run(path: &Path) -> anyhow::Result<()> {
    let mut drive = vr_drive::tables::load_drive(path)?;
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
