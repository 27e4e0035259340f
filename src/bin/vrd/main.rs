//! `vrd`: the command line of vr-drive (docs/CONTRACT.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod angles;
mod campaign;
mod demo;
mod envelope;
mod export;
mod fmu;
mod identify;
mod info;
mod map;
mod output;
mod plot;
mod profile;
mod simulate;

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
        /// One JSON object on stdout: the identification, the profiles and the runs, with their inputs.
        #[arg(long)]
        json: bool,
    },
    /// Parse and validate a motor or drive file.
    Check {
        /// The RON file.
        file: PathBuf,
        /// One JSON object on stdout: the file, what it is, and its main figures.
        #[arg(long)]
        json: bool,
    },
    /// A torque-sharing flux profile: figures, CSV, plot; or every strategy compared.
    Profile {
        #[command(flatten)]
        design: DesignArgs,
        /// Write the profile as CSV (position,flux_wb,current_a).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write an SVG plot.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
        /// One table of every strategy at this torque and speed.
        #[arg(long)]
        compare: bool,
        /// A speed-scheduled family over speeds A:B:N under --bus-voltage: the table over position
        /// and speed a drive interpolates (feedforward `Scheduled` in a drive file).
        #[arg(long, value_name = "A:B:N")]
        family: Option<String>,
        /// min-voltage only: also a certified lower bound on the peak back-EMF of every ripple-free
        /// profile at this torque and speed, and how far above it the design is (seconds more).
        #[arg(long)]
        certify: bool,
    },
    /// A closed-loop drive run from a drive file.
    Simulate(simulate::SimulateArgs),
    /// An FMI 3.0 co-simulation FMU of a drive file (the closed loop) or a motor file (the plant).
    Fmu(fmu::FmuArgs),
    /// Fit F and R from locked-rotor measurements (paper, Sections III and VI).
    Identify(identify::IdentifyArgs),
    /// A virtual locked-rotor test bench: campaigns in the format of the shared ones, from any motor.
    Campaign {
        /// The motor file (RON).
        motor: PathBuf,
        /// Output folder (flux_experiment.csv, torque_experiment.csv).
        #[arg(long)]
        out: PathBuf,
        /// Noise seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Blocked positions of the flux experiment.
        #[arg(long, default_value_t = 24)]
        positions: usize,
        /// Blocked positions of the torque experiment.
        #[arg(long, default_value_t = 48)]
        torque_positions: usize,
        /// DC currents of the torque experiment (A), comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = [2.5, 5.0, 7.5, 10.0])]
        currents: Vec<f64>,
        /// Amplitude of the sinusoidal voltage (V).
        #[arg(long, default_value_t = 120.0)]
        voltage: f64,
        /// Instead of a fixed amplitude, turn it at each position until the current peaks at this
        /// value (A): the flux experiment of a saturating motor (for `identify --model flux-map`).
        #[arg(long, conflicts_with = "voltage")]
        peak_current: Option<f64>,
        /// One JSON object on stdout: what was written, and the options used.
        #[arg(long)]
        json: bool,
        /// Frequency of the voltage (Hz).
        #[arg(long, default_value_t = 20.0)]
        frequency: f64,
        /// Voltage noise, rms (V).
        #[arg(long, default_value_t = 0.2)]
        voltage_noise: f64,
        /// Current noise, rms (A).
        #[arg(long, default_value_t = 0.01)]
        current_noise: f64,
        /// Current-sensor offset (A).
        #[arg(long, default_value_t = 0.004)]
        current_offset: f64,
        /// Torque noise, absolute rms.
        #[arg(long, default_value_t = 0.2)]
        torque_noise: f64,
        /// Torque noise, relative part.
        #[arg(long, default_value_t = 0.005)]
        torque_noise_rel: f64,
    },
    /// Operating maps over torque and speed: can each strategy deliver the torque ripple-free under the
    /// bus voltage and the flux limit, and at what loss?
    Map(map::MapArgs),
    /// Firmware tables of a profile: C header, Rust constants or CSV, optionally fixed point.
    Export {
        #[command(flatten)]
        design: DesignArgs,
        /// c, rust or csv.
        #[arg(long, default_value = "c")]
        format: String,
        /// q15 or q31 (default: float tables).
        #[arg(long)]
        fixed_point: Option<String>,
        /// Output file (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
        /// One JSON object on stdout: the inputs, and the generated text (or the file written).
        #[arg(long)]
        json: bool,
    },
    /// A motor's static characteristics, the first pictures of an SRM: flux linkage against current at
    /// several positions, torque against position at several currents, inductance against position.
    Plot {
        /// The motor file (RON).
        motor: PathBuf,
        /// The SVG to write.
        #[arg(long, default_value = "motor.svg")]
        out: PathBuf,
        /// One JSON object on stdout: the inputs and the file written.
        #[arg(long)]
        json: bool,
    },
    /// Conventional angle control: the best turn-on, turn-off and current at a torque and speed.
    Angles(angles::AnglesArgs),
    /// The torque-speed envelope: angle control's largest torque beside the ripple-free torque of the
    /// torque-sharing profiles under the same bus, the base speed, and a picture.
    Envelope(envelope::EnvelopeArgs),
    /// Derived figures of a motor.
    Info {
        /// The motor file (RON).
        motor: PathBuf,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// A profile design point on the command line, shared by `profile` and `export`.
#[derive(clap::Args, Clone)]
pub struct DesignArgs {
    /// The motor file (RON).
    pub motor: PathBuf,
    /// min-copper, min-voltage, speed-scheduled, linear, cubic, sinusoidal or exponential.
    #[arg(long, default_value = "min-voltage")]
    pub strategy: String,
    /// Design torque (N·m, or N for a linear motor).
    #[arg(long, allow_negative_numbers = true)]
    pub torque: f64,
    /// Speed where the peak voltage is evaluated (and designed for): rad/s (m/s for a linear motor),
    /// or with a unit, `750rpm`, `78.5rad/s`, `0.5m/s`. Without it no peak voltage is reported, and
    /// the strategies whose design depends on the speed (speed-scheduled, min-bus-voltage) refuse.
    #[arg(long, allow_negative_numbers = true, value_parser = parse_speed)]
    pub speed: Option<f64>,
    /// Samples per step, a multiple of the phase count.
    #[arg(long, default_value_t = 360)]
    pub samples: usize,
    /// Inverter bus voltage (V), for speed-scheduled (and profile --compare).
    #[arg(long)]
    pub bus_voltage: Option<f64>,
}

impl DesignArgs {
    /// The speed to design at: the one given, or (for a strategy whose design does not depend on
    /// it) zero; `what` names the command for the error.
    pub fn design_speed(&self, strategy: &str, what: &str) -> anyhow::Result<f64> {
        Ok(vr_drive::commands::design_speed(strategy, self.speed, what)?)
    }
}

fn main() -> ExitCode {
    // A reader that closes the pipe early (`vrd ... | head`) ends the output, not the program with a
    // panic: `println!` panics on a closed stdout, and this quiet exit is what Unix tools do.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info.payload().downcast_ref::<String>().map(String::as_str).unwrap_or("");
        if msg.contains("failed printing to stdout") {
            std::process::exit(0);
        }
        default_hook(info);
    }));
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo { out, json } => demo::run(&out, json),
        Command::Check { file, json } => info::check(&file, json),
        Command::Plot { motor, out, json } => load_motor(&motor).and_then(|m| {
            plot::motor(&m, &out)?;
            if json {
                let v = serde_json::json!({
                    "inputs": {"motor": motor.display().to_string(), "out": out.display().to_string()},
                    "written": out.display().to_string(),
                    "motor": m.name(),
                });
                println!("{v}");
            }
            Ok(())
        }),
        Command::Info { motor, json } => info::info(&motor, json),
        Command::Export { design, format, fixed_point, out, json } => {
            export::run(&export::ExportArgs { design, format, fixed_point, out, json })
        }
        Command::Map(a) => map::run(&a),
        Command::Campaign {
            motor,
            out,
            seed,
            positions,
            torque_positions,
            currents,
            voltage,
            peak_current,
            json,
            frequency,
            voltage_noise,
            current_noise,
            current_offset,
            torque_noise,
            torque_noise_rel,
        } => load_motor(&motor).and_then(|m| {
            let o = vr_drive::core::identify::CampaignOptions {
                flux_positions: positions,
                torque_positions,
                currents_a: currents,
                voltage_amplitude_v: voltage,
                peak_current_a: peak_current,
                frequency_hz: frequency,
                voltage_noise_v: voltage_noise,
                current_noise_a: current_noise,
                current_offset_a: current_offset,
                torque_noise: (torque_noise, torque_noise_rel),
                seed,
                ..Default::default()
            };
            let (f, t) = campaign::run(&m, &out, &o)?;
            if json {
                let peak = f.iter().map(|r| r.current_a.abs()).fold(0.0, f64::max);
                let j = serde_json::json!({
                    "motor": motor.display().to_string(),
                    "out": out.display().to_string(),
                    "flux_samples": f.len(),
                    "positions": positions,
                    "torque_samples": t.len(),
                    "peak_current_a": peak,
                    "options": {
                        "seed": o.seed, "torque_positions": o.torque_positions, "currents_a": o.currents_a,
                        "voltage_amplitude_v": o.voltage_amplitude_v, "peak_current_a": o.peak_current_a,
                        "frequency_hz": o.frequency_hz, "voltage_noise_v": o.voltage_noise_v,
                        "current_noise_a": o.current_noise_a, "current_offset_a": o.current_offset_a,
                        "torque_noise": o.torque_noise,
                    },
                });
                println!("{j}");
                return Ok(());
            }
            println!(
                "{}: {} flux samples at {positions} positions, {} torque samples",
                out.display(),
                f.len(),
                t.len()
            );
            Ok(())
        }),
        Command::Identify(a) => identify::run(&a),
        Command::Angles(a) => angles::run(&a),
        Command::Envelope(a) => envelope::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Fmu(a) => fmu::run(&a),
        Command::Profile { design, csv, plot, json, compare, family, certify } => {
            profile::run(&profile::ProfileArgs { design, csv, plot, json, compare, family, certify })
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A progress bar on stderr when it is a terminal (never otherwise, so never in `--json` output
/// captured by a program), showing `what` and the time left; `None` when not a terminal.
pub fn progress_bar(len: u64, what: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!("{{bar:30}} {{percent:>3}} % {what}, {{eta}} left"))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    Some(bar)
}

/// A spinner with the elapsed time on stderr when it is a terminal, for work of unknown length.
pub fn spinner(what: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!("{{spinner}} {what} {{elapsed}}"))
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    Some(bar)
}

