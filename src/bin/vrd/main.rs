//! `vrd`: the command line of vr-drive (CONTRACT.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod demo;
mod info;

#[derive(Parser)]
#[command(name = "vrd", version, about = "Variable-reluctance motors: model, identify, control, simulate")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job on built-in defaults (RS-1410 reference motor).
    Demo {
        /// Where pictures and CSV go.
        #[arg(long, default_value = "vrd-demo")]
        out: PathBuf,
    },
    /// Parse and validate a motor or drive file.
    Check {
        /// The RON file.
        file: PathBuf,
    },
    /// Derived figures of a motor.
    Info {
        /// The motor file (RON).
        motor: PathBuf,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo { out } => demo::run(&out),
        Command::Check { file } => info::check(&file),
        Command::Info { motor, json } => info::info(&motor, json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Read a file to a string, naming it on failure.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Load and validate a motor file; errors are prefixed with the file name (and line:column).
pub fn load_motor(path: &Path) -> Result<vr_drive::core::Motor<vr_drive::core::Magnetics>> {
    let text = read_text(path)?;
    vr_drive::core::file::parse_motor(&text).map_err(|e| anyhow::anyhow!("{}:{e}", path.display()))
}
