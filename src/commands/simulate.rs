//! `vrd simulate`: a closed-loop drive run from a drive file, with the options that override the
//! file (`--speed`, `--torque`, `--duration`, `--max-steps`), and the JSON of `--json`.

use std::path::Path;

use vr_control::drive::{Drive, DriveFile, Load, SimSummary, TorqueCommand};
use vr_control::profile::ProgressFn;
use vr_control::ControlError;
use vr_core::Magnetics;

use super::{CommandError, Result};

/// What a run may override in its drive file: `vrd simulate`'s `--speed`, `--torque`,
/// `--duration` and `--max-steps` (the Python package's `speed`, `torque`, `duration`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    /// The speed a constant-speed load holds (rad/s or m/s).
    pub speed: Option<f64>,
    /// A constant torque command's value (N·m or N).
    pub torque: Option<f64>,
    /// The run's length (s).
    pub duration_s: Option<f64>,
    /// The most integration steps the run may take.
    pub max_steps: Option<u64>,
}

/// The variant name of a torque command, for messages (`Velocity`, `Steps`, ...).
pub fn command_kind(c: &TorqueCommand) -> String {
    let d = format!("{c:?}");
    d.split(|ch: char| !ch.is_alphanumeric()).next().unwrap_or("another command").to_string()
}

impl Overrides {
    /// The load with `speed` applied: only a constant-speed load's speed is overridden.
    pub fn load(&self, load: Load) -> Result<Load> {
        match (self.speed, load) {
            (None, l) => Ok(l),
            (Some(w), Load::ConstantSpeed { .. }) => Ok(Load::ConstantSpeed { speed: w }),
            (Some(_), other) => Err(CommandError::option(
                "--speed",
                format!("--speed overrides a constant-speed load, and this drive has {other:?}"),
            )),
        }
    }

    /// The torque command with `torque` applied: only a constant command is overridden.
    pub fn torque_command(&self, command: TorqueCommand) -> Result<TorqueCommand> {
        match (self.torque, command) {
            (None, c) => Ok(c),
            (Some(t), TorqueCommand::Constant(_)) => Ok(TorqueCommand::Constant(t)),
            (Some(_), other) => Err(CommandError::option(
                "--torque",
                format!(
                    "--torque overrides a constant torque command, and this drive's command is {}: edit its \
                     torque_command to run it open-loop",
                    command_kind(&other)
                ),
            )),
        }
    }

    /// Apply the load, command and length overrides to a parsed drive file (`--max-steps` is the
    /// built drive's, [`build`]).
    pub fn apply(&self, file: &mut DriveFile) -> Result<()> {
        file.load = self.load(file.load)?;
        file.torque_command = self.torque_command(file.torque_command)?;
        if let Some(d) = self.duration_s {
            file.duration_s = d;
        }
        Ok(())
    }

    /// Set again on `drive`, built from `file` (at `path`) and perhaps run since, what a run
    /// changes or these overrides set: the load and the torque command (from the file, with the
    /// overrides), the length, the step cap, no progress report; then checked as [`build`] checks.
    /// A drive whose profile design is kept so runs again without designing it anew.
    pub fn reapply(&self, drive: &mut Drive<Magnetics>, file: &DriveFile, path: &Path) -> Result<()> {
        drive.load = self.load(file.load)?;
        drive.outer = self.torque_command(file.torque_command)?.into_outer();
        drive.duration_s = self.duration_s.unwrap_or(file.duration_s);
        if let Some(n) = self.max_steps {
            drive.max_steps = n;
        }
        drive.progress = None;
        validate(drive, path)
    }
}

/// Check a drive before its run ([`Drive::validate`]), the error naming its file.
pub fn validate(drive: &Drive<Magnetics>, path: &Path) -> Result<()> {
    drive.validate().map_err(|e| CommandError::Control(ControlError::InFile(format!("{}: {e}", path.display()))))
}

/// Build the drive of `file` (read from `path`: its motor files are relative to it) with `o`
/// applied as `vrd simulate` applies its options, `progress` told of each profile design, and
/// check it ([`validate`]).
pub fn build(
    path: &Path,
    mut file: DriveFile,
    o: &Overrides,
    progress: Option<ProgressFn<'_>>,
) -> Result<Drive<Magnetics>> {
    o.apply(&mut file)?;
    let mut drive = crate::tables::build_drive_observed(path, file, &crate::tables::MotorRegistry::new(), progress)?;
    if let Some(n) = o.max_steps {
        drive.max_steps = n;
    }
    validate(&drive, path)?;
    Ok(drive)
}

