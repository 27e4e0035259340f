//! A user's program on the vr-drive library alone (`default-features = false`): one call loads a
//! drive file (its motor, relative paths, flux maps and all), and the drive is stepped a controller
//! period at a time, its state printed as it goes.
//!
//! ```sh
//! cargo run --release -p library-user -- examples/configs/srm-8-6-deadbeat.ron
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let path = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/rs1410-best.ron"));
    let mut drive = match vr_drive::tables::load_drive(&path) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut running = match drive.start(None) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let half = running.planned_periods() / 2;
    for k in 0..2 * half {
        if let Err(e) = running.step_period() {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
        if k % (half / 5).max(1) == 0 {
            let s = running.state();
            println!(
                "t {:.4} s  x {:.4}  w {:.3}  torque {:.3}  currents {:?}",
                s.time_s, s.position, s.speed, s.torque, s.current_a
            );
        }
    }
    let (summary, _) = running.finish();
    println!("mean torque {:.3}, ripple {:.3} % p-p", summary.torque_mean, summary.torque_ripple_pp_percent);
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    ExitCode::SUCCESS
}