/// A speed: a number in rad/s (or m/s), or with its unit: `rpm`, `rad/s`, `m/s`, `mm/s`.
pub fn parse_speed(s: &str) -> std::result::Result<f64, String> {
    let t = s.trim();
    let (num, scale) = [("rpm", 2.0 * std::f64::consts::PI / 60.0), ("rad/s", 1.0), ("mm/s", 1e-3), ("m/s", 1.0)]
        .iter()
        .find_map(|(u, k)| t.strip_suffix(u).map(|n| (n.trim(), *k)))
        .unwrap_or((t, 1.0));
    let v: f64 = num
        .parse()
        .map_err(|_| format!("'{s}' is not a speed: a number (rad/s or m/s) or one with rpm, rad/s, m/s"))?;
    if !v.is_finite() {
        return Err(format!("'{s}' is not a finite speed"));
    }
    Ok(v * scale)
}

/// Read a file to a string, naming it on failure.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Load and validate a motor file; errors are prefixed with the file name (and line:column), and
/// what building it noticed goes to stderr.
pub fn load_motor(path: &Path) -> Result<vr_drive::core::Motor<vr_drive::core::Magnetics>> {
    output::register_input(path);
    let m = vr_drive::commands::load_motor(path)?;
    for w in m.warnings() {
        eprintln!("warning: {}: {w}", path.display());
    }
    Ok(m)
}