/// The JSON object of `vrd simulate --json`: the run's summary, and `inputs`, what it came from
/// (the drive file, the overrides given, and the length, step and bus of the drive that ran).
pub fn summary_json(s: &SimSummary, path: &Path, o: &Overrides, drive: &Drive<Magnetics>) -> serde_json::Value {
    let mut j = serde_json::to_value(s).unwrap_or_default();
    if let Some(m) = j.as_object_mut() {
        m.insert(
            "inputs".into(),
            serde_json::json!({
                "drive": path.display().to_string(),
                "speed_override": o.speed,
                "torque_override": o.torque,
                "duration_s": drive.duration_s,
                "step_s": drive.step_s,
                "bus_voltage_v": drive.inverter.bus_voltage_v,
            }),
        );
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str) -> (std::path::PathBuf, DriveFile) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/configs").join(name);
        let f = crate::tables::read_drive_file(&path).unwrap();
        (path, f)
    }

    /// `--speed` overrides only a held speed and `--torque` only a constant command: otherwise the
    /// error names the option and what the drive has instead.
    #[test]
    fn an_override_the_drive_cannot_take_names_the_option() {
        let (path, f) = file("rs1410-velocity-step.ron");
        let o = Overrides { torque: Some(5.0), ..Default::default() };
        let e = build(&path, f.clone(), &o, None).err().unwrap();
        assert!(matches!(e, CommandError::Option { option: "--torque", .. }), "{e:?}");
        let kind = command_kind(&f.torque_command);
        assert!(e.to_string().contains(&format!("this drive's command is {kind}: edit its torque_command")), "{e}");
        assert!(kind.chars().all(char::is_alphanumeric) && !kind.is_empty(), "{kind}");
        let held = matches!(f.load, Load::ConstantSpeed { .. });
        let e = Overrides { speed: Some(5.0), ..Default::default() }.load(f.load);
        assert_eq!(e.is_ok(), held);
        if let Err(e) = e {
            assert!(matches!(e, CommandError::Option { option: "--speed", .. }), "{e:?}");
            assert!(
                e.to_string().starts_with("--speed overrides a constant-speed load, and this drive has Inertia"),
                "{e}"
            );
        }
    }

    /// A length the drive refuses is an error naming the drive file and the field.
    #[test]
    fn a_bad_length_names_the_file_and_the_field() {
        let (path, f) = file("rs1410-best.ron");
        let e = build(&path, f, &Overrides { duration_s: Some(-1.0), ..Default::default() }, None).err().unwrap();
        let m = e.to_string();
        assert!(m.starts_with(&format!("{}: ", path.display())) && m.contains("duration_s"), "{m}");
    }

    /// The overrides reach the run (the mean torque follows the overridden command; the held speed
    /// is the overridden one), a drive reset by `reapply` runs as one built afresh with the same
    /// overrides (bit for bit, wall time aside), and the JSON says what was overridden.
    #[test]
    fn overrides_reach_the_run_and_a_reapplied_drive_runs_as_a_fresh_one() {
        let (path, f) = file("rs1410-best.ron");
        let first = Overrides { duration_s: Some(0.004), ..Default::default() };
        let second = Overrides { speed: Some(2.0), torque: Some(100.0), duration_s: Some(0.004), max_steps: None };
        let mut kept = build(&path, f.clone(), &first, None).unwrap();
        kept.run(None).unwrap();
        second.reapply(&mut kept, &f, &path).unwrap();
        let (again, _) = kept.run(None).unwrap();
        let mut fresh = build(&path, f.clone(), &second, None).unwrap();
        let (want, _) = fresh.run(None).unwrap();
        assert_eq!(SimSummary { seconds: 0.0, ..again.clone() }, SimSummary { seconds: 0.0, ..want.clone() });
        assert!((want.torque_mean - 100.0).abs() < 1.0, "{}", want.torque_mean);
        assert!((want.speed_mean - 2.0).abs() < 1e-9, "{}", want.speed_mean);
        let j = summary_json(&want, &path, &second, &fresh);
        assert_eq!((&j["inputs"]["torque_override"], &j["inputs"]["speed_override"]), (&100.0.into(), &2.0.into()));
        assert_eq!((&j["inputs"]["duration_s"], &j["torque_mean"]), (&0.004.into(), &want.torque_mean.into()));
        assert_eq!(j["inputs"]["drive"], path.display().to_string());
    }
}
